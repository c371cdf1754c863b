"""The built wheel, installed into a fresh venv outside the repository, run as a user runs it: one
top-level package, every command that reads package data works from elsewhere, and it does not
collide with a distribution that ships the generic names the old layout installed."""
from __future__ import annotations

import csv
import json
import select
import signal
import subprocess
import sys
import zipfile

import pytest
from wheel_layout import PYPROJECT, REPO, wheel_files

pytestmark = pytest.mark.wheel

WHERE = """
import importlib.metadata as md, importlib.util, json, sys, maglev
print(json.dumps({
    "maglev": maglev.__file__,
    "dist": str(md.distribution("maglev-ftdo").locate_file("")),
    "finders": [type(f).__name__ for f in sys.meta_path],
    "bare": [n for n in ("tools", "hil", "drivers", "firmware_py", "maglev.dev") if importlib.util.find_spec(n)],
    "path": sys.path,
}))
"""


def _record(wheel) -> list[str]:
    with zipfile.ZipFile(wheel) as z:
        (record,) = [n for n in z.namelist() if n.endswith(".dist-info/RECORD")]
        return [row[0] for row in csv.reader(z.read(record).decode().splitlines())]


def _ok(r: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert r.returncode == 0, f"exit {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


def test_the_wheel_holds_one_top_level_package_maglev_and_its_data(wheels):
    names = set(_record(wheels["maglev_ftdo"]))
    info = f"maglev_ftdo-{PYPROJECT['project']['version']}.dist-info"
    assert {n.split("/")[0] for n in names} == {"maglev", info}
    assert f"{info}/licenses/LICENSE" in names
    assert not [n for n in names if n.startswith("maglev/dev/")], "developer tools stay out of the wheel"
    # every module and data file of the listed packages: the rig files, sweep specs, DBC, firmware
    # sources and stand-in files the commands read at run time
    want = wheel_files()
    assert {"maglev/__main__.py", "maglev/hil/maglev.dbc", "maglev/firmware/control.py",
            "maglev/pil/standin/standin.mjs"} <= want
    assert want - names == set()
    assert {n for n in names if not n.startswith(info)} == want


def test_installed_maglev_comes_from_the_venv_not_the_repository(installed):
    where = json.loads(_ok(installed.run("python", "-c", WHERE)).stdout)
    for key in ("maglev", "dist"):
        assert str(installed.site) in where[key] and str(REPO) not in where[key], where
    assert not [f for f in where["finders"] if "editable" in f.lower()], where["finders"]
    # the one path into the repository's folder may be the dependencies' site-packages (a venv there)
    assert [p for p in where["path"] if p.startswith(str(REPO)) and p not in installed.dependencies] == []
    assert where["bare"] == [], "nothing but maglev is importable, and maglev.dev is not installed"


def test_experiment_plot_and_help_from_outside_the_repository(installed, tmp_path):
    """The same metrics and trace bytes as the source tree, then the figures redrawn from the folder."""
    exp = installed.cwd / "exp"
    _ok(installed.run("maglev", "experiment", "--duration", "25", "--out", str(exp)))
    tree = tmp_path / "tree"
    _ok(subprocess.run([sys.executable, "-m", "maglev", "experiment", "--duration", "25", "--out", str(tree)],
                       cwd=REPO, capture_output=True, text=True, timeout=120))
    got, want = (json.loads((d / "metrics.json").read_text()) for d in (exp, tree))
    assert got["controllers"] and {**got, "provenance": None} == {**want, "provenance": None}
    for law in got["controllers"]:
        assert (exp / f"{law}.csv").read_bytes() == (tree / f"{law}.csv").read_bytes(), law

    figures = sorted(p.name for p in exp.glob("*.png"))
    assert figures
    for p in exp.glob("*.png"):
        p.unlink()
    _ok(installed.run("maglev", "plot", str(exp)))
    assert sorted(p.name for p in exp.glob("*.png")) == figures

    for args in (("python", "-m", "maglev", "experiment", "--help"), ("python", "-m", "maglev", "--help")):
        assert _ok(installed.run(*args)).stdout.startswith("usage: maglev"), args


def test_hil_serve_and_run_lockstep_from_outside_the_repository(installed):
    serve = installed.popen("maglev", "hil", "serve", "--link", "serial", "--mode", "lockstep",
                        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert select.select([serve.stdout], [], [], 60)[0], "maglev hil serve printed nothing in 60 s"
        line = serve.stdout.readline()
        assert line.startswith("{"), f"first stdout line {line!r}"
        url = json.loads(line)["daq"]
        assert url.startswith("hil-serial:")
        out = installed.cwd / "run"
        _ok(installed.run("maglev", "run", "--daq", url, "--duration", "2", "--no-rt", "--no-figures",
                      "--out", str(out)))
        assert {p.name for p in out.iterdir()} >= {"metrics.json", "proposed.csv"}
    finally:
        serve.send_signal(signal.SIGINT)   # the emulator's own stop (coil off, exit event): it must end
        try:
            serve.communicate(timeout=30)
        finally:
            serve.kill()   # only if it did not


def test_firmware_bundle_from_the_installed_package(installed, tmp_path):
    """The firmware sources and the bundle's files are package data: the files of a build from the
    source tree, each compiled from the installed sources (the [board] extra's mpy-cross)."""
    pytest.importorskip("mpy_cross")
    out, tree = installed.cwd / "bundle", tmp_path / "bundle"
    _ok(installed.run("maglev", "firmware", "bundle", "--target", "unix", "--out", str(out)))
    _ok(subprocess.run([sys.executable, "-m", "maglev", "firmware", "bundle", "--target", "unix", "--out", str(tree)],
                       cwd=REPO, capture_output=True, text=True, timeout=120))
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert "lib/firmware_py/control.mpy" in files and "main.py" in files
    assert files == sorted(p.relative_to(tree).as_posix() for p in tree.rglob("*") if p.is_file())
    for rel in files:
        mine = (out / rel).read_bytes()
        if rel.endswith(".mpy"):   # mpy-cross writes the source's path into the .mpy
            assert str(REPO).encode() not in mine, rel
        else:
            assert mine == (tree / rel).read_bytes(), rel


def test_next_to_a_distribution_with_top_level_tools_hil_drivers(wheels, make_venv):
    """Both import and work; uninstalling the other leaves every file of maglev-ftdo in place."""
    venv = make_venv(wheels["maglev_ftdo"], wheels["throwaway_generic_names"])
    code = ("import json, tools, tools.cli, hil, drivers, maglev.drivers, maglev.hil; print(json.dumps("
            "[tools.WHO, tools.cli.main(), hil.WHO, drivers.WHO, maglev.drivers.open_daq.__module__,"
            " maglev.hil.__name__]))")
    got = json.loads(_ok(venv.run("python", "-c", code)).stdout)
    assert got == ["throwaway", "throwaway", "throwaway", "throwaway", "maglev.drivers", "maglev.hil"]
    _ok(venv.run("maglev", "experiment", "--duration", "3", "--out", str(venv.cwd / "exp")))
    assert (venv.cwd / "exp" / "metrics.json").is_file()

    venv.pip("uninstall", "-y", "throwaway-generic-names")
    files = ("import importlib.metadata as md; d = md.distribution('maglev-ftdo'); "
             "print(sum(not d.locate_file(f).exists() for f in d.files), len(d.files))")
    missing, total = map(int, _ok(venv.run("python", "-c", files)).stdout.split())
    assert missing == 0 and total > 90
    assert _ok(venv.run("maglev", "check", "--daq", "sim://maglev")).stdout.rstrip().endswith("ok")
