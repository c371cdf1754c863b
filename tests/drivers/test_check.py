"""`maglev check`, run in process through maglev.cli.main, against sim:// and the simulated card."""
from __future__ import annotations

import errno

import pytest

from maglev.cli import main


def run(capsys, *args):
    rc = main(["check", *args])
    out, err = capsys.readouterr()
    return rc, out, err


def test_check_on_sim(capsys):
    rc, out, err = run(capsys, "--daq", "sim://maglev")
    assert rc == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == "sim://maglev: PCI-1711 (SimDAQ)"
    assert ("AI 0  sensor  code 3112   +2.5995 V (+-5 V, ground)  h =  25.998 mm  "
            "inside the safety window 1.5..27.5 mm") in lines[1]
    assert "AO 0  coil    wrote 0 V (0..5 V): coil off" in lines[2] and lines[-1] == "ok"


def test_check_on_the_card_reads_the_configured_channel_and_writes_0v(capsys, fake_comedi, tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("[daq]\nai_channel = 3\nao_channel = 1\n[calibration]\ngain_v_per_m = 100\noffset_v = 0\n")
    fake_comedi.set_ai_code(3, 2457)  # +1.0 V at +-5 V -> 10 mm at 100 V/m
    rc, out, err = run(capsys, "--daq", "comedi:/dev/comedi0", "--rig", str(rig))
    assert rc == 0 and err == "", err
    assert "AI 3  sensor  code 2457   +1.0000 V (+-5 V, ground)  h =  10.000 mm  inside" in out
    reads = fake_comedi.log("comedi_data_read")
    assert [(c["channel"], c["range"], c["aref"]) for c in reads] == [(3, 1, 0)]
    writes = [(c["channel"], c["value"]) for c in fake_comedi.log("comedi_data_write")]
    assert writes[0] == (1, 0) and fake_comedi.ao_code(1) == 0 and fake_comedi.ao_code(0) == 0
    assert fake_comedi.open_count() == 0


def test_check_all_lists_every_channel_and_the_di_lines(capsys, fake_comedi):
    fake_comedi.set_di(0x00F0, loopback=False)
    rc, out, _ = run(capsys, "--daq", "comedi:/dev/comedi0", "--all")
    assert rc == 0
    assert sum(line.lstrip().startswith("AI ") for line in out.splitlines()) == 16
    assert "DI lines       0x00F0" in out


def test_sensor_on_a_rail_fails_after_writing_0v(capsys, fake_comedi):
    fake_comedi.set_ai_code(0, 4095)
    rc, out, err = run(capsys, "--daq", "comedi:/dev/comedi0")
    assert rc == 1 and "OUT OF RANGE" in out
    assert err.count("\n") == 1 and "AI 0 reads code 4095: out of range" in err
    assert fake_comedi.log("comedi_data_write")[0]["value"] == 0 and fake_comedi.ao_code(0) == 0


def test_reading_outside_the_safety_window_fails(capsys, fake_comedi):
    fake_comedi.set_ai_code(0, 3300)  # +3.06 V -> 28.3 mm, past the 27.5 mm limit
    rc, out, err = run(capsys, "--daq", "comedi:/dev/comedi0")
    assert rc == 1 and "OUTSIDE the safety window 1.5..27.5 mm" in out
    assert "is outside the safety window 1.5..27.5 mm: check the sensor wiring" in err and err.count("\n") == 1


def test_dead_device_is_one_line_exit_1(capsys, fake_comedi):
    fake_comedi.fail_open(errno.ENODEV)
    rc, out, err = run(capsys, "--daq", "comedi:/dev/comedi0")
    assert rc == 1 and out == ""
    assert err.count("\n") == 1 and "comedi_open on /dev/comedi0 failed: No such device" in err


@pytest.mark.parametrize("args,match", [
    (["--daq", "nope:x"], "unknown scheme 'nope:'"),
    (["--daq", "sim://maglev?bogus=1"], "unknown option 'bogus'"),
    (["--daq", "sim://maglev", "--rig", "no-such-rig"], "no such bundled rig"),
    ([], "required: --daq"),
])
def test_usage_errors_exit_2(capsys, args, match):
    rc, out, err = run(capsys, *args)
    assert rc == 2 and match in err and err.count("\n") == 1 and "Traceback" not in err


def test_a_rig_file_past_the_physical_limits_is_one_line_exit_2(capsys, tmp_path):
    rig = tmp_path / "bad.toml"
    rig.write_text("[plant]\nu_max = 1000\n")
    rc, out, err = run(capsys, "--daq", "sim://maglev", "--rig", str(rig))
    assert rc == 2 and out == ""
    assert err == f"maglev check: rig file {rig}: [plant] u_max: must satisfy 0 < u_max <= 10 V (the PCI-1711 AO range), got 1000\n"
