"""Sweep files for ``maglev sweep``: the TOML grammar, its checks, and the points it expands to.

docs/sweeps.md documents the grammar for users; in short:

    [sweep]     seed, controllers, cases, estimators, seeds, draws, duration, dt, disturbance_scale,
                rig, gains
    [perturb]   mass, gamma, sensor_gain, sensor_offset, noise = { pct = P, dist = "uniform"|"normal" }
    [gains.LAW] any key of that controller's gains (Table 2): a value, a list (a grid axis),
                { pct = P, dist = ... } or { uniform = [lo, hi] } (a random draw)

A point is one run: every controller of ``controllers`` through maglev.experiment.core.run_experiment with
one set of inputs. The points are the product, in this order, of cases, dt, disturbance_scale,
estimators, each gain grid (in file order), the draws and the noise seeds (innermost); a point's index
is its place in that product. Every random value of draw ``d`` comes from the stream
SeedSequence(seed, spawn_key=(d, crc32(name))) of its own name (``perturb.mass``,
``gains.proposed.k1``): it depends on the sweep seed, the draw and the name only, never on the worker,
the order, the other keys, or the noise seed. So all of a draw's points share one perturbed plant
(the same plant under every noise seed and every grid value), and a sweep's points are the same on
any engine.

Every point is built, and so checked, when the file is loaded: a key, a value or a draw that makes
an impossible plant, sensor or gain is refused then (maglev.errors.UsageError, exit status 2), naming the
file, the key and, for a draw, the point.
"""
from __future__ import annotations

import dataclasses
import hashlib
import importlib.resources
import itertools
import json
import math
import numbers
import tomllib
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from maglev.drivers.rig import RigFileError, rig_from_dict
from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator
from maglev.firmware.params import GAIN_CLASSES, GainError
from maglev.errors import UsageError
from maglev.options import OptionError, dt_s, duration_s
from maglev.outputs.files import atomic_write_text, prepare_out_dir
from maglev.experiment.estimators import DEFAULT_ESTIMATORS, parse_estimator_option
from maglev.config.gains import load_gains
from maglev.config.rigfile import load_rig

#: example sweep files shipped with the project: package data, found through the import system
SWEEPS_DIR = Path(str(importlib.resources.files(__package__) / "specs"))
DEFAULT_ESTIMATOR = "default"
# The perturbable plant and sensor parameters: name -> (section, field) of the rig.
PERTURB = {"mass": ("plant", "mass"), "gamma": ("plant", "gamma"), "sensor_gain": ("sensor", "gain_v_per_m"),
           "sensor_offset": ("sensor", "offset_v"), "noise": ("sensor", "noise_v")}
DISTS = ("uniform", "normal")
SWEEP_KEYS = ("seed", "controllers", "cases", "estimators", "seeds", "draws", "duration", "dt",
              "disturbance_scale", "rig", "gains")
CASES = (1, 2)
# More points than this is a typo (a grid product that exploded), not a sweep: each is 1 s or more.
MAX_POINTS = 1_000_000


def bundled_sweeps() -> list[str]:
    return sorted(p.stem for p in SWEEPS_DIR.glob("*.toml"))


def resolve_spec_path(path) -> Path:
    """A sweep file, or the name of one bundled in SWEEPS_DIR (``smoke`` -> SWEEPS_DIR/smoke.toml)."""
    p = Path(path)
    if not p.exists() and p.parent == Path(".") and not p.suffix:
        bundled = SWEEPS_DIR / f"{p.name}.toml"
        if bundled.exists():
            return bundled
        raise UsageError(f"sweep {str(path)!r}: no such file and no such bundled sweep; bundled sweeps: "
                         + ", ".join(bundled_sweeps()))
    return p


@dataclasses.dataclass(frozen=True)
class Draw:
    """A random value: ``pct`` percent about the base value (uniform half-width or normal standard
    deviation), or uniform over [lo, hi]."""

    name: str
    dist: str
    pct: float | None = None
    lo: float | None = None
    hi: float | None = None

    def sample(self, seed: int, draw: int, base: float) -> float:
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(
            seed, spawn_key=(draw, zlib.crc32(self.name.encode())))))
        if self.pct is None:
            return self.lo + (self.hi - self.lo) * float(rng.random())
        x = float(rng.uniform(-1.0, 1.0)) if self.dist == "uniform" else float(rng.standard_normal())
        return base * (1.0 + self.pct / 100.0 * x)


@dataclasses.dataclass(frozen=True)
class Sweep:
    path: Path
    seed: int
    controllers: tuple
    points: tuple            # of dicts (see point()), in index order
    axes: tuple              # names of the row columns that vary across points
    gain_columns: tuple      # ("gain.proposed.k1", ...): the gain keys the file sets
    digest: str              # sha256 of the points: a resumed sweep must have the same


class _Where:
    """Refusals that name the file."""

    def __init__(self, path):
        self.path = path

    def __call__(self, text):
        return UsageError(f"sweep file {self.path}: {text}")


def _is_number(v):
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _list_of(where, key, value, check):
    """A scalar or a non-empty list of distinct items, each passed through ``check``."""
    items = value if isinstance(value, list) else [value]
    if not items:
        raise where(f"{key} = []: give at least one value")
    out = [check(x) for x in items]
    if len(set(map(repr, out))) != len(out):
        raise where(f"{key} = {value!r}: a value is repeated")
    return out


def _typed(where, key, kind, what):
    def check(x):
        if not _is_number(x):
            raise where(f"{key} = {x!r}: must be a number of seconds")
        try:
            return kind(repr(x))
        except OptionError as exc:
            raise where(f"{key} = {x!r}: {what} {exc}") from None
    return check


def _draw(where, name, spec, allow_range):
    if not isinstance(spec, Mapping):
        raise where(f"{name} = {spec!r}: must be a table {{ pct = P, dist = \"uniform\" }}"
                    + (" or { uniform = [lo, hi] }" if allow_range else ""))
    valid = ("pct", "dist", "uniform") if allow_range else ("pct", "dist")
    unknown = [k for k in spec if k not in valid]
    if unknown:
        raise where(f"{name}: unknown key {unknown[0]!r}; valid keys: {', '.join(valid)}")
    if "uniform" in spec:
        if "pct" in spec or "dist" in spec:
            raise where(f"{name}: give either uniform = [lo, hi] or pct (and dist), not both")
        r = spec["uniform"]
        if not (isinstance(r, list) and len(r) == 2 and all(_is_number(x) and math.isfinite(x) for x in r)
                and r[0] < r[1]):
            raise where(f"{name}.uniform = {r!r}: must be [lo, hi], two finite numbers with lo < hi")
        return Draw(name, "uniform", lo=float(r[0]), hi=float(r[1]))
    if "pct" not in spec:
        raise where(f"{name}: needs pct (the +-% about the base value)")
    pct, dist = spec["pct"], spec.get("dist", "uniform")
    if dist not in DISTS:
        raise where(f"{name}.dist = {dist!r}: must be one of {', '.join(DISTS)}")
    if not (_is_number(pct) and math.isfinite(pct) and pct > 0):
        raise where(f"{name}.pct = {pct!r}: must be a number > 0 (percent)")
    if dist == "uniform" and pct >= 100:
        raise where(f"{name}.pct = {pct!r}: a uniform +-{pct}% reaches zero or below; must be < 100")
    return Draw(name, dist, pct=float(pct))


def read_spec_file(path):
    path = resolve_spec_path(path)
    where = _Where(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise UsageError(f"sweep file {path}: cannot read it: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise where("not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise where(f"not valid TOML: {exc}") from None
    return path, where, data


def load_sweep(path) -> Sweep:
    """The sweep a file describes, every point built and checked."""
    path, where, data = read_spec_file(path)
    unknown = [k for k in data if k not in ("sweep", "perturb", "gains")]
    if unknown:
        raise where(f"unknown table [{unknown[0]}]; valid tables: [sweep], [perturb], [gains.CONTROLLER]")
    for t in ("sweep", "perturb", "gains"):
        if t in data and not isinstance(data[t], Mapping):
            raise where(f"{t} = {data[t]!r} must be a table ([{t}] with its keys below it)")
    sw = data.get("sweep", {})
    unknown = [k for k in sw if k not in SWEEP_KEYS]
    if unknown:
        raise where(f"[sweep] unknown key {unknown[0]!r}; valid keys: {', '.join(SWEEP_KEYS)}")

    seed = sw.get("seed", 0)
    if not (isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0):
        raise where(f"[sweep] seed = {seed!r}: must be an integer >= 0")
    controllers = sw.get("controllers", list(control.LAWS))
    controllers = _list_of(where, "[sweep] controllers", controllers, lambda x: x)
    bad = [c for c in controllers if c not in control.LAWS]
    if bad:
        raise where(f"[sweep] controllers: unknown controller {bad[0]!r}; valid: {', '.join(control.LAWS)}")
    controllers = tuple(c for c in control.LAWS if c in controllers)

    def case_check(x):
        if not (isinstance(x, int) and not isinstance(x, bool) and x in CASES):
            raise where(f"[sweep] cases: {x!r} is not a case; valid: 1 (eqs 42/43), 2 (eqs 44/45)")
        return x
    cases = _list_of(where, "[sweep] cases", sw.get("cases", 1), case_check)
    dts = _list_of(where, "[sweep] dt", sw.get("dt", 1e-3), _typed(where, "[sweep] dt", dt_s, "a period that"))
    duration = _typed(where, "[sweep] duration", duration_s, "a duration that")(sw.get("duration", 40.0))

    def scale_check(x):
        if not (_is_number(x) and math.isfinite(x) and x >= 0):
            raise where(f"[sweep] disturbance_scale: {x!r} must be a number >= 0 (1 = the paper's amplitude)")
        return float(x)
    scales = _list_of(where, "[sweep] disturbance_scale", sw.get("disturbance_scale", 1.0), scale_check)

    def seed_check(x):
        if not (isinstance(x, int) and not isinstance(x, bool) and x >= 0):
            raise where(f"[sweep] seeds: {x!r} must be an integer >= 0 (a sensor-noise seed)")
        return x
    seeds = sw.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            raise where(f"[sweep] seeds = {seeds}: a count must be >= 1 (or give a list of seeds)")
        seeds = list(range(seeds))
    elif isinstance(seeds, list):
        seeds = _list_of(where, "[sweep] seeds", seeds, seed_check)
    else:
        raise where(f"[sweep] seeds = {seeds!r}: must be a count (seeds 0..N-1) or a list of integers >= 0")
    draws = sw.get("draws", 1)
    if not (isinstance(draws, int) and not isinstance(draws, bool) and draws >= 1):
        raise where(f"[sweep] draws = {draws!r}: must be an integer >= 1")

    def estimator_check(x):
        if not isinstance(x, str):
            raise where(f"[sweep] estimators: {x!r} must be a string (an --estimator option or \"default\")")
        if x.strip().lower() == DEFAULT_ESTIMATOR:
            return DEFAULT_ESTIMATOR
        try:
            parse_estimator_option(x, controllers)
        except UsageError as exc:
            raise where(f"[sweep] estimators: {exc}") from None
        return x.strip()
    estimators = _list_of(where, "[sweep] estimators", sw.get("estimators", DEFAULT_ESTIMATOR), estimator_check)

    base = path.parent
    rig = _base_file(where, sw, "rig", base, load_rig)
    gains = _base_file(where, sw, "gains", base, load_gains)

    perturb = data.get("perturb", {})
    unknown = [k for k in perturb if k not in PERTURB]
    if unknown:
        raise where(f"[perturb] unknown key {unknown[0]!r}; valid keys: {', '.join(PERTURB)}")
    pdraws = {k: _draw(where, f"perturb.{k}", perturb[k], allow_range=False) for k in PERTURB if k in perturb}

    fixed, grids, gdraws = {}, [], {}
    gtab = data.get("gains", {})
    for law, table in gtab.items():
        if law not in control.LAWS:
            raise where(f"[gains.{law}]: unknown controller; valid: {', '.join(control.LAWS)}")
        if law not in controllers:
            raise where(f"[gains.{law}]: {law} is not in [sweep] controllers ({', '.join(controllers)})")
        if not isinstance(table, Mapping):
            raise where(f"gains.{law} = {table!r} must be a table ([gains.{law}] with its keys below it)")
        names = [f.name for f in dataclasses.fields(GAIN_CLASSES[law])]
        for key, value in table.items():
            if key not in names:
                raise where(f"[gains.{law}] unknown key {key!r}; valid keys: {', '.join(names)}")
            name = f"gains.{law}.{key}"
            if isinstance(value, list):
                grids.append(((law, key), _list_of(where, name, value, lambda x: x)))
            elif isinstance(value, Mapping):
                d = _draw(where, name, value, allow_range=True)
                if not _is_number(getattr(gains[law], key)):
                    raise where(f"{name}: {key} is not a number; give a value or a list")
                gdraws[(law, key)] = d
                _check_range(where, name, d, law, key, gains[law])
            else:
                fixed[(law, key)] = value
    random = bool(pdraws or gdraws)
    if draws > 1 and not random:
        raise where(f"[sweep] draws = {draws}: nothing in the file is random ([perturb] or a random gain), "
                    "so every draw would repeat the same runs")

    total = len(cases) * len(dts) * len(scales) * len(estimators) * draws * len(seeds)
    for _, values in grids:
        total *= len(values)
    if total > MAX_POINTS:
        raise where(f"the sweep has {total:,} points, more than {MAX_POINTS:,}; shrink a grid or a count")

    rig_dict = {k: dataclasses.asdict(getattr(rig, k)) for k in ("plant", "sensor", "daq", "calibration", "safety")}
    gain_columns = tuple(f"gain.{law}.{key}" for law, key in [*fixed, *(g for g, _ in grids), *gdraws])
    drawn = {}     # draw -> (rig sections, {(law, key): value}), built once per draw
    points = []
    grid_keys = [g for g, _ in grids]
    for idx, combo in enumerate(itertools.product(cases, dts, scales, estimators, *(v for _, v in grids),
                                                  range(draws), seeds)):
        case, dt, scale, est = combo[:4]
        grid_vals = dict(zip(grid_keys, combo[4:4 + len(grids)]))
        d, noise_seed = combo[-2], combo[-1]
        if d not in drawn:
            drawn[d] = _draw_values(where, idx, seed, d, rig_dict, pdraws, gains, gdraws)
        sections, gvals = drawn[d]
        point = _point(where, idx, controllers, case, dt, duration, scale, est, noise_seed, d, sections, gains,
                       {**fixed, **grid_vals, **gvals})
        points.append(point)
    digest = hashlib.sha256(json.dumps(points, sort_keys=True).encode()).hexdigest()
    axes = _varying(points, gain_columns)
    return Sweep(path, seed, controllers, tuple(points), axes, gain_columns, digest)


def _base_file(where, sw, key, base, loader):
    if key not in sw:
        return loader(None)
    value = sw[key]
    if not isinstance(value, str):
        raise where(f"[sweep] {key} = {value!r}: must be a file name (relative to the sweep file)")
    p = Path(value)
    target = p if p.is_absolute() or (p.parent == Path(".") and not p.suffix and not (base / p).exists()) \
        else base / p
    try:
        return loader(target)
    except (UsageError, RigFileError) as exc:
        raise where(f"[sweep] {key}: {exc}") from None


def _check_range(where, name, draw, law, key, base):
    """A uniform range must hold only possible gains, whichever values the draws happen to hit."""
    if draw.dist != "uniform":
        return
    b = getattr(base, key)
    ends = (draw.lo, draw.hi) if draw.pct is None else (b * (1 - draw.pct / 100), b * (1 + draw.pct / 100))
    for v in ends:
        try:
            GAIN_CLASSES[law].from_dict({key: v}, base=base)
        except GainError as exc:
            raise where(f"{name}: the range reaches {v!r}: {exc}") from None


def _draw_values(where, idx, seed, d, rig_dict, pdraws, gains, gdraws):
    sections = {k: dict(v) for k, v in rig_dict.items()}
    factors = {}
    for name, draw in pdraws.items():
        sec, field = PERTURB[name]
        base = rig_dict[sec][field]
        factors[name] = draw.sample(seed, d, 1.0)
        if name != "gamma":
            sections[sec][field] = base * factors[name]
    # Gamma = sigma*K^2/m (PlantParams): a heavier ball has a smaller Gamma; "gamma" perturbs sigma*K^2.
    if "mass" in factors or "gamma" in factors:
        sections["plant"]["gamma"] = rig_dict["plant"]["gamma"] * factors.get("gamma", 1.0) / factors.get("mass", 1.0)
    gvals = {(law, key): draw.sample(seed, d, getattr(gains[law], key)) for (law, key), draw in gdraws.items()}
    try:
        rig_from_dict(sections, where="rig")
    except RigFileError as exc:
        keys = ", ".join(f"perturb.{k}" for k in pdraws)
        raise where(f"{keys} at draw {d} (point {idx}) make an impossible rig: {str(exc).removeprefix('rig: ')} "
                    "(gamma follows mass: Gamma = sigma*K^2/m)") from None
    return sections, gvals


def _point(where, idx, controllers, case, dt, duration, scale, est, noise_seed, d, sections, gains, gvals):
    sections = {k: dict(v) for k, v in sections.items()}
    sections["plant"]["disturbance_scale"] = scale
    if int(round(duration / dt)) < 1:
        raise where(f"[sweep] duration {duration:g} s is shorter than one period (dt = {dt:g} s)")
    per_law = {}
    for law in controllers:
        changes = {key: v for (lw, key), v in gvals.items() if lw == law}
        try:
            per_law[law] = GAIN_CLASSES[law].from_dict(changes, base=gains[law]).as_dict()
        except (GainError, TypeError) as exc:
            keys = ", ".join(f"gains.{law}.{k}" for k in changes) or f"[sweep] gains ({law})"
            raise where(f"point {idx} ({keys}): {exc}") from None
    specs = (DEFAULT_ESTIMATORS if est == DEFAULT_ESTIMATOR else parse_estimator_option(est, controllers))
    estimators = {}
    for law in controllers:
        try:
            estimators[law] = make_estimator(specs[law], dt).spec
        except ValueError as exc:
            raise where(f"[sweep] estimators {est!r} at dt = {dt:g} s: {exc}") from None
    return {"index": idx, "case": case, "dt": dt, "duration": duration, "seed": noise_seed, "draw": d,
            "disturbance_scale": scale, "estimator": est, "controllers": list(controllers),
            "rig": sections, "gains": per_law, "estimators": estimators,
            "gain_values": {f"gain.{law}.{key}": v for (law, key), v in sorted(gvals.items())}}


def inputs_of(point, gain_columns):
    """The input columns of a point's row, in order."""
    plant, sensor = point["rig"]["plant"], point["rig"]["sensor"]
    row = {"index": point["index"], "case": point["case"], "dt_s": point["dt"], "duration_s": point["duration"],
           "seed": point["seed"], "draw": point["draw"], "disturbance_scale": point["disturbance_scale"],
           "estimator": point["estimator"], "mass": plant["mass"], "gamma": plant["gamma"],
           "sensor_gain_v_per_m": sensor["gain_v_per_m"], "sensor_offset_v": sensor["offset_v"],
           "sensor_noise_v": sensor["noise_v"]}
    for col in gain_columns:
        row[col] = point["gain_values"][col]
    return row


def _varying(points, gain_columns):
    if not points:
        return ()
    rows = [inputs_of(p, gain_columns) for p in points]
    return tuple(k for k in rows[0] if k not in ("index", "draw") and len({repr(r[k]) for r in rows}) > 1)


# ------------------------------------------------------------------------------ reproducing a point

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)     # the shortest text that reads back as the same double
    return json.dumps(v)   # a TOML basic string


def toml_text(tables, header=""):
    lines = [header] if header else []
    for name, table in tables.items():
        lines.append(f"[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        lines.append("")
    return "\n".join(lines)


def point_files(point):
    """(rig file text, gains file text) that make ``maglev experiment`` run this point."""
    note = (f"# point {point['index']} of a maglev sweep: case {point['case']}, seed {point['seed']}, "
            f"draw {point['draw']}\n")
    return toml_text(point["rig"], note), toml_text(point["gains"], note)


def experiment_command(point, rig_path, gains_path, out):
    """The ``maglev experiment`` command lines that run this point: one for all three controllers,
    or one per controller (each in its own folder under ``out``) for fewer."""
    laws = point["controllers"]
    which = [("all", out)] if tuple(laws) == control.LAWS else [(law, Path(out) / law) for law in laws]
    def estimator(c):
        return ",".join(f"{law}={point['estimators'][law]}" for law in laws) if c == "all" else point["estimators"][c]
    return [f"maglev experiment --case {point['case']} --controller {c} --dt {point['dt']!r} "
            f"--duration {point['duration']!r} --seed {point['seed']} --rig {rig_path} --gains {gains_path} "
            f"--estimator {estimator(c)} --out {folder}" for c, folder in which]


def export_point(sweep, index, out):
    """Write point ``index``'s rig.toml and gains.toml in out/point-INDEX; returns (rig path, gains
    path, the maglev experiment command lines that run it)."""
    if not 0 <= index < len(sweep.points):
        raise UsageError(f"--export {index}: the sweep has points 0..{len(sweep.points) - 1}")
    point = sweep.points[index]
    folder = prepare_out_dir(Path(out) / f"point-{index}", who="maglev sweep")
    rig_text, gains_text = point_files(point)
    atomic_write_text(folder / "rig.toml", rig_text)
    atomic_write_text(folder / "gains.toml", gains_text)
    return folder / "rig.toml", folder / "gains.toml", experiment_command(point, folder / "rig.toml",
                                                                          folder / "gains.toml", folder)
