"""The controller step path under MicroPython: the golden trace, from source and from mpy-cross output,
gives the same bits as CPython running the same portable elementary functions (firmware_py/libm.py:
MicroPython's own libm differs from glibc by an ulp now and then, measured below)."""
import ast
import base64
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import golden

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).parent
# The modules a target needs for the control period (the step path).
STEP_MODULES = ("libm", "fmath", "control", "differentiator", "reference", "period")
# Compiled by mpy-cross too: what a target needs besides the step path.
TARGET_MODULES = STEP_MODULES + ("executive",)
ALLOWED_IMPORTS = {"math", "array"}
# libm reads sys.implementation and, on CPython only, os.environ to choose its set once at import.
ALLOWED_EXTRA = {"libm": {"sys", "os"}}


def run_mp(node, files, code):
    job = {"files": [[p, base64.b64encode(data).decode()] for p, data in files], "code": code}
    r = subprocess.run([node, str(HERE / "run_mp.mjs")], input=json.dumps(job), capture_output=True,
                       text=True, cwd=HERE, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def source_files():
    files = [("/lib/firmware_py/__init__.py", b"")]
    files += [(f"/lib/firmware_py/{m}.py", (ROOT / "firmware_py" / f"{m}.py").read_bytes()) for m in STEP_MODULES]
    return files


def mpy_files(tmp_path):
    files = [("/lib/firmware_py/__init__.py", b"")]
    for m in TARGET_MODULES:
        out = tmp_path / f"{m}.mpy"
        r = subprocess.run([sys.executable, "-m", "mpy_cross", "-o", str(out), str(ROOT / "firmware_py" / f"{m}.py")],
                           capture_output=True, text=True)
        assert r.returncode == 0 and out.stat().st_size > 0, f"mpy-cross {m}.py: {r.stderr}"
        files.append((f"/lib/firmware_py/{m}.mpy", out.read_bytes()))
    return files


def traces_under_micropython(node, files):
    h, _ = golden.load()
    code = golden.DRIVER + "".join(
        "\nprint(%r + ' ' + binascii.hexlify(%s).decode())" % (name, golden.call_source(name, h)) for name in golden.TRACES)
    got = {}
    for line in run_mp(node, files, code).splitlines():
        name, hexdata = line.split(" ")
        got[name] = np.frombuffer(bytes.fromhex(hexdata), dtype="<f8").reshape(len(h), len(golden.OUTPUTS))
    return got


def assert_same(got):
    _, traces = golden.load("portable")
    assert set(got) == set(traces)
    for name, ref in traces.items():
        # Bit patterns, not values: the baselines' Delta_hat is NaN, which no float comparison equals.
        diff = np.any(got[name].view("<u8") != ref.view("<u8"), axis=1)
        assert not diff.any(), f"{name}: MicroPython differs from CPython first at step {int(np.argmax(diff))}"


def test_golden_trace_under_micropython_from_source(node):
    assert_same(traces_under_micropython(node, source_files()))


def test_golden_trace_under_micropython_from_mpy_cross(node, tmp_path):
    """What a real target runs: the modules compiled to .mpy bytecode by mpy-cross."""
    assert_same(traces_under_micropython(node, mpy_files(tmp_path)))


def test_micropython_refuses_nan_like_cpython(node):
    out = run_mp(node, source_files(), """
from firmware_py import control
from firmware_py.control import StepInputError
ctrl = control.MaglevController("nftsmc1", control.build_axis(("linear", ((5.0, 5.0, 0.8), 50.0, 5.1))), 0.001, 1.36884e-3, 9.81, 4.5)
try:
    ctrl.step(float("nan"), 0.0, 0.015, 0.0, 0.0)
    print("accepted")
except StepInputError as e:
    print("refused", "not finite" in str(e))
""")
    assert out.strip() == "refused True"


@pytest.mark.parametrize("module", STEP_MODULES)
def test_step_path_imports_only_math_and_itself(module):
    """No numpy, dataclasses or typing where the step runs (docs/architecture.md, Packages)."""
    tree = ast.parse((ROOT / "firmware_py" / f"{module}.py").read_text())
    for node_ in ast.walk(tree):
        if isinstance(node_, ast.Import):
            names = [a.name for a in node_.names]
        elif isinstance(node_, ast.ImportFrom):
            # the firmware imports itself relatively, so that the bundle's lib/firmware_py/ needs no rename
            if node_.level:
                names = ["." + node_.module] if node_.module else ["." + a.name for a in node_.names]
            else:
                names = [node_.module]
        else:
            continue
        for n in names:
            ok = n in ALLOWED_IMPORTS | ALLOWED_EXTRA.get(module, set()) or n.startswith(".")
            assert ok, f"{module}.py imports {n}"
            if n.startswith("."):
                assert n[1:] in STEP_MODULES, f"{module}.py imports the host-side {n}"


def test_micropython_libm_differs_from_glibc_so_portable_is_needed(node):
    """Why maglev.firmware.libm exists: MicroPython's native sin differs from CPython's on some arguments,
    while the portable functions agree bit for bit on all of them."""
    import math
    xs = np.linspace(0.001, 40.0, 2000)
    data = xs.astype("<f8").tobytes().hex()
    code = """
import math, struct, binascii
from firmware_py import libm
xs = binascii.unhexlify(%r)
out = bytearray(len(xs) * 2)
for i in range(len(xs) // 8):
    x = struct.unpack_from("<d", xs, 8 * i)[0]
    struct.pack_into("<dd", out, 16 * i, math.sin(x), libm.sin(x))
print(binascii.hexlify(out).decode())
""" % data
    got = np.frombuffer(bytes.fromhex(run_mp(node, source_files(), code).strip()), dtype="<f8").reshape(-1, 2)
    from maglev.firmware import libm
    native_cpython = np.array([math.sin(x) for x in xs])
    portable_cpython = np.array([libm.p_sin(x) for x in xs])
    assert np.sum(got[:, 0] != native_cpython) > 0          # the platforms' libms disagree somewhere
    assert np.array_equal(got[:, 1], portable_cpython)       # the portable set never does


EXECUTIVE_RUN = """
from firmware_py import executive


class Clock:
    # Time advances by sleeping, by the body's simulated compute time and by 1 us per clock read
    # (so a spin wait ends): every run is exact and the same on any interpreter.
    def __init__(self):
        self.t = 0.0

    def now(self):
        self.t += 1e-6
        return self.t

    def sleep(self, d):
        if d > 0.0:
            self.t += d


class Body:
    def __init__(self):
        self.k = 0
        self.starts = []

    def step(self, t):
        self.starts.append(clock.t)
        self.k += 1
        # 200 us of work, and every 7th slot overruns by 1.5 periods
        clock.t += 0.0002 if self.k % 7 else 0.0025
        return 0.0


for overrun in ("skip", "catchup"):
    clock = Clock()
    body = Body()
    exe = executive.Executive(body, 0.001, clock=clock.now, sleep=clock.sleep, wait="spin", overrun=overrun,
                              margin=0.0001, disable_gc=False)
    st = exe.run(60, t0=0.0)
    print(overrun, body.k, st.misses, " ".join("%.9f" % s for s in body.starts))
"""


def test_executive_schedules_identically_under_micropython(node):
    """The fixed-rate executive, on an injected clock, makes the same slot decisions (which slots run,
    when they start, which ones miss) under MicroPython as under CPython."""
    files = source_files() + [("/lib/firmware_py/executive.py", (ROOT / "firmware_py" / "executive.py").read_bytes())]
    mp = run_mp(node, files, EXECUTIVE_RUN).strip().splitlines()
    r = subprocess.run([sys.executable, "-c", EXECUTIVE_RUN], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 0, r.stderr
    cp = r.stdout.strip().splitlines()
    assert mp == cp
    skip, catch = (line.split() for line in cp)
    assert int(skip[1]) < 60 and int(catch[1]) == 60     # skip dropped slots; catchup ran them all
    assert 0 < int(skip[2]) < 60 and 0 < int(catch[2]) < 60


def test_estimator_specs_under_micropython_like_cpython(node):
    """maglev.firmware.differentiator's grammar on a target: the same objects, canonical specs, refusals
    and (portable libm) the same velocity bits as CPython with MAGLEV_LIBM=portable."""
    code = """
import struct, binascii
from firmware_py.differentiator import make_estimator, spec_of
out = []
for spec in ("svf:40", "SVF:120.0", "fo:5ms", "fo:0.003", "levant:100"):
    d = make_estimator(spec, 0.001)
    bits = bytearray(8 * 200)
    for k in range(200):
        struct.pack_into("<d", bits, 8 * k, d.step(0.02 + 1e-4 * k * k * 0.001))
    out.append(spec_of(d) + " " + binascii.hexlify(bits).decode())
for bad in ("svf:x", "svf:-1", "kalman:3", "svf"):
    try:
        make_estimator(bad, 0.001)
        out.append("accepted " + bad)
    except ValueError as e:
        out.append("refused " + str("valid forms" in str(e) and repr(bad) in str(e)))
print(chr(10).join(out))
"""
    mp = run_mp(node, source_files(), code).strip().splitlines()
    env = dict(os.environ, MAGLEV_LIBM="portable")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert r.returncode == 0, r.stderr
    assert mp == r.stdout.strip().splitlines()
    assert [line.split(" ")[0] for line in mp[:5]] == ["svf:40", "svf:120", "fo:5ms", "fo:3ms", "levant:100"]
    assert mp[5:] == ["refused True"] * 4
