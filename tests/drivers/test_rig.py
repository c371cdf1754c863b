"""Rig mapping, calibration, safety limits and the rig TOML file."""
from __future__ import annotations

import math
import re

import pytest

from maglev.drivers.rig import Calibration, Rig, RigFileError, RigMap, SafetyLimits
from maglev.hil.params import PlantParams, SensorParams
from maglev.config.rigfile import RIGS_DIR, bundled_rigs, load_rig

EXAMPLE = RIGS_DIR / "feedback-33-942.toml"


def test_defaults():
    assert RigMap() == RigMap(ai_channel=0, ai_range_v=5.0, ao_channel=0, ao_range_v=5.0, aref="ground")
    assert Calibration() == Calibration(gain_v_per_m=200.0, offset_v=-2.6)
    assert SafetyLimits() == SafetyLimits(h_min_m=0.0015, h_max_m=0.0275, u_max_v=4.5)


def test_calibration_volts_to_metres_and_back():
    cal = Calibration()
    assert cal.metres(-2.6) == 0.0 and cal.metres(2.6) == pytest.approx(0.026, abs=1e-15)
    assert cal.metres(0.4) == pytest.approx(0.015, abs=1e-15)  # the paper's 15 mm reference
    for h in (0.0, 0.0123, 0.026):
        assert cal.metres(cal.volts(h)) == pytest.approx(h, abs=1e-15)
    inverted = Calibration(gain_v_per_m=-200.0, offset_v=2.6)
    assert inverted.metres(-2.6) == pytest.approx(0.026)


def test_safety_window():
    s = SafetyLimits()
    assert s.h_in_window(0.015) and s.h_in_window(0.026)
    assert not s.h_in_window(0.001) and not s.h_in_window(0.03) and not s.h_in_window(math.nan)


@pytest.mark.parametrize("make,match", [
    (lambda: RigMap(ai_channel=-1), r"RigMap.ai_channel: must satisfy >= 0 \(a channel number\), got -1"),
    (lambda: RigMap(ao_channel=1.0), r"RigMap.ao_channel: must be an integer, >= 0 \(a channel number\), got 1.0"),
    (lambda: RigMap(ai_range_v=0), r"RigMap.ai_range_v: must satisfy > 0 V, got 0"),
    (lambda: RigMap(ao_range_v="5"), r"RigMap.ao_range_v: must be a real number, got '5'"),
    (lambda: RigMap(aref="floating"), r"RigMap.aref: must be one of ground, common, diff, other"),
    (lambda: Calibration(gain_v_per_m=0.0), r"Calibration.gain_v_per_m: must satisfy != 0"),
    (lambda: Calibration(offset_v=math.nan), r"Calibration.offset_v: must satisfy finite, got nan"),
    (lambda: SafetyLimits(h_min_m=0.02, h_max_m=0.01), r"SafetyLimits.h_max_m: must satisfy > h_min_m \(0.02\)"),
    (lambda: SafetyLimits(u_max_v=-1), r"SafetyLimits.u_max_v: must satisfy > 0 and <= 10 V"),
    (lambda: SafetyLimits(u_max_v=10.01), r"SafetyLimits.u_max_v: must satisfy > 0 and <= 10 V \(the PCI-1711 AO range\)"),
    (lambda: RigMap.from_dict({"ai_chanel": 1}), r"RigMap: unknown key 'ai_chanel'; valid keys: ai_channel, "),
    (lambda: SafetyLimits.from_dict([1]), r"SafetyLimits: expected a table, got list"),
])
def test_validation(make, match):
    with pytest.raises(RigFileError, match=match):
        make()


def test_frozen():
    with pytest.raises(AttributeError):
        RigMap().ai_channel = 3


def test_no_file_gives_the_defaults_and_the_example_describes_them():
    rig = load_rig()
    assert rig == Rig(PlantParams(), SensorParams(), RigMap(), Calibration(), SafetyLimits())
    assert load_rig(EXAMPLE) == rig == load_rig("feedback-33-942")
    assert "feedback-33-942" in bundled_rigs()


def test_every_value_in_the_example_has_a_comment():
    lines = [ln for ln in EXAMPLE.read_text().splitlines() if re.match(r"^\s*\w+\s*=", ln)]
    assert len(lines) == 13 + 4 + 5 + 2 + 3  # every field of every section
    assert all("#" in ln.split("=", 1)[1] for ln in lines)


def test_partial_file_takes_defaults(tmp_path):
    f = tmp_path / "rig.toml"
    f.write_text("[daq]\nai_channel = 3\n\n[calibration]\ngain_v_per_m = 180\n")
    rig = load_rig(f)
    assert rig.daq == RigMap(ai_channel=3) and rig.calibration == Calibration(gain_v_per_m=180.0)
    assert rig.plant == PlantParams() and rig.safety == SafetyLimits()


@pytest.mark.parametrize("text,match", [
    ("[plant]\ng = 9.81\n[motor]\nx = 1\n", r"rig file .*rig.toml: unknown section \[motor\]; valid sections: "
                                             r"\[plant\], \[sensor\], \[daq\], \[calibration\], \[safety\]"),
    ("[daq]\nai_channel = 0\nchannel = 1\n", r"rig file .*rig.toml: \[daq\] unknown key 'channel'"),
    ("[plant]\nmass = -1\n", r"rig file .*rig.toml: \[plant\] mass: must satisfy > 0"),
    ("[sensor]\nnoise = 1\n", r"rig file .*rig.toml: \[sensor\] unknown key 'noise'"),
    ("[safety]\nh_max_m = 0.001\n", r"\[safety\] h_max_m: must satisfy > h_min_m"),
    ("[daq\n", r"rig file .*rig.toml: not valid TOML"),
    ("ai_channel = 1\n", r"unknown section \[ai_channel\]"),
    # past the physical limits: the message names the bound
    ("[plant]\nu_max = 1000\n", r"\[plant\] u_max: must satisfy 0 < u_max <= 10 V .*, got 1000$"),
    ("[plant]\nsubsteps = 3e6\n", r"\[plant\] substeps: must be an integer, 1 <= substeps <= 1000, got 3000000.0$"),
    ("[plant]\nsubsteps = 3000000\n", r"\[plant\] substeps: must satisfy 1 <= substeps <= 1000, got 3000000$"),
    ("[safety]\nu_max_v = 1000\n", r"\[safety\] u_max_v: must satisfy > 0 and <= 10 V .*, got 1000$"),
    ("[safety]\nh_min_m = -1e300\nh_max_m = 1e300\n", r"\[safety\] h_min_m: must be in \[0, 0.026\) m .*, got -1e\+300$"),
    ("[safety]\nh_max_m = 1e300\n", r"\[safety\] h_max_m: must be in \(0.002, 0.0284\] m .*, got 1e\+300$"),
    # entirely below the stand, where the ball can never be
    ("[safety]\nh_min_m = 0.027\nh_max_m = 0.028\n", r"\[safety\] h_min_m: must be in \[0, 0.026\) m"),
    # entirely above the upper stop
    ("[safety]\nh_min_m = 0.0\nh_max_m = 0.0015\n", r"\[safety\] h_max_m: must be in \(0.002, 0.0284\] m"),
    # the window follows the plant of the same file: a stand at 40 mm allows 43.8 mm
    ("[plant]\nh_stand = 0.04\nh0 = 0.04\n[safety]\nh_max_m = 0.044\n", r"h_max_m: must be in \(0.002, 0.0438\] m"),
])
def test_bad_files_name_the_file_section_and_key(tmp_path, text, match):
    f = tmp_path / "rig.toml"
    f.write_text(text)
    with pytest.raises(RigFileError, match=match) as err:
        load_rig(f)
    assert not re.search(r"PlantParams|SensorParams|RigMap|Calibration|SafetyLimits", str(err.value))


def test_windows_within_the_slack_past_the_stops_are_accepted():
    # The default reaches past both stops (1.5 < 2 mm, 27.5 > 26 mm); a window wholly inside the
    # travel, one short of the stand, and the extreme edges are legitimate too.
    for lo, hi in ((0.0015, 0.0275), (0.005, 0.02), (0.0015, 0.0255), (0.0, 0.0284)):
        assert Rig(safety=SafetyLimits(h_min_m=lo, h_max_m=hi)).safety.h_max_m == hi


def test_missing_files(tmp_path):
    with pytest.raises(RigFileError, match=r"rig file .*nope.toml: cannot read it: No such file"):
        load_rig(tmp_path / "nope.toml")
    with pytest.raises(RigFileError, match=r"rig 'nope': no such file and no such bundled rig; "
                                           r"bundled rigs: feedback-33-942"):
        load_rig("nope")
