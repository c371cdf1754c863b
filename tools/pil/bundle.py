"""``maglev firmware bundle``: the files a MicroPython board needs to run the controller in the loop.

    maglev firmware bundle --target rp2 --out bundle/      # then: mpremote cp -r bundle/. : + reset

A bundle holds ``lib/firmware_py/*.mpy`` (the step path, the framing and the target application,
compiled by mpy-cross), ``maglev_config.py`` (the rig's constants and every controller's gains and
velocity estimator, frozen as IEEE-754 bit patterns, with a CRC-32 that the PC checks before a run),
``main.py`` (the loop, started at boot), ``bundle.json`` (what was built, with which mpy-cross) and a
README on flashing it with mpremote.

Targets and mpy-cross's ``-march``: rp2 (RP2040, Cortex-M0+) armv6m, stm32 (Cortex-M4F) armv7emsp,
esp32 xtensawin; unix: no -march, plain bytecode, which any port loads and the WebAssembly stand-in
runs (``maglev pil`` uses it). The firmware holds no native code today, so mpy-cross writes the same
plain bytecode for every -march (header arch "none", which every port loads); the flag is passed so
that a module given ``@micropython.native`` or ``viper`` later compiles for the right CPU. The board
bundles differ from the unix one in main.py: the link is the board's USB serial port.
"""
from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
import zlib
from pathlib import Path

from maglev import firmware
from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator, spec_of
from maglev.firmware.params import TABLE2, axis_spec
from maglev.firmware.period import stuck_periods
from maglev.errors import UsageError

MARCH = {"unix": None, "rp2": "armv6m", "stm32": "armv7emsp", "esp32": "xtensawin"}
# What a target needs: the step path (tests/micropython), the framing and the application.
MODULES = ("libm", "fmath", "control", "differentiator", "reference", "period", "framing", "target")
CONFIG = "maglev_config"
# The .mpy ABI that MicroPython 1.23 and later load, the WebAssembly runtime of the stand-in (1.27.0)
# included (sys.implementation._mpy & 0x3ff == 6 | 3 << 8): version 6; sub-version 3 where the file
# holds native code (a bytecode-only file carries sub-version 0 and arch none, and is not checked).
MPY_ABI = (6, 3)
INSTALL_HINT = "pip install 'maglev-ftdo[board]' (or: pip install mpy-cross mpremote)"

MAIN_USB = '''"""PIL target: the maglev controller in the loop, over USB-CDC (built by maglev firmware bundle)."""
import sys

import micropython

import maglev_config
from firmware_py import target


class UsbLink:
    # The link is the USB serial port itself, binary: Ctrl-C (0x03) in a frame must not interrupt.
    def __init__(self):
        self.readinto = sys.stdin.buffer.readinto
        self.write = sys.stdout.buffer.write


micropython.kbd_intr(-1)
try:
    target.serve(UsbLink(), maglev_config)
finally:
    micropython.kbd_intr(3)
'''

MAIN_STANDIN = '''"""PIL target on the WebAssembly stand-in: the link is the device its Node bridge provides."""
import maglev_config
from firmware_py import target

link = open("/dev/link", "r+b")
try:
    target.serve(link, maglev_config)
except target.LinkClosed:
    pass
'''

README = """# maglev PIL bundle for {target}

Built by `maglev firmware bundle --target {target}` with mpy-cross {mpy_cross} (`-march={march}`,
.mpy ABI {abi}), dt = {dt:g} s, config check {check:08x}.

The controller needs double-precision floats: a MicroPython build with `MICROPY_FLOAT_IMPL_DOUBLE`
(the unix and WebAssembly ports have it; most board builds use single precision and must be rebuilt
with it). `main.py` refuses to start otherwise.

Flash it (MicroPython already on the board, at /dev/ttyACM0 here):

    mpremote connect /dev/ttyACM0 fs cp -r lib maglev_config.py main.py :
    mpremote connect /dev/ttyACM0 reset

At boot `main.py` takes over the USB serial port as the link (the REPL is gone until the board is
reset with the port closed; `mpremote connect /dev/ttyACM0 fs rm :main.py` from the REPL gives it
back). Then, on the PC:

    maglev pil --port /dev/ttyACM0 --no-upload --case 1 --controller proposed --duration 5 --out out/pil

(`maglev pil --port /dev/ttyACM0 ...` without `--no-upload` builds, uploads and resets itself.)
"""


def _f(x: float) -> str:
    return "F(%r)" % struct.pack(">d", float(x)).hex()


def literal(x) -> str:
    """Python source for a config value, every float as its bit pattern (no decimal parsing on the
    target: MicroPython's float parser need not round as CPython's does)."""
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return repr(x)
    if isinstance(x, float):
        return _f(x)
    if isinstance(x, (tuple, list)):
        return "(" + "".join(literal(v) + ", " for v in x) + ")"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{literal(k)}: {literal(v)}" for k, v in x.items()) + "}"
    raise TypeError(f"cannot freeze {type(x).__name__}")


def config_source(rig, gains, dt: float, estimators=None) -> tuple[str, int]:
    """The frozen config module of maglev.firmware.target and its check (CRC-32 of the text above CHECK).
    The numbers are those maglev experiment builds from the same rig and gains (same factories)."""
    from maglev.drivers.board import PCI1711
    from maglev.firmware.params import MaglevModel
    from maglev.experiment.estimators import DEFAULT_ESTIMATORS

    gains = dict(TABLE2) if gains is None else gains
    ai, ao = PCI1711.ai, PCI1711.ao
    m = rig.daq
    ai_r = ai.range_index(m.ai_range_v)
    ao_r = ao.range_index(m.ao_range_v)
    ai_rng, ao_rng = ai.ranges[ai_r], ao.ranges[ao_r]
    ao_cfg = [ao.default_range] * ao.n_channels
    ao_cfg[m.ao_channel] = ao_r
    order = [m.ao_channel] + [c for c in range(ao.n_channels) if c != m.ao_channel]
    model = MaglevModel(u_max=rig.safety.u_max_v)
    laws = {}
    for law in control.LAWS:
        spec = spec_of(make_estimator((estimators or {}).get(law) or DEFAULT_ESTIMATORS[law], dt))
        laws[law] = (axis_spec(law, gains[law], dt), (model.gamma_hat, model.g, model.u_max), spec)
    values = {
        "DT": float(dt),
        "AI": (m.ai_channel, ai_r, ai_rng.lo, ai_rng.hi - ai_rng.lo, ai.maxdata),
        "AO": (m.ao_channel, ao_r, ao_rng.lo, ao_rng.hi, ao_rng.hi - ao_rng.lo, ao.maxdata),
        "SAFE": tuple((c, ao_cfg[c], ao.from_phys(0.0, ao_cfg[c])) for c in order),
        "CAL": (rig.calibration.offset_v, rig.calibration.gain_v_per_m),
        "WINDOW": (rig.safety.h_min_m, rig.safety.h_max_m),
        "STUCK": stuck_periods(dt),
        "LAWS": laws,
    }
    lines = ['"""The rig\'s constants and the controllers\' gains, frozen by maglev firmware bundle."""',
             "from firmware_py.target import bits as F", "",
             "if F('3ff0000000000001') == 1.0:",
             "    raise ImportError('this MicroPython has single-precision floats; the controller needs a "
             "double-precision build (MICROPY_FLOAT_IMPL_DOUBLE)')", ""]
    lines += [f"{k} = {literal(v)}" for k, v in values.items()]
    text = "\n".join(lines) + "\n"
    check = zlib.crc32(text.encode())
    return text + f"CHECK = {check:#010x}\n", check


def mpy_cross_version() -> str:
    try:
        r = subprocess.run([sys.executable, "-m", "mpy_cross", "--version"], capture_output=True, text=True,
                           timeout=60)
    except OSError as exc:
        raise UsageError(f"cannot run mpy-cross: {exc}; {INSTALL_HINT}") from None
    if r.returncode != 0:
        raise UsageError(f"mpy-cross is not installed ({(r.stderr.strip().splitlines() or ['?'])[-1]}); {INSTALL_HINT}")
    return r.stdout.strip()


def compile_mpy(src: Path, dst: Path, march: str | None) -> None:
    # -s: the source name a board's traceback shows, the same wherever the package is installed (without
    # it mpy-cross records this machine's path, and bundles differ from install to install)
    cmd = [sys.executable, "-m", "mpy_cross", "-o", str(dst), "-s", f"firmware_py/{src.name}"]
    if march is not None:
        cmd.append(f"-march={march}")
    r = subprocess.run(cmd + [str(src)], capture_output=True, text=True, timeout=120)
    if r.returncode != 0 or not dst.is_file():
        raise RuntimeError(f"mpy-cross {src.name}: {r.stderr.strip() or 'no output'}")


def mpy_header(data: bytes) -> tuple[int, int, str | None]:
    """(version, sub-version, arch name or None) of an .mpy file's header."""
    if len(data) < 4 or data[0] != ord("M"):
        raise ValueError("not an .mpy file")
    arch = data[2] >> 2
    names = {v: k for k, v in _ARCH_CODES.items()}
    return data[1], data[2] & 3, names.get(arch, f"arch {arch}") if arch else None


# py/persistentcode.h MP_NATIVE_ARCH_*
_ARCH_CODES = {"armv6m": 4, "armv7emsp": 7, "xtensawin": 10}


def build_bundle(target: str, out: Path, rig, gains, dt: float, estimators=None) -> dict:
    """Write the bundle for ``target`` into ``out``; returns what bundle.json says."""
    if target not in MARCH:
        raise UsageError(f"--target {target}: must be one of {', '.join(MARCH)}")
    version = mpy_cross_version()
    march = MARCH[target]
    out = Path(out)
    lib = out / "lib" / "firmware_py"
    if lib.exists():
        shutil.rmtree(lib)
    lib.mkdir(parents=True)
    root = Path(firmware.__file__).resolve().parent   # the installed package's sources
    files = []
    (lib / "__init__.py").write_text("")
    files.append("lib/firmware_py/__init__.py")
    for m in MODULES:
        dst = lib / f"{m}.mpy"
        compile_mpy(root / f"{m}.py", dst, march)
        ver, sub, arch = mpy_header(dst.read_bytes())
        if ver != MPY_ABI[0] or (arch is not None and sub != MPY_ABI[1]):
            raise RuntimeError(f"mpy-cross ({version}) wrote .mpy v{ver}.{sub}; MicroPython >= 1.23 and "
                               f"the stand-in load v{MPY_ABI[0]}.{MPY_ABI[1]}: install a matching mpy-cross")
        files.append(f"lib/firmware_py/{m}.mpy")
    text, check = config_source(rig, gains, dt, estimators)
    (out / f"{CONFIG}.py").write_text(text)
    (out / "main.py").write_text(MAIN_STANDIN if target == "unix" else MAIN_USB)
    files += [f"{CONFIG}.py", "main.py"]
    info = {"target": target, "march": march, "mpy_cross": version, "mpy_abi": "%d.%d" % MPY_ABI,
            "dt_s": dt, "check": f"{check:08x}", "files": files}
    (out / "README.md").write_text(README.format(target=target, mpy_cross=version, march=march or "none",
                                                 abi=info["mpy_abi"], dt=dt, check=check))
    (out / "bundle.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def check_of(bundle: Path) -> int:
    """The config check of a built bundle (what RUN must carry)."""
    return int(json.loads((Path(bundle) / "bundle.json").read_text())["check"], 16)

