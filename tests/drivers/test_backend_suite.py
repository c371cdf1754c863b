"""The shared DAQ suite: every test runs on sim://maglev, on comedi over the simulated card, and on the
real card named by MAGLEV_TEST_DAQ (see conftest.py). What reached the device is checked at the
device's side (the emulated rig's inputs, the fake library's call log)."""
from __future__ import annotations

import math
import os

import pytest

from maglev import drivers
from maglev.drivers import DaqClosedError, DaqError, DaqRangeError, DaqValueError
from maglev.hil.card import ai_volts, ao_code

def test_real_card():
    """The suite also runs on a real card (the "real" backend) when MAGLEV_TEST_DAQ names one."""
    url = os.environ.get("MAGLEV_TEST_DAQ")
    if not url:
        pytest.skip("no real card: MAGLEV_TEST_DAQ=comedi:/dev/comedi0 runs this suite on one "
                    "(it writes up to 10 V on every AO channel: disconnect the coil amplifier)")
    with drivers.open_daq(url) as daq:
        assert daq.board.ai.n_channels >= 16 and daq.board.ao.n_channels >= 2


AI_RANGES = [(10.0, 0, -10.0, 10.0), (5.0, 1, -5.0, 5.0), (2.5, 2, -2.5, 2.5), (1.25, 3, -1.25, 1.25),
             (0.625, 4, -0.625, 0.625)]


def test_ai_codes_convert_like_comedi_on_every_range(backend):
    backend.need_device_side()
    with backend.open() as daq:
        for range_v, index, lo, hi in AI_RANGES:
            daq.set_ai_range(3, range_v)
            for code in (1, 7, 1000, 2047, 2048, 3500, 4094):
                backend.set_ai_code(3, code)
                assert daq.read_ai_code(3) == code
                volts = daq.read_ai(3)
                assert volts == lo + code * (hi - lo) / 4095  # comedi_to_phys
                assert volts == ai_volts(code, index)         # bit-identical to the emulator's ADC model
            assert backend.ai_reads()[-1] == (3, index)


def test_ai_rail_codes_are_out_of_range_not_a_plausible_value(backend):
    backend.need_device_side()
    with backend.open() as daq:
        for code, side in ((0, "below -5 V"), (4095, "above 5 V")):
            backend.set_ai_code(0, code)
            assert daq.read_ai_code(0) == code  # the raw code is still available
            with pytest.raises(DaqRangeError, match=f"AI 0 reads code {code}: out of range.*{side}"):
                daq.read_ai(0)
            with pytest.raises(DaqRangeError):
                daq.read_ai_many([0])
        assert daq.stats["ai_out_of_range"] == 4


def test_default_ranges_and_range_selection_reach_the_device(backend):
    backend.need_device_side()
    with backend.open() as daq:
        daq.read_ai(0)
        daq.read_ai(7)
        assert backend.ai_reads()[-2:] == [(0, 1), (7, 0)]  # sensor at +-5 V, the others at +-10 V
        daq.set_ai_range(7, 1.25)
        daq.read_ai(7)
        assert backend.ai_reads()[-1] == (7, 3)
        assert str(daq.ai_range(7)) == "+-1.25 V"
        daq.set_ao_range(1, 10)
        daq.write_ao(1, 7.5)
        assert backend.ao_writes()[-1] == (1, 1, 3071)  # floor(7.5/10*4095 + 0.5)
    with backend.open("ai_range=0.625&ao_range=10") as daq:
        daq.read_ai_code(0)
        daq.write_ao(0, 10.0)
        assert backend.ai_reads()[-1] == (0, 4)
        assert backend.ao_writes()[-1] == (0, 1, 4095)


def test_ranges_the_board_lacks_are_refused(backend):
    with backend.open() as daq:
        with pytest.raises(DaqValueError, match=r"AI range 7 is not one of this board's ranges: "
                                                r"10 \(\+-10 V\), 5"):
            daq.set_ai_range(0, 7)
        with pytest.raises(DaqValueError, match=r"AO range 2.5 is not one of .*5 \(0..5 V\), 10 \(0..10 V\)"):
            daq.set_ao_range(0, 2.5)
        with pytest.raises(DaqValueError, match="AI channel 16 does not exist"):
            daq.set_ai_range(16, 5)
        assert str(daq.ai_range(0)) == "+-5 V" and str(daq.ao_range(0)) == "0..5 V"
    with pytest.raises(DaqValueError, match="AI range 3.0 is not one of"):
        backend.open("ai_range=3")


def test_read_ai_many_reads_each_channel_in_order(backend):
    backend.need_device_side()
    with backend.open() as daq:
        for ch in range(16):
            backend.set_ai_code(ch, 100 + 200 * ch)
        before = len(backend.ai_reads())
        volts = daq.read_ai_many([3, 0, 15, 3])
        assert volts == [daq.read_ai(3), daq.read_ai(0), daq.read_ai(15), daq.read_ai(3)]
        assert [ch for ch, _ in backend.ai_reads()[before:before + 4]] == [3, 0, 15, 3]
        assert volts[1] == ai_volts(100, 1) and volts[2] == ai_volts(3100, 0)
        assert daq.read_ai_many([]) == []
        with pytest.raises(DaqValueError, match="AI channel 16 does not exist"):
            daq.read_ai_many([0, 16])


def test_every_ai_channel_reads_on_any_backend(backend):
    with backend.open() as daq:
        codes = [daq.read_ai_code(ch) for ch in range(16)]
        assert all(type(c) is int and 0 <= c <= 4095 for c in codes)
        inside = [ch for ch, c in enumerate(codes) if 0 < c < 4095]  # a floating real input may sit on a rail
        volts = daq.read_ai_many(inside)
        assert len(volts) == len(inside) and all(-10.0 < v < 10.0 for v in volts)
        assert daq.stats["ai_reads"] == 16 + len(inside)


def test_digital_io(backend):
    with backend.open() as daq:
        daq.write_do(0xA5A5)
        if backend.dio_loopback:
            assert daq.read_di() == 0xA5A5
        else:
            assert 0 <= daq.read_di() <= 0xFFFF
        for bad in (0x10000, -1, 1.0, True, "1"):
            with pytest.raises(DaqValueError, match="DO mask"):
                daq.write_do(bad)
        assert daq.stats["do_writes"] == 1 and daq.stats["di_reads"] == 1


def test_do_reaches_the_device(backend):
    backend.need_device_side()
    with backend.open() as daq:
        daq.write_do(0x8001)
        daq.write_do(0x0F0F)
        assert daq.read_di() == 0x0F0F
        if backend.name == "comedi":
            assert backend.fake.do_bits() == 0x0F0F
            assert backend.fake.log("comedi_dio_bitfield2")[-2]["bits_in"] == 0x0F0F


@pytest.mark.parametrize("volts,code", [(0.0, 0), (5.0, 4095), (2.5, 2048), (1.0, 819), (4.5, 3686),
                                        (1e-3, 1), (4.999, 4094),
                                        (1.5, 1229), (3.5, 2867)])  # half up, not half-even)
def test_ao_volts_to_codes_like_comedi(backend, volts, code):
    backend.need_device_side()
    with backend.open() as daq:
        daq.write_ao(0, volts)
        assert backend.ao_code(0) == code == ao_code(volts, 0)


@pytest.mark.parametrize("bad", [12.0, 5.0001, -0.001, math.nan, math.inf, -math.inf, "1.0", None, 1j])
def test_ao_values_outside_the_range_are_refused_and_the_coil_goes_to_0v(backend, bad):
    with backend.open() as daq:
        daq.write_ao(0, 3.0)
        with pytest.raises(DaqValueError, match=r"AO 0: .* outside the selected range 0..5 V and was refused, "
                                                r"not clamped; AO 0 driven to 0 V"):
            daq.write_ao(0, bad)
        assert daq.stats["ao_refused"] == 1 and daq.stats["ao_writes"] == 1


@pytest.mark.parametrize("bad", [12.0, math.nan])
def test_refused_ao_value_leaves_the_device_at_0v(backend, bad):
    backend.need_device_side()
    with backend.open() as daq:
        daq.write_ao(0, 3.0)
        assert backend.ao_code(0) == 2457
        with pytest.raises(DaqValueError):
            daq.write_ao(0, bad)
        assert backend.ao_code(0) == 0
        assert all(code <= 4095 for _, _, code in backend.ao_writes())
        daq.set_ao_range(1, 10)
        daq.write_ao(1, 10.0)
        with pytest.raises(DaqValueError, match="0..10 V"):
            daq.write_ao(1, 10.5)
        assert backend.ao_code(1) == 0


def test_channels_the_board_lacks_are_refused_before_the_device(backend):
    with backend.open() as daq:
        for bad in (16, -1, 100, "0", None, 1.5):
            with pytest.raises(DaqValueError, match=r"AI channel .* does not exist on .* \(valid: 0..15\)"):
                daq.read_ai(bad)
            with pytest.raises(DaqValueError, match="AI channel"):
                daq.read_ai_code(bad)
        for bad in (2, -1, "0"):
            with pytest.raises(DaqValueError, match=r"AO channel .* does not exist on .* \(valid: 0..1\)"):
                daq.write_ao(bad, 1.0)
        assert daq.stats["ai_reads"] == 0 and daq.stats["ao_writes"] == 0
    with pytest.raises(DaqValueError, match="AI channel 16 does not exist"):
        backend.open("ai_channel=16")
    with pytest.raises(DaqValueError, match="AO channel 2 does not exist"):
        backend.open("ao_channel=2")


def test_bad_channels_never_reach_the_device(backend):
    backend.need_device_side()
    with backend.open() as daq:
        for bad in (16, -1):
            with pytest.raises(DaqValueError):
                daq.read_ai(bad)
        with pytest.raises(DaqValueError):
            daq.write_ao(2, 1.0)
    assert all(0 <= ch < 16 for ch, _ in backend.ai_reads())
    assert all(0 <= ch < 2 for ch, _, _ in backend.ao_writes())


def test_close_drives_every_ao_channel_to_0v_coil_first(backend):
    backend.need_device_side()
    daq = backend.open()
    daq.write_ao(0, 3.0)
    daq.write_ao(1, 4.0)
    assert (backend.ao_code(0), backend.ao_code(1)) == (2457, 3276)
    daq.close()
    assert (backend.ao_code(0), backend.ao_code(1)) == (0, 0)
    assert [ch for ch, _, _ in backend.ao_writes()[-2:]] == [0, 1]
    assert daq.stats["safe_state_writes"] == 2


def test_close_drives_the_configured_coil_channel_first(backend):
    backend.need_device_side()
    daq = backend.open("ao_channel=1")
    daq.write_ao(1, 2.0)
    daq.close()
    assert [(ch, code) for ch, _, code in backend.ao_writes()[-2:]] == [(1, 0), (0, 0)]


@pytest.mark.parametrize("exc_type", [RuntimeError, KeyboardInterrupt, DaqRangeError])
def test_an_exception_or_ctrl_c_inside_with_drives_0v(backend, exc_type):
    daq = backend.open()
    with pytest.raises(exc_type, match="boom"):
        with daq:
            daq.write_ao(0, 3.0)
            raise exc_type("boom")
    assert daq.closed
    if backend.device_side:
        assert backend.ao_code(0) == 0 and backend.ao_code(1) == 0


def test_double_close_and_use_after_close(backend):
    daq = backend.open()
    daq.write_ao(0, 1.0)
    daq.close()
    writes = daq.stats["safe_state_writes"]
    daq.close()
    assert daq.stats["safe_state_writes"] == writes and daq.closed
    calls = [lambda: daq.read_ai(0), lambda: daq.read_ai_code(0), lambda: daq.read_ai_many([0]),
             lambda: daq.write_ao(0, 0.0), lambda: daq.read_di(), lambda: daq.write_do(0),
             lambda: daq.set_ai_range(0, 5), lambda: daq.set_ao_range(0, 5), lambda: daq.truth(),
             lambda: daq.ai_volts(0, 100)]
    for call in calls:
        with pytest.raises(DaqClosedError, match="on a closed DAQ"):
            call()
    assert issubclass(DaqClosedError, DaqError) and "closed" in repr(daq)


def test_nothing_reaches_the_device_after_close(backend):
    backend.need_device_side()
    daq = backend.open()
    daq.close()
    n_ai, n_ao = len(backend.ai_reads()), len(backend.ao_writes())
    for call in (lambda: daq.read_ai(0), lambda: daq.write_ao(0, 1.0)):
        with pytest.raises(DaqClosedError):
            call()
    assert (len(backend.ai_reads()), len(backend.ao_writes())) == (n_ai, n_ao)


def test_stats_count_every_operation(backend):
    with backend.open() as daq:
        for _ in range(3):
            daq.read_ai_code(0)
        daq.write_ao(0, 0.5)
        daq.write_ao(1, 0.0)
        daq.write_do(1)
        daq.read_di()
        assert {k: daq.stats[k] for k in ("ai_reads", "ao_writes", "do_writes", "di_reads", "io_errors")} \
            == {"ai_reads": 3, "ao_writes": 2, "do_writes": 1, "di_reads": 1, "io_errors": 0}
        assert all(type(v) is int for v in daq.stats.values())
