"""Rig files: ``--rig FILE`` or the name of a rig bundled in tools/config/rigs/ (package data).

The format and the parameter classes live in maglev.drivers.rig (so that ``sim://maglev?rig=PATH`` can read
a rig file without importing the tools); this module adds the lookup by name, and the rig a Python
caller gives (a path, a name or a loaded Rig).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from maglev.drivers.rig import Calibration, Rig, RigFileError, RigMap, SafetyLimits, read_rig

from .gains import not_utf8

__all__ = ["RIGS_DIR", "Rig", "RigMap", "Calibration", "SafetyLimits", "RigFileError", "bundled_rigs",
           "load_rig", "rig_of"]

#: example rig files shipped with the project
RIGS_DIR = Path(__file__).resolve().parent / "rigs"


def bundled_rigs() -> list[str]:
    return sorted(p.stem for p in RIGS_DIR.glob("*.toml"))


def load_rig(path: str | Path | None = None) -> Rig:
    """The rig a file describes; None gives the built-in defaults (maglev.drivers.rig, maglev.hil.params).

    A name without a directory or suffix that is not an existing file names a bundled rig
    (``feedback-33-942`` -> tools/config/rigs/feedback-33-942.toml).
    """
    if path is None:
        return Rig()
    p = Path(path)
    if not p.exists() and p.parent == Path(".") and not p.suffix:
        bundled = RIGS_DIR / f"{p.name}.toml"
        if bundled.exists():
            p = bundled
        else:
            raise RigFileError(f"rig {str(path)!r}: no such file and no such bundled rig; bundled rigs: "
                               + ", ".join(bundled_rigs()))
    try:
        return read_rig(p)
    except UnicodeDecodeError as exc:
        raise RigFileError(not_utf8(f"rig file {p}", exc)) from None
    except RigFileError as exc:
        # The section already names the table ([daq]); the parameter class behind it means nothing
        # to whoever edits the file.
        raise RigFileError(_SECTION_CLASS.sub("", str(exc))) from None


_SECTION_CLASS = re.compile(r"\b(?:PlantParams|SensorParams|RigMap|Calibration|SafetyLimits)(?:\.|: )")


def rig_of(value) -> Rig:
    """The rig ``value`` gives: None (the built-in defaults), a file's path or a bundled rig's name
    (load_rig), or a Rig."""
    if isinstance(value, Rig):
        return value
    if value is None or isinstance(value, (str, os.PathLike)):
        return load_rig(value)
    raise RigFileError(f"rig = {value!r}: give a rig file's path, a bundled rig's name, a Rig or None")
