"""MAT output (maglev.outputs.matfile, --format mat): loaded back with scipy.io.loadmat, every log column is the
CSV's column to the bit and the metrics struct is metrics.json under the documented mapping."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import scipy.io

from maglev.outputs import matfile
from maglev.errors import UsageError
from maglev.cli import main as cli

LAWS = ("proposed", "nftsmc1", "nftsmc2")


def load(path):
    return scipy.io.loadmat(path, simplify_cells=True)


def same(mat, js, where="metrics"):
    """mat (as loadmat(simplify_cells=True) gives it) is the MAT value maglev.outputs.matfile makes of js."""
    if js is None:
        assert isinstance(mat, np.ndarray) and mat.size == 0 and mat.dtype == float, where
    elif isinstance(js, bool):
        assert int(mat) == int(js), where
    elif isinstance(js, (int, float)):
        assert float(mat) == float(js) or (math.isnan(js) and math.isnan(mat)), where
    elif isinstance(js, str):
        assert mat == js, where
    elif isinstance(js, dict):
        assert isinstance(mat, dict), where
        names = {}
        for key in js:
            names[matfile.identifier(key, names)] = key
        assert set(mat) == set(names), where
        for name, key in names.items():
            same(mat[name], js[key], f"{where}.{name}")
    elif isinstance(js, list):
        if not js:
            assert isinstance(mat, np.ndarray) and mat.size == 0 and mat.dtype == object, where
        elif all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)) for x in js):
            want = np.array([np.nan if x is None else float(x) for x in js])
            assert np.array_equal(np.asarray(mat, float).ravel(), want, equal_nan=True), where
        elif all(isinstance(x, list) for x in js):
            assert np.array_equal(np.asarray(mat, float), np.array(js, float)), where
        else:
            items = list(mat) if isinstance(mat, (list, np.ndarray)) else [mat]
            assert len(items) == len(js), where
            for i, (m, j) in enumerate(zip(items, js)):
                same(m, j, f"{where}[{i}]")
    else:
        raise AssertionError(f"{where}: unexpected JSON value {js!r}")


def read_csv(path):
    with open(path) as f:
        header = next(csv.reader(f))
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def check_tables(mat, folder, names):
    """Each table's fields are its CSV's columns, bit for bit, and the legend maps them to the headers."""
    for law, csv_name in names.items():
        header, rows = read_csv(folder / csv_name)
        legend = mat["columns"][law]
        assert [h for _, h in legend] == header
        fields = [f for f, _ in legend]
        assert list(mat[law]) == fields
        for i, field in enumerate(fields):
            assert np.array_equal(mat[law][field], rows[:, i], equal_nan=True), (law, field)


def test_identifiers_follow_the_documented_rule():
    assert [matfile.identifier(h) for h in ("t [s]", "Delta_hat [m/s^2]", "qr_d1 [rad/s]", "p99.9", "1st",
                                             "_private", "a - b", "", "tau1 [N m]")] == \
        ["t", "Delta_hat", "qr_d1", "p99_9", "x1st", "private", "a_b", "x", "tau1"]
    assert matfile.identifier("x [m]", {"x"}) == "x_2"
    assert matfile.identifier("x", {"x", "x_2"}) == "x_3"
    long = "a" * 80
    assert matfile.identifier(long) == "a" * 63
    assert matfile.identifier(long, {"a" * 63}) == "a" * 61 + "_2"


def test_every_json_kind_round_trips_as_documented(tmp_path):
    doc = {"none": None, "yes": True, "no": False, "int": 7, "float": 2.5, "nan": math.nan, "text": "svf:30",
           "numbers": [1, None, 2.5], "matrix": [[1, 2], [3, 4]], "empty": [], "strings": ["maglev", "run"],
           "mixed": [{"t_s": 1.0, "event": "abort"}, "x"], "nested": {"stage 2": None, "p99.9": 3},
           "emptydict": {}}
    path = tmp_path / "doc.mat"
    matfile.write_mat(path, {"log": {"t [s]": [0.0, 1.0], "x [m]": [2.0, np.nan]}}, doc)
    m = load(path)
    same(m["metrics"], doc)
    raw = scipy.io.loadmat(path)
    assert raw["log"]["t"][0, 0].shape == (2, 1)                        # columns are N x 1
    # loadmat reads a logical back as uint8; MATLAB's class of the value is what whosmat tells
    scipy.io.savemat(tmp_path / "flag.mat", {"flag": matfile.mat_value(True)})
    assert scipy.io.whosmat(tmp_path / "flag.mat") == [("flag", (1, 1), "logical")]
    assert np.array_equal(m["log"]["x"], [2.0, np.nan], equal_nan=True)


def test_the_same_data_gives_the_same_bytes(tmp_path):
    for name in ("a.mat", "b.mat"):
        matfile.write_mat(tmp_path / name, {"log": {"t [s]": np.arange(5.0)}}, {"seed": 0})
    assert (tmp_path / "a.mat").read_bytes() == (tmp_path / "b.mat").read_bytes()
    assert (tmp_path / "a.mat").read_bytes().startswith(b"MATLAB 5.0 MAT-file")


def test_a_table_too_large_for_one_variable_is_refused():
    with pytest.raises(UsageError, match="do not fit a MAT file's variable"):
        matfile.check_fits(40_000_000, 10, "--duration 40000 s")


@pytest.fixture(scope="module")
def experiment_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiment")
    assert cli(["experiment", "--duration", "1.5", "--format", "mat", "--out", str(out)]) == 0
    return out


def test_experiment_mat_holds_the_csvs_and_metrics(experiment_dir):
    assert not list(experiment_dir.glob("fig*"))                      # mat alone: no figures
    m = load(experiment_dir / "experiment.mat")
    assert set(m) - {"__header__", "__version__", "__globals__"} == {"columns", "metrics", *LAWS}
    check_tables(m, experiment_dir, {law: f"{law}.csv" for law in LAWS})
    same(m["metrics"], json.loads((experiment_dir / "metrics.json").read_text()))
    assert m["metrics"]["provenance"]["seed"] == 0


def test_maglev_plot_writes_the_same_mat_from_the_files(experiment_dir, tmp_path):
    first = (experiment_dir / "experiment.mat").read_bytes()
    (experiment_dir / "experiment.mat").unlink()
    assert cli(["plot", str(experiment_dir), "--format", "mat"]) == 0
    assert (experiment_dir / "experiment.mat").read_bytes() == first


def test_run_mat_holds_the_streamed_csv_and_metrics(tmp_path):
    out = tmp_path / "run"
    assert cli(["run", "--daq", "sim://maglev", "--no-rt", "--duration", "0.3", "--format", "svg,mat",
                "--out", str(out)]) == 0
    assert (out / "fig12_position.svg").is_file()
    m = load(out / "run.mat")
    check_tables(m, out, {"proposed": "proposed.csv"})
    metrics = json.loads((out / "metrics.json").read_text())
    same(m["metrics"], metrics)
    assert len(m["proposed"]["t"]) == metrics["log"]["rows"]


def test_robot_mat_holds_the_csvs_and_metrics(tmp_path):
    out = tmp_path / "robot"
    assert cli(["robot", "--duration", "0.2", "--format", "mat", "--out", str(out)]) == 0
    m = load(out / "robot.mat")
    check_tables(m, out, {law: f"log_{law}.csv" for law in LAWS})
    metrics = json.loads((out / "metrics.json").read_text())
    same(m["metrics"], metrics)
    assert m["metrics"]["provenance"]["pinocchio"]
