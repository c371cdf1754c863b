"""maglev pil on the stand-in: bit for bit MAGLEV_LIBM=portable maglev experiment (the CSV, and
metrics.json's controllers); a board at --port (here the stand-in on a pty, as a board's USB port
would be); a bundle that is not the run's is refused."""
import json
import os
import select
import subprocess
import sys
import threading
import tty
from pathlib import Path

import pytest

from maglev.firmware import control

ROOT = Path(__file__).resolve().parents[2]
DURATION = "1.5"
# What a run's own circumstances put into a controller's metrics (none of the controllers object today).
EXCLUDED = {"timing", "provenance"}


def maglev(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "maglev", *args], cwd=ROOT, capture_output=True, text=True,
                          env=dict(os.environ, **(env or {})), timeout=timeout)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp")
    r = maglev("experiment", "--case", "1", "--duration", DURATION, "--no-figures", "--out", str(out),
               env={"MAGLEV_LIBM": "portable"})
    assert r.returncode == 0, r.stderr
    return out


def controllers(path):
    doc = json.loads((path / "metrics.json").read_text())
    return {law: {k: v for k, v in m.items() if k not in EXCLUDED} for law, m in doc["controllers"].items()}, doc


@pytest.mark.parametrize("law", control.LAWS)
def test_pil_on_the_stand_in_is_bit_identical_to_the_experiment(law, runtime, experiment, tmp_path):
    r = maglev("pil", "--case", "1", "--controller", law, "--duration", DURATION, "--no-figures", "--out",
               str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / f"{law}.csv").read_bytes() == (experiment / f"{law}.csv").read_bytes()
    got, doc = controllers(tmp_path)
    want, _ = controllers(experiment)
    assert got == {law: want[law]}
    assert doc["pil"]["report"]["status"] == 0 and doc["pil"]["report"]["periods"] == 1500
    assert doc["pil"]["relay"]["log"] >= 1500 and doc["pil"]["relay"]["bad_from_target"] == 0


class Cable:
    """Two ptys joined master to master by a thread: a serial cable with a device node at each end
    (a pty has a path on one side only)."""

    def __init__(self):
        self.ends = [os.openpty() for _ in range(2)]
        for _, slave in self.ends:
            tty.setraw(slave)
        self.paths = [os.ttyname(slave) for _, slave in self.ends]
        self.stop_r, self.stop_w = os.pipe()
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self):
        (a, _), (b, _) = self.ends
        other = {a: b, b: a}
        while True:
            r, _, _ = select.select([a, b, self.stop_r], [], [])
            if self.stop_r in r:
                return
            for fd in r:
                try:
                    data = os.read(fd, 65536)
                except OSError:   # no one on that end (yet, or any more)
                    continue
                os.write(other[fd], data)

    def close(self):
        os.write(self.stop_w, b"x")
        self.thread.join(5)
        for fds in self.ends:
            for fd in fds:
                os.close(fd)
        os.close(self.stop_r)
        os.close(self.stop_w)


@pytest.fixture
def board(runtime, tmp_path):
    """A 'board' at a serial port: the stand-in running a bundle built by hand (as after mpremote) on
    one end of a cable; the port to give maglev pil is the other end."""
    from maglev.pil.runtime import standin_command
    from maglev.pil.bundle import build_bundle
    from maglev.config.rigfile import load_rig

    started = []

    def start(dt=1e-3):
        bundle = tmp_path / f"bundle-{len(started)}"
        build_bundle("unix", bundle, load_rig(None), None, dt)
        cable = Cable()
        node, rt = runtime
        p = subprocess.Popen(standin_command(node, rt, bundle, cable.paths[0]), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        started.append((p, cable))
        return cable.paths[1]

    yield start
    for p, cable in started:
        p.terminate()
        p.wait(10)
        cable.close()


def test_pil_on_a_board_at_a_port(board, experiment, tmp_path):
    port = board()
    r = maglev("pil", "--port", port, "--no-upload", "--controller", "nftsmc1", "--duration", DURATION,
               "--no-figures", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "nftsmc1.csv").read_bytes() == (experiment / "nftsmc1.csv").read_bytes()
    assert controllers(tmp_path)[1]["pil"]["target"].startswith(f"board at {port}")


def test_a_board_with_another_bundle_refuses_the_run(board, tmp_path):
    port = board(dt=2e-3)     # its config (dt) is not this run's
    r = maglev("pil", "--port", port, "--no-upload", "--duration", "0.1", "--no-figures", "--out", str(tmp_path))
    assert r.returncode == 1
    assert "upload it again" in r.stderr and len(r.stderr.splitlines()) == 1, r.stderr
