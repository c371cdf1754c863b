"""maglev.outputs.figures and ``maglev plot``: what is drawn, in which format, from which files (short runs)."""
import json

import numpy as np
import pytest

from maglev.experiment import core as experiment
from maglev.outputs import figures
from maglev.cli import main as cli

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
    assert "wrote 5 files" in capsys.readouterr().out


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


# Every command that draws, each controller alone and all together, with every warning an error: a
# stray matplotlib or numpy warning (an empty legend, a log axis of zeros, ...) fails the command.
DRAWING = [pytest.param(["experiment", "--duration", "1.5", "--controller", law], id=f"experiment-{law}")
           for law in ("proposed", "nftsmc1", "nftsmc2", "all")]
DRAWING += [pytest.param(["robot", "--duration", "0.3", "--controller", law], id=f"robot-{law}")
            for law in ("proposed", "nftsmc1", "nftsmc2", "all")]
DRAWING += [pytest.param(["run", "--daq", "sim://maglev", "--no-rt", "--duration", "0.3", "--controller", "nftsmc1"],
                         id="run-nftsmc1"),
            pytest.param(["jitter", "--baseline", "--no-rt", "--duration", "0.2"], id="jitter"),
            pytest.param(["jitter", "--sweep", "--spreads", "0,100", "--duration", "23"], id="jitter-sweep")]


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("argv", DRAWING)
def test_drawing_and_redrawing_warn_nothing(tmp_path, capsys, argv):
    out = tmp_path / "out"
    assert cli([*argv, "--format", "png,svg", "--out", str(out)]) == 0, capsys.readouterr().err
    drawn = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".svg"))
    assert drawn and len(drawn) % 2 == 0
    assert cli(["plot", str(out), "--format", "pdf"]) == 0, capsys.readouterr().err
    assert sorted(p.stem for p in out.glob("*.pdf")) == sorted({p.rsplit(".", 1)[0] for p in drawn})
    assert "Warning" not in capsys.readouterr().err


def test_every_figure_in_every_format_asked_for(short_run, tmp_path):
    logs = {law: np.loadtxt(short_run / f"{law}.csv", delimiter=",", skiprows=1) for law in
            ("proposed", "nftsmc1", "nftsmc2")}
    files = figures.plot_experiment(tmp_path, logs, {}, 1, fmt=("png", "svg", "pdf"))
    assert sorted(p.rsplit("/", 1)[1] for p in files) == sorted(f"{f}.{x}" for f in EXPERIMENT_FIGS
                                                                 for x in ("png", "svg", "pdf"))


@pytest.mark.parametrize("argv", [["jitter", "--baseline", "--no-rt", "--duration", "0.2"],
                                  ["jitter", "--sweep", "--spreads", "0", "--duration", "23"]])
def test_jitter_figures_redraw_identically_from_the_json(tmp_path, argv):
    out = tmp_path / "out"
    assert cli([*argv, "--format", "svg", "--out", str(out)]) == 0
    (svg,) = out.glob("*.svg")
    first = svg.read_bytes()
    svg.unlink()
    assert cli(["plot", str(out), "--format", "svg"]) == 0
    assert svg.read_bytes() == first


def test_jitter_no_figures_writes_the_json_only(tmp_path):
    out = tmp_path / "out"
    assert cli(["jitter", "--baseline", "--no-rt", "--duration", "0.2", "--no-figures", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["jitter.json"]


def synthetic_jitter(nbins, width_us=0.25):
    """A jitter.json object whose period error fills ``nbins`` consecutive bins, one count each,
    and whose other two histograms are empty."""
    empty = {"bin_us": width_us, "over_us": 2000.0, "over": 0, "bins": []}
    summary = {"p50": 1.0, "p99": 2.0, "p999": 2.0, "max": 3.0}
    return {"daq": None, "rate_hz": 1000.0, "wait": "spin", "samples": nbins, "deadline_misses": 0,
            "period_error_us": summary, "compute_us": summary, "io_us": summary,
            "histograms_us": {"period_error": {**empty, "over": 3,
                                               "bins": [[round(i * width_us, 3), 1] for i in range(nbins)]},
                              "compute": empty, "io": empty}}


@pytest.mark.parametrize("nbins", [1, 399, 400, 401, 8000])
def test_the_jitter_histogram_is_one_step_outline_of_bounded_size(tmp_path, monkeypatch, nbins):
    import matplotlib.axes
    drawn = []
    real = matplotlib.axes.Axes.stairs
    monkeypatch.setattr(matplotlib.axes.Axes, "stairs",
                        lambda self, values, edges, **k: drawn.append((values, edges)) or real(self, values, edges, **k))
    monkeypatch.setattr(matplotlib.axes.Axes, "bar", lambda *a, **k: pytest.fail("bars drawn"))
    figures.plot_jitter(tmp_path, synthetic_jitter(nbins))
    ((values, edges),) = drawn                                  # the empty histograms draw nothing
    assert len(values) <= figures.HIST_STEPS and len(edges) == len(values) + 1
    assert sum(v for v in values if v >= 1) == nbins             # every count lands in one step
    assert edges[-1] >= nbins * 0.25 - 1e-9                      # and the occupied range is covered
