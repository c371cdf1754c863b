"""The core install works without the optional extras: pinocchio ([robot]) and scipy ([mat]).

A subprocess hides them (``sys.modules[name] = None``: ``import name`` then fails as for a package
that is not installed); the commands that need one are refused at once with the install command, and
everything else runs.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from maglev.cli import SUBCOMMANDS
from maglev.errors import EXTRAS

REPO = Path(__file__).resolve().parents[2]
HANG_GUARD_S = 120


def maglev_without(hidden, *argv):
    code = ("import sys\n"
            f"for name in {list(hidden)!r}:\n"
            "    sys.modules[name] = None\n"
            "from maglev.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=REPO, capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=HANG_GUARD_S)


@pytest.mark.parametrize("argv, missing", [
    (["robot", "--duration", "0.01"], "pinocchio"),
    (["robot", "--duration", "0.01", "--format", "mat"], "pinocchio"),
    (["robot", "--duration", "0.01", "--format", "mat"], "scipy"),
    (["experiment", "--duration", "0.05", "--format", "svg,mat"], "scipy"),
    (["run", "--daq", "sim://maglev", "--no-rt", "--duration", "0.05", "--format", "mat"], "scipy"),
    (["plot", "{out}", "--format", "mat"], "scipy"),
])
def test_a_command_that_needs_a_missing_extra_is_refused_at_once_naming_it(tmp_path, argv, missing):
    out = tmp_path / "out"
    extra = EXTRAS[missing]
    argv = [a.replace("{out}", str(out)) for a in argv]
    r = maglev_without([missing], *argv, *([] if argv[0] == "plot" else ["--out", str(out)]))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"maglev {argv[0]}: "), r.stderr
    assert f"pip install 'maglev-ftdo[{extra}]'" in lines[0]
    assert not out.exists()                                   # refused before anything was made
    assert r.stdout == ""


def test_every_subcommand_loads_and_shows_its_help_without_the_extras():
    for name in SUBCOMMANDS:
        r = maglev_without(EXTRAS, name, "--help")
        assert r.returncode == 0, (name, r.stderr)
        assert "usage: maglev " + name in r.stdout


def test_the_core_commands_run_without_the_extras(tmp_path):
    robot = tmp_path / "robot"
    # made with pinocchio, in this process; redrawn below without it
    from maglev.cli import main
    assert main(["robot", "--duration", "0.2", "--no-figures", "--out", str(robot)]) == 0
    runs = [["experiment", "--duration", "0.2", "--format", "svg", "--out", str(tmp_path / "exp")],
            ["run", "--daq", "sim://maglev", "--no-rt", "--duration", "0.2", "--out", str(tmp_path / "run")],
            ["jitter", "--baseline", "--no-rt", "--duration", "0.1", "--out", str(tmp_path / "jit")],
            ["plot", str(robot)]]
    for argv in runs:
        r = maglev_without(EXTRAS, *argv)
        assert r.returncode == 0, (argv, r.stderr)
    assert json.loads((tmp_path / "exp" / "metrics.json").read_text())["controllers"]
    assert (robot / "fig4_path_3d.png").is_file()


def test_loading_every_subcommand_imports_no_extra():
    code = ("import sys\n"
            "from maglev.cli import SUBCOMMANDS, build_parser\n"
            "for name in SUBCOMMANDS:\n"
            "    build_parser([name])\n"
            f"print(sorted(m for m in {list(EXTRAS)!r} if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=HANG_GUARD_S)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
