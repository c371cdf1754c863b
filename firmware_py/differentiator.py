"""Velocity from quantised position (DESIGN.md 6.8): the rig measures h only.

Two candidates, same interface (``step(h)`` returns the velocity estimate and leaves the filtered
position in ``h`` and the velocity in ``v``):

* ``FilteredDifference``: a critically damped second-order low-pass whose internal rate state is the
  velocity, i.e. the backward difference seen through that filter. Discretised exactly with the
  newest sample held over the period just ended (no added delay), so it is stable for any bandwidth;
  the price is a velocity scale error on ramps of about wT/48 (0.52 % at 40 Hz and 1 ms, measured
  in tests/experiment/test_differentiator_choice.py). A first-order-hold discretisation removes that
  bias but adds half a sample of lag, which cost the baselines 25 % more tracking error in the
  closed loop. Linear: quantisation steps become small smooth ramps.
* ``Levant``: Levant's robust exact differentiator (2nd order), explicit Euler at dt. Exact for
  noise-free signals with |h'''| <= L, but its relay terms turn every 12 um quantisation step into a
  velocity burst whose size grows with L.

The choice (``FilteredDifference`` at 40 Hz) was made by measurement in the closed loop on the rig's
12-bit, 2 mV-noise sensor: ``maglev bench`` prints each candidate's tracking error and chattering
(``differentiator_closed_loop``), and tests/experiment/test_differentiator_choice.py holds it.
"""
import math

from firmware_py.libm import exp as _exp
from firmware_py.libm import pw


class FilteredDifference:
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
        self.h = 0.0
        self.v = 0.0
        self.primed = False

    def reset(self):
        self.h = self.v = 0.0
        self.primed = False

    def step(self, h):
        if not self.primed:
            self.h = h
            self.v = 0.0
            self.primed = True
            return 0.0
        x1, x2 = self.h, self.v
        self.h = self.f11 * x1 + self.f12 * x2 + self.g1 * h
        self.v = self.f21 * x1 + self.f22 * x2 + self.g2 * h
        return self.v


class Levant:
    """z0' = -2 L^(1/3) |z0-h|^(2/3) sgn + z1, z1' = -1.5 L^(1/2) |z1-z0'|^(1/2) sgn + z2,
    z2' = -1.1 L sgn(z2 - z1') (Levant 2003, second order)."""

    def __init__(self, dt, L=100.0):
        if not (dt > 0.0 and L > 0.0):
            raise ValueError("Levant needs dt > 0 and L > 0, got dt=%r L=%r" % (dt, L))
        self.dt = dt
        self.L = L
        self.k0 = 2.0 * pw(L, 1.0 / 3.0)
        self.k1 = 1.5 * pw(L, 0.5)
        self.k2 = 1.1 * L
        self.h = self.v = self.a = 0.0
        self.primed = False

    def reset(self):
        self.h = self.v = self.a = 0.0
        self.primed = False

    def step(self, h):
        if not self.primed:
            self.h = h
            self.v = self.a = 0.0
            self.primed = True
            return 0.0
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
