"""Preallocated timing statistics: histogram percentiles against numpy, bins, summaries."""
import numpy as np
import pytest

from maglev.firmware.executive import Histogram, TimingStats

W = 0.25e-6


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_percentiles_match_numpy_to_one_bin(seed):
    rng = np.random.Generator(np.random.PCG64(seed))
    x = rng.lognormal(np.log(5e-6), 0.8, 20_000)              # a long-tailed latency sample, seconds
    h = Histogram(0.0, W, 8000)
    for v in x.tolist():
        h.add(v)
    for q in (0.5, 0.9, 0.99, 0.999):
        exact = np.quantile(x, q, method="inverted_cdf")   # nearest rank, like the histogram
        got = h.percentile(q)
        assert exact <= got <= exact + W, (q, exact, got)
    assert h.n == x.size
    assert h.min == x.min() and h.max == x.max()
    assert h.sum == pytest.approx(x.sum(), rel=1e-12)
    assert h.percentile(1.0) == x.max()


def test_known_small_sample_and_edges():
    h = Histogram(0.0, 1.0, 10)
    for v in [0.5, 1.5, 1.5, 2.5, 9.5]:
        h.add(v)
    assert list(h.counts) == [0, 1, 2, 1, 0, 0, 0, 0, 0, 0, 1, 0]
    assert h.percentile(0.2) == 1.0        # rank 1 of 5 in bin [0, 1): its upper edge
    assert h.percentile(0.5) == 2.0        # rank 3 in [1, 2)
    assert h.percentile(0.8) == 3.0        # rank 4 in [2, 3)
    assert h.percentile(0.99) == 9.5       # the top bin's edge 10 is clamped to the max
    h.add(-1.0)
    h.add(25.0)
    assert h.counts[0] == 1 and h.counts[11] == 1          # underflow and overflow bins
    assert h.percentile(1e-9) == -1.0 and h.percentile(1.0) == 25.0   # they report min and max
    assert Histogram(0.0, 1.0, 4).percentile(0.5) is None
    with pytest.raises(ValueError, match="width"):
        Histogram(0.0, 0.0, 4)


def test_timing_stats_summary_schema_and_reset():
    st = TimingStats(1e-3)
    assert st.period_error.nbins == 8000 and st.period_error.width == pytest.approx(W)
    for k in range(1000):
        st.period_error.add(k * 1e-6)
        st.compute.add(20e-6)
        st.io.add(3e-6)
    st.periods = 1000
    d = st.as_dict()
    assert d["samples"] == 1000 and d["deadline_misses"] == 0
    assert set(d["period_error_us"]) == {"p50", "p99", "p999", "max", "min", "mean"}
    assert 499.0 - 1e-9 <= d["period_error_us"]["p50"] <= 499.25 + 1e-9   # nearest rank 500 of 0..999 us
    assert 989.0 - 1e-9 <= d["period_error_us"]["p99"] <= 989.25 + 1e-9
    assert d["period_error_us"]["max"] == pytest.approx(999.0)
    assert d["compute_us"]["p99"] == pytest.approx(20.0, abs=0.25) and d["io_us"]["max"] == pytest.approx(3.0)
    st.reset()
    assert st.period_error.n == 0 and sum(st.compute.counts) == 0 and st.as_dict()["compute_us"]["p50"] is None
