"""comedi:/dev/comedi0: a real PCI-1711 through libcomedi, by ctypes (no compiled extension).

URL grammar:

    comedi:DEVICE[?name=value[&name=value...]]      e.g. comedi:/dev/comedi0?ai_range=5&aref=ground

    DEVICE         the comedi device file (comedi:///dev/comedi0 is accepted too; empty = /dev/comedi0)
    + the common options of maglev.drivers.base: ai_channel, ai_range, ao_channel, ao_range, aref, rig

The library is libcomedi.so.0 (Debian/Ubuntu package libcomedi0); the environment variable
MAGLEV_LIBCOMEDI names another file (the test suite points it at a simulated card).

The card must present the PCI-1711 layout of comedi's adv_pci1710 driver: subdevice 0 AI, 1 AO,
2 DI, 3 DO. Channel counts, maxdata, ranges and analog references are read from the device
(comedi_get_n_channels, comedi_get_maxdata, comedi_get_range, comedi_get_subdevice_flags), so the
conversions use the ranges the driver reports. Every failed call raises with comedi_strerror's text;
the comedi errno travels as the OSError cause.
"""
from __future__ import annotations

import ctypes
import errno
import os
from ctypes import POINTER, c_char_p, c_double, c_int, c_uint, c_void_p
from typing import NoReturn

from .base import DAQ
from .board import AREFS, Board, Range, Subdevice
from .errors import DaqDeviceError, DaqLibraryError, DaqTimeoutError

LIBRARY = "libcomedi.so.0"
DEFAULT_DEVICE = "/dev/comedi0"

# comedi.h
COMEDI_SUBD_AI, COMEDI_SUBD_AO, COMEDI_SUBD_DI, COMEDI_SUBD_DO = 1, 2, 3, 4
_SUBD_NAMES = {0: "unused", 1: "AI", 2: "AO", 3: "DI", 4: "DO", 5: "DIO", 6: "counter", 7: "timer",
               8: "memory", 9: "calibration", 10: "processor", 11: "serial"}
_SDF_AREF = {"ground": 0x00100000, "common": 0x00200000, "diff": 0x00400000, "other": 0x00800000}
UNIT_VOLT = 0
_LAYOUT = (("ai", 0, COMEDI_SUBD_AI), ("ao", 1, COMEDI_SUBD_AO), ("di", 2, COMEDI_SUBD_DI),
           ("do", 3, COMEDI_SUBD_DO))


class ComediRange(ctypes.Structure):
    _fields_ = [("min", c_double), ("max", c_double), ("unit", c_uint)]


_PROTOTYPES = {
    "comedi_open": (c_void_p, [c_char_p]),
    "comedi_close": (c_int, [c_void_p]),
    "comedi_data_read": (c_int, [c_void_p, c_uint, c_uint, c_uint, c_uint, POINTER(c_uint)]),
    "comedi_data_write": (c_int, [c_void_p, c_uint, c_uint, c_uint, c_uint, c_uint]),
    "comedi_dio_bitfield2": (c_int, [c_void_p, c_uint, c_uint, POINTER(c_uint), c_uint]),
    "comedi_get_range": (POINTER(ComediRange), [c_void_p, c_uint, c_uint, c_uint]),
    "comedi_get_maxdata": (c_uint, [c_void_p, c_uint, c_uint]),
    "comedi_get_n_channels": (c_int, [c_void_p, c_uint]),
    "comedi_get_n_ranges": (c_int, [c_void_p, c_uint, c_uint]),
    "comedi_get_subdevice_type": (c_int, [c_void_p, c_uint]),
    "comedi_get_subdevice_flags": (c_int, [c_void_p, c_uint]),
    "comedi_get_board_name": (c_char_p, [c_void_p]),
    "comedi_errno": (c_int, []),
    "comedi_strerror": (c_char_p, [c_int]),
}

_libraries: dict[str, ctypes.CDLL] = {}


def load_library() -> ctypes.CDLL:
    """libcomedi (or $MAGLEV_LIBCOMEDI) with the prototypes this backend uses; cached per path."""
    path = os.environ.get("MAGLEV_LIBCOMEDI") or LIBRARY
    lib = _libraries.get(path)
    if lib is not None:
        return lib
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        raise DaqLibraryError(
            f"comedi: cannot load {path} ({exc}); install it with `apt-get install libcomedi0` "
            f"(or set MAGLEV_LIBCOMEDI to the library's path)") from exc
    for name, (restype, argtypes) in _PROTOTYPES.items():
        try:
            fn = getattr(lib, name)
        except AttributeError as exc:
            raise DaqLibraryError(f"comedi: {path} has no {name}(): not a usable libcomedi") from exc
        fn.restype = restype
        fn.argtypes = argtypes
    _libraries[path] = lib
    return lib


class ComediDAQ(DAQ):
    scheme = "comedi"

    def __init__(self, target: str = "", **common):
        self.device = target or DEFAULT_DEVICE
        lib = self._lib = load_library()
        self._dev = lib.comedi_open(self.device.encode())
        if not self._dev:
            self._fail("comedi_open")
        self._sample = c_uint(0)
        self._sample_ref = ctypes.byref(self._sample)
        self._bits = c_uint(0)
        self._bits_ref = ctypes.byref(self._bits)
        # Bound once: the hot path pays no attribute lookup on the library.
        self._data_read = lib.comedi_data_read
        self._data_write = lib.comedi_data_write
        try:
            board = self._query_board()
            super().__init__(board, **common)
        except BaseException:
            lib.comedi_close(self._dev)
            self._dev = None
            raise

    # -------------------------------------------------------------------------------------- hooks

    def _read_ai_code(self, channel: int, range_index: int, aref: int) -> int:
        if self._data_read(self._dev, 0, channel, range_index, aref, self._sample_ref) < 0:
            self._fail(f"comedi_data_read(AI subdevice 0, channel {channel}, range {range_index})")
        return self._sample.value

    def _write_ao_code(self, channel: int, range_index: int, code: int) -> None:
        if self._data_write(self._dev, 1, channel, range_index, 0, code) < 0:
            self._fail(f"comedi_data_write(AO subdevice 1, channel {channel}, code {code})")

    def _read_di(self) -> int:
        self._bits.value = 0
        if self._lib.comedi_dio_bitfield2(self._dev, 2, 0, self._bits_ref, 0) < 0:
            self._fail("comedi_dio_bitfield2(DI subdevice 2)")
        return self._bits.value & ((1 << self.board.di.n_channels) - 1)

    def _write_do(self, mask: int) -> None:
        self._bits.value = mask
        write_mask = (1 << self.board.do.n_channels) - 1
        if self._lib.comedi_dio_bitfield2(self._dev, 3, write_mask, self._bits_ref, 0) < 0:
            self._fail(f"comedi_dio_bitfield2(DO subdevice 3, bits 0x{mask:X})")

    def _close(self) -> None:
        dev, self._dev = self._dev, None
        if dev and self._lib.comedi_close(dev) < 0:
            self._fail("comedi_close")

    # ------------------------------------------------------------------------------------ helpers

    def _fail(self, call: str) -> NoReturn:
        """Raise the DaqError for the comedi call that just failed, with comedi_strerror's text; the
        comedi errno is the chained OSError cause."""
        code = self._lib.comedi_errno()
        text = (self._lib.comedi_strerror(code) or b"unknown error").decode(errors="replace")
        cls = DaqTimeoutError if code in (errno.ETIME, errno.ETIMEDOUT) else DaqDeviceError
        raise cls(f"comedi: {call} on {self.device} failed: {text} (comedi errno {code})") \
            from OSError(code, text)

    def _query_board(self) -> Board:
        lib, dev = self._lib, self._dev
        name = (lib.comedi_get_board_name(dev) or b"?").decode(errors="replace")
        subs = {}
        for kind, index, expected in _LAYOUT:
            kind_code = lib.comedi_get_subdevice_type(dev, index)
            if kind_code < 0:
                self._fail(f"comedi_get_subdevice_type({index})")
            if kind_code != expected:
                raise DaqDeviceError(
                    f"comedi: {self.device} ({name}): subdevice {index} is "
                    f"{_SUBD_NAMES.get(kind_code, kind_code)}, "
                    f"expected {_SUBD_NAMES[expected]}; this backend needs the PCI-1711 layout "
                    f"(AI 0, AO 1, DI 2, DO 3)")
            n = lib.comedi_get_n_channels(dev, index)
            maxdata = lib.comedi_get_maxdata(dev, index, 0)
            if n <= 0 or maxdata == 0:
                self._fail(f"comedi_get_n_channels/comedi_get_maxdata({index})")
            ranges, arefs = (), ("ground",)
            if kind in ("ai", "ao"):
                ranges = self._query_ranges(index, name)
            if kind == "ai":
                flags = lib.comedi_get_subdevice_flags(dev, index)
                if flags < 0:
                    self._fail("comedi_get_subdevice_flags(0)")
                arefs = tuple(a for a in AREFS if flags & _SDF_AREF[a]) or ("ground",)
            subs[kind] = Subdevice(kind, index, n, maxdata, ranges, default_range=0, arefs=arefs)
        return Board(name=name, **subs)

    def _query_ranges(self, index: int, name: str) -> tuple[Range, ...]:
        lib, dev = self._lib, self._dev
        count = lib.comedi_get_n_ranges(dev, index, 0)
        if count <= 0:
            self._fail(f"comedi_get_n_ranges({index})")
        ranges = []
        for r in range(count):
            p = lib.comedi_get_range(dev, index, 0, r)
            if not p:
                self._fail(f"comedi_get_range(subdevice {index}, range {r})")
            rng = p.contents
            if rng.unit != UNIT_VOLT:
                raise DaqDeviceError(f"comedi: {self.device} ({name}): subdevice {index} range {r} is "
                                     f"not in volts (unit {rng.unit})")
            ranges.append(Range(rng.min, rng.max))
        return tuple(ranges)
