"""The package boundaries of docs/architecture.md, Packages, checked on every import statement of the tree."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("firmware_py", "drivers", "hil", "tools")
# What each package may import of ours. drivers takes from hil only the plant/rig (for sim://) and
# the wire protocols (for hil-serial:/hil-can:).
ALLOWED = {
    "firmware_py": {"firmware_py"},
    "hil": {"hil", "firmware_py"},         # never drivers or tools
    "drivers": {"drivers", "hil.maglev", "hil.jitter", "hil.wire", "hil.can_codec", "hil.slcan"},
    "tools": set(OURS),
}


def imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "hil":      # from hil import wire
                for a in node.names:
                    yield f"hil.{a.name}"
            else:
                yield node.module


def violations(package, paths):
    out = []
    for path in paths:
        for name in imports(path):
            if name.split(".")[0] in OURS and not any(name == a or name.startswith(a + ".") for a in ALLOWED[package]):
                out.append(f"{path.name} imports {name}")
    return out


@pytest.mark.parametrize("package", OURS)
def test_package_imports_respect_the_boundaries(package):
    bad = violations(package, sorted((ROOT / package).glob("*.py")))
    assert not bad, "\n".join(bad)


def test_the_check_sees_a_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import drivers\nfrom hil import emulator\nfrom firmware_py.control import Axis\n")
    assert violations("hil", [f]) == ["x.py imports drivers"]
    assert violations("drivers", [f]) == ["x.py imports hil.emulator", "x.py imports firmware_py.control"]


def test_firmware_imports_no_numpy():
    for path in (ROOT / "firmware_py").glob("*.py"):
        assert not any(n.split(".")[0] == "numpy" for n in imports(path)), path.name
