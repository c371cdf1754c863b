"""Reference trajectories with analytic first and second derivatives: eqs (43) and (45) (metres)."""
import math

from .libm import cos as _cos
from .libm import sin as _sin

_PI = math.pi


class Reference:
    """``eval(t)`` returns h_r and leaves h_r' and h_r'' in ``rd`` and ``rdd`` (no allocation)."""

    def __init__(self, case):
        if case not in (1, 2):
            raise ValueError("reference case must be 1 (eq 43) or 2 (eq 45), got %r" % (case,))
        self.case = case
        self.mean = 0.015
        self.amp = 0.0025
        self.w = _PI / 10.0 if case == 1 else 7.0 * _PI / 50.0
        self.r = self.rd = self.rdd = 0.0

    def eval(self, t):
        a, w = self.amp, self.w
        if self.case == 1:
            sn = _sin(w * t)                      # (43): 15 + 2.5 sin(pi t/10) mm
            self.r = self.mean + a * sn
            self.rd = a * w * _cos(w * t)
            self.rdd = -a * w * w * sn
        else:
            cs = _cos(w * t)                      # (45): 15 + 2.5 cos(7 pi t/50) mm
            self.r = self.mean + a * cs
            self.rd = -a * w * _sin(w * t)
            self.rdd = -a * w * w * cs
        return self.r
