"""MAT files (MATLAB level 5, scipy.io.savemat) of a run's logs and its metrics.json.

    write_mat(out / "experiment.mat", {"proposed": {"t [s]": t, "h_true [m]": h, ...}, ...}, metrics)

What the file holds (docs/outputs.md shows it from MATLAB):

* one struct per table (a controller's log), named after the table; its fields are the CSV columns,
  each an N x 1 double, with the same doubles as the CSV;
* ``columns``: a struct with one field per table, an n x 2 cell {field, CSV header}: which header
  each field stands for, with its unit;
* ``metrics``: the metrics.json object (its ``provenance`` inside it) as a struct.

MATLAB names are identifiers of at most 63 characters (namelengthmax): a header loses its
`` [unit]``, every run of other characters than letters, digits and ``_`` becomes one ``_``, a name
that does not start with a letter is prefixed ``x``, and a name already taken in the same struct gets
``_2``, ``_3``, ... (``t [s]`` -> ``t``, ``p99.9`` -> ``p99_9``, ``1st`` -> ``x1st``). The same rule
names the tables and metrics.json's keys.

JSON values become: an object a struct; a number a double (integers too: MATLAB computes in
doubles); true/false a logical; a string a char row; null an empty double ``[]``; a list of numbers
(null among them: NaN) a 1 x n double; a list of equal-length lists of numbers an m x n double; an
empty list an empty cell ``{}``; any other list a 1 x n cell of converted values.

scipy is the ``[mat]`` extra; nothing here imports it until a file is written.
"""
from __future__ import annotations

import math
import re

import numpy as np

from maglev.errors import require
from maglev.outputs.files import atomic_open

NAME_MAX = 63                 # MATLAB's namelengthmax
# A level-5 variable's size is a 32-bit byte count; half of it leaves room for headers and names.
MAX_BYTES = 1 << 31
_OTHER = re.compile(r"[^A-Za-z0-9_]+")
# The descriptive text of a level-5 file's 128-byte header: 116 bytes, starting as MATLAB expects.
HEADER_TEXT = b"MATLAB 5.0 MAT-file, written by maglev-ftdo through scipy.io.savemat".ljust(116)


def identifier(text: str, taken=()) -> str:
    """The MATLAB name of ``text`` (a CSV header, a key) not in ``taken``, by the module's rule."""
    base = _OTHER.sub("_", text.split(" [", 1)[0].strip()).strip("_") or "x"
    if not base[0].isalpha():
        base = "x" + base
    base = base[:NAME_MAX]
    name, k = base, 1
    while name in taken:
        k += 1
        suffix = f"_{k}"
        name = base[:NAME_MAX - len(suffix)] + suffix
    return name


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def mat_value(v):
    """A JSON value as the object scipy.io.savemat writes as the MATLAB value the module names."""
    if v is None:
        return np.empty((0, 0))
    if isinstance(v, bool):
        return np.bool_(v)
    if _number(v):
        return float(v)
    if isinstance(v, str):
        return v
    if isinstance(v, dict):
        out = {}
        for key, item in v.items():
            out[identifier(str(key), out)] = mat_value(item)
        return out
    if isinstance(v, (list, tuple)):
        if not v:
            return np.empty((0, 0), dtype=object)
        if all(x is None or _number(x) for x in v) and any(_number(x) for x in v):
            return np.array([[math.nan if x is None else float(x) for x in v]])
        if (all(isinstance(x, (list, tuple)) and x and all(_number(y) for y in x) for x in v)
                and len({len(x) for x in v}) == 1):
            return np.array(v, dtype=float)
        cell = np.empty((1, len(v)), dtype=object)
        for i, x in enumerate(v):
            cell[0, i] = mat_value(x)
        return cell
    raise TypeError(f"no MAT value for {type(v).__name__} {v!r}")


def check_fits(rows: int, cols: int, what: str) -> None:
    """Refuse (UsageError) a table too large for one level-5 variable, before a run makes it."""
    from maglev.errors import UsageError

    if rows * cols * 8 > MAX_BYTES:
        raise UsageError(f"{what}: {rows:.4g} rows of {cols} columns do not fit a MAT file's variable "
                         f"({MAX_BYTES >> 30} GiB); shorten the run or drop mat from --format (the CSV holds any length)")


def write_mat(path, tables: dict, doc: dict) -> None:
    """Write ``tables`` ({name: {CSV header: 1-D array}}) and ``doc`` (the metrics.json object) to
    ``path`` as the module describes; whole or absent (maglev.outputs.files.atomic_open)."""
    require("scipy", "mat")
    from scipy.io import savemat

    top = {"columns": None, "metrics": None}
    columns = {}
    for name, table in tables.items():
        var = identifier(name, top)
        fields, legend = {}, []
        n = None
        for header, values in table.items():
            try:
                a = np.asarray(values, dtype=float).reshape(-1, 1)
            except (TypeError, ValueError):   # a text column (a sweep's status and cause): N x 1 cell
                a = np.array(["" if v is None else str(v) for v in values], dtype=object).reshape(-1, 1)
            if n is not None and len(a) != n:
                raise ValueError(f"MAT table {name}: column {header!r} has {len(a)} rows, the others {n}")
            n = len(a)
            field = identifier(header, fields)
            fields[field] = a
            legend.append((field, header))
        check_fits(n or 0, len(fields), f"MAT table {name}")
        cell = np.empty((len(legend), 2), dtype=object)
        for i, pair in enumerate(legend):
            cell[i, 0], cell[i, 1] = pair
        top[var] = fields
        columns[var] = cell
    top["columns"] = columns
    top["metrics"] = mat_value(doc)
    with atomic_open(path, "wb") as f:
        savemat(f, top, long_field_names=True, do_compression=False, oned_as="column")
        # savemat puts the clock time in the header's text; a fixed text makes the same data the same bytes
        f.seek(0)
        f.write(HEADER_TEXT)
