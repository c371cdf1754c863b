"""On-target cost under MicroPython: the live heap does not grow over 1000 periods of the whole target
path (link bytes in, ControlPeriod, command and LOG out), measured with MicroPython's own
gc.mem_alloc() on the stand-in (maglev.firmware.target.Bench says how)."""
import subprocess

import pytest

from maglev.firmware import control


@pytest.fixture(scope="module")
def bench_bundle(tmp_path_factory):
    from maglev.pil.bundle import build_bundle
    from maglev.config.rigfile import load_rig

    out = tmp_path_factory.mktemp("bench") / "bundle"
    build_bundle("unix", out, load_rig(None), None, 1e-3)
    return out


@pytest.mark.parametrize("law", control.LAWS)
def test_no_heap_growth_over_1000_periods_under_micropython(law, runtime, bench_bundle):
    from maglev.pil.bench import BENCH_WARM, bench_code, parse_bench, replay_stream
    from maglev.pil.runtime import standin_command
    from maglev.experiment.core import run_controller
    from maglev.config.rigfile import load_rig

    rig = load_rig(None)
    warm, n = BENCH_WARM, 1000
    log = run_controller(law, duration=(warm + n + 1) * 1e-3, rig=rig)
    (bench_bundle / "replay.bin").write_bytes(replay_stream(log, rig))
    node, rt = runtime
    r = subprocess.run(standin_command(node, rt, bench_bundle, code=bench_code(law, 1, 0, warm, n)),
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    got = parse_bench(r.stdout)
    assert got["periods"] == n
    # The periods allocate (every float result is a heap object under MicroPython) ...
    assert got["allocated_b"] > 100 * n
    # ... and keep none of it: the live heap after them is not larger than before. (It may be one
    # 16-byte block smaller, when a stale word had kept a dead object alive at the first mark.)
    assert got["heap_live_after_b"] - got["heap_live_before_b"] <= 0, got
