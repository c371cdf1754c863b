"""The golden trace: recorded position samples driven through the firmware step path (differentiator,
reference, controller) for each controller, outputs compared bit for bit.

DRIVER is plain MicroPython-compatible source, executed by CPython (tests/firmware) and by MicroPython
(tests/micropython), so both run literally the same loop. Only the package's name differs: a board's
bundle holds it as ``firmware_py``, the PC's install as ``maglev.firmware``. Every float crosses as its
IEEE-754 bytes (hex), never as decimal text, so nothing is lost in parsing.
"""
import binascii
import struct
from pathlib import Path

import numpy as np

from maglev.firmware.params import TABLE2, MaglevModel, axis_spec

GOLDEN = Path(__file__).parent / "golden" / "maglev_trace.npz"
DT = 1e-3
CASE = 1
CUTOFF_HZ = 40.0
N_STEPS = 4000
# name -> (law, observer form)
TRACES = {
    "proposed": ("proposed", "proof"),
    "proposed_literal": ("proposed", "literal"),
    "nftsmc1": ("nftsmc1", None),
    "nftsmc2": ("nftsmc2", None),
}
OUTPUTS = ("u", "u_d", "delta_hat", "delta_star", "s")

DRIVER = '''
import struct
import binascii
from firmware_py import control
from firmware_py.differentiator import FilteredDifference
from firmware_py.reference import Reference


def F(hexbits):
    return struct.unpack("<d", binascii.unhexlify(hexbits))[0]


def run(law, spec, model, dt, case, cutoff, hbytes, n):
    ctrl = control.MaglevController(law, control.build_axis(spec), dt, model[0], model[1], model[2])
    diff = FilteredDifference(dt, cutoff)
    ref = Reference(case)
    out = bytearray(40 * n)
    for k in range(n):
        h = struct.unpack_from("<d", hbytes, 8 * k)[0]
        hd = diff.step(h)
        hr = ref.eval(k * dt)
        u = ctrl.step(h, hd, hr, ref.rd, ref.rdd)
        struct.pack_into("<ddddd", out, 40 * k, u, ctrl.u_d, ctrl.delta_hat, ctrl.delta_star, ctrl.s)
    return out
'''


def hexf(x):
    return binascii.hexlify(struct.pack("<d", float(x))).decode()


def literal(obj):
    """Python source for a spec made of tuples, strings, ints, None and floats (floats as F('hex'))."""
    if obj is None or isinstance(obj, (str, bool, int)) and not isinstance(obj, float):
        return repr(obj)
    if isinstance(obj, float):
        return "F(%r)" % hexf(obj)
    if isinstance(obj, tuple):
        return "(" + "".join(literal(x) + ", " for x in obj) + ")"
    raise TypeError(type(obj))


def spec_of(name):
    law, form = TRACES[name]
    gains = TABLE2[law] if form is None else TABLE2[law].replace(observer_form=form)
    m = MaglevModel()
    return law, axis_spec(law, gains, DT), (m.gamma_hat, m.g, m.u_max)


def call_source(name, h):
    """Source of the expression that runs one trace on the given inputs (after DRIVER)."""
    law, spec, model = spec_of(name)
    hbytes = np.asarray(h, dtype="<f8").tobytes()
    return "run(%r, %s, %s, F(%r), %d, F(%r), binascii.unhexlify(%r), %d)" % (
        law, literal(spec), literal(model), hexf(DT), CASE, hexf(CUTOFF_HZ),
        binascii.hexlify(hbytes).decode(), len(h))


def run_cpython(name, h):
    ns = {}
    exec(DRIVER.replace("from firmware_py", "from maglev.firmware"), ns)
    out = eval(call_source(name, h), ns)
    return np.frombuffer(bytes(out), dtype="<f8").reshape(len(h), len(OUTPUTS))


def load(libm="native"):
    """The golden inputs and, for the given elementary-function set, the expected traces."""
    data = np.load(GOLDEN)
    suffix = "" if libm == "native" else "@" + libm
    return data["h"], {name: data[name + suffix] for name in TRACES}


def run_in_subprocess(libm):
    """All traces computed by a fresh CPython whose firmware_py uses the given libm (chosen at import)."""
    import os
    import subprocess
    import sys
    env = dict(os.environ, MAGLEV_LIBM=libm)
    r = subprocess.run([sys.executable, __file__], env=env, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    h, _ = load()
    out = {}
    for line in r.stdout.splitlines():
        name, hexdata = line.split(" ")
        if name == "libm":
            if bytes.fromhex(hexdata).decode() != libm:
                raise RuntimeError(f"the subprocess ran with libm {bytes.fromhex(hexdata).decode()!r}, not {libm!r}")
            continue
        out[name] = np.frombuffer(bytes.fromhex(hexdata), dtype="<f8").reshape(len(h), len(OUTPUTS))
    return out


if __name__ == "__main__":
    from maglev.firmware import libm as _libm
    h, _ = load()
    for name in TRACES:
        print(name, run_cpython(name, h).tobytes().hex())
    print("libm", _libm.NAME.encode().hex())
