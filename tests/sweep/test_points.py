"""A sweep point is the experiment: its row equals run_experiment on the same inputs bit for bit,
and the files --export writes make `maglev experiment` run exactly that point."""
from __future__ import annotations

import json

import pytest

from helpers import maglev, write_spec
from maglev.experiment.core import run_experiment
from maglev.config.gains import load_gains
from maglev.config.rigfile import load_rig
from maglev.experiment.metrics import metric_names, metrics_of
from maglev.sweeps.point import make_row, run_point
from maglev.sweeps.spec import load_sweep

SPEC = """
[sweep]
seed = 11
controllers = ["proposed", "nftsmc2"]
cases = [2]
seeds = [4]
draws = 2
duration = 1.5
dt = 0.002
disturbance_scale = 0.5
estimators = ["nftsmc2=svf:40"]

[perturb]
mass = { pct = 10 }
gamma = { pct = 10, dist = "normal" }
sensor_gain = { pct = 3 }
sensor_offset = { pct = 2 }
noise = { pct = 40 }

[gains.proposed]
k0 = { uniform = [0.5, 1.0] }
alpha2 = [40.0]
"""


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    return load_sweep(write_spec(tmp_path_factory.mktemp("points"), SPEC))


def _metrics(row, law):
    return {m: row[f"{law}.{m}"] for m in metric_names(law)}


def _flat(law, m):
    return {x.name: x.get(m) for x in metrics_of(law)}


def test_a_row_equals_run_experiment_on_the_exported_files(sweep, tmp_path):
    point = sweep.points[1]
    row = make_row(point, run_point(point), sweep.gain_columns)
    assert row["status"] == "ok"
    maglev("sweep", sweep.path, "--out", tmp_path, "--export", 1)
    folder = tmp_path / "point-1"
    rig, gains = load_rig(folder / "rig.toml"), load_gains(folder / "gains.toml")
    assert rig.plant.mass == point["rig"]["plant"]["mass"] != 0.02
    assert rig.plant.disturbance_scale == 0.5
    assert gains["proposed"].k0 == point["gains"]["proposed"]["k0"]
    m = run_experiment(case=2, controllers=("proposed", "nftsmc2"), duration=1.5, dt=0.002, seed=4, rig=rig,
                       gains=gains, estimators={"proposed": "svf:30", "nftsmc2": "svf:40"}, figures=False)
    for law in ("proposed", "nftsmc2"):
        assert _flat(law, m["controllers"][law]) == _metrics(row, law)      # exactly, every bit


def test_the_exported_commands_are_that_experiment(sweep, tmp_path):
    r = maglev("sweep", sweep.path, "--out", tmp_path, "--export", 0)
    commands = [line.split() for line in r.stdout.splitlines() if line.startswith("maglev experiment")]
    assert len(commands) == 2       # two of the three controllers: one command (and folder) each
    point = sweep.points[0]
    row = make_row(point, run_point(point), sweep.gain_columns)
    for command, law in zip(commands, ("proposed", "nftsmc2")):
        maglev(*command[1:], "--no-figures")
        doc = json.loads((tmp_path / "point-0" / law / "metrics.json").read_text())
        assert _flat(law, doc["controllers"][law]) == _metrics(row, law)


def test_perturbations_reach_the_plant_and_sensor(sweep):
    a, b = sweep.points
    assert a["draw"] == 0 and b["draw"] == 1
    pa, pb = a["rig"]["plant"], b["rig"]["plant"]
    for p in (pa, pb):
        assert 0.018 <= p["mass"] <= 0.022 and p["disturbance_scale"] == 0.5
    assert pa["mass"] != pb["mass"] and a["rig"]["sensor"]["noise_v"] != b["rig"]["sensor"]["noise_v"]
    assert a["rig"]["calibration"] == b["rig"]["calibration"]      # the controller keeps believing the nominal sensor
    ra, rb = run_point(a), run_point(b)
    assert ra["proposed"]["metrics"] != rb["proposed"]["metrics"]


def test_a_controller_that_loses_the_ball_is_a_failed_row_and_the_others_still_run(tmp_path):
    # A sensor of 1.2x the calibrated gain reads the ball on the stand at 31 mm: past the safety window.
    (tmp_path / "bad.toml").write_text("[sensor]\ngain_v_per_m = 240.0\n")
    sweep = load_sweep(write_spec(tmp_path, '[sweep]\nrig = "bad.toml"\nduration = 0.5\n'))
    row = make_row(sweep.points[0], run_point(sweep.points[0]), sweep.gain_columns)
    assert row["status"] == "failed"
    for law in ("proposed", "nftsmc1", "nftsmc2"):
        assert row[f"{law}.status"] == "failed"
        assert "safety window" in row[f"{law}.cause"]
        assert row[f"{law}.rms_stage1_m"] is None
    assert row["cause"].startswith("proposed: stopped at t = 0.000 s")


def test_a_failed_run_is_a_row_of_runs_csv_and_exit_0(tmp_path):
    (tmp_path / "bad.toml").write_text("[sensor]\ngain_v_per_m = 240.0\n")
    spec = write_spec(tmp_path, '[sweep]\nrig = "bad.toml"\nduration = 0.5\ncontrollers = ["nftsmc1"]\nseeds = 2\n')
    r = maglev("sweep", spec, "--out", tmp_path / "out", "--workers", 1, "--no-progress", "--no-figures")
    assert "2 of 2 runs failed" in r.stdout
    text = (tmp_path / "out" / "runs.csv").read_text().splitlines()
    assert len(text) == 3 and all(",failed," in line for line in text[1:])
