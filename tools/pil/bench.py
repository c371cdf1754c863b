"""``maglev pil --bench``: the target's cost under the stand-in. The bundle runs a recorded emulator
stream (the whole period: link bytes in, ControlPeriod, command and LOG out) and reports microseconds
and MicroPython's gc.mem_alloc() over the measured periods; CPython counts the bytecodes of the same
periods for the Cortex-M4 estimate (docs/pil.md).
"""
from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path


from maglev.firmware.period import LOG_COLUMNS
from maglev.firmware.target import DONE
from maglev.hil import wire

from .bundle import CONFIG, build_bundle
from .runtime import RUNTIME_VERSION, ensure_runtime, node_version, standin_command

BENCH_WARM = 1000      # periods before the measured ones: every first-use allocation is behind them
# Cortex-M4 estimate: MicroPython cycles per bytecode for this code, a range (docs/pil.md says why).
M4_HZ = 168e6
M4_CYCLES_PER_BYTECODE = (40, 100)


def bench_code(law, case, seed, warm, n, path="/replay.bin") -> tuple[str, ...]:
    """The stand-in's top-level calls of maglev.firmware.target.Bench (why several: its docstring)."""
    return (f"import {CONFIG}\nfrom firmware_py import target\n"
            f"b = target.Bench({CONFIG}, {law!r}, {path!r}, {case}, {seed}, {warm})",
            "b.mark()", f"b.measure({n})", "b.mark()", "print(b.line())")


def parse_bench(stdout: str) -> dict:
    """The BENCH line of the stand-in's output as numbers."""
    line = next((x for x in stdout.splitlines() if x.startswith("BENCH ")), None)
    if line is None:
        raise RuntimeError(f"the stand-in printed no BENCH line: {stdout[-300:]!r}")
    _, law, n, live0, live1, alloc, us = line.split(" ")
    return {"law": law, "periods": int(n), "heap_live_before_b": int(live0), "heap_live_after_b": int(live1),
            "allocated_b": int(alloc), "us": int(us)}


def replay_stream(log, rig, n_extra=2) -> bytes:
    """The bytes a lockstep emulator sends a target (truth off) for the sensor readings of ``log``
    (an experiment log): the handshake's answers, then one Sample per period and n_extra more."""
    from maglev.drivers.board import PCI1711
    from maglev.hil import card

    r = PCI1711.ai.range_index(rig.daq.ai_range_v)
    cal = rig.calibration
    h_meas = log[:, LOG_COLUMNS.index("h_meas")]
    codes = [card.ai_code(cal.volts(h), r) for h in h_meas]
    if any(cal.metres(card.ai_volts(c, r)) != h for c, h in zip(codes, h_meas)):
        raise RuntimeError("the log's h_meas is not a 12-bit code's: cannot replay it")
    ch = rig.daq.ai_channel
    codes = list(codes) + [int(codes[-1])] * n_extra
    seq = 0
    out = bytearray()
    for k, code in [(0, codes[0])] + list(enumerate(codes)):
        out += wire.encode_sample(seq, k, [(ch, r, int(code))])
        seq += 1
        if seq == 2:
            out += wire.encode(wire.Status(seq, 0, wire.FLAG_RUNNING, 0.0, 0, 0, 0, 0))
            seq += 1
    return bytes(out)


def count_bytecodes(law, cfg, replay: Path, case, seed, warm, n) -> float:
    """CPython instructions per period of the target's loop over the replay (sys.settrace opcode
    events), periods warm .. warm + n - 1: the difference of two runs, so the handshake cancels."""
    from maglev.firmware import target

    def count(periods):
        total = [0]

        def tracer(frame, event, arg):
            frame.f_trace_opcodes = True
            if event == "opcode":
                total[0] += 1
            return tracer

        link = target.LinkRig(target.Replay(str(replay)), cfg.AI, cfg.AO, cfg.SAFE)
        sys.settrace(tracer)
        try:
            status, done, text, _ = target.run(link, cfg, law, periods, case, seed)
        finally:
            sys.settrace(None)
        if status != DONE:
            raise RuntimeError(f"{law} on the replay under CPython: {text}")
        return total[0]

    return (count(warm + n) - count(warm)) / n


def bench(laws, *, case, seed, dt, periods, rig, gains) -> dict:
    """The target's cost of each of ``laws`` under the stand-in, measured over ``periods`` periods
    after BENCH_WARM: microseconds and heap per period, CPython's bytecodes per period and the
    Cortex-M4 estimate from them (the document ``maglev pil --bench`` prints)."""
    from maglev.experiment.core import run_controller

    node, rt = ensure_runtime()
    warm, n = BENCH_WARM, periods
    res = {"interpreter": f"MicroPython {RUNTIME_VERSION} (WebAssembly, Node {node_version(node)})",
           "periods": n, "after_warmup_periods": warm, "dt_s": dt, "controllers": {}}
    with tempfile.TemporaryDirectory(prefix="maglev-pil-bench-") as tmp:
        bundle = Path(tmp) / "bundle"
        build_bundle("unix", bundle, rig, gains, dt)
        sys.path.insert(0, str(bundle))
        try:
            cfg = __import__(CONFIG)
        finally:
            sys.path.remove(str(bundle))
            sys.modules.pop(CONFIG, None)
        for law in laws:
            log = run_controller(law, case=case, duration=(warm + n + 1) * dt, dt=dt, seed=seed,
                                 rig=rig, gains=gains[law])
            replay = replay_stream(log, rig)
            (bundle / "replay.bin").write_bytes(replay)
            r = subprocess.run(standin_command(node, rt, bundle, code=bench_code(law, case, seed, warm, n)),
                               capture_output=True, text=True, timeout=600)
            if r.returncode != 0:
                raise RuntimeError(f"the stand-in's bench of {law} failed: {(r.stderr.strip() or r.stdout)[-500:]}")
            got = parse_bench(r.stdout)
            us_per = got["us"] / n
            bc = count_bytecodes(law, cfg, bundle / "replay.bin", case, seed, warm, min(n, 300))
            lo, hi = (bc * c / M4_HZ * 1e6 for c in M4_CYCLES_PER_BYTECODE)
            res["controllers"][law] = {
                "us_per_period": round(us_per, 2), "budget_fraction_1khz": round(us_per / 1000.0, 4),
                "heap_live_before_b": got["heap_live_before_b"], "heap_live_after_b": got["heap_live_after_b"],
                "heap_growth_per_period_b": (got["heap_live_after_b"] - got["heap_live_before_b"]) / n,
                "allocated_per_period_b": got["allocated_b"] / n,
                "cpython_bytecodes_per_period": round(bc, 1),
                "cortex_m4_168mhz_us_estimate": [round(lo), round(hi)],
            }
    res["cortex_m4_method"] = (f"CPython 3.{sys.version_info[1]} instructions per period x {M4_CYCLES_PER_BYTECODE[0]}-"
                               f"{M4_CYCLES_PER_BYTECODE[1]} cycles per MicroPython bytecode / 168 MHz: an estimate, "
                               "not a measurement (docs/pil.md)")
    return res
