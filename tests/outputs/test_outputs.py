"""maglev.outputs.files: folders refused before a run, files whole or absent, Ctrl-C deferred while writing."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from maglev.firmware.period import LOG_COLUMNS, LOG_UNITS
from maglev.errors import UsageError
from maglev.outputs.files import (REFUSE, REMOVE, atomic_open, atomic_write_text, check_log_fits, deferred_interrupt,
                           prepare_out_dir, prepare_out_file, stale_files, write_log_csv)


def one_line(exc):
    text = str(exc)
    assert text and "\n" not in text
    return text


def test_a_file_a_kernel_path_and_an_uncreatable_folder_are_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    for path, needle in ((f, "is a file"), ("/proc/forbidden", "/proc is a kernel file system"),
                         (f / "sub", "cannot create the folder"), ("", "an output folder is needed")):
        with pytest.raises(UsageError) as e:
            prepare_out_dir(path)
        assert needle in one_line(e.value)


def test_a_folder_that_cannot_be_written_is_refused_by_the_probe(tmp_path, monkeypatch):
    def refuse(*a, **k):
        raise OSError(30, "Read-only file system")
    monkeypatch.setattr("tempfile.mkstemp", refuse)
    with pytest.raises(UsageError, match="cannot write in this folder: Read-only file system"):
        prepare_out_dir(tmp_path)


def write_earlier_run(folder):
    names = ["proposed.csv", "nftsmc1.csv", "metrics.json", "timing.json", "fig12_position.png", "x.mat",
             "runs.csv", "summary.json", "log_nftsmc2.csv", "jitter.json"]
    for n in names:
        (folder / n).write_text("old")
    (folder / "notes.txt").write_text("mine")      # not a kind the project writes: never touched
    (folder / "other.csv").write_text("mine")
    return sorted(names)


def test_a_simulation_removes_an_earlier_runs_outputs_and_says_which(tmp_path, capsys):
    names = write_earlier_run(tmp_path)
    assert stale_files(tmp_path) == names
    prepare_out_dir(tmp_path, replace=REMOVE, who="maglev experiment")
    assert sorted(os.listdir(tmp_path)) == ["notes.txt", "other.csv"]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("maglev experiment: removed") and "metrics.json" in err


def test_a_measurement_refuses_an_earlier_runs_outputs_unless_forced(tmp_path, capsys):
    names = write_earlier_run(tmp_path)
    with pytest.raises(UsageError) as e:
        prepare_out_dir(tmp_path, replace=REFUSE)
    assert "--force" in one_line(e.value) and "metrics.json" in str(e.value)
    assert stale_files(tmp_path) == names
    prepare_out_dir(tmp_path, replace=REFUSE, force=True, who="maglev run")
    assert stale_files(tmp_path) == [] and "maglev run: removed" in capsys.readouterr().err


def test_an_out_file_is_checked_like_a_folder(tmp_path):
    assert prepare_out_file(tmp_path / "new" / "bench.json") == tmp_path / "new" / "bench.json"
    with pytest.raises(UsageError, match="is a folder"):
        prepare_out_file(tmp_path)
    (tmp_path / "f").write_text("x")
    with pytest.raises(UsageError, match="is a file, not a folder"):
        prepare_out_file(tmp_path / "f" / "bench.json")


def test_atomic_open_leaves_the_old_file_and_no_temporary_on_failure(tmp_path):
    target = tmp_path / "metrics.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write("half")
            raise RuntimeError("cut")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["metrics.json"]
    atomic_write_text(target, "new")
    assert target.read_text() == "new" and os.listdir(tmp_path) == ["metrics.json"]
    assert (target.stat().st_mode & 0o777) == 0o644


def test_a_write_error_names_the_final_file(tmp_path):
    with pytest.raises(OSError) as e:
        atomic_write_text(tmp_path / "missing" / "metrics.json", "x")
    assert str(tmp_path / "missing" / "metrics.json") in one_line(e.value) and ".part" not in str(e.value)


def test_write_log_csv_is_the_experiment_csv(tmp_path):
    rng = np.random.default_rng(1)
    log = rng.standard_normal((25_003, 10))
    log[::7, 1] = np.nan
    write_log_csv(tmp_path / "a.csv", log)
    header = ",".join(f"{c} [{u}]" for c, u in zip(LOG_COLUMNS, LOG_UNITS))
    text = header + "\n" + "".join(",".join(map(repr, row)) + "\n" for row in log.tolist())
    assert (tmp_path / "a.csv").read_text() == text
    back = np.loadtxt(tmp_path / "a.csv", delimiter=",", skiprows=1)
    assert np.array_equal(back, log, equal_nan=True)


def test_ctrl_c_while_writing_completes_the_files_then_interrupts(tmp_path, capsys):
    before = signal.getsignal(signal.SIGINT)     # SIG_IGN when the suite runs as a background job
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupt():
            atomic_write_text(tmp_path / "a.csv", "first\n")
            os.kill(os.getpid(), signal.SIGINT)          # arrives here, between two files
            atomic_write_text(tmp_path / "b.csv", "second\n")
    assert (tmp_path / "a.csv").read_text() == "first\n" and (tmp_path / "b.csv").read_text() == "second\n"
    assert signal.getsignal(signal.SIGINT) is before
    assert "finishing the output files" in capsys.readouterr().err


def test_no_signal_no_interrupt():
    with deferred_interrupt() as came:
        pass
    assert came == []


def test_a_log_that_would_not_fit_is_refused_with_its_size(monkeypatch):
    monkeypatch.setattr("maglev.outputs.files.mem_available", lambda: 4 << 30)
    check_log_fits(1_000_000, 10, "--duration 1000 s")               # 80 MB
    with pytest.raises(UsageError) as e:
        check_log_fits(10**9, 10, "--duration 1e6 s at --dt 0.001 s")
    text = one_line(e.value)
    assert "--duration 1e6 s" in text and "74.5 GiB" in text and "half of the 4 GiB" in text
    monkeypatch.setattr("maglev.outputs.files.mem_available", lambda: None)
    with pytest.raises(UsageError, match="more than 8 GiB"):
        check_log_fits((8 << 30) // 8 + 1, 1, "x")
