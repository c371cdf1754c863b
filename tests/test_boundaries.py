"""The package's shape, checked on every import statement of the tree (docs/architecture.md):

* one import name: nothing of ours imports the bare folder names (tools, hil, drivers, firmware_py);
* the boundaries: firmware imports only itself, hil never drivers or the tools, drivers only the
  parts of hil it needs;
* library code never imports the command line;
* no import circle anywhere in the package, function-level imports included.

Modules are named as installed: tools/X.py is maglev.X, hil/X.py is maglev.hil.X, and so on.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"tools": "maglev", "hil": "maglev.hil", "drivers": "maglev.drivers", "firmware_py": "maglev.firmware"}
BARE = set(FOLDERS) - {"maglev"}
# What each part may import of ours, by module-name prefix.
ALLOWED = {
    "maglev.firmware": ("maglev.firmware",),
    "maglev.hil": ("maglev.hil", "maglev.firmware"),          # never drivers or the tools
    # the card, the rig file's parameter classes and their checks, the emulated rig for sim://, the
    # links' codecs and bus
    "maglev.drivers": ("maglev.drivers", "maglev.hil.card", "maglev.hil.checks", "maglev.hil.params",
                       "maglev.hil.disturbance", "maglev.hil.rig", "maglev.hil.jitter", "maglev.hil.wire",
                       "maglev.hil.can_codec", "maglev.hil.can_bus", "maglev.hil.slcan"),
}
CLI = "maglev.cli"
# Developer tools in tools/ that the wheel leaves out.
DEV = "maglev.dev"


def module_files():
    """{module name: path} for every .py file of the four folders."""
    out = {}
    for folder, prefix in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join([prefix, *parts])
            # maglev.hil etc. come from their own folders, not from tools/hil
            if folder == "tools" and len(parts) and parts[0] in ("hil", "drivers", "firmware"):
                raise AssertionError(f"{path} would shadow {name}")
            out[name] = path
    return out


MODULES = module_files()


def is_package(name):
    return MODULES.get(name, Path()).name == "__init__.py"


def raw_imports(path, module):
    """(imported name, line) for every import statement, relative ones resolved."""
    package = module if is_package(module) else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            for a in node.names:
                sub = f"{mod}.{a.name}"
                yield (sub if sub in MODULES else mod), node.lineno


def edges(module):
    """The modules of ours that ``module`` imports (a name of ours that is no module is its package)."""
    out = set()
    for name, _ in raw_imports(MODULES[module], module):
        while name and name not in MODULES and name.startswith("maglev"):
            name = name.rpartition(".")[0]
        if name in MODULES and name != module:
            out.add(name)
    return out


def unresolved(module):
    """The names of ours that ``module`` imports and that are neither a module nor a name in one."""
    out = []
    for name, line in raw_imports(MODULES[module], module):
        if not name.startswith("maglev") or name in MODULES:
            continue
        parent, _, leaf = name.rpartition(".")
        # "from maglev.x import NAME": NAME must then be defined in maglev.x (or be a submodule)
        if parent in MODULES and leaf in defined_names(parent):
            continue
        out.append(f"{module}:{line} imports {name}")
    return list(dict.fromkeys(out))


def defined_names(module):
    tree = ast.parse(MODULES[module].read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                names |= {n.id for n in ast.walk(target) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    if module == "maglev":          # the API's names resolve lazily (module-level __getattr__)
        names |= set(ast.literal_eval(next(
            n.value for n in tree.body if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "_HOMES")))
    return names


def test_every_import_of_ours_resolves():
    bad = [x for m in MODULES for x in unresolved(m)]
    assert not bad, "\n".join(bad)


def test_the_tree_is_mapped():
    assert {"maglev", "maglev.cli", "maglev.hil", "maglev.drivers", "maglev.firmware"} <= set(MODULES)


def absolute_imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield node.lineno, [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.lineno, [node.module]


def code_strings(tree):
    """String constants that are Python source (a child's ``-c`` code, MicroPython code): (line, tree)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and "import " in node.value:
            try:
                yield node.lineno, ast.parse(node.value)
            except SyntaxError:
                continue


@pytest.mark.parametrize("folder", [*FOLDERS, "tests"])
def test_no_bare_folder_name_is_imported(folder):
    bad = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if "node_modules" in path.parts:
            continue
        tree = ast.parse(path.read_text(), str(path))
        for line, names in absolute_imports(tree):
            bad += [f"{path.relative_to(ROOT)}:{line} imports {n}" for n in names if n.split(".")[0] in BARE]
        # Code run by a child process: on a board the firmware's package is firmware_py (its bundle's
        # lib/firmware_py/), so only that name may appear there. tests/packaging imports the bare names
        # on purpose: they are another distribution's there, installed beside the wheel.
        for at, code in ([] if "packaging" in path.parts else code_strings(tree)):
            for _, names in absolute_imports(code):
                bad += [f"{path.relative_to(ROOT)}:{at} runs code importing {n}" for n in names
                        if n.split(".")[0] in BARE - {"firmware_py"}]
    assert not bad, "\n".join(bad)


def violations(prefix):
    out = []
    for module, path in MODULES.items():
        if not (module == prefix or module.startswith(prefix + ".")):
            continue
        for name in edges(module):
            if name.startswith("maglev") and not any(name == a or name.startswith(a + ".") for a in ALLOWED[prefix]):
                out.append(f"{module} imports {name}")
    return out


@pytest.mark.parametrize("prefix", sorted(ALLOWED))
def test_package_imports_respect_the_boundaries(prefix):
    bad = violations(prefix)
    assert not bad, "\n".join(bad)


def test_library_code_never_imports_the_command_line():
    bad = [f"{m} imports {n}" for m in MODULES if not (m == CLI or m.startswith(CLI + ".") or m == "maglev.__main__"
                                                      or m.startswith(DEV))
           for n in edges(m) if n == CLI or n.startswith(CLI + ".")]
    assert not bad, "\n".join(bad)


def cycles(graph):
    """Every strongly connected component of more than one module (or a module importing itself)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):   # Tarjan, iterative enough for a tree of a few hundred modules
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle():
    graph = {m: edges(m) for m in MODULES}
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_the_checks_see_a_violation_and_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_firmware_imports_no_numpy():
    for module, path in MODULES.items():
        if module.startswith("maglev.firmware"):
            assert not any(n.split(".")[0] == "numpy" for n, _ in raw_imports(path, module)), module
