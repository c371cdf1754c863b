"""Third-party DAQ backends through the ``maglev.daq`` entry points (maglev.drivers): the lookup in
process with entry points made here, then a real backend distribution installed next to the wheel,
opened by maglev.drivers.open_daq and by ``maglev check --daq``."""
from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys

import pytest

from maglev import drivers, options
from maglev.drivers import PCI1711, DaqLibraryError, DaqValueError
from maglev.drivers.sim import SimDAQ


@pytest.fixture
def register(tmp_path, monkeypatch):
    """register(distribution, {scheme: "module:Class"}): an installed distribution's metadata (a
    dist-info folder on sys.path, as pip leaves it) with those maglev.daq entry points."""
    def make(dist: str, eps: dict) -> None:
        info = tmp_path / f"{dist.replace('-', '_')}-1.0.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
        (info / "entry_points.txt").write_text(f"[{drivers.ENTRY_POINT_GROUP}]\n"
                                               + "".join(f"{k} = {v}\n" for k, v in eps.items()))
    monkeypatch.syspath_prepend(str(tmp_path))
    return make


def test_an_entry_point_adds_a_scheme(register):
    register("loopdaq", {"Loop": "maglev.drivers.sim:SimDAQ"})
    assert drivers.backend_class("loop") is SimDAQ
    with drivers.open_daq("LOOP://maglev?seed=3") as daq:     # schemes are case-insensitive
        assert isinstance(daq, SimDAQ) and daq.emulator.seed == 3
    assert "case" in drivers.accepted_options("loop://maglev")
    assert drivers.url_scheme("Loop:x") == "loop" and options.daq_url("loop:x") == "loop:x"
    with pytest.raises(options.OptionError, match=r"^'nope:x' has unknown scheme 'nope:'; valid schemes: .*, loop:$"):
        options.daq_url("nope:x")
    with pytest.raises(DaqValueError, match=r"unknown scheme 'nope:'; valid schemes: sim:, comedi:, hil-serial:, "
                                            r"hil-can:, loop:$"):
        drivers.open_daq("nope://x")


def test_built_in_schemes_win_over_an_entry_point_of_the_same_name(register):
    register("impostor", {"sim": "no_such_module:Nope", "comedi": "maglev.drivers.sim:SimDAQ"})
    assert drivers.backend_class("sim") is SimDAQ
    assert drivers.backend_class("comedi").__name__ == "ComediDAQ"
    with pytest.raises(DaqValueError, match=r"valid schemes: sim:, comedi:, hil-serial:, hil-can:$"):
        drivers.open_daq("nope:")


def test_a_scheme_two_distributions_register_is_refused_naming_both(register):
    register("twin-a", {"twin": "maglev.drivers.sim:SimDAQ"})
    register("twin-b", {"twin": "maglev.drivers.comedi:ComediDAQ"})
    msg = (r"the twin: DAQ scheme is registered by several installed distributions \(twin-a: "
           r"maglev.drivers.sim:SimDAQ; twin-b: maglev.drivers.comedi:ComediDAQ\) in the maglev.daq entry points")
    with pytest.raises(DaqLibraryError, match=msg):
        drivers.open_daq("twin://maglev")
    with pytest.raises(DaqLibraryError, match=msg):
        drivers.backend_class("twin")
    with drivers.open_daq("sim://maglev"):   # the other schemes are not affected
        pass


@pytest.mark.parametrize("value,match", [
    ("no_such_module_xyz:Nope", r"the bad: DAQ backend \(no_such_module_xyz:Nope\) cannot be loaded: No module"),
    ("maglev.drivers.sim:Nope", r"the bad: DAQ backend \(maglev.drivers.sim:Nope\) cannot be loaded"),
    ("maglev.drivers.board:PCI1711", r"the bad: DAQ backend \(maglev.drivers.board:PCI1711\) is not a subclass of"),
])
def test_a_backend_that_cannot_be_used_is_a_library_error(register, value, match):
    register("bad-dist", {"bad": value})
    with pytest.raises(DaqLibraryError, match=match):
        drivers.open_daq("bad://x")


def test_a_built_in_url_does_not_read_the_installed_entry_points(monkeypatch):
    def entry_points(**_):
        raise AssertionError("entry points read for a built-in scheme")

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    with drivers.open_daq("sim://maglev"):
        pass


TOY = """
import json
from maglev.drivers import PCI1711, open_daq
with open_daq("toy://bench?code=3000", ai_range=10) as daq:
    first = [type(daq).__module__ + ":" + type(daq).__name__, daq.read_ai_code(0), daq.read_ai(0)]
    daq.write_ao(0, 1.5)
    daq.write_do(0b101)
    first += [daq.ao[0], daq.read_di()]
with open_daq("sim://maglev") as sim:
    first.append(type(sim).__name__)
print(json.dumps(first))
"""


@pytest.mark.wheel
def test_an_installed_backend_distribution_opens_by_url_and_in_maglev_check(installed):
    r = installed.run("python", "-c", TOY)
    assert r.returncode == 0, r.stderr
    name, code, volts, ao_code, di, sim = json.loads(r.stdout)
    assert (name, code, volts) == ("toydaq:ToyDAQ", 3000, PCI1711.ai.to_phys(3000, 0))
    assert (ao_code, di, sim) == (PCI1711.ao.from_phys(1.5, 0), 0b101, "SimDAQ")   # sim: stays built in

    r = installed.run("maglev", "check", "--daq", "toy://bench")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("toy://bench: PCI-1711 (ToyDAQ)\n") and r.stdout.endswith("ok\n")
    r = installed.run("maglev", "check", "--daq", "toy://bench?speed=1")
    assert (r.returncode, r.stderr) == (2, "maglev check: toy://bench?speed=1: unknown option 'speed'; "
                                           "valid options for toy: ai_channel, ai_range, ao_channel, ao_range, "
                                           "aref, code, rig\n")
    r = installed.run("maglev", "check", "--daq", "nope://x")
    assert r.returncode == 2 and "valid schemes: sim:, comedi:, hil-serial:, hil-can:, toy: (see" in r.stderr


def test_importing_the_registry_reads_no_entry_points_and_imports_no_backend():
    code = ("import sys; before = set(sys.modules); import maglev.drivers; print(sorted(m for m in ("
            "'importlib.metadata', 'maglev.drivers.sim', 'maglev.drivers.comedi', 'maglev.drivers.hil_serial', "
            "'maglev.drivers.hil_can') if m in set(sys.modules) - before))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
