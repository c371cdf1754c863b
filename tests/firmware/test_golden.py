"""Determinism: the committed golden trace is reproduced bit for bit by the step path."""
import numpy as np
import pytest

import golden
from maglev.firmware.params import TABLE2, make_maglev_controller


@pytest.mark.parametrize("name", list(golden.TRACES))
def test_golden_trace_bit_for_bit(name):
    h, traces = golden.load()
    got = golden.run_cpython(name, h)
    assert got.shape == traces[name].shape == (golden.N_STEPS, len(golden.OUTPUTS))
    assert got.tobytes() == traces[name].tobytes(), f"{name}: first mismatch at step {int(np.argmax(np.any(got != traces[name], axis=1)))}"


def test_golden_trace_with_portable_libm_bit_for_bit():
    """The set a target reproduces (tests/micropython): a fresh CPython with MAGLEV_LIBM=portable."""
    _, traces = golden.load("portable")
    got = golden.run_in_subprocess("portable")
    for name, ref in traces.items():
        assert got[name].tobytes() == ref.tobytes(), name


def test_golden_driver_builds_what_the_factory_builds():
    """The driver builds controllers from plain specs; they must step exactly like make_maglev_controller's."""
    h, traces = golden.load()
    from maglev.firmware.differentiator import FilteredDifference
    from maglev.firmware.reference import Reference
    c = make_maglev_controller("proposed", golden.DT, gains=TABLE2["proposed"])
    d, r = FilteredDifference(golden.DT, golden.CUTOFF_HZ), Reference(golden.CASE)
    u = [c.step(x, d.step(x), r.eval(k * golden.DT), r.rd, r.rdd) for k, x in enumerate(h[:500])]
    assert np.array(u).tobytes() == traces["proposed"][:500, 0].tobytes()


def test_golden_traces_are_distinct_and_meaningful():
    """Guards against a golden file of constants: the controllers differ and the observer moves."""
    _, traces = golden.load()
    assert not np.array_equal(traces["proposed"][:, 0], traces["nftsmc1"][:, 0])
    assert not np.array_equal(traces["proposed"][:, 2], traces["proposed_literal"][:, 2])
    assert np.ptp(traces["proposed"][:, 2]) > 0.5 and np.ptp(traces["proposed"][:, 0]) > 1.0
