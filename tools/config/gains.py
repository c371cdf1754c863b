"""Gains files for the command line: ``--gains FILE``, TOML tables [proposed], [nftsmc1], [nftsmc2]
whose keys override Table 2 (maglev.firmware.params). Every refusal is one line naming the file and the
table (maglev.errors.UsageError, exit status 2)."""
from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path

from maglev.firmware import control
from maglev.firmware.params import GAIN_CLASSES, TABLE2
from maglev.errors import UsageError


def load_gains(path):
    """Gains per law: Table 2 overridden by the tables of a TOML file (unknown tables/keys refused)."""
    gains = dict(TABLE2)
    if path is None:
        return gains
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise UsageError(f"gains file {path}: cannot read it: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UsageError(f"gains file {path}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"gains file {path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(control.LAWS))
    if unknown:
        raise UsageError(f"gains file {path}: unknown table(s) {', '.join(unknown)}; "
                         f"valid: {', '.join(control.LAWS)}")
    for law, table in data.items():
        if not isinstance(table, Mapping):
            raise UsageError(f"gains file {path}: {law} = {table!r} must be a table ([{law}] with its keys "
                             "below it)")
        try:
            gains[law] = GAIN_CLASSES[law].from_dict(table, base=TABLE2[law])
        except (ValueError, TypeError) as exc:
            # a value of the wrong type fails in the gains' own checks with a TypeError
            raise UsageError(f"gains file {path}: [{law}] {exc}") from None
    return gains
