"""`maglev robot`: the outputs' schema, determinism and argument checks (short runs)."""
import csv
import json
import math
import os

import pytest

from maglev import cli
from maglev.experiment import arm as robot

LAWS = ("proposed", "nftsmc1", "nftsmc2")
FIGS = ("fig3_lumped_uncertainty.png", "fig4_path_3d.png", "fig5_error_x.png", "fig6_error_y.png",
        "fig7_error_z.png", "fig8_torques.png", "fig9_delta_star.png")


def finite(v):
    return isinstance(v, float) and math.isfinite(v)


def test_short_run_writes_metrics_logs_and_figures(tmp_path, capsys):
    out = tmp_path / "robot"
    assert cli.main(["robot", "--out", str(out), "--duration", "1"]) == 0
    printed = capsys.readouterr().out
    assert "Proposed" in printed and "NFTSMC1 (38)" in printed and "chattering" in printed
    m = json.loads((out / "metrics.json").read_text())
    assert m["dt_s"] == 0.001 and m["duration_s"] == 1.0 and m["elbow"] == "up"
    assert set(m["controllers"]) == set(LAWS)
    for law, c in m["controllers"].items():
        for key in ("rms_error_m", "max_error_m"):
            assert set(c[key]) == {"x", "y", "z"} and all(finite(v) for v in c[key].values())
        assert c["convergence_time_s"] is None or finite(c["convergence_time_s"])
        assert finite(c["chattering_nm_per_s"]) and c["chattering_nm_per_s"] > 0.0
        if law == "proposed":
            assert set(c["observer_rms"]) == {"joint1", "joint2", "joint3"}
            assert all(finite(v) for v in c["observer_rms"].values())
        else:
            assert c["observer_rms"] is None
    # the run is long enough to see the laws apart: the baselines switch every period
    prop = m["controllers"]["proposed"]
    assert prop["convergence_time_s"] is not None and prop["convergence_time_s"] < 1.0
    assert all(m["controllers"][b]["chattering_nm_per_s"] > 100 * prop["chattering_nm_per_s"]
               for b in ("nftsmc1", "nftsmc2"))
    for law in LAWS:
        with open(out / f"log_{law}.csv") as f:
            rows = list(csv.reader(f))
        assert rows[0] == robot.COLUMNS
        assert all("[" in name and name.endswith("]") for name in rows[0])  # every column has a unit
        assert len(rows) == 1 + 1001 and float(rows[-1][0]) == pytest.approx(1.0)
    for name in FIGS:
        assert (out / name).stat().st_size > 10_000


def run_files(out, *extra):
    assert cli.main(["robot", "--out", str(out), "--duration", "0.5", "--no-figures", *extra]) == 0
    return {name: (out / name).read_bytes() for name in sorted(os.listdir(out))}


def test_two_runs_are_bit_identical(tmp_path):
    a = run_files(tmp_path / "a")
    b = run_files(tmp_path / "b")
    assert list(a) == ["log_nftsmc1.csv", "log_nftsmc2.csv", "log_proposed.csv", "metrics.json"]
    assert a == b


def test_seed_draws_the_initial_offset_reproducibly(tmp_path):
    a = run_files(tmp_path / "a", "--controller", "nftsmc2", "--seed", "7")
    b = run_files(tmp_path / "b", "--controller", "nftsmc2", "--seed", "7")
    c = run_files(tmp_path / "c", "--controller", "nftsmc2", "--seed", "8")
    assert a == b and a["log_nftsmc2.csv"] != c["log_nftsmc2.csv"]
    off = json.loads(a["metrics.json"])["initial_offset_rad"]
    assert all(abs(v) <= 0.05 for v in off) and len(set(off)) == 3


@pytest.mark.parametrize("argv, word", [(["--dt", "0"], "--dt"), (["--dt", "0.0007"], "whole number"),
                                        (["--duration", "-1"], "--duration"), (["--offset", "2"], "--offset"),
                                        (["--substeps", "0"], "--substeps")])
def test_bad_arguments_are_one_line_usage_errors(tmp_path, capsys, argv, word):
    assert cli.main(["robot", "--out", str(tmp_path / "x"), "--duration", "1", *argv]) == 2
    err = capsys.readouterr().err
    assert word in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()
