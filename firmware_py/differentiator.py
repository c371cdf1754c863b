"""Velocity from quantised position: the rig measures h only.

Three estimators, one interface: ``step(h)`` returns the velocity estimate (the first call primes the
state and returns 0.0), ``reset()`` forgets the past, ``spec`` is the canonical text that builds the
same object again with ``make_estimator(spec, dt)``.

* ``FilteredDifference`` (``svf:HZ``): a critically damped second-order state-variable filter whose
  rate state is the velocity, i.e. the backward difference seen through that low-pass. Discretised
  exactly with the newest sample held over the period just ended (no added delay), so it is stable
  for any bandwidth; the price is a velocity scale error on ramps of about wT/48 (0.52 % at 40 Hz and
  1 ms). A first-order-hold discretisation removes that bias but adds half a sample of lag. Linear:
  quantisation steps become small smooth ramps.
* ``FirstOrderDifference`` (``fo:TAUms`` or ``fo:SECONDS``): the backward difference through a
  first-order low-pass of time constant tau, discretised exactly for a difference held over the
  period. One state, the cheapest; it passes more quantisation noise at a given lag than the SVF.
* ``Levant`` (``levant:L``): Levant's robust exact differentiator (2nd order), explicit Euler at dt.
  Exact for noise-free signals with |h'''| <= L, but its relay terms turn every 12 um quantisation
  step into a velocity burst whose size grows with L.

Which estimator each controller runs with is chosen by one procedure applied to every controller
alike (maglev.experiment.scan, ``maglev estimators scan``), not here.
"""
import math

from .libm import exp as _exp
from .libm import pw

VALID_FORMS = "svf:HZ (e.g. svf:40), fo:TAUms or fo:SECONDS (e.g. fo:5ms, fo:0.005), levant:L (e.g. levant:100)"


def _num_text(x):
    """Shortest of %g and repr that reads back to the same double (MicroPython has no shortest repr)."""
    s = "%g" % x
    return s if float(s) == x else repr(x)


class _Estimator:
    """State shared by the estimators: the last filtered position h and velocity v; the first sample
    only primes them (no difference exists yet)."""

    def reset(self):
        self.h = self.v = 0.0
        self.primed = False

    def _prime(self, h):
        self.h = h
        self.primed = True
        return 0.0


class FilteredDifference(_Estimator):
    def __init__(self, dt, cutoff_hz=40.0):
        if not (dt > 0.0 and cutoff_hz > 0.0):
            raise ValueError("FilteredDifference needs dt > 0 and cutoff_hz > 0, got dt=%r cutoff_hz=%r" % (dt, cutoff_hz))
        w = 2.0 * math.pi * cutoff_hz
        T = dt
        e = _exp(-w * T)
        # x' = A x + B h with A = [[0, 1], [-w^2, -2w]], B = [0, w^2]: exp(A T) and its ZOH input column.
        self.f11 = e * (1.0 + w * T)
        self.f12 = e * T
        self.f21 = -e * w * w * T
        self.f22 = e * (1.0 - w * T)
        self.g1 = 1.0 - self.f11
        self.g2 = -self.f21
        self.dt = dt
        self.cutoff_hz = cutoff_hz
        self.spec = "svf:" + _num_text(cutoff_hz)
        self.reset()

    def step(self, h):
        if not self.primed:
            return self._prime(h)
        x1, x2 = self.h, self.v
        self.h = self.f11 * x1 + self.f12 * x2 + self.g1 * h
        self.v = self.f21 * x1 + self.f22 * x2 + self.g2 * h
        return self.v


class FirstOrderDifference(_Estimator):
    """v' = ((h_k - h_{k-1})/dt - v)/tau with the difference held over the period:
    v_k = a v_{k-1} + (1 - a)(h_k - h_{k-1})/dt, a = e^{-dt/tau}."""

    def __init__(self, dt, tau):
        if not (dt > 0.0 and tau > 0.0):
            raise ValueError("FirstOrderDifference needs dt > 0 and tau > 0, got dt=%r tau=%r" % (dt, tau))
        self.a = _exp(-dt / tau)
        self.b = (1.0 - self.a) / dt
        self.dt = dt
        self.tau = tau
        ms = tau * 1000.0
        self.spec = "fo:" + (_num_text(ms) + "ms" if float(_num_text(ms)) / 1000.0 == tau else _num_text(tau))
        self.reset()

    def step(self, h):
        if not self.primed:
            return self._prime(h)
        self.v = self.a * self.v + self.b * (h - self.h)
        self.h = h
        return self.v


class Levant(_Estimator):
    """z0' = -2 L^(1/3) |z0-h|^(2/3) sgn + z1, z1' = -1.5 L^(1/2) |z1-z0'|^(1/2) sgn + z2,
    z2' = -1.1 L sgn(z2 - z1') (Levant 2003, second order)."""

    def __init__(self, dt, L=100.0):
        if not (dt > 0.0 and L > 0.0):
            raise ValueError("Levant needs dt > 0 and L > 0, got dt=%r L=%r" % (dt, L))
        self.dt = dt
        self.L = L
        self.spec = "levant:" + _num_text(L)
        self.k0 = 2.0 * pw(L, 1.0 / 3.0)
        self.k1 = 1.5 * pw(L, 0.5)
        self.k2 = 1.1 * L
        self.reset()

    def reset(self):
        self.a = 0.0
        _Estimator.reset(self)

    def step(self, h):
        if not self.primed:
            return self._prime(h)
        e0 = self.h - h
        ae0 = e0 if e0 >= 0.0 else -e0
        d0 = -self.k0 * pw(ae0, 2.0 / 3.0) * (1.0 if e0 > 0.0 else (-1.0 if e0 < 0.0 else 0.0)) + self.v
        e1 = self.v - d0
        ae1 = e1 if e1 >= 0.0 else -e1
        d1 = -self.k1 * pw(ae1, 0.5) * (1.0 if e1 > 0.0 else (-1.0 if e1 < 0.0 else 0.0)) + self.a
        e2 = self.a - d1
        d2 = -self.k2 * (1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else 0.0))
        dt = self.dt
        self.h += dt * d0
        self.v += dt * d1
        self.a += dt * d2
        return self.v


def _bad(spec, why):
    return ValueError("velocity estimator %r: %s; valid forms: %s" % (spec, why, VALID_FORMS))


def _positive(spec, text):
    try:
        x = float(text)
    except ValueError:
        raise _bad(spec, "%r is not a number" % (text,))
    if not (x > 0.0 and x - x == 0.0):     # x - x is NaN for inf and NaN
        raise _bad(spec, "the parameter must be a positive finite number, got %r" % (text,))
    return x


def make_estimator(spec, dt):
    """The estimator a spec names, for period ``dt`` (s). Case and surrounding spaces are ignored."""
    if not isinstance(spec, str):
        raise _bad(spec, "a spec is a string")
    parts = spec.strip().lower().split(":")
    if len(parts) != 2 or not parts[1]:
        raise _bad(spec, "expected KIND:PARAMETER")
    kind, arg = parts[0].strip(), parts[1].strip()
    if kind == "svf":
        return FilteredDifference(dt, _positive(spec, arg))
    if kind == "fo":
        if arg.endswith("ms"):
            return FirstOrderDifference(dt, _positive(spec, arg[:-2]) / 1000.0)
        return FirstOrderDifference(dt, _positive(spec, arg[:-1] if arg.endswith("s") else arg))
    if kind == "levant":
        return Levant(dt, _positive(spec, arg))
    raise _bad(spec, "unknown kind %r" % (kind,))


def spec_of(estimator):
    """The canonical spec of an estimator made here (what metrics record)."""
    try:
        return estimator.spec
    except AttributeError:
        raise ValueError("%s is not one of maglev.firmware.differentiator's estimators (no spec); valid forms: %s"
                         % (type(estimator).__name__, VALID_FORMS))
