"""The velocity differentiator, chosen by measurement in the closed loop (DESIGN.md 6.8)."""
import math

import pytest

from firmware_py.differentiator import FilteredDifference, Levant
from tools.bench import differentiator_comparison


@pytest.fixture(scope="module")
def comparison():
    return differentiator_comparison()


def test_filtered_difference_40hz_is_the_best_candidate(comparison):
    """Measured (maglev bench): stage-2 RMS 1.4e-5 m at 10 V/s for the 40 Hz filter; 20 Hz lags
    (6.5e-5 m), 80 Hz doubles the chattering; Levant loses the ball at L = 10 and 100 (quantisation
    bursts) and tracks 3x worse with 4.6x the chattering at L = 1000."""
    chosen = comparison["filtered_difference_40hz"]
    others = {k: v for k, v in comparison.items() if k != "filtered_difference_40hz"}
    assert all(chosen["rms_error_m_stage2"] < v["rms_error_m_stage2"] for v in others.values())
    for name, v in others.items():
        if name.startswith("levant") or name.endswith("80hz"):
            assert chosen["chattering_v_per_s"] < v["chattering_v_per_s"], name
    assert comparison["levant_L100"]["convergence_time_s"] is None


def test_filtered_difference_on_a_ramp_and_a_sine():
    """On a ramp the velocity settles 0.52 % low (the zero-order hold of the newest sample, documented
    in firmware_py/differentiator.py); a sine's velocity comes out with the filter's gain."""
    d = FilteredDifference(1e-3, 40.0)
    v = [d.step(0.02 + 0.003 * k * 1e-3) for k in range(2000)]
    assert v[-1] == pytest.approx(0.003 * (1 - 0.00525), rel=1e-4)
    # Critically damped second order: the velocity of a sine lags by 2 atan(w/wc).
    d = FilteredDifference(1e-3, 40.0)
    w = 2 * math.pi * 2.0
    est = [d.step(math.sin(w * k * 1e-3)) for k in range(4000)]
    amp = max(abs(x) for x in est[2000:])
    assert amp == pytest.approx(w / (1 + (w / (2 * math.pi * 40.0)) ** 2) * (1 - 0.0052), rel=1e-3)


def test_levant_is_exact_on_a_smooth_noise_free_signal():
    d = Levant(1e-4, L=10.0)
    for k in range(50000):
        t = k * 1e-4
        v = d.step(0.5 * t * t + t)
    assert v == pytest.approx(5.0 + 1.0, rel=1e-3)


@pytest.mark.parametrize("bad", [dict(dt=0.0), dict(dt=1e-3, cutoff_hz=-1.0)])
def test_differentiator_parameters_are_validated(bad):
    with pytest.raises(ValueError, match="needs dt > 0"):
        FilteredDifference(**bad)
