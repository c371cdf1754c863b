"""The Python API (docs/api.md): a light namespace, run_experiment equal to `maglev experiment`, its
input forms, and its refusals before anything runs."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import maglev
from maglev.drivers.rig import RigFileError
from maglev.firmware.params import GainError
from maglev.firmware.period import LOG_COLUMNS

SHORT = 0.5


def python(code, cwd):
    r = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout


def test_import_maglev_imports_nothing_else_and_no_name_pulls_in_matplotlib(tmp_path):
    out = python("import sys, maglev\n"
                 "print(sorted(m for m in sys.modules if m.startswith('maglev')))\n"
                 "for name in maglev.__all__:\n"
                 "    getattr(maglev, name)\n"
                 "print('matplotlib' in sys.modules)\n", tmp_path)
    assert out.split("\n")[:2] == ["['maglev']", "False"]


def test_maglev_check_does_not_pay_for_matplotlib(tmp_path):
    out = python("import sys\nfrom maglev.cli import main\n"
                 "assert main(['check', '--daq', 'sim://maglev']) == 0\n"
                 "print('matplotlib' in sys.modules)\n", tmp_path)
    assert out.splitlines()[-1] == "False"


def test_every_name_of_all_resolves_and_sweep_is_the_api_function():
    import maglev.sweeps.spec  # noqa: F401  (the subpackage has its own name: maglev.sweep stays the function)
    from maglev.api import sweep
    from maglev.drivers import DaqError, open_daq
    from maglev.experiment.core import RunAborted
    assert set(maglev.__all__) <= set(dir(maglev))
    assert maglev.open_daq is open_daq and maglev.DaqError is DaqError and maglev.RunAborted is RunAborted
    assert maglev.RigFileError is RigFileError and maglev.GainError is GainError
    assert all(issubclass(e, ValueError) for e in (maglev.UsageError, maglev.RigFileError, maglev.GainError))
    assert maglev.sweep is sweep
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        maglev.nope  # noqa: B018


def without_command(metrics):
    metrics = json.loads(json.dumps(metrics))    # tuples as lists, as metrics.json holds them
    metrics["provenance"].pop("command")
    return metrics


def test_the_command_and_run_experiment_give_the_same_metrics_logs_and_files(tmp_path):
    """`maglev experiment` in a subprocess and run_experiment here, on the same inputs: metrics.json
    equal but for provenance.command (the command line), the same files, the CSVs byte for byte and
    equal to .traces. No timing is in metrics.json (the wall times are printed only)."""
    cli_out, api_out = tmp_path / "cli", tmp_path / "api"
    r = subprocess.run([sys.executable, "-m", "maglev", "experiment", "--case", "2", "--duration", "2.5",
                        "--seed", "1", "--estimator", "nftsmc1=svf:40", "--no-figures", "--out", str(cli_out)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = maglev.run_experiment(case=2, controllers="all", duration_s=2.5, seed=1, estimators="nftsmc1=svf:40",
                                out=api_out, formats=())
    from_cli = json.loads((cli_out / "metrics.json").read_text())
    assert without_command(res.metrics) == without_command(from_cli)
    assert json.loads((api_out / "metrics.json").read_text()) == json.loads(json.dumps(res.metrics))
    assert sorted(os.listdir(api_out)) == sorted(os.listdir(cli_out)) == [
        "metrics.json", "nftsmc1.csv", "nftsmc2.csv", "proposed.csv"]
    for law in ("proposed", "nftsmc1", "nftsmc2"):
        csv = (cli_out / f"{law}.csv").read_bytes()
        assert (api_out / f"{law}.csv").read_bytes() == csv
        header = csv.decode().splitlines()[0].split(",")
        assert [h.split(" [")[0] for h in header] == list(res.traces[law]) == list(LOG_COLUMNS)
        rows = np.loadtxt(cli_out / f"{law}.csv", delimiter=",", skiprows=1)
        traced = np.column_stack([res.traces[law][c] for c in LOG_COLUMNS])
        assert np.array_equal(rows, traced, equal_nan=True) and len(rows) == 2500


def test_it_prints_nothing_and_writes_nothing_without_out(tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    seen = []
    res = maglev.run_experiment(duration_s=SHORT, progress=lambda law, wall_s: seen.append((law, wall_s > 0)))
    assert capfd.readouterr() == ("", "")
    assert os.listdir(tmp_path) == []
    assert seen == [("proposed", True), ("nftsmc1", True)]
    assert list(res.metrics["controllers"]) == ["proposed", "nftsmc1"]      # the default controllers


def run(**kw):
    """(metrics but the command line, the logs' bytes) of a short run."""
    res = maglev.run_experiment(duration_s=SHORT, **kw)
    return without_command(res.metrics), b"".join(log.tobytes() for log in res.logs.values())


def test_each_form_of_an_input_gives_the_same_run(tmp_path):
    from maglev.config import bundled_rigs
    from maglev.config.rigfile import RIGS_DIR
    name = bundled_rigs()[0]
    by_name = run(controllers="nftsmc2", rig=name)
    assert by_name == run(controllers=("nftsmc2",), rig=RIGS_DIR / f"{name}.toml")
    assert by_name == run(controllers=["nftsmc2"], rig=maglev.load_rig(name))
    stronger = tmp_path / "stronger.toml"
    stronger.write_text("[plant]\ngamma = 1.40e-3\n")
    other = run(controllers="nftsmc2", rig=str(stronger))
    assert other == run(controllers="nftsmc2", rig=maglev.load_rig(stronger))
    assert other[1] != by_name[1]                                   # the rig did change the run

    gains_file = tmp_path / "g.toml"
    gains_file.write_text("[proposed]\nalpha2 = 40.0\n")
    from_file = run(controllers="proposed", gains=gains_file, estimators="fo:5ms")
    assert from_file == run(controllers="proposed", gains={"proposed": {"alpha2": 40.0}},
                            estimators={"proposed": "fo:5ms"})
    assert from_file == run(controllers="proposed", gains=maglev.load_gains(gains_file),
                            estimators={"proposed": "fo:5.0ms"})
    assert from_file[1] != run(controllers="proposed", estimators="fo:5ms")[1]       # the gains did
    assert from_file[1] != run(controllers="proposed", gains=gains_file)[1]          # the estimator did


@pytest.mark.parametrize("kw, error, needle", [
    ({"case": 3}, maglev.UsageError, "case 3"),
    ({"controllers": "pid"}, maglev.UsageError, "'pid' is not one of"),
    ({"controllers": ("proposed", "proposed")}, maglev.UsageError, "at most once"),
    ({"controllers": ()}, maglev.UsageError, "controllers"),
    ({"duration_s": -1}, maglev.UsageError, "duration_s -1"),
    ({"duration_s": 1e-4}, maglev.UsageError, "shorter than one period"),
    ({"dt_s": 0}, maglev.UsageError, "dt_s 0"),
    ({"seed": 1.5}, maglev.UsageError, "seed 1.5"),
    ({"daq": "gopher://x"}, maglev.UsageError, "unknown scheme"),
    ({"rig": "no-such-rig"}, RigFileError, "no-such-rig"),
    ({"rig": 3}, RigFileError, "rig = 3"),
    ({"gains": {"pid": {}}}, maglev.UsageError, r"unknown table\(s\) pid"),
    ({"gains": {"proposed": {"alpha22": 1.0}}}, maglev.UsageError, "alpha22"),
    ({"estimators": {"nftsmc2": "svf:40"}}, maglev.UsageError, "'nftsmc2' is not one of the controllers run"),
    ({"estimators": "svf:0"}, maglev.UsageError, "positive"),
    ({"formats": ("gif",)}, maglev.UsageError, "'gif'"),
    ({"observer_form": "printed"}, maglev.UsageError, "observer_form"),
])
def test_a_bad_value_is_refused_before_anything_runs(tmp_path, kw, error, needle):
    out = tmp_path / "out"
    with pytest.raises(error, match=needle):
        maglev.run_experiment(out=out, **{"duration_s": SHORT, **kw})
    assert not out.exists()


def test_a_gains_object_of_the_wrong_law_is_refused():
    with pytest.raises((maglev.UsageError, GainError)):
        maglev.run_experiment(duration_s=SHORT, gains={"nftsmc1": maglev.load_gains(None)["proposed"]})
