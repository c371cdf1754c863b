"""The wheel as a user gets it: built from a copy of the tree, installed into fresh venvs outside the
repository, run from a folder outside it with no PYTHONPATH.

The fresh venvs have no pip and no dependencies of their own: a ``.pth`` line adds the test
interpreter's site-packages after theirs, so numpy, matplotlib, python-can, mpy-cross ... come from
there without a download. A path line of a ``.pth`` file is not a site directory, so the ``.pth`` files
inside it (the editable install's finder among them) are not run: ``maglev`` can only come from the
installed wheel, and the tests check that it does.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))   # wheel_layout.py, the layout pyproject.toml declares
from wheel_layout import PACKAGE_DIR, PYPROJECT, REPO  # noqa: E402


def _pyproject(name: str, rest: str) -> str:
    """A throwaway distribution's pyproject.toml, built by the same backend as maglev-ftdo."""
    return f"""
        [build-system]
        requires = {json.dumps(PYPROJECT["build-system"]["requires"])}
        build-backend = "setuptools.build_meta"

        [project]
        name = "{name}"
        version = "1.0"
        """ + rest


# A distribution that ships the generic top-level names the old layout installed.
THROWAWAY = {
    "pyproject.toml": _pyproject("throwaway-generic-names", """
        [tool.setuptools]
        packages = ["tools", "hil", "drivers"]
        """),
    "tools/__init__.py": "WHO = 'throwaway'\n",
    "tools/cli.py": "def main():\n    return 'throwaway'\n",
    "hil/__init__.py": "WHO = 'throwaway'\n",
    "drivers/__init__.py": "WHO = 'throwaway'\n",
}

# A third-party DAQ backend, registered through the maglev.daq entry points. It also claims the
# built-in scheme sim:, which must not take it over (maglev.drivers: built-ins win).
TOYDAQ = {
    "pyproject.toml": _pyproject("maglev-toydaq", """
        [project.entry-points."maglev.daq"]
        toy = "toydaq:ToyDAQ"
        sim = "toydaq:ToyDAQ"

        [tool.setuptools]
        py-modules = ["toydaq"]
        """),
    "toydaq.py": '''
        """toy:NAME[?code=N]: a loopback card. Every AI conversion gives `code` (default 2048), AO
        codes are kept in .ao, the DI lines read back the DO lines."""
        from maglev.drivers import DAQ, PCI1711, DaqValueError


        class ToyDAQ(DAQ):
            scheme = "toy"
            url_options = {"code": int}

            def __init__(self, target="", *, code=2048, **common):
                url = common.get("url") or "toy:"
                if not target:
                    raise DaqValueError(f"{url}: a toy card needs a name (toy:NAME)")
                self.code, self.ao, self.do = code, {}, 0
                super().__init__(PCI1711, **common)

            def _read_ai_code(self, channel, range_index, aref):
                return self.code

            def _write_ao_code(self, channel, range_index, code):
                self.ao[channel] = code

            def _read_di(self):
                return self.do

            def _write_do(self, mask):
                self.do = mask

            def _close(self):
                pass
        ''',
}


def _write_tree(root: Path, files: dict) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text).lstrip())
    return root


def _copy_repo(dst: Path) -> Path:
    """What `pip wheel .` reads: the project files and the folders package-dir maps (pyproject.toml)."""
    dst.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, dst / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build", "node_modules")
    for folder in sorted(set(PACKAGE_DIR.values())):
        shutil.copytree(REPO / folder, dst / folder, ignore=ignore)
    return dst


def clean_env(venv: Path) -> dict:
    """The environment of a user's shell with only this venv on PATH: nothing points at the repo."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP", "MAGLEV_TRACEBACK")}
    env["PATH"] = str(venv / "bin") + os.pathsep + env.get("PATH", "")
    env["PYTHONNOUSERSITE"] = "1"
    env["MPLBACKEND"] = "Agg"
    return env


class Venv:
    """A fresh venv with some wheels installed; run() runs a command in it from `cwd` (outside the repo)."""

    def __init__(self, root: Path, wheels: list[Path]):
        self.root = root
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(root)], check=True, timeout=120)
        self.python = root / "bin" / "python"
        site = subprocess.run([str(self.python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                              capture_output=True, text=True, check=True).stdout.strip()
        #: the test interpreter's site-packages, where the venv's dependencies come from
        self.dependencies = sorted({sysconfig.get_path("purelib"), sysconfig.get_path("platlib")})
        Path(site, "_test_dependencies.pth").write_text("".join(f"{p}\n" for p in self.dependencies))
        self.site = Path(site)
        self.cwd = root.parent / f"{root.name}-work"
        self.cwd.mkdir()
        self.env = clean_env(root)
        self.pip("install", "--no-deps", "--no-index", "--ignore-installed", *map(str, wheels))

    def pip(self, *args: str) -> None:
        # The test interpreter's pip, acting on this venv (pip >= 22.3), so the venv needs none of its own.
        r = subprocess.run([sys.executable, "-m", "pip", "--python", str(self.python), "-q", *args],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"pip {' '.join(args)}: {r.stdout}{r.stderr}"

    def run(self, *args: str, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
        """args[0] is a console script of the venv (maglev) or python."""
        exe = self.python if args[0] == "python" else self.root / "bin" / args[0]
        return subprocess.run([str(exe), *args[1:]], cwd=self.cwd, env=self.env, capture_output=True,
                              text=True, timeout=timeout, **kw)

    def popen(self, *args: str, **kw) -> subprocess.Popen:
        return subprocess.Popen([str(self.root / "bin" / args[0]), *args[1:]], cwd=self.cwd, env=self.env,
                                text=True, **kw)


@pytest.fixture(scope="session")
def wheels(tmp_path_factory) -> dict:
    """name -> wheel file: maglev-ftdo from a copy of the tree, and the two throwaway distributions.
    One `pip wheel` call; its build environments come from the package index (or pip's cache)."""
    tmp = tmp_path_factory.mktemp("wheels")
    assert REPO not in tmp.parents, "the wheel tests must run outside the repository"
    srcs = [_copy_repo(tmp / "maglev-src"), _write_tree(tmp / "throwaway-src", THROWAWAY),
            _write_tree(tmp / "toydaq-src", TOYDAQ)]
    dist = tmp / "dist"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), *map(str, srcs)],
                       capture_output=True, text=True, timeout=600, cwd=tmp)
    assert r.returncode == 0, r.stdout + r.stderr
    found = {p.name.split("-")[0]: p for p in dist.glob("*.whl")}
    assert sorted(found) == ["maglev_ftdo", "maglev_toydaq", "throwaway_generic_names"], found
    return found


@pytest.fixture(scope="session")
def make_venv(tmp_path_factory):
    """make_venv(*wheels) -> a Venv with them installed."""
    def make(*wheel_files: Path) -> Venv:
        return Venv(tmp_path_factory.mktemp("venv") / "venv", list(wheel_files))
    return make


@pytest.fixture(scope="session")
def installed(wheels, make_venv) -> Venv:
    """maglev-ftdo and the toy DAQ backend (its own top-level module, toydaq) in a fresh venv."""
    return make_venv(wheels["maglev_ftdo"], wheels["maglev_toydaq"])
