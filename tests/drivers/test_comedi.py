"""The comedi backend over the simulated PCI-1711 (fake_comedi.c): calls checked at the library's side,
bad input and dead devices give clear errors and leave the coil at 0 V."""
from __future__ import annotations

import dataclasses
import errno
import math

import pytest

from maglev import drivers
from maglev.drivers import (PCI1711, DaqDeviceError, DaqLibraryError, DaqRangeError, DaqTimeoutError,
                     DaqValueError)


def io_calls(fake):
    io = ("comedi_data_read", "comedi_data_write", "comedi_dio_bitfield2")
    return [c for c in fake.log() if c["fn"] in io]


def test_every_call_reaches_the_library_with_subdevice_channel_range_aref_value(fake_comedi):
    fake_comedi.set_ai_code(0, 3112)
    fake_comedi.set_ai_code(5, 1234)
    daq = drivers.open_daq("comedi:/dev/comedi0?aref=common&ai_range=2.5")
    assert fake_comedi.log("comedi_open") == [{"fn": "comedi_open", "file": "/dev/comedi0"}]
    assert fake_comedi.open_count() == 1
    fake_comedi.set_ai_code(0, 3000)
    assert daq.read_ai(0) == -2.5 + 3000 * 5.0 / 4095
    assert daq.read_ai(5) == -10.0 + 1234 * 20.0 / 4095
    daq.write_ao(0, 1.0)
    daq.set_ao_range(1, 10)
    daq.write_ao(1, 7.5)
    daq.write_do(0x1234)
    assert daq.read_di() == 0x1234
    daq.close()
    strip = [{k: v for k, v in c.items() if k != "fn"} for c in io_calls(fake_comedi)]
    assert strip == [
        {"subdevice": 0, "channel": 0, "range": 2, "aref": 1, "value": 3000, "result": 1},
        {"subdevice": 0, "channel": 5, "range": 0, "aref": 1, "value": 1234, "result": 1},
        {"subdevice": 1, "channel": 0, "range": 0, "aref": 0, "value": 819, "result": 1},
        {"subdevice": 1, "channel": 1, "range": 1, "aref": 0, "value": 3071, "result": 1},
        {"subdevice": 3, "write_mask": 0xFFFF, "bits_in": 0x1234, "bits_out": 0x1234, "result": 0},
        {"subdevice": 2, "write_mask": 0, "bits_in": 0, "bits_out": 0x1234, "result": 0},
        # close: every AO channel to 0 V, coil first, each at its selected range
        {"subdevice": 1, "channel": 0, "range": 0, "aref": 0, "value": 0, "result": 1},
        {"subdevice": 1, "channel": 1, "range": 1, "aref": 0, "value": 0, "result": 1},
    ]
    assert fake_comedi.log()[-1] == {"fn": "comedi_close"} and fake_comedi.open_count() == 0


def test_the_board_is_read_from_the_device(fake_comedi):
    with drivers.open_daq("comedi:/dev/comedi0") as daq:
        assert daq.board.name == "pci1711"
        assert dataclasses.replace(daq.board, name=PCI1711.name) == PCI1711
        assert daq.truth() is None
    ranges = [(c["subdevice"], c["range"]) for c in fake_comedi.log("comedi_get_range")]
    assert ranges == [(0, r) for r in range(5)] + [(1, 0), (1, 1)]


def test_di_reads_the_card_inputs(fake_comedi):
    fake_comedi.set_di(0xBEEF, loopback=False)
    with drivers.open_daq("comedi:/dev/comedi0") as daq:
        daq.write_do(0x0001)
        assert daq.read_di() == 0xBEEF and fake_comedi.do_bits() == 0x0001


@pytest.mark.parametrize("url,file", [("comedi:/dev/comedi3", "/dev/comedi3"),
                                      ("comedi:///dev/comedi0", "/dev/comedi0"), ("comedi:", "/dev/comedi0")])
def test_device_file_in_the_url(fake_comedi, url, file):
    with drivers.open_daq(url) as daq:
        assert daq.device == file
    assert fake_comedi.log("comedi_open")[0]["file"] == file


def test_issue_bad_inputs_give_clear_errors_and_the_coil_ends_at_0v(fake_comedi):
    with pytest.raises(DaqValueError, match=r"AI channel 16 does not exist on pci1711 \(valid: 0..15\)"):
        with drivers.open_daq("comedi:/dev/comedi0") as daq:
            daq.write_ao(0, 2.0)
            daq.read_ai(16)
    assert fake_comedi.ao_code(0) == 0 and fake_comedi.open_count() == 0
    assert not [c for c in fake_comedi.log("comedi_data_read") if c["channel"] >= 16]

    for bad, text in ((12.0, "12.0 V is outside the selected range 0..5 V"), (math.nan, "nan V is outside")):
        fake_comedi.reset()
        with drivers.open_daq("comedi:/dev/comedi0") as daq:
            daq.write_ao(0, 2.0)
            with pytest.raises(DaqValueError, match=f"{text}.*refused, not clamped; AO 0 driven to 0 V"):
                daq.write_ao(0, bad)
            assert fake_comedi.ao_code(0) == 0  # already, before close
        assert [c["value"] for c in fake_comedi.log("comedi_data_write")] == [1638, 0, 0, 0]


def test_dead_device_file_gives_the_comedi_error_text(fake_comedi):
    fake_comedi.fail_open(errno.ENODEV)
    with pytest.raises(DaqDeviceError, match=r"comedi: comedi_open on /dev/comedi0 failed: No such device "
                                             r"\(comedi errno 19\)") as info:
        drivers.open_daq("comedi:/dev/comedi0")
    assert isinstance(info.value, OSError)
    assert isinstance(info.value.__cause__, OSError) and info.value.__cause__.errno == errno.ENODEV
    assert fake_comedi.log("comedi_data_write") == [] and fake_comedi.ao_code(0) == 0
    assert fake_comedi.open_count() == 0


def test_read_error_mid_run_raises_and_the_coil_ends_at_0v(fake_comedi):
    fake_comedi.fail_after(5, errno.EIO, reads=True)
    daq = drivers.open_daq("comedi:/dev/comedi0")
    with pytest.raises(DaqDeviceError, match=r"comedi_data_read\(AI subdevice 0, channel 0, range 1\) on "
                                             r"/dev/comedi0 failed: Input/output error"):
        with daq:
            for _ in range(100):
                daq.read_ai(0)
                daq.write_ao(0, 3.0)
    assert daq.stats["ai_reads"] == 5 and daq.stats["io_errors"] == 1
    writes = fake_comedi.log("comedi_data_write")
    assert [w["value"] for w in writes[-2:]] == [0, 0] and fake_comedi.ao_code(0) == 0
    assert fake_comedi.log()[-1]["fn"] == "comedi_close" and fake_comedi.open_count() == 0


def test_a_hardware_timeout_is_a_timeout_error(fake_comedi):
    fake_comedi.fail_after(0, errno.ETIMEDOUT, reads=True)
    with drivers.open_daq("comedi:/dev/comedi0") as daq:
        with pytest.raises(DaqTimeoutError, match="timed out") as info:
            daq.read_ai(0)
    assert isinstance(info.value, TimeoutError)


def test_a_card_that_vanished_still_reports_the_first_error_and_is_released(fake_comedi):
    daq = drivers.open_daq("comedi:/dev/comedi0")
    daq.write_ao(0, 3.0)
    fake_comedi.fail_after(0, errno.ENODEV, reads=True, writes=True)
    with pytest.raises(DaqDeviceError, match="comedi_data_read.*No such device") as info:
        with daq:
            daq.read_ai(0)
    notes = " ".join(getattr(info.value, "__notes__", []))
    assert "while closing after it" in notes and "comedi_data_write" in notes
    assert fake_comedi.open_count() == 0 and daq.closed


def test_close_reports_when_the_coil_could_not_be_driven_to_0v(fake_comedi):
    daq = drivers.open_daq("comedi:/dev/comedi0")
    fake_comedi.fail_after(0, errno.EIO, writes=True, reads=False)
    with pytest.raises(DaqDeviceError, match="comedi_data_write.*Input/output error") as info:
        daq.close()
    assert "could not all be driven to 0 V" in " ".join(info.value.__notes__)
    assert fake_comedi.open_count() == 0 and daq.closed
    daq.close()  # idempotent even after a failed close


def test_a_card_with_another_layout_is_refused_and_released(fake_comedi):
    fake_comedi.set_subdevice_type(1, 5)  # DIO where the AO should be
    with pytest.raises(DaqDeviceError, match=r"subdevice 1 is DIO, expected AO; .*PCI-1711 layout"):
        drivers.open_daq("comedi:/dev/comedi0")
    assert fake_comedi.open_count() == 0


def test_bad_options_release_the_device(fake_comedi):
    with pytest.raises(DaqValueError, match="AI aref 'diff' is not supported by pci1711; valid: ground, common"):
        drivers.open_daq("comedi:/dev/comedi0?aref=diff")
    assert fake_comedi.open_count() == 0


def test_rail_codes_from_the_card_are_out_of_range(fake_comedi):
    fake_comedi.set_ai_code(0, 4095)
    with drivers.open_daq("comedi:/dev/comedi0") as daq:
        with pytest.raises(DaqRangeError, match="code 4095: out of range"):
            daq.read_ai(0)


def test_missing_library_says_which_package_to_install(fake_comedi, monkeypatch, tmp_path):
    monkeypatch.setenv("MAGLEV_LIBCOMEDI", str(tmp_path / "libcomedi.so.0"))
    with pytest.raises(DaqLibraryError, match=r"apt-get install libcomedi0") as info:
        drivers.open_daq("comedi:/dev/comedi0")
    assert isinstance(info.value, OSError) and isinstance(info.value.__cause__, OSError)


def test_a_library_without_the_comedi_api_is_refused(fake_comedi, monkeypatch):
    import ctypes.util
    libm = ctypes.util.find_library("m")
    monkeypatch.setenv("MAGLEV_LIBCOMEDI", libm)
    with pytest.raises(DaqLibraryError, match=f"{libm} has no comedi_open"):
        drivers.open_daq("comedi:/dev/comedi0")


def test_set_ai_range_with_aref_reaches_the_library(fake_comedi):
    with drivers.open_daq("comedi:/dev/comedi0") as daq:
        daq.set_ai_range(9, 0.625, aref="common")
        daq.read_ai(9)
        daq.set_ai_range(9, 10)  # aref kept
        daq.read_ai(9)
        assert daq.ai_aref(9) == "common" and daq.ai_aref(0) == "ground"
    reads = [(c["channel"], c["range"], c["aref"]) for c in fake_comedi.log("comedi_data_read")]
    assert reads == [(9, 4, 1), (9, 0, 1)]
