"""The portable elementary functions (firmware_py/libm.py) against the platform's libm."""
import math

import numpy as np
import pytest

from maglev.firmware import libm

RNG = np.random.default_rng(11)


def max_ulp(f, ref, xs):
    return max(abs(f(x) - ref(x)) / math.ulp(ref(x)) for x in xs if ref(x) != 0.0)


def test_exp_log_sin_cos_within_one_ulp():
    assert max_ulp(libm.p_exp, math.exp, np.concatenate([RNG.uniform(-700, 700, 2000), RNG.uniform(-1, 1, 2000)])) <= 1.0
    assert max_ulp(libm.p_log, math.log, np.concatenate([10 ** RNG.uniform(-300, 300, 2000), RNG.uniform(0.5, 2, 2000)])) <= 1.0
    ts = np.concatenate([RNG.uniform(-100, 100, 2000), RNG.uniform(-1e4, 1e4, 2000)])
    assert max_ulp(libm.p_sin, math.sin, ts) <= 1.0
    assert max_ulp(libm.p_cos, math.cos, ts) <= 1.0


@pytest.mark.parametrize("y", [0.8, 1.6, 0.6, 0.7, 1.7, 2 / 3, 0.5, 1.2])
def test_power_relative_error_below_1e_14(y):
    xs = 10 ** RNG.uniform(-9, 6, 2000)
    assert max(abs(libm.p_pw(x, y) - x ** y) / x ** y for x in xs) < 1e-14
    assert libm.p_pw(0.0, y) == 0.0


def test_edges():
    assert libm.p_exp(-800.0) == 0.0 and libm.p_exp(0.0) == 1.0
    with pytest.raises(OverflowError):
        libm.p_exp(710.0)
    with pytest.raises(ValueError):
        libm.p_log(-1.0)
    with pytest.raises(ValueError):
        libm.p_pw(-2.0, 0.5)
    with pytest.raises(ValueError, match="beyond the reduction"):
        libm.p_sin(1e6)


def test_native_is_the_default_on_cpython():
    assert libm.NAME == "native" and libm.exp is math.exp
