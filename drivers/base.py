"""The abstract DAQ: public methods in volts with every check, backends do raw code I/O only.

Template-method style, as python-can's BusABC: the public methods (read_ai, write_ao, read_di, ...)
check the channel, apply the selected range, convert codes <-> volts like comedi, count, and enforce
the safe state; a backend overrides only the private raw-code hooks:

    _read_ai_code(channel, range_index, aref) -> int   one AI conversion, code 0..maxdata
    _write_ao_code(channel, range_index, code) -> None one AO update
    _read_di() -> int                                  all DI lines as a bit mask
    _write_do(mask) -> None                            all DO lines from a bit mask
    _close() -> None                                   release the device or link (called once)
    _truth() -> Truth | None                           optional: the emulator's truth (sim, HIL)
    _safe_state() -> None                              optional: drive the outputs safe (default:
                                                       every AO channel to 0 V, coil first)

Hooks receive channels, range indexes and arefs already validated (ints), and codes already in
0..maxdata; they raise the DaqError leaf that fits (DaqTimeoutError, DaqLinkError, DaqDeviceError ...).

A backend's constructor takes the URL target (what follows the scheme, without the query) and its
own keyword options, opens its device or link, then calls ``super().__init__(board, **common)`` with
the common options; if anything fails after the device was opened it releases the device before
re-raising. ``url_options`` maps each extra URL query option to its converter (str -> value) and
``kwarg_options`` names the keyword-only arguments that have no URL form. A link backend whose URL
target itself contains a '?' overrides ``parse_url``.

Common options, for every backend, in the URL query or as keyword arguments of drivers.open_daq:

    ai_channel=N   AI channel of the position sensor (default 0)
    ai_range=V     its range, by upper limit: 10, 5, 2.5, 1.25, 0.625 (+-V; default 5)
    ao_channel=N   AO channel driving the coil amplifier (default 0)
    ao_range=V     its range: 5 (0..5 V, default) or 10 (0..10 V)
    aref=NAME      analog reference of every AI channel: ground (default) or common
    rig=PATH       a rig TOML file; its [daq] section gives the defaults of the five options above
    rig_map=RigMap (keyword only) the same as a RigMap object; a Rig object may be given as rig=

Keyword arguments override URL options; a keyword argument given as None counts as not given.
AI channels other than the sensor's start at the board's default range (PCI-1711: +-10 V).

Safe state: close(), any exception leaving a ``with daq:`` block (KeyboardInterrupt included) and a
refused AO value drive the outputs to 0 V. close() is idempotent; I/O after it raises DaqClosedError.
"""
from __future__ import annotations

import abc
import dataclasses
import urllib.parse
from collections.abc import Callable, Iterable, Mapping
from typing import Any, ClassVar

from maglev.hil.card import from_phys, to_phys

from .board import AREF_NAMES, AREFS, PCI1711, Board, Range, out_of_range_text
from .errors import DaqClosedError, DaqError, DaqRangeError, DaqValueError
from .rig import Rig, RigMap, read_rig

#: URL query options every backend accepts: name -> converter from the URL text.
COMMON_OPTIONS: Mapping[str, Callable[[str], Any]] = {
    "ai_channel": int, "ai_range": float, "ao_channel": int, "ao_range": float, "aref": str, "rig": str,
}

_STATS = ("ai_reads", "ao_writes", "di_reads", "do_writes",
          "ai_out_of_range", "ao_refused", "io_errors", "safe_state_writes")

_CLOSED: dict = {}  # the channel tables of a closed DAQ: every lookup misses, at no cost to the hot path


class DAQ(abc.ABC):
    """A PCI-1711-style card: AI/AO in volts, DI/DO as bit masks. See the module docstring."""

    #: URL scheme of the backend (for messages).
    scheme: ClassVar[str] = ""
    #: extra URL query options of the backend: name -> converter (str -> value).
    url_options: ClassVar[Mapping[str, Callable[[str], Any]]] = {}
    #: extra keyword-only constructor arguments with no URL form.
    kwarg_options: ClassVar[tuple[str, ...]] = ()

    def __init__(self, board: Board = PCI1711, *, url: str = "", rig: Rig | None = None,
                 rig_map: RigMap | None = None, ai_channel: int | None = None, ai_range: float | None = None,
                 ao_channel: int | None = None, ao_range: float | None = None, aref: str | None = None):
        self.board = board
        self.url = url or f"{self.scheme}:"
        self._closed = False
        #: counters (ints): reads, writes, refused values, out-of-range codes, backend I/O errors, ...
        self.stats: dict[str, int] = dict.fromkeys(_STATS, 0)
        if rig_map is None:
            rig_map = rig.daq if rig is not None else RigMap()
        if not isinstance(rig_map, RigMap):
            raise DaqValueError(f"{self.url}: rig_map must be a maglev.drivers.rig.RigMap, "
                                f"got {type(rig_map).__name__}")
        given = {"ai_channel": ai_channel, "ai_range_v": ai_range, "ao_channel": ao_channel,
                 "ao_range_v": ao_range, "aref": aref}
        try:
            rig_map = dataclasses.replace(rig_map, **{k: v for k, v in given.items() if v is not None})
        except DaqValueError as exc:
            raise DaqValueError(f"{self.url}: {exc}") from exc
        self.rig_map = rig_map
        ai, ao = board.ai, board.ao
        try:
            self.sensor_channel = ai.check_channel(rig_map.ai_channel, board.name)
            self.coil_channel = ao.check_channel(rig_map.ao_channel, board.name)
            aref_code = self._aref_code(rig_map.aref)
            self._ai_cfg = [(ai.default_range, aref_code)] * ai.n_channels
            self._ao_cfg = [ao.default_range] * ao.n_channels
            self._ai_cfg[self.sensor_channel] = (ai.range_index(rig_map.ai_range_v), aref_code)
            self._ao_cfg[self.coil_channel] = ao.range_index(rig_map.ao_range_v)
        except DaqValueError as exc:
            raise DaqValueError(f"{self.url}: {exc}") from exc
        # Hot-path tables, one tuple per channel: (channel, range index, aref, lo, hi, maxdata) for AI and
        # (channel, range index, lo, hi, maxdata) for AO, rebuilt when a range changes.
        self._ai: dict[int, tuple] = {}
        self._ao: dict[int, tuple] = {}
        for ch in range(ai.n_channels):
            self._build_ai(ch)
        for ch in range(ao.n_channels):
            self._build_ao(ch)

    # ------------------------------------------------------------------------------------ opening

    @classmethod
    def parse_url(cls, url: str) -> tuple[str, list[tuple[str, str]]]:
        """Split ``scheme:[//]target[?name=value&...]`` into the target and the option pairs."""
        rest = url.partition(":")[2]
        if rest.startswith("//"):
            rest = rest[2:]
        target, _, query = rest.partition("?")
        try:
            pairs = urllib.parse.parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
        except ValueError as exc:
            raise DaqValueError(f"{url}: malformed options {query!r} (expected name=value&...)") from exc
        return target, pairs

    @classmethod
    def option_names(cls) -> frozenset[str]:
        """Every option this backend takes, in the URL or as a keyword argument."""
        return frozenset({*COMMON_OPTIONS, *cls.url_options, "rig_map", *cls.kwarg_options})

    @classmethod
    def from_url(cls, url: str, **kwargs) -> DAQ:
        """Open from a URL; keyword arguments override its options (None = not given)."""
        target, pairs = cls.parse_url(url)
        converters = {**COMMON_OPTIONS, **cls.url_options}
        options: dict[str, Any] = {}
        for name, text in pairs:
            convert = converters.get(name)
            if convert is None:
                raise DaqValueError(f"{url}: unknown option {name!r}; valid options for {cls.scheme}: "
                                    + ", ".join(sorted(converters)))
            if name in options:
                raise DaqValueError(f"{url}: option {name!r} given twice")
            try:
                options[name] = convert(text)
            except ValueError as exc:
                raise DaqValueError(f"{url}: option {name}={text!r}: {exc}") from exc
        valid_kwargs = cls.option_names()
        for name, value in kwargs.items():
            if name not in valid_kwargs:
                raise DaqValueError(f"{url}: unknown keyword argument {name!r}; valid for {cls.scheme}: "
                                    + ", ".join(sorted(valid_kwargs)))
            if value is not None:
                options[name] = value
        rig = options.get("rig")
        if rig is not None and not isinstance(rig, Rig):
            options["rig"] = read_rig(rig)
        return cls(target, url=url, **options)

    # ------------------------------------------------------------------------------ backend hooks

    @abc.abstractmethod
    def _read_ai_code(self, channel: int, range_index: int, aref: int) -> int:
        """One AI conversion: the raw code 0..maxdata."""

    @abc.abstractmethod
    def _write_ao_code(self, channel: int, range_index: int, code: int) -> None:
        """One AO update with a code already in 0..maxdata."""

    @abc.abstractmethod
    def _read_di(self) -> int:
        """All DI lines as a bit mask (line n = bit n)."""

    @abc.abstractmethod
    def _write_do(self, mask: int) -> None:
        """All DO lines from a bit mask already in range."""

    @abc.abstractmethod
    def _close(self) -> None:
        """Release the device or link. Called once, after _safe_state."""

    def _truth(self):
        """The emulator's truth at the held sample, or None for real hardware."""
        return None

    def _safe_state(self) -> None:
        """Drive every AO channel to 0 V, coil first; raise the first failure after trying them all."""
        ao = self.board.ao
        first_error = None
        for ch in [self.coil_channel] + [c for c in range(ao.n_channels) if c != self.coil_channel]:
            r = self._ao_cfg[ch]
            try:
                self._write_ao_code(ch, r, ao.from_phys(0.0, r))
                self.stats["safe_state_writes"] += 1
            except DaqError as exc:
                self.stats["io_errors"] += 1
                first_error = first_error or exc
        if first_error is not None:
            raise first_error

    # ---------------------------------------------------------------------------- analog, hot path

    def read_ai(self, channel: int) -> float:
        """Volts on an AI channel at its selected range; DaqRangeError if the code is 0 or maxdata."""
        code = self._checked_code(channel, "read_ai")
        ch, _, _, lo, hi, md = self._ai[channel]
        if 0 < code < md:
            return to_phys(code, lo, hi, md)
        self.stats["ai_out_of_range"] += 1
        raise self._range_error(ch, code)

    def write_ao(self, channel: int, volts: float) -> None:
        """Set an AO channel, in volts inside its selected range. A value outside it (or NaN, inf, not a
        number) is refused, never clamped, and the channel is driven to 0 V before DaqValueError."""
        try:
            ch, r, lo, hi, md = self._ao[channel]
        except (KeyError, TypeError) as exc:
            raise self._lookup_error(self.board.ao, channel, "write_ao") from exc
        try:
            ok = lo <= volts <= hi  # False for NaN
        except TypeError as exc:
            raise self._refuse(ch, volts) from exc
        if not ok:
            raise self._refuse(ch, volts)
        try:
            self._write_ao_code(ch, r, from_phys(volts, lo, hi, md))
        except DaqError:
            self.stats["io_errors"] += 1
            raise
        self.stats["ao_writes"] += 1

    def read_ai_code(self, channel: int) -> int:
        """The raw code of an AI channel at its selected range (0 and maxdata included)."""
        return self._checked_code(channel, "read_ai_code")

    def _checked_code(self, channel, op: str) -> int:
        """The channel check, the backend's raw read and its counters, for read_ai and read_ai_code."""
        try:
            ch, r, aref, _, _, _ = self._ai[channel]
        except (KeyError, TypeError) as exc:
            raise self._lookup_error(self.board.ai, channel, op) from exc
        try:
            code = self._read_ai_code(ch, r, aref)
        except DaqError:
            self.stats["io_errors"] += 1
            raise
        self.stats["ai_reads"] += 1
        return code

    def ai_volts(self, channel: int, code: int) -> float:
        """Volts of an AI code at the channel's selected range, exactly as read_ai converts it."""
        try:
            ch, _, _, lo, hi, md = self._ai[channel]
        except (KeyError, TypeError) as exc:
            raise self._lookup_error(self.board.ai, channel, "ai_volts") from exc
        if 0 < code < md:
            return to_phys(code, lo, hi, md)
        raise self._range_error(ch, code)

    def read_ai_many(self, channels: Iterable[int]) -> list[float]:
        """Volts of several AI channels, in the order given (repeats allowed)."""
        read = self.read_ai
        return [read(c) for c in channels]

    # ------------------------------------------------------------------------------ configuration

    def set_ai_range(self, channel: int, range_v, aref: str | None = None) -> None:
        """Select an AI channel's range by its upper limit (5 -> +-5 V) or (lo, hi); optionally its aref."""
        self._check_open("set_ai_range")
        ai = self.board.ai
        ch = ai.check_channel(channel, self.board.name)
        r = ai.range_index(range_v)
        a = self._ai_cfg[ch][1] if aref is None else self._aref_code(aref)
        self._ai_cfg[ch] = (r, a)
        self._build_ai(ch)

    def set_ao_range(self, channel: int, range_v) -> None:
        """Select an AO channel's range by its upper limit (5 -> 0..5 V, 10 -> 0..10 V) or (lo, hi)."""
        self._check_open("set_ao_range")
        ao = self.board.ao
        ch = ao.check_channel(channel, self.board.name)
        self._ao_cfg[ch] = ao.range_index(range_v)
        self._build_ao(ch)

    def ai_range(self, channel: int) -> Range:
        ai = self.board.ai
        return ai.ranges[self._ai_cfg[ai.check_channel(channel, self.board.name)][0]]

    def ai_aref(self, channel: int) -> str:
        ai = self.board.ai
        return AREF_NAMES[self._ai_cfg[ai.check_channel(channel, self.board.name)][1]]

    def ao_range(self, channel: int) -> Range:
        ao = self.board.ao
        return ao.ranges[self._ao_cfg[ao.check_channel(channel, self.board.name)]]

    # ------------------------------------------------------------------------------------ digital

    def read_di(self) -> int:
        """All DI lines as a bit mask (line n = bit n)."""
        self._check_open("read_di")
        try:
            bits = self._read_di()
        except DaqError:
            self.stats["io_errors"] += 1
            raise
        self.stats["di_reads"] += 1
        return bits

    def write_do(self, mask: int) -> None:
        """All DO lines from a bit mask, 0 .. 2^n_channels - 1."""
        self._check_open("write_do")
        n = self.board.do.n_channels
        if isinstance(mask, bool) or not isinstance(mask, int) or not 0 <= mask < (1 << n):
            raise DaqValueError(f"{self.url}: DO mask {mask!r} is not an integer 0..0x{(1 << n) - 1:X} "
                                f"({n} lines on {self.board.name})")
        try:
            self._write_do(mask)
        except DaqError:
            self.stats["io_errors"] += 1
            raise
        self.stats["do_writes"] += 1

    # --------------------------------------------------------------------------- truth, lifecycle

    def truth(self):
        """The emulator's truth at the held sample (maglev.hil.truth.Truth) or None on real hardware.
        Beside the data path: for loggers and scoring, never for the controller."""
        self._check_open("truth")
        return self._truth()

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Drive the outputs to 0 V, then release the device. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._ai = self._ao = _CLOSED
        try:
            self._safe_state()
        except DaqError as exc:
            exc.add_note(f"{self.url}: the outputs could not all be driven to 0 V on close")
            raise
        finally:
            self._close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc is None:
            self.close()
            return False
        # Leaving on an error or Ctrl-C: still drive 0 V, but never hide the original exception.
        try:
            self.close()
        except Exception as close_exc:
            exc.add_note(f"while closing after it: {type(close_exc).__name__}: {close_exc}")
        return False

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.url!r} {self.board.name} {state}>"

    # ------------------------------------------------------------------------------------- helpers

    def _build_ai(self, ch: int) -> None:
        r, aref = self._ai_cfg[ch]
        rng = self.board.ai.ranges[r]
        self._ai[ch] = (ch, r, aref, rng.lo, rng.hi, self.board.ai.maxdata)

    def _build_ao(self, ch: int) -> None:
        r = self._ao_cfg[ch]
        rng = self.board.ao.ranges[r]
        self._ao[ch] = (ch, r, rng.lo, rng.hi, self.board.ao.maxdata)

    def _aref_code(self, name) -> int:
        if name not in self.board.ai.arefs:
            raise DaqValueError(f"AI aref {name!r} is not supported by {self.board.name}; "
                                f"valid: {', '.join(self.board.ai.arefs)}")
        return AREFS[name]

    def _check_open(self, op: str) -> None:
        if self._closed:
            raise DaqClosedError(f"{self.url}: {op}() on a closed DAQ")

    def _lookup_error(self, sub, channel, op: str) -> DaqError:
        if self._closed:
            return DaqClosedError(f"{self.url}: {op}() on a closed DAQ")
        try:
            sub.check_channel(channel, self.board.name)
        except DaqValueError as exc:
            return DaqValueError(f"{self.url}: {exc}")
        return DaqValueError(f"{self.url}: {sub.name} channel {channel!r} is not usable")

    def _range_error(self, ch: int, code: int) -> DaqError:
        ai = self.board.ai
        rng = ai.ranges[self._ai_cfg[ch][0]]
        return DaqRangeError(f"{self.url}: {out_of_range_text(ai, ch, code, rng)}")

    def _refuse(self, ch: int, volts) -> DaqError:
        """A refused AO value: count it, drive the channel to 0 V, and say so."""
        self.stats["ao_refused"] += 1
        rng = self.board.ao.ranges[self._ao_cfg[ch]]
        what = f"{volts!r} V" if isinstance(volts, (int, float)) else f"{volts!r} (not a number of volts)"
        try:
            self._write_ao_code(ch, self._ao_cfg[ch], self.board.ao.from_phys(0.0, self._ao_cfg[ch]))
            self.stats["safe_state_writes"] += 1
            after = f"AO {ch} driven to 0 V"
        except DaqError as exc:
            self.stats["io_errors"] += 1
            after = f"driving AO {ch} to 0 V failed too: {exc}"
        return DaqValueError(f"{self.url}: AO {ch}: {what} is outside the selected range {rng} "
                             f"and was refused, not clamped; {after}")
