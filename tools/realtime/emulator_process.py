"""``maglev hil serve`` as a child process: spawned, its URL read, stopped, in one place.

    with EmulatorProcess(["--link", "serial", "--mode", "realtime"], stderr=log) as emu:
        daq = maglev.open_daq(emu.url)
        ...                                   # emu.proc is the subprocess.Popen, emu.info the first line

API (used by the HIL benchmark, soak, PIL and the link tests):

    EmulatorProcess(serve_args: list[str], *, stderr=None, ready_timeout_s: float = 30.0)
        Starts ``[sys.executable, "-m", "maglev", "hil", "serve", *serve_args]`` (no cwd: the installed
        package, wherever it is) and waits for its first stdout line, ``{"daq": URL, ...}``.
        ``stderr``: where the child's event lines go, as Popen takes it (None: inherited, a file,
        subprocess.DEVNULL, or subprocess.PIPE to read them as text from ``proc.stderr``).
    .url: str            the "daq" of that line
    .info: dict          the whole line
    .proc: subprocess.Popen
    .stop(timeout_s: float = 5.0) -> int | None
        The one stop policy: SIGINT, then up to ``timeout_s`` for the child to exit, then SIGKILL.
        Returns the exit status; closes the pipes this object opened. Calling it again does nothing more.
    with ... as emu:     stop() on the way out, whatever happened inside.

SIGINT because it is what the emulator documents as its clean end (Ctrl-C): it drives the coil to
0 V, logs its exit event with the counters and closes the link before exiting 0. A child still
starting up ends on it too (KeyboardInterrupt), and SIGKILL covers one that hangs.

A child that exits, prints anything but that JSON line, or prints nothing within ``ready_timeout_s``
is stopped, and the constructor raises one EmulatorStartError naming the command and what it printed
(and, with ``stderr=subprocess.PIPE``, the last line of its stderr).
"""
from __future__ import annotations

import json
import os
import select
import shlex
import signal
import subprocess
import sys
import time

COMMAND = ("maglev", "hil", "serve")


def end_child(proc: subprocess.Popen, timeout_s: float = 5.0, sig: int = signal.SIGINT) -> int | None:
    """End a child of ours: ``sig`` (a Ctrl-C by default), up to ``timeout_s`` to exit, then SIGKILL;
    its exit status. The one way the package stops what it started (the emulator, the PIL stand-in,
    the scope's viewer)."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


class EmulatorStartError(RuntimeError):
    """``maglev hil serve`` did not come up with its URL line."""


class EmulatorProcess:
    """``maglev hil serve`` in a child process; see the module docstring."""

    def __init__(self, serve_args: list[str], *, stderr=None, ready_timeout_s: float = 30.0):
        self.args = [str(a) for a in serve_args]
        self.command = shlex.join([*COMMAND, *self.args])
        self._own_stderr = stderr == subprocess.PIPE
        self.proc = subprocess.Popen([sys.executable, "-m", *COMMAND, *self.args], stdout=subprocess.PIPE,
                                     stderr=stderr, text=True)
        try:
            line = self._first_line(ready_timeout_s)
            try:
                info = json.loads(line)
                url = info["daq"]
            except (ValueError, KeyError, TypeError):
                raise self._failed(f"printed {line.strip()!r} instead of its {{\"daq\": URL}} line") from None
            if not isinstance(url, str):
                raise self._failed(f"printed {line.strip()!r}: its \"daq\" is not a URL")
        except BaseException:
            self.stop()
            raise
        self.info: dict = info
        self.url: str = url

    def _first_line(self, timeout_s: float) -> str:
        # The raw pipe, not proc.stdout's buffer, so that the wait can time out; nothing else reads
        # the child's stdout.
        fd = self.proc.stdout.fileno()
        buf = b""
        end = time.monotonic() + timeout_s
        while b"\n" not in buf:
            left = end - time.monotonic()
            if left <= 0 or not select.select([fd], [], [], left)[0]:
                raise self._failed(f"printed {'nothing' if not buf else repr(buf.decode(errors='replace'))} "
                                   f"within {timeout_s:g} s instead of its {{\"daq\": URL}} line")
            chunk = os.read(fd, 4096)
            if not chunk:
                try:
                    rc = self.proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    rc = None
                said = f" after printing {buf.decode(errors='replace')!r}" if buf else ""
                raise self._failed(f"exited (status {rc}){said} before its {{\"daq\": URL}} line")
            buf += chunk
        return buf.partition(b"\n")[0].decode(errors="replace")

    def _failed(self, what: str) -> EmulatorStartError:
        msg = f"{self.command} {what}"
        if self._own_stderr:
            self._end()   # so that its stderr ends and can be read whole
            tail = (self.proc.stderr.read().strip().splitlines() or [""])[-1]
            if tail:
                msg += f"; its stderr: {tail}"
        return EmulatorStartError(msg)

    def _end(self, timeout_s: float = 5.0) -> int | None:
        return end_child(self.proc, timeout_s)

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """Stop the child (see the module docstring); returns its exit status."""
        rc = self._end(timeout_s)
        for pipe in (self.proc.stdout, self.proc.stderr if self._own_stderr else None):
            if pipe is not None and not pipe.closed:
                pipe.close()
        return rc

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
