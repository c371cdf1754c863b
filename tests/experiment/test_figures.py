"""tools.figures and ``maglev plot``: what is drawn, in which format, from which files (short runs)."""
import json

import numpy as np
import pytest

from tools import experiment, figures
from tools.cli import main as cli

EXPERIMENT_FIGS = ("fig12_position", "fig13_error", "fig14_voltage", "fig15_observer", "fig16_adaptive_gain")
ROBOT_FIGS = ("fig3_lumped_uncertainty", "fig4_path_3d", "fig5_error_x", "fig6_error_y", "fig7_error_z",
              "fig8_torques", "fig9_delta_star")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 1.5 s run of the three controllers, written as maglev experiment writes it, without figures."""
    out = tmp_path_factory.mktemp("run")
    experiment.run_experiment(case=1, duration=1.5, out=out, figures=False)
    return out


def test_stage_onset_only_when_the_run_reaches_it():
    assert figures.stage_onset({}, 40.0) == 20.0
    assert figures.stage_onset({"disturbance_onset_s": 12.5}, 40.0) == 12.5
    assert figures.stage_onset({"disturbance_onset_s": 12.5}, 12.0) is None
    assert figures.stage_onset({}, 3.0) is None


def test_running_rms_against_the_definition():
    x = np.array([3.0, -4.0, 0.0, 1.0, 1.0])
    got = figures.running_rms(x, 2)
    want = [3.0, np.sqrt(12.5), np.sqrt(8.0), np.sqrt(0.5), 1.0]
    np.testing.assert_allclose(got, want, rtol=1e-12)


@pytest.mark.parametrize("fmt", ["png", "svg", "pdf"])
def test_plot_experiment_writes_every_figure_in_the_format(short_run, tmp_path, fmt):
    logs = {law: np.loadtxt(short_run / f"{law}.csv", delimiter=",", skiprows=1) for law in
            ("proposed", "nftsmc1", "nftsmc2")}
    metrics = json.loads((short_run / "metrics.json").read_text())
    files = figures.plot_experiment(tmp_path, logs, metrics, 1, fmt=fmt)
    assert [p.rsplit("/", 1)[1] for p in files] == [f"{f}.{fmt}" for f in EXPERIMENT_FIGS]
    assert all((tmp_path / f"{f}.{fmt}").stat().st_size > 5_000 for f in EXPERIMENT_FIGS)


def test_no_stage_line_before_the_onset_and_one_per_panel_after(short_run, tmp_path, monkeypatch):
    import matplotlib.axes
    drawn = []
    real = matplotlib.axes.Axes.axvline
    monkeypatch.setattr(matplotlib.axes.Axes, "axvline", lambda self, x, *a, **k: drawn.append(x) or real(self, x, *a, **k))
    logs = {law: np.loadtxt(short_run / f"{law}.csv", delimiter=",", skiprows=1) for law in ("proposed", "nftsmc1")}
    figures.plot_experiment(tmp_path, logs, {}, 1)
    assert drawn == []                                              # the 1.5 s run ends before 20 s
    figures.plot_experiment(tmp_path, logs, {"disturbance_onset_s": 1.0}, 1)
    # Figs 12, 14: a panel per controller; Fig 13: one more (the RMS); Fig 15: two; Fig 16: one.
    assert drawn == [1.0] * (2 + 3 + 2 + 2 + 1)


def test_baselines_only_no_observer_figures(short_run, tmp_path):
    logs = {"nftsmc1": np.loadtxt(short_run / "nftsmc1.csv", delimiter=",", skiprows=1)}
    files = figures.plot_experiment(tmp_path, logs, {}, 1)
    assert [p.rsplit("/", 1)[1] for p in files] == ["fig12_position.png", "fig13_error.png", "fig14_voltage.png"]


def test_bad_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="png, svg, pdf"):
        figures.plot_experiment(tmp_path, {}, {}, 1, fmt="jpg")


def test_maglev_plot_redraws_a_finished_experiment_identically(short_run, capsys):
    assert cli(["plot", str(short_run), "--format", "svg"]) == 0
    first = {f: (short_run / f"{f}.svg").read_bytes() for f in EXPERIMENT_FIGS}
    assert cli(["plot", str(short_run), "--format", "svg"]) == 0
    assert {f: (short_run / f"{f}.svg").read_bytes() for f in EXPERIMENT_FIGS} == first
    assert "wrote 5 figures" in capsys.readouterr().out


def test_maglev_plot_redraws_a_robot_run(tmp_path):
    out = tmp_path / "robot"
    assert cli(["robot", "--out", str(out), "--duration", "0.5", "--no-figures"]) == 0
    assert not (out / "fig4_path_3d.png").exists()
    assert cli(["plot", str(out)]) == 0
    assert all((out / f"{f}.png").stat().st_size > 10_000 for f in ROBOT_FIGS)


def test_maglev_plot_without_metrics_is_one_line_rc_2(tmp_path, capsys):
    (tmp_path / "proposed.csv").write_text("t [s]\n0.0\n")
    assert cli(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no metrics.json" in err and err.count("\n") == 1


def test_maglev_plot_with_a_missing_log_names_it(short_run, tmp_path, capsys):
    (tmp_path / "metrics.json").write_text((short_run / "metrics.json").read_text())
    assert cli(["plot", str(tmp_path)]) == 2
    assert "proposed.csv is missing" in capsys.readouterr().err
