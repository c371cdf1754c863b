import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent / "firmware"))   # golden.py


@pytest.fixture(scope="session")
def node():
    """Node.js with the MicroPython WebAssembly runtime installed from npm (package-lock.json). A
    missing node or registry is a failure, not a skip: this test is part of every run."""
    exe = shutil.which("node")
    npm = shutil.which("npm")
    if exe is None or npm is None:
        pytest.fail("node and npm are needed to run the MicroPython golden test (Debian: apt-get install nodejs npm)")
    if not (HERE / "node_modules" / "@micropython" / "micropython-webassembly-pyscript").is_dir():
        r = subprocess.run([npm, "ci", "--no-audit", "--no-fund", "--loglevel=error"], cwd=HERE,
                           capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            pytest.fail(f"npm ci in {HERE} failed: {r.stderr.strip()[-2000:]}")
    return exe
