"""maglev.hil.card: the PCI-1711 and its one volts <-> code conversion, pinned against comedilib.

The reference is comedilib's range conversion (lib/range.c), transcribed here from its C source:

    comedi_from_phys: s = (data - min)/(max - min)*maxdata; s < 0 -> 0; s > maxdata -> maxdata;
                      else floor(s + 0.5)                   (round half up, clamped)
    comedi_to_phys:   x = data; x /= maxdata; x *= (max - min); x += min

comedi_from_physical / comedi_to_physical, the calibrated variants, apply a polynomial instead and
round with nearbyint (the current rounding mode: half to even) without clamping; the PCI-1711 has
no calibration polynomial, and the drivers and the emulator use the range conversion.
"""
import math

import pytest

from maglev import drivers
from maglev.hil import card
from maglev.hil.rig import MaglevRig

RANGES = [("ai", i, lo, hi, card.AI_MAXDATA) for i, (lo, hi) in enumerate(card.AI_RANGES)] + \
         [("ao", i, lo, hi, card.AO_MAXDATA) for i, (lo, hi) in enumerate(card.AO_RANGES)]
IDS = [f"{kind}{i}" for kind, i, *_ in RANGES]


def comedi_from_phys(v, lo, hi, maxdata):
    s = (v - lo) / (hi - lo) * maxdata
    if s < 0:
        return 0
    if s > maxdata:
        return maxdata
    return math.floor(s + 0.5)


def comedi_to_phys(code, lo, hi, maxdata):
    x = float(code)
    x /= maxdata
    x *= hi - lo
    x += lo
    return x


def test_the_card():
    assert card.AI_RANGES == ((-10.0, 10.0), (-5.0, 5.0), (-2.5, 2.5), (-1.25, 1.25), (-0.625, 0.625))
    assert card.AO_RANGES == ((0.0, 5.0), (0.0, 10.0))
    assert (card.AI_CHANNELS, card.AO_CHANNELS, card.AI_MAXDATA, card.AO_MAXDATA) == (16, 2, 4095, 4095)
    assert card.AO_V_MAX == 10.0


@pytest.mark.parametrize("kind,index,lo,hi,maxdata", RANGES, ids=IDS)
def test_half_steps_round_up_as_comedi(kind, index, lo, hi, maxdata):
    exact = 0
    for k in range(maxdata):
        v = lo + (k + 0.5) * (hi - lo) / maxdata      # the midpoint between codes k and k + 1
        for x in (math.nextafter(v, -math.inf), v, math.nextafter(v, math.inf)):
            assert card.from_phys(x, lo, hi, maxdata) == comedi_from_phys(x, lo, hi, maxdata), (k, x)
        if (v - lo) / (hi - lo) * maxdata == k + 0.5:   # exactly half a step, as comedi computes it
            exact += 1
            assert card.from_phys(v, lo, hi, maxdata) == k + 1   # half up (round() would pick the even one)
    assert exact > maxdata // 10   # the exact case above is really exercised


@pytest.mark.parametrize("kind,index,lo,hi,maxdata", RANGES, ids=IDS)
def test_range_ends(kind, index, lo, hi, maxdata):
    f = card.from_phys
    lsb = (hi - lo) / maxdata
    assert f(lo, lo, hi, maxdata) == 0 and f(hi, lo, hi, maxdata) == maxdata
    for v in (lo - 1.0, lo - 1e-300, -math.inf, lo + 0.49 * lsb):
        assert f(v, lo, hi, maxdata) == 0 == comedi_from_phys(v, lo, hi, maxdata)
    for v in (hi + 1.0, math.inf, 1e300, hi - 0.49 * lsb):
        assert f(v, lo, hi, maxdata) == maxdata == comedi_from_phys(v, lo, hi, maxdata)
    assert f(lo + 0.51 * lsb, lo, hi, maxdata) == 1 and f(hi - 0.51 * lsb, lo, hi, maxdata) == maxdata - 1
    assert f(math.nan, lo, hi, maxdata) == 0   # comedi leaves NaN undefined; ours is the bottom code
    assert card.to_phys(0, lo, hi, maxdata) == lo == comedi_to_phys(0, lo, hi, maxdata)
    assert card.to_phys(maxdata, lo, hi, maxdata) == hi == comedi_to_phys(maxdata, lo, hi, maxdata)


@pytest.mark.parametrize("kind,index,lo,hi,maxdata", RANGES, ids=IDS)
def test_to_phys_is_comedis_value_within_an_ulp_and_round_trips(kind, index, lo, hi, maxdata):
    for code in range(maxdata + 1):
        v = card.to_phys(code, lo, hi, maxdata)
        assert abs(v - comedi_to_phys(code, lo, hi, maxdata)) <= math.ulp(hi - lo)   # the order of operations
        assert card.from_phys(v, lo, hi, maxdata) == code


@pytest.mark.parametrize("index", range(len(card.AO_RANGES)))
def test_the_driver_the_board_and_the_emulated_dac_agree_at_half_steps(index):
    """A DAQ's write_ao, the board's from_phys and the emulator's DAC: one conversion, half steps included."""
    lo, hi = card.AO_RANGES[index]
    md = card.AO_MAXDATA
    with drivers.open_daq("sim://maglev") as daq:
        daq.set_ao_range(1, hi)   # AO 1 is not the coil: a write only sets the DAC
        for k in range(0, md, 7):
            v = min(lo + (k + 0.5) * (hi - lo) / md, hi)
            code = comedi_from_phys(v, lo, hi, md)
            daq.write_ao(1, v)
            assert drivers.PCI1711.ao.from_phys(v, index) == card.ao_code(v, index) == code
            assert daq.emulator.ao_out_volts[1] == card.ao_volts(code, index) == card.to_phys(code, lo, hi, md)


def test_the_emulated_adc_is_the_card_conversion():
    rig = MaglevRig(seed=5)
    for k in range(300):
        rig.step(2.5 + 0.002 * k)
        for r, (lo, hi) in enumerate(card.AI_RANGES):
            assert rig.read_ai_code(0, r) == card.from_phys(rig.sensor_volts, lo, hi, card.AI_MAXDATA)
