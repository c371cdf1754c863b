"""The WebAssembly stand-in of a board: MicroPython's npm runtime (installed once, from the stand-in's
package-lock.json, into a cache folder) and the Node command that runs a bundle on it.

The stand-in's own files (standin/: standin.mjs, package.json, package-lock.json) are package data
of maglev.pil (pyproject.toml), found through importlib.resources, not the working directory.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

from maglev.errors import UsageError

# A regular package's resources are files beside its modules, in a wheel as in a checkout.
STANDIN = Path(str(resources.files(__package__) / "standin"))
RUNTIME_PACKAGE = "@micropython/micropython-webassembly-pyscript"
RUNTIME_VERSION = "1.27.0"
NODE_HINT = "Node.js >= 18 and npm (Debian: apt-get install nodejs npm; or give --port for a board)"


def runtime_dir() -> Path:
    """Where the stand-in's npm runtime lives: $MAGLEV_MICROPYTHON_RUNTIME, else a cache folder."""
    given = os.environ.get("MAGLEV_MICROPYTHON_RUNTIME")
    if given:
        return Path(given)
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "maglev-ftdo" / f"micropython-webassembly-{RUNTIME_VERSION}"


def ensure_runtime() -> tuple[str, Path]:
    """node, and a runtime folder with the npm package installed from the stand-in's package-lock.json
    (npm ci, once)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        raise UsageError(f"the board stand-in needs {NODE_HINT}")
    rt = runtime_dir()
    if not (rt / "node_modules" / RUNTIME_PACKAGE / "micropython.mjs").is_file():
        try:
            rt.mkdir(parents=True, exist_ok=True)
            for name in ("package.json", "package-lock.json"):
                shutil.copyfile(STANDIN / name, rt / name)
        except OSError as exc:
            raise UsageError(f"cannot prepare the stand-in's runtime folder {rt}: {exc.strerror or exc} "
                             "(set MAGLEV_MICROPYTHON_RUNTIME to a writable folder)") from None
        print(f"maglev pil: installing the MicroPython WebAssembly runtime {RUNTIME_VERSION} from npm into {rt} "
              "(once)", file=sys.stderr, flush=True)
        r = subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=rt, capture_output=True,
                           text=True, timeout=600)
        if r.returncode != 0:
            raise RuntimeError(f"npm ci in {rt} failed: {r.stderr.strip()[-500:]}")
    return node, rt


def standin_command(node, rt, bundle, tty_path=None, code=()) -> list[str]:
    """The stand-in running the bundle's main.py on a tty, or each of ``code`` as a top-level call."""
    cmd = [node, str(STANDIN / "standin.mjs"), "--runtime", str(rt), "--bundle", str(bundle)]
    if tty_path is not None:
        cmd += ["--tty", tty_path]
    for c in code:
        cmd += ["--exec", c]
    return cmd


def node_version(node) -> str:
    r = subprocess.run([node, "--version"], capture_output=True, text=True, timeout=30)
    return r.stdout.strip()
