"""maglev bench writes the documented keys (what the figures are is its business: nothing here times)."""
import json

from maglev.cli import main as cli


def test_bench_writes_the_documented_keys(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert cli(["bench", "--repeats", "3", "--no-link", "--realtime-seconds", "0.5", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    laws = {"proposed", "nftsmc1", "nftsmc2"}
    for key in ("controller_step_us", "period_us", "step_ratio_vs_simple_pid", "step_ratio_vs_simple_pid_clock"):
        assert set(res[key]) == laws and all(v > 0 for v in res[key].values()), key
    assert res["simple_pid_step_us"] > 0 and res["experiment_realtime_factor"] > 0
    r = res["step_ratio_vs_simple_pid"]["proposed"]
    assert abs(r - res["controller_step_us"]["proposed"] / res["simple_pid_step_us"]) < 1e-12
    assert set(res["driver_call_us"]) == {"read_ai", "write_ao_aux"} and min(res["driver_call_us"].values()) > 0
    from maglev.experiment.estimators import COMMON_ESTIMATOR, DEFAULT_ESTIMATORS
    assert set(res["estimator_step_us"]) == set(DEFAULT_ESTIMATORS.values()) | {COMMON_ESTIMATOR}
    assert min(res["estimator_step_us"].values()) > 0
    assert "x simple-pid" in capsys.readouterr().out
