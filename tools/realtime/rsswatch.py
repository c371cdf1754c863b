"""Resident memory of a command and its children over a long run: is it flat?

    python -m maglev.realtime.rsswatch --every 10 -- maglev run --daq sim://maglev --duration 600 --no-rt --out out/rss

runs the command, samples VmRSS of its whole process tree (the log writer included) from /proc every
--every seconds, prints one line per sample on stderr, and at the end the first, last and largest
totals and the growth after the first minute (start-up, imports and first allocations excluded) in
KiB per minute. A log kept in memory grows by about 80 B per row, 4.7 MiB per minute at 1 kHz; a
streamed one should stay within noise. Exit status: the command's.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time

WARMUP_S = 60.0


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(c) for c in f.read().split()]
    except OSError:
        return []


def tree(pid):
    """pid and every descendant still alive."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(_children(p))
    return out


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0     # gone, or a zombie


def slope_kib_per_min(samples):
    """Least-squares growth of (t, kib) samples, KiB per minute; None with fewer than two."""
    if len(samples) < 2:
        return None
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mk = sum(k for _, k in samples) / n
    var = sum((t - mt) ** 2 for t, _ in samples)
    if var == 0:
        return None
    return 60.0 * sum((t - mt) * (k - mk) for t, k in samples) / var


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m maglev.realtime.rsswatch", description=__doc__.split("\n\n")[0])
    p.add_argument("--every", type=float, default=10.0, help="seconds between samples (default 10)")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- then the command to run")
    a = p.parse_args(argv)
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not cmd or not a.every > 0:
        p.error("give --every > 0 and a command after --")
    proc = subprocess.Popen(cmd)
    t0 = time.monotonic()
    samples = []
    try:
        while proc.poll() is None:
            t = time.monotonic() - t0
            pids = tree(proc.pid)
            per = {q: rss_kib(q) for q in pids}
            total = sum(per.values())
            samples.append((t, total))
            print(f"t {t:8.1f} s  rss {total:8d} KiB  " + " ".join(f"{q}:{k}" for q, k in per.items()),
                  file=sys.stderr, flush=True)
            try:
                proc.wait(a.every)
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        proc.wait()
    if samples:
        late = [s for s in samples if s[0] >= WARMUP_S] or samples
        slope = slope_kib_per_min(late)
        print(f"rss first {samples[0][1]} KiB, last {samples[-1][1]} KiB, max {max(k for _, k in samples)} KiB; "
              f"after {WARMUP_S:g} s it grows "
              + ("(too few samples)" if slope is None else f"{slope:+.1f} KiB/min"), file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
