"""hil/maglev.dbc, the one definition of the HIL messages on CAN, loaded once."""
from __future__ import annotations

from pathlib import Path

import cantools

DBC_PATH = Path(__file__).with_name("maglev.dbc")

_db = None


def database():
    """The DBC, loaded once and strictly (cantools' parse takes milliseconds)."""
    global _db
    if _db is None:
        _db = cantools.database.load_file(str(DBC_PATH), strict=True)
    return _db
