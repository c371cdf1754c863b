"""Fixtures of the drivers tests: the simulated PCI-1711 library and the backends of the shared suite.

The shared suite (test_backend_suite.py) runs once per backend, the way pyserial runs its suite on
loop://: ``sim`` (sim://maglev), ``comedi`` (the real comedi backend over tests/drivers/fake_comedi.c,
compiled here with the machine's C compiler) and ``real`` (the card named by MAGLEV_TEST_DAQ, e.g.
MAGLEV_TEST_DAQ=comedi:/dev/comedi0; skipped when unset). WARNING: the suite writes up to 5 V on
every AO channel of a real card: disconnect the coil amplifier first.
"""
from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from maglev import drivers

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="session")
def fake_comedi_path(tmp_path_factory) -> Path:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        pytest.fail("no C compiler found (set CC): the comedi tests build tests/drivers/fake_comedi.c")
    out = tmp_path_factory.mktemp("fake_comedi") / "libfakecomedi.so"
    proc = subprocess.run([cc, "-shared", "-fPIC", "-O1", "-Wall", "-Werror", "-o", str(out),
                           str(HERE / "fake_comedi.c")], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(f"building fake_comedi.c failed:\n{proc.stderr}")
    return out


class FakeComedi:
    """Test-side handle on the simulated card: control functions and the call log."""

    def __init__(self, path: Path):
        self.path = path
        lib = self.lib = ctypes.CDLL(str(path))  # the same handle the backend gets (dlopen by path)
        lib.fake_comedi_log_json.restype = ctypes.c_char_p
        lib.fake_comedi_ao_code.restype = ctypes.c_uint
        lib.fake_comedi_ao_code.argtypes = [ctypes.c_uint]
        lib.fake_comedi_do_bits.restype = ctypes.c_uint
        lib.fake_comedi_set_ai_code.argtypes = [ctypes.c_uint, ctypes.c_uint]
        lib.fake_comedi_set_di.argtypes = [ctypes.c_uint, ctypes.c_int]
        lib.fake_comedi_fail_open.argtypes = [ctypes.c_int]
        lib.fake_comedi_fail_after.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_int]

    def reset(self):
        self.lib.fake_comedi_reset()

    def log(self, fn: str | None = None) -> list[dict]:
        calls = json.loads(self.lib.fake_comedi_log_json())
        return [c for c in calls if fn is None or c["fn"] == fn]

    def set_ai_code(self, ch: int, code: int):
        assert self.lib.fake_comedi_set_ai_code(ch, code) == 0

    def set_di(self, bits: int, loopback: bool):
        self.lib.fake_comedi_set_di(bits, int(loopback))

    def ao_code(self, ch: int) -> int:
        return self.lib.fake_comedi_ao_code(ch)

    def do_bits(self) -> int:
        return self.lib.fake_comedi_do_bits()

    def open_count(self) -> int:
        return self.lib.fake_comedi_open_count()

    def fail_open(self, err: int):
        self.lib.fake_comedi_fail_open(err)

    def set_subdevice_type(self, subd: int, comedi_type: int):
        self.lib.fake_comedi_set_subdevice_type(subd, comedi_type)

    def fail_after(self, n: int, err: int, reads: bool = True, writes: bool = False):
        self.lib.fake_comedi_fail_after(n, err, int(reads) | 2 * int(writes))


@pytest.fixture
def fake_comedi(fake_comedi_path, monkeypatch) -> FakeComedi:
    fake = FakeComedi(fake_comedi_path)
    fake.reset()
    monkeypatch.setenv("MAGLEV_LIBCOMEDI", str(fake_comedi_path))
    return fake


# ------------------------------------------------------------------------- shared-suite backends

class Backend:
    """One backend of the shared suite. Device-side hooks (forcing AI codes, reading back what
    reached the device) exist for sim and the fake card; `device_side` is False on a real card."""

    device_side = True
    dio_loopback = True

    def __init__(self, name: str, url: str):
        self.name = name
        self.url = url

    def open(self, query: str = "", **kwargs) -> drivers.DAQ:
        sep = "&" if "?" in self.url else "?"
        return drivers.open_daq(self.url + (sep + query if query else ""), **kwargs)

    def need_device_side(self):
        if not self.device_side:
            pytest.skip(f"{self.name}: needs device-side control and read-back (sim, fake comedi)")


class SimBackend(Backend):
    """sim://maglev with recorders on the emulated rig: what reached the 'device' is what the
    MaglevRig was asked for."""

    def open(self, query: str = "", **kwargs):
        daq = super().open(query, **kwargs)
        emu = daq.emulator
        read, write = emu.read_ai_code, emu.write_ao_code
        self.forced: dict[int, int] = {}
        self.ai_calls: list[tuple] = []
        self.ao_calls: list[tuple] = []

        def read_ai_code(ch, r):
            self.ai_calls.append((ch, r))
            return self.forced[ch] if ch in self.forced else read(ch, r)

        def write_ao_code(ch, code, r):
            self.ao_calls.append((ch, r, code))
            write(ch, code, r)

        emu.read_ai_code = read_ai_code
        emu.write_ao_code = write_ao_code
        self.daq = daq
        return daq

    def set_ai_code(self, ch, code):
        self.forced[ch] = code

    def ai_reads(self):
        return list(self.ai_calls)

    def ao_writes(self):
        return list(self.ao_calls)

    def ao_code(self, ch):
        codes = [c for (k, _, c) in self.ao_calls if k == ch]
        return codes[-1] if codes else 0


class ComediBackend(Backend):
    def __init__(self, fake: FakeComedi):
        super().__init__("comedi", "comedi:/dev/comedi0")
        self.fake = fake

    def set_ai_code(self, ch, code):
        self.fake.set_ai_code(ch, code)

    def ai_reads(self):
        return [(c["channel"], c["range"]) for c in self.fake.log("comedi_data_read")]

    def ao_writes(self):
        return [(c["channel"], c["range"], c["value"]) for c in self.fake.log("comedi_data_write")
                if c["result"] >= 0]

    def ao_code(self, ch):
        return self.fake.ao_code(ch)


class RealBackend(Backend):
    device_side = False
    dio_loopback = os.environ.get("MAGLEV_TEST_DIO_LOOPBACK") == "1"  # DO wired to DI on the card


REAL_DAQ = os.environ.get("MAGLEV_TEST_DAQ")


@pytest.fixture(params=["sim", "comedi"] + (["real"] if REAL_DAQ else []))
def backend(request) -> Backend:
    """The backends of the shared suite; "real" only when MAGLEV_TEST_DAQ names a card (otherwise the
    suite's one test_real_card skip says so)."""
    if request.param == "sim":
        return SimBackend("sim", "sim://maglev?seed=0")
    if request.param == "comedi":
        return ComediBackend(request.getfixturevalue("fake_comedi"))
    return RealBackend("real", REAL_DAQ)
