"""Each controller's velocity estimator: the defaults that the selection procedure chose
(maglev.experiment.scan, ``maglev estimators scan``), and the grammar of an estimator option.

``DEFAULT_ESTIMATORS`` holds the result of the default scan and ``COMMON_ESTIMATOR`` its common choice;
reproduce them with

    maglev estimators scan --out out/estimators.json

(about 2 minutes; the scan and tables are in docs/results.md, the procedure in docs/estimators.md).
"""
from __future__ import annotations

from collections.abc import Mapping

from maglev.firmware import control
from maglev.firmware.differentiator import make_estimator, spec_of
from maglev.errors import UsageError

# The per-controller result of the default scan (step 4), and the common one (step 5).
DEFAULT_ESTIMATORS = {
    control.PROPOSED: "svf:30",
    control.NFTSMC1: "fo:3ms",
    control.NFTSMC2: "fo:3ms",
}
COMMON_ESTIMATOR = "fo:5ms"

# A spec's canonical text does not depend on the period it is made for.
_ANY_DT = 1e-3


def canonical(spec: str) -> str:
    """The canonical text of a spec (``svf:40.0`` -> ``svf:40``); UsageError naming it if invalid."""
    try:
        return make_estimator(spec, _ANY_DT).spec
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def parse_estimator_option(text: str, laws=control.LAWS) -> dict:
    """``SPEC`` (every controller) or ``law=SPEC,law=SPEC`` (the others keep DEFAULT_ESTIMATORS)."""
    text = text.strip()
    if "=" not in text:
        spec = canonical(text)
        return {law: spec for law in laws}
    out = {law: DEFAULT_ESTIMATORS[law] for law in laws}
    seen = set()
    for item in text.split(","):
        law, sep, spec = item.partition("=")
        law = law.strip()
        if not sep or law not in laws:
            raise UsageError(f"estimator option {text!r}: {item.strip()!r} is not CONTROLLER=SPEC with "
                             f"CONTROLLER one of {', '.join(laws)}; or give one SPEC for all")
        if law in seen:
            raise UsageError(f"estimator option {text!r}: {law} is given twice")
        seen.add(law)
        out[law] = canonical(spec)
    return out


def estimators_of(value, laws=control.LAWS) -> dict | None:
    """The {law: canonical spec} ``value`` chooses for ``laws``: None (each controller's default), an
    option's text (parse_estimator_option) or a {law: spec} dict (the laws it leaves out keep theirs)."""
    if value is None or isinstance(value, str):
        return None if value is None else parse_estimator_option(value, laws)
    if not isinstance(value, Mapping):
        raise UsageError(f"estimators = {value!r}: give a spec, a dict {{controller: spec}} or None")
    unknown = [law for law in value if law not in laws]
    if unknown:
        raise UsageError(f"estimators: {unknown[0]!r} is not one of the controllers run ({', '.join(laws)})")
    return {law: canonical(value[law]) if law in value else DEFAULT_ESTIMATORS[law] for law in laws}


def estimators_for(laws, chosen, dt) -> dict:
    """{law: canonical spec} of the estimator each of ``laws`` runs with at period ``dt``: the one
    ``chosen`` names (a {law: spec} dict, None for none), else the controller's default."""
    return {law: spec_of(make_estimator((chosen or {}).get(law) or DEFAULT_ESTIMATORS[law], dt)) for law in laws}
