"""The PCI-1711 description and its comedi-like conversions, the exception tree, URL parsing and the
backend registry."""
from __future__ import annotations

import math
import subprocess
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from maglev import drivers
from maglev.drivers import (PCI1711, DaqClosedError, DaqDeviceError, DaqError, DaqLibraryError, DaqLinkError,
                     DaqProtocolError, DaqRangeError, DaqTimeoutError, DaqValueError, Range)
from maglev.hil.card import ai_code, ai_volts, ao_code


def test_pci1711_description():
    b = PCI1711
    assert [(s.kind, s.index, s.n_channels, s.maxdata) for s in (b.ai, b.ao, b.di, b.do)] == [
        ("ai", 0, 16, 4095), ("ao", 1, 2, 4095), ("di", 2, 16, 1), ("do", 3, 16, 1)]
    assert [str(r) for r in b.ai.ranges] == ["+-10 V", "+-5 V", "+-2.5 V", "+-1.25 V", "+-0.625 V"]
    assert [str(r) for r in b.ao.ranges] == ["0..5 V", "0..10 V"]
    assert b.ai.arefs == ("ground", "common")
    assert b.ai.range_index(5) == 1 and b.ai.range_index((-0.625, 0.625)) == 4 and b.ao.range_index(10.0) == 1


def test_to_phys_reports_rail_codes_as_out_of_range_on_inputs_only():
    ai, ao = PCI1711.ai, PCI1711.ao
    for code in (0, 4095):
        with pytest.raises(DaqRangeError, match=f"code {code}: out of range"):
            ai.to_phys(code, 1)
    assert ao.to_phys(0, 0) == 0.0 and ao.to_phys(4095, 1) == 10.0  # an output's rails are real values
    assert ai.to_phys(2048, 1) == -5.0 + 2048 * 10.0 / 4095
    with pytest.raises(DaqValueError, match="AO code 4096 is not in 0..4095"):
        ao.to_phys(4096, 0)


def test_from_phys_clamps_and_rounds_half_up_like_comedi():
    ai, ao = PCI1711.ai, PCI1711.ao
    assert ao.from_phys(12.0, 0) == 4095 and ao.from_phys(-1.0, 0) == 0 and ai.from_phys(math.inf, 1) == 4095
    assert ao.from_phys(1.5, 0) == 1229 and ao.from_phys(3.5, 0) == 2867  # x.5 -> up (Python's round: even)
    with pytest.raises(DaqValueError, match="NaN"):
        ao.from_phys(math.nan, 0)


@given(st.integers(1, 4094), st.integers(0, 4))
def test_ai_codes_round_trip_and_match_the_emulator(code, r):
    volts = PCI1711.ai.to_phys(code, r)
    assert PCI1711.ai.from_phys(volts, r) == code == ai_code(volts, r)
    assert volts == ai_volts(code, r)


@given(st.floats(0.0, 10.0), st.integers(0, 1))
def test_ao_codes_match_the_emulator_dac_model(volts, r):
    if volts <= PCI1711.ao.ranges[r].hi:
        assert PCI1711.ao.from_phys(volts, r) == ao_code(volts, r)


def test_exception_tree():
    leaves = {DaqValueError: ValueError, DaqRangeError: ValueError, DaqClosedError: ValueError,
              DaqTimeoutError: TimeoutError, DaqLinkError: ConnectionError, DaqProtocolError: ConnectionError,
              DaqDeviceError: OSError, DaqLibraryError: OSError}
    for cls, builtin in leaves.items():
        assert issubclass(cls, DaqError) and issubclass(cls, builtin)
    assert issubclass(DaqRangeError, DaqValueError) and issubclass(DaqProtocolError, DaqLinkError)
    assert DaqError.__bases__ == (Exception,)


@pytest.mark.parametrize("url,match", [
    ("ftp://maglev", r"unknown scheme 'ftp:'; valid schemes: sim:, comedi:, hil-serial:, hil-can:"),
    ("maglev", r"has no scheme; valid schemes: sim:"),
    ("sim://maglev?speed=9", r"unknown option 'speed'; valid options for sim: ai_channel, ai_range, ao_channel, "
                             r"ao_range, aref, case, dt, jitter_delay_us, jitter_dist, jitter_sample_us, "
                             r"jitter_seed, rig, seed"),
    ("comedi:/dev/comedi0?case=1", r"unknown option 'case'; valid options for comedi: ai_channel, ai_range, "
                                   r"ao_channel, ao_range, aref, rig$"),
    ("sim://maglev?case=one", r"option case='one': invalid literal for int"),
    ("sim://maglev?seed=1&seed=2", r"option 'seed' given twice"),
    ("sim://maglev?case", r"malformed options 'case' \(expected name=value&...\)"),
    ("sim://maglev?aref=diff", r"AI aref 'diff' is not supported by PCI-1711; valid: ground, common"),
    ("sim://maglev?ai_range=-5", r"RigMap.ai_range_v: must satisfy > 0 V, got -5.0"),
])
def test_bad_urls_name_the_problem_and_the_valid_choices(url, match):
    with pytest.raises(DaqValueError, match=match):
        drivers.open_daq(url)


def test_unknown_keyword_arguments_are_refused_and_none_means_not_given():
    with pytest.raises(DaqValueError, match=r"unknown keyword argument 'cse'; valid for sim: .*case"):
        drivers.open_daq("sim://maglev", cse=1)
    with pytest.raises(DaqValueError, match=r"unknown keyword argument 'plant'; valid for comedi"):
        drivers.open_daq("comedi:/dev/comedi0", plant=None)
    with drivers.open_daq("sim://maglev?seed=4", seed=None, case=None) as daq:
        assert daq.emulator.seed == 4
    with pytest.raises(DaqValueError, match="must be a string"):
        drivers.open_daq(b"sim://maglev")


def test_accepted_options_lets_callers_pass_only_what_a_backend_takes():
    common = {"ai_channel", "ai_range", "ao_channel", "ao_range", "aref", "rig", "rig_map"}
    jitter = {"jitter_sample_us", "jitter_delay_us", "jitter_dist", "jitter_seed"}
    assert drivers.accepted_options("sim://maglev") == common | {"case", "seed", "dt", "plant", "sensor"} | jitter
    assert drivers.accepted_options("comedi:/dev/comedi0") == common
    with pytest.raises(DaqValueError, match="unknown scheme"):
        drivers.accepted_options("nope:")


def test_registry_and_lazy_imports():
    assert drivers.BACKENDS == {"sim": "maglev.drivers.sim:SimDAQ", "comedi": "maglev.drivers.comedi:ComediDAQ",
                                "hil-serial": "maglev.drivers.hil_serial:HilSerialDAQ",
                                "hil-can": "maglev.drivers.hil_can:HilCanDAQ"}
    code = ("import sys, maglev.drivers, maglev.drivers.rig; "
            "print(sorted(m for m in ('maglev.drivers.sim', 'maglev.drivers.comedi', 'maglev.drivers.hil_serial', 'maglev.drivers.hil_can', "
            "'maglev.drivers.link', 'maglev.hil.rig', 'maglev.hil.plant', 'numpy', 'ctypes') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_backend_that_cannot_be_imported_is_a_library_error(monkeypatch):
    monkeypatch.setitem(drivers.BACKENDS, "sim", "drivers.no_such_module:Nope")
    with pytest.raises(DaqLibraryError,
                       match=r"the sim: DAQ backend \(drivers.no_such_module:Nope\) cannot be loaded"):
        drivers.open_daq("sim://maglev")


def test_range_str():
    assert str(Range(-2.5, 2.5)) == "+-2.5 V" and str(Range(0.0, 10.0)) == "0..10 V"
