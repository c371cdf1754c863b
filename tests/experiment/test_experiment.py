"""maglev experiment: schema, determinism, the paper's claims on the default emulated rig, refusals."""
import json

import numpy as np
import pytest

from maglev.firmware.period import LOG_COLUMNS, LOG_UNITS
from maglev.config import load_gains
from maglev.experiment import core as experiment
from maglev.cli import main as cli

KEYS = {"convergence_time_s", "rms_error_m", "max_error_m", "chattering_v_per_s", "saturation_fraction",
        "observer_rms", "settling_bound_s"}


@pytest.fixture(scope="module")
def full_runs():
    """Both cases, 40 s, all three controllers and the literal observer (about 5 s in all)."""
    out = {}
    for case in (1, 2):
        out[case] = experiment.run_experiment(case=case, figures=False)
        out[(case, "literal")] = experiment.run_experiment(case=case, controllers=("proposed",),
                                                           observer_form="literal", figures=False)
    return out


def test_short_experiment_writes_schema_logs_and_figures(tmp_path, capsys):
    assert cli(["experiment", "--case", "1", "--duration", "3", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert {"case", "dt_s", "duration_s", "daq", "controllers"} <= set(m)
    assert (m["case"], m["dt_s"], m["duration_s"], m["daq"]) == (1, 0.001, 3.0, "sim://maglev")
    assert set(m["controllers"]) == {"proposed", "nftsmc1", "nftsmc2"}
    for law, c in m["controllers"].items():
        assert KEYS <= set(c), law
        assert set(c["rms_error_m"]) == set(c["max_error_m"]) == {"stage1", "stage2"}
        assert isinstance(c["rms_error_m"]["stage1"], float)
        assert c["rms_error_m"]["stage2"] is None and c["max_error_m"]["stage2"] is None   # ends before 22 s
    assert m["windows_s"] == {"stage1": [2.0, 3.0], "stage2": None} and m["disturbance_onset_s"] == 20.0
    assert isinstance(m["controllers"]["proposed"]["observer_rms"], float)
    assert m["controllers"]["nftsmc1"]["observer_rms"] is None
    for law in m["controllers"]:
        lines = (tmp_path / f"{law}.csv").read_text().splitlines()
        assert lines[0] == ",".join(f"{c} [{u}]" for c, u in zip(LOG_COLUMNS, LOG_UNITS))
        assert len(lines) == 1 + 3000
    for fig in ("fig12_position", "fig13_error", "fig14_voltage", "fig15_observer", "fig16_adaptive_gain"):
        assert (tmp_path / f"{fig}.png").stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "RMS error stage 2 [m]" in out and "proposed" in out and "nftsmc2" in out
    assert "no stage 2" in out


def test_same_seed_same_bits_other_seed_differs(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d, seed in ((a, 3), (b, 3), (c, 4)):
        experiment.run_experiment(case=2, duration=2.0, seed=seed, out=d, figures=False)
    assert (a / "metrics.json").read_text() == (b / "metrics.json").read_text()
    for law in ("proposed", "nftsmc1", "nftsmc2"):
        assert (a / f"{law}.csv").read_bytes() == (b / f"{law}.csv").read_bytes()
        assert (a / f"{law}.csv").read_bytes() != (c / f"{law}.csv").read_bytes()


def test_controller_outputs_do_not_depend_on_the_truth_channel():
    with_truth = experiment.run_controller("proposed", duration=2.0, truth=True)
    without = experiment.run_controller("proposed", duration=2.0, truth=False)
    assert np.array_equal(with_truth[:, 4], without[:, 4])          # u
    assert np.isnan(without[:, 1]).all() and np.isfinite(with_truth[:, 1]).all()


@pytest.mark.parametrize("case", [1, 2])
def test_paper_claims_on_the_default_rig(full_runs, case):
    m = full_runs[case]["controllers"]
    p, b1, b2 = m["proposed"], m["nftsmc1"], m["nftsmc2"]
    # The proposed law converges (|e| < 0.5 mm to the end) and stays through stage 2.
    assert p["convergence_time_s"] is not None and p["convergence_time_s"] < 1.0
    assert p["max_error_m"]["stage2"] < 5e-4
    # It beats both baselines on stage-2 RMS error and on chattering.
    assert p["rms_error_m"]["stage2"] < min(b1["rms_error_m"]["stage2"], b2["rms_error_m"]["stage2"])
    assert p["chattering_v_per_s"] < min(b1["chattering_v_per_s"], b2["chattering_v_per_s"])
    # The proposed law within the paper's order of magnitude (1e-5..1e-4 m). The baselines' band is not
    # held: where they land depends on the velocity estimator they get (docs/estimators.md).
    assert 1e-6 < p["rms_error_m"]["stage2"] < 1e-4


@pytest.mark.parametrize("case", [1, 2])
def test_literal_observer_fails_through_stage_2(full_runs, case):
    lit = full_runs[(case, "literal")]["controllers"]["proposed"]
    proof = full_runs[case]["controllers"]["proposed"]
    # |e| >= 0.5 mm until late in the run (it may dip under the bound in the run's last moments).
    assert lit["convergence_time_s"] is None or lit["convergence_time_s"] > 35.0
    assert lit["max_error_m"]["stage2"] > 1e-3
    assert lit["rms_error_m"]["stage2"] > 10 * proof["rms_error_m"]["stage2"]
    assert lit["observer_rms"] > 10 * proof["observer_rms"]


def test_chattering_lower_for_proposed_on_a_short_run():
    m = experiment.run_experiment(case=1, duration=6.0, figures=False)["controllers"]
    assert m["proposed"]["chattering_v_per_s"] < min(m["nftsmc1"]["chattering_v_per_s"], m["nftsmc2"]["chattering_v_per_s"])


@pytest.mark.parametrize("args,needle", [
    (["--case", "3"], "invalid choice"),
    (["--duration", "-1"], "--duration"),
    (["--dt", "0"], "--dt"),
    (["--rig", "no-such-rig"], "no-such-rig"),
    (["--daq", "gopher://x"], "unknown scheme"),
])
def test_bad_arguments_give_one_line_and_nonzero_exit(tmp_path, capsys, args, needle):
    try:
        rc = cli(["experiment", "--out", str(tmp_path), "--no-figures", "--duration", "0.1"] + args)
    except SystemExit as e:          # argparse's own refusals
        rc = e.code
    err = capsys.readouterr().err
    assert rc != 0 and needle in err
    assert "Traceback" not in err


def test_gain_file_overrides_and_refusals(tmp_path):
    good = tmp_path / "g.toml"
    good.write_text("[proposed]\nalpha2 = 40.0\n[nftsmc1]\nLambda = 30.0\n")
    g = load_gains(good)
    assert g["proposed"].alpha2 == 40.0 and g["proposed"].beta2 == 10.0 and g["nftsmc1"].Lambda == 30.0
    for text, needle in (("[pid]\nkp = 1\n", r"unknown table\(s\) pid"),
                         ("[proposed]\nalpha22 = 1.0\n", "alpha22"),
                         ("[proposed]\nomega1 = 1.5\n", "omega1")):
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ValueError, match=needle):
            load_gains(bad)


def test_ctrl_c_mid_run_keeps_the_log_and_leaves_the_coil_at_zero(tmp_path, monkeypatch):
    """Ctrl-C arrives at t = 0.5 s (raised from inside the period, where a signal would land)."""
    import maglev.drivers.sim
    from maglev.firmware import reference

    real_eval = reference.Reference.eval
    last_coil = {}

    def eval_(self, t):
        if t >= 0.5:
            raise KeyboardInterrupt
        return real_eval(self, t)

    monkeypatch.setattr(reference.Reference, "eval", eval_)
    real_close = maglev.drivers.sim.SimDAQ._close

    def close(self):
        last_coil["volts"] = self.emulator.ao_out_volts[self.coil_channel]
        real_close(self)

    monkeypatch.setattr(maglev.drivers.sim.SimDAQ, "_close", close)
    with pytest.raises(KeyboardInterrupt):
        experiment.run_experiment(case=1, duration=2.0, out=tmp_path, figures=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["aborted"]["controller"] == "proposed" and m["aborted"]["error"] == "KeyboardInterrupt"
    assert m["aborted"]["at_s"] == pytest.approx(0.5)
    rows = (tmp_path / "proposed.csv").read_text().splitlines()
    assert len(rows) == 1 + 500                       # every period before the interrupt, readable
    assert last_coil["volts"] == 0.0                  # the DAQ drove the coil to 0 V before closing


def test_safety_window_trip_is_named_and_keeps_the_log(tmp_path):
    from maglev.config.rigfile import Rig, SafetyLimits
    rig = Rig(safety=SafetyLimits(h_min_m=0.0015, h_max_m=0.0255))   # the stand (26 mm) is outside
    with pytest.raises(experiment.RunAborted, match="outside the safety window"):
        experiment.run_experiment(case=1, duration=1.0, out=tmp_path, rig=rig, figures=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["aborted"]["error"] == "SafetyTrip"
