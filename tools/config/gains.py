"""Gains: ``--gains FILE`` (TOML tables [proposed], [nftsmc1], [nftsmc2] whose keys override Table 2,
maglev.firmware.params) or, through the Python API, a dict of the same tables or of gain objects.
Every refusal is one line naming the file (or the argument) and the table (maglev.errors.UsageError,
exit status 2)."""
from __future__ import annotations

import os
import tomllib
from collections.abc import Mapping
from pathlib import Path

from maglev.firmware import control
from maglev.firmware.params import GAIN_CLASSES, TABLE2
from maglev.errors import UsageError


def not_utf8(what, exc: UnicodeDecodeError) -> str:
    """The one-line refusal of a TOML file that is not UTF-8 text (``what`` names it)."""
    return (f"{what}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
            "a TOML file must be UTF-8")


def load_gains(path):
    """Gains per law: Table 2 overridden by the tables of a TOML file (unknown tables/keys refused)."""
    if path is None:
        return dict(TABLE2)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"gains file {path}: cannot read it: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(not_utf8(f"gains file {path}", exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"gains file {path}: not valid TOML: {exc}") from None
    return gains_from_tables(data, f"gains file {path}")


def gains_from_tables(data: Mapping, where: str) -> dict:
    """Table 2 overridden by ``data`` ({law: {key: value}} or {law: gains object}); ``where`` names
    the source in a refusal."""
    gains = dict(TABLE2)
    unknown = sorted(set(data) - set(control.LAWS))
    if unknown:
        raise UsageError(f"{where}: unknown table(s) {', '.join(map(str, unknown))}; "
                         f"valid: {', '.join(control.LAWS)}")
    for law, table in data.items():
        if isinstance(table, GAIN_CLASSES[law]):
            gains[law] = table
            continue
        if not isinstance(table, Mapping):
            raise UsageError(f"{where}: {law} = {table!r} must be a table ([{law}] with its keys "
                             "below it)")
        try:
            gains[law] = GAIN_CLASSES[law].from_dict(table, base=TABLE2[law])
        except (ValueError, TypeError) as exc:
            # a value of the wrong type fails in the gains' own checks with a TypeError
            raise UsageError(f"{where}: [{law}] {exc}") from None
    return gains


def gains_of(value) -> dict:
    """The gains ``value`` gives: None (Table 2), a TOML file's path, or a dict as gains_from_tables
    takes."""
    if value is None or isinstance(value, (str, os.PathLike)):
        return load_gains(value)
    if isinstance(value, Mapping):
        return gains_from_tables(value, "gains")
    raise UsageError(f"gains = {value!r}: give a TOML file's path, a dict {{controller: gains}} or None")
