"""Validated gains, initial states and presets (Tables 1 and 2), and the factories that turn them into
step-path objects.

This module is host-side configuration: it uses dataclasses and is never imported by the step path
(maglev.firmware.control / observer / fmath / differentiator / reference), which takes plain numbers, so
the step stays portable to MicroPython. Names follow the paper's symbols with their subscripts.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping

from . import control
from .fmath import epsilon_of


class GainError(ValueError):
    """A gain or initial state violates the paper's conditions, or a key is unknown."""


def _check(cls_name: str, name: str, value: Any, cond: str) -> None:
    ok_number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok_number:
        raise GainError(f"{cls_name}.{name} = {value!r}: must be a finite number ({cond})")
    ok = {
        "> 0": value > 0,
        ">= 0": value >= 0,
        "0 < x < 1": 0 < value < 1,
        "> 1": value > 1,
        "finite": True,
    }[cond]
    if not ok:
        text = cond.replace("x", name) if "x" in cond else f"{name} {cond}"
        raise GainError(f"{cls_name}.{name} = {value!r} violates the condition {text}")


class _Gains:
    """Shared machinery: per-field conditions, strict from_dict, replace."""

    _conditions: dict[str, str] = {}

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            cond = self._conditions.get(f.name)
            if cond is not None:
                _check(type(self).__name__, f.name, getattr(self, f.name), cond)
        self._check_more()

    def _check_more(self) -> None:
        pass

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any], base: "_Gains | None" = None):
        names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
        unknown = sorted(set(mapping) - set(names))
        if unknown:
            raise GainError(f"unknown {cls.__name__} key(s) {', '.join(map(repr, unknown))}; valid keys: {', '.join(names)}")
        start = base if base is not None else cls()
        return dataclasses.replace(start, **dict(mapping))  # type: ignore[type-var]

    def replace(self, **changes: Any):
        return self.from_dict(changes, base=self)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)  # type: ignore[call-overload]


def _exp_guard(owner: str, rate_name: str, rate: float, eps: float) -> None:
    # The sigmoids evaluate e^{rate*eps} at |x| = 0; keep it a finite double.
    if rate * eps > 700.0:
        raise GainError(f"{owner}: {rate_name}*epsilon = {rate * eps:.4g} > 700 overflows e^(.); lower {rate_name} or beta/alpha")


@dataclass(frozen=True)
class ProposedGains(_Gains):
    """Proposed law: surface (19), reaching law (26), observer (11)-(12), adaptive law (17)-(18),
    and the initial states the paper leaves open (docs/paper-notes.md, item 7). Defaults are Table 2 (maglev).
    The (11) gains alpha3..omega3 are validated and kept for the record, but reach no output: (11)'s
    N3 term cancels in the observer's varpi (firmware_py/control.py)."""

    alpha1: float = 5.0
    beta1: float = 5.0
    eta1: float = 0.2
    mu1: float = 1.4
    omega1: float = 0.8
    alpha2: float = 50.0
    beta2: float = 10.0
    phi2: float = 1.6
    lambda2: float = 0.8
    alpha3: float = 2.0
    beta3: float = 2.0
    eta3: float = 0.8
    mu3: float = 1.2
    omega3: float = 0.8
    alpha4: float = 3.0
    beta4: float = 3.0
    eta4: float = 0.8
    mu4: float = 1.2
    omega4: float = 0.8
    delta0: float = 2.0
    delta_d: float = 5.0
    psi0: float = 0.5
    rho: float = 4.0
    k0: float = 0.8
    k1: float = 0.6
    kappa: float = 0.8
    theta: float = 0.7
    # Initial states. Delta*(0) = k1 makes psi(0) = 0 with xi(0) = 0: the adaptive law starts at rest.
    delta_star0: float = 0.6
    delta_hat0: float = 0.0
    delta1_0: float = 0.0
    xi0: float = 0.0
    observer_form: str = "proof"

    _conditions = {
        **{k: "> 0" for k in ("alpha1", "beta1", "eta1", "mu1", "alpha2", "beta2", "alpha3", "beta3", "eta3",
                              "mu3", "alpha4", "beta4", "eta4", "mu4", "delta0", "delta_d", "rho", "k0", "k1",
                              "kappa", "theta")},
        **{k: "0 < x < 1" for k in ("omega1", "omega3", "omega4", "lambda2")},
        "phi2": "> 1",
        "psi0": ">= 0",
        "delta_star0": ">= 0",
        "delta1_0": ">= 0",
        "delta_hat0": "finite",
        "xi0": "finite",
    }

    def _check_more(self) -> None:
        if self.observer_form not in ("proof", "literal"):
            raise GainError(f"ProposedGains.observer_form = {self.observer_form!r}: must be 'proof' or 'literal'")
        for i in (1, 3, 4):
            a, b, eta, mu, w = (getattr(self, f"{n}{i}") for n in ("alpha", "beta", "eta", "mu", "omega"))
            eps = epsilon_of(a, b, w)
            _exp_guard("ProposedGains", f"eta{i}", eta, eps)
            _exp_guard("ProposedGains", f"mu{i}", mu, eps)


@dataclass(frozen=True)
class Nftsmc1Gains(_Gains):
    """NFTSMC1 (38)/(47): linear-plus-power surface, Lambda s + (Delta* + nu) sgn(s). Table 2."""

    alpha: float = 5.0
    beta: float = 5.0
    omega: float = 0.8
    Lambda: float = 50.0
    delta_star: float = 5.0
    nu: float = 0.1

    _conditions = {"alpha": "> 0", "beta": "> 0", "omega": "0 < x < 1", "Lambda": "> 0",
                   "delta_star": "> 0", "nu": "> 0"}


@dataclass(frozen=True)
class Nftsmc2Gains(_Gains):
    """NFTSMC2 (39)/(48): the logistic surface of (19) with Lambda s + (Delta* + nu) sgn(s). Table 2."""

    alpha: float = 5.0
    beta: float = 5.0
    eta: float = 0.2
    mu: float = 1.4
    omega: float = 0.8
    Lambda: float = 50.0
    delta_star: float = 5.0
    nu: float = 0.1

    _conditions = {"alpha": "> 0", "beta": "> 0", "eta": "> 0", "mu": "> 0", "omega": "0 < x < 1",
                   "Lambda": "> 0", "delta_star": "> 0", "nu": "> 0"}

    def _check_more(self) -> None:
        eps = epsilon_of(self.alpha, self.beta, self.omega)
        _exp_guard("Nftsmc2Gains", "eta", self.eta, eps)
        _exp_guard("Nftsmc2Gains", "mu", self.mu, eps)


@dataclass(frozen=True)
class MaglevModel(_Gains):
    """The controller's nominal maglev model (40)-(41) and its actuator limit."""

    gamma_hat: float = 1.36884e-3
    g: float = 9.81
    u_max: float = 4.5

    _conditions = {"gamma_hat": "> 0", "g": "> 0", "u_max": "> 0"}


# Presets: Table 2 is the maglev experiment (IV.B), Table 1 the manipulator simulation (IV.A).
TABLE2 = {
    control.PROPOSED: ProposedGains(),
    control.NFTSMC1: Nftsmc1Gains(),
    control.NFTSMC2: Nftsmc2Gains(),
}
TABLE1 = {
    control.PROPOSED: ProposedGains(
        alpha1=5.0, beta1=5.0, eta1=0.9, mu1=1.2, omega1=0.8,
        alpha2=5.0, beta2=5.0, phi2=1.7, lambda2=0.6,
        alpha3=6.0, beta3=6.0, eta3=0.9, mu3=1.2, omega3=0.7,
        alpha4=6.0, beta4=6.0, eta4=0.9, mu4=1.2, omega4=0.7,
        delta0=5.0, delta_d=20.0, psi0=0.7, rho=4.0, k0=0.4, k1=3.0, kappa=0.9, theta=0.7,
        delta_star0=3.0),
    control.NFTSMC1: Nftsmc1Gains(alpha=5.0, beta=5.0, omega=0.8, Lambda=5.0, delta_star=13.0, nu=0.1),
    control.NFTSMC2: Nftsmc2Gains(alpha=5.0, beta=5.0, eta=0.9, mu=1.2, omega=0.8, Lambda=5.0,
                                  delta_star=13.0, nu=0.1),
}
GAIN_CLASSES = {control.PROPOSED: ProposedGains, control.NFTSMC1: Nftsmc1Gains, control.NFTSMC2: Nftsmc2Gains}


def _check_law(law: str) -> None:
    if law not in control.LAWS:
        raise GainError(f"unknown controller {law!r}; valid: {', '.join(control.LAWS)}")


def _check_dt(dt: Any) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
        raise GainError(f"dt = {dt!r} violates the condition dt > 0 (seconds)")
    return float(dt)


def axis_spec(law: str, gains: Any, dt: float) -> tuple:
    """The plain-number description of one axis that maglev.firmware.control.build_axis turns into an
    object (the same numbers on every target, MicroPython included)."""
    _check_law(law)
    expected = GAIN_CLASSES[law]
    if not isinstance(gains, expected):
        raise GainError(f"{law} needs {expected.__name__}, got {type(gains).__name__}")
    dt = _check_dt(dt)
    g = gains
    if law == control.PROPOSED:
        surface = (g.alpha1, g.beta1, g.eta1, g.mu1, g.omega1, epsilon_of(g.alpha1, g.beta1, g.omega1))
        # (11)'s gains are not passed: its N3 term cancels in varpi (firmware_py/control.py).
        obs = (g.alpha4, g.beta4, g.eta4, g.mu4, g.omega4, epsilon_of(g.alpha4, g.beta4, g.omega4),
               g.delta0, g.delta_d, g.psi0, g.rho, g.k0, g.k1, g.kappa, g.theta)
        form = control.LITERAL if g.observer_form == "literal" else control.PROOF
        return ("nftsm", (dt, surface, obs, form, (g.alpha2, g.beta2, g.phi2, g.lambda2), 0.0, 0.0,
                          (g.delta_star0, g.delta_hat0, g.delta1_0, g.xi0)))
    if law == control.NFTSMC1:
        return ("linear", ((g.alpha, g.beta, g.omega), g.Lambda, g.delta_star + g.nu))
    surface = (g.alpha, g.beta, g.eta, g.mu, g.omega, epsilon_of(g.alpha, g.beta, g.omega))
    return ("nftsm", (dt, surface, None, control.PROOF, (1.0, 1.0, 2.0, 0.5), g.Lambda, g.delta_star + g.nu))


def make_axis(law: str, gains: Any, dt: float):
    """One axis of ``law`` (maglev.firmware.control.NftsmAxis or LinearAxis) with ``gains``."""
    return control.build_axis(axis_spec(law, gains, dt))


def make_maglev_controller(law: str, dt: float, gains: Any = None, model: MaglevModel | None = None,
                           observer_form: str | None = None) -> control.MaglevController:
    """A maglev controller with the Table 2 preset unless ``gains`` is given."""
    _check_law(law)
    gains = TABLE2[law] if gains is None else gains
    if observer_form is not None:
        if law != control.PROPOSED:
            raise GainError(f"observer_form applies to the proposed law only, not {law}")
        gains = gains.replace(observer_form=observer_form)
    model = MaglevModel() if model is None else model
    return control.MaglevController(law, make_axis(law, gains, dt), _check_dt(dt), model.gamma_hat, model.g, model.u_max)


def make_arm_controller(law: str, dt: float, n: int = 3, gains: Any = None) -> control.ArmController:
    """An n-axis manipulator controller with the Table 1 preset (same gains on every axis)."""
    _check_law(law)
    if not isinstance(n, int) or n < 1:
        raise GainError(f"n = {n!r}: the number of axes must be a positive integer")
    gains = TABLE1[law] if gains is None else gains
    return control.ArmController(law, [make_axis(law, gains, dt) for _ in range(n)], _check_dt(dt))
