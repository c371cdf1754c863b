"""maglev.realtime.emulator_process: the one way to start `maglev hil serve`, read its URL and stop it."""
from __future__ import annotations

import subprocess
import sys

import pytest
from lockstep import drive, reference

from maglev import drivers
from maglev.realtime.emulator_process import EmulatorProcess, EmulatorStartError


def test_url_from_the_first_line_and_a_clean_stop(tmp_path):
    log = tmp_path / "events.jsonl"
    with open(log, "w") as err, EmulatorProcess(["--link", "serial"], stderr=err) as emu:
        assert emu.info == {"daq": emu.url} and emu.url.startswith("hil-serial:/dev/pts/")
        with drivers.open_daq(emu.url + "?timeout=1") as daq:
            assert drive(daq, 50) == reference(50)
    # SIGINT is the emulator's clean end: status 0, its exit event logged, the pipe closed.
    assert emu.proc.returncode == 0 and emu.proc.stdout.closed
    assert '"event": "exit"' in log.read_text().splitlines()[-1]
    assert emu.stop() == 0        # once stopped, stop() only reports


def test_a_child_that_exits_first_is_one_error_naming_the_command_and_its_stderr():
    with pytest.raises(EmulatorStartError) as ei:
        EmulatorProcess(["--link", "serial", "--fault", "drop=2"], stderr=subprocess.PIPE)
    msg = str(ei.value)
    assert msg.startswith("maglev hil serve --link serial --fault drop=2 exited (status 2)")
    assert msg.endswith("its stderr: maglev hil serve: --fault drop=2: must be in 0..1"), msg


def _fake_python(tmp_path, monkeypatch, body):
    """sys.executable replaced by a script: the child is then whatever `body` does."""
    exe = tmp_path / "python"
    exe.write_text("#!/bin/sh\n" + body + "\n")
    exe.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(exe))


def test_a_child_printing_something_else_is_stopped_and_named(tmp_path, monkeypatch):
    _fake_python(tmp_path, monkeypatch, "echo 'Listening on /dev/pts/3'\nexec sleep 30")
    with pytest.raises(EmulatorStartError, match=r"^maglev hil serve --link can printed "
                                                 r"'Listening on /dev/pts/3' instead of its \{\"daq\": URL\} line$"):
        EmulatorProcess(["--link", "can"], stderr=subprocess.DEVNULL)


def test_a_silent_child_times_out_and_is_stopped(tmp_path, monkeypatch):
    pid = tmp_path / "pid"
    _fake_python(tmp_path, monkeypatch, f"echo $$ > {pid}\nexec sleep 30")
    with pytest.raises(EmulatorStartError, match=r"--link serial printed nothing within 0.5 s"):
        EmulatorProcess(["--link", "serial"], ready_timeout_s=0.5)
    r = subprocess.run(["ps", "-o", "stat=", "-p", pid.read_text().strip()], capture_output=True, text=True)
    assert r.stdout.strip() in ("", "Z"), r.stdout     # gone (reaped), not left running
