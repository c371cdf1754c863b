"""Timing-jitter injection for the lockstep emulated rig: ``JitteredRig``, a ``MaglevRig`` whose
sampling instants and actuation delays are perturbed by a seeded distribution.

Period k has the nominal instant t_k = k*dt. In a real loop the controller's sample is taken a
little after t_k and its new voltage reaches the coil later still, on a slow link or a busy host
several periods later; here:

* the sample of period k is taken at s_k = t_k + delta_k (``sample_us`` spread, clipped to
  0.999*dt so each sample stays inside its own period);
* the voltage u_k written in period k takes effect at a_k = t_k + max(tau_k, delta_k)
  (``delay_us`` spread, clipped to MAX_DELAY_PERIODS periods); until then the older voltages keep
  the coil. The max keeps it causal (a write cannot act before the sample it answers), and the
  actuations keep their order (a_k >= a_(k-1): a first-in first-out transport, as a bus or a queue is).

One write integrates the plant from s_k to s_(k+1) over the sub-intervals between the actuation
instants that fall in it, each by ``MaglevPlant.step(volts, dt, t)`` (its RK4 with ``substeps``).
delta and tau are drawn independently per period:

    uniform   U[0, spread]
    gaussian  |N(0, spread)|  (half-normal with scale ``spread``: latencies are never negative)

The first sample (t = 0) is not delayed. ``rig.t`` is the actual sample instant s_k and ``rig.truth``
is the plant's truth there; the controller still computes with the nominal t_k, exactly as a real
loop that believes its timer. With both spreads 0 the rig is bit-for-bit the plain lockstep MaglevRig.

The delays come from their own PCG64 streams (``jitter_seed``), independent of the sensor noise, so
changing the spread never changes the noise sequence. They are drawn in blocks (no numpy per period).
"""
from __future__ import annotations

import math
import numbers

import numpy as np

from collections import deque

from .checks import seed as _seed
from .rig import MaglevRig

DISTRIBUTIONS = ("uniform", "gaussian")
_BLOCK = 4096
_MAX_FRACTION = 0.999      # of dt: the latest instant a delayed sample may fall on
MAX_DELAY_PERIODS = 100    # the longest actuation delay, in periods


def _spread(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value < 0:
        raise ValueError(f"JitteredRig: {name} must be a finite number of microseconds >= 0, got {value!r}")
    return float(value)


class _DelayStream:
    """Seeded delays in seconds, clipped to [0, cap], handed out one by one from blocks."""

    def __init__(self, rng, dist, spread_s, cap_s):
        self.rng = rng
        self.dist = dist
        self.spread = spread_s
        self.cap = cap_s
        self.buf = []
        self.i = 0

    def next(self):
        if self.spread == 0.0:
            return 0.0
        i = self.i
        if i >= len(self.buf):
            if self.dist == "uniform":
                x = self.rng.uniform(0.0, self.spread, _BLOCK)
            else:
                x = np.abs(self.rng.normal(0.0, self.spread, _BLOCK))
            self.buf = np.minimum(x, self.cap).tolist()
            i = 0
        self.i = i + 1
        return self.buf[i]


class JitteredRig(MaglevRig):
    """MaglevRig with jittered sampling instants and actuation delays (module docstring).

    Extra arguments: sample_us and delay_us (spreads in microseconds, default 0), dist
    ('uniform' or 'gaussian'), jitter_seed (non-negative int, default 0). Everything else as MaglevRig.
    """

    def __init__(self, *args, sample_us: float = 0.0, delay_us: float = 0.0, dist: str = "uniform",
                 jitter_seed: int = 0, **kwargs):
        self.sample_us = _spread("sample_us", sample_us)
        self.delay_us = _spread("delay_us", delay_us)
        if dist not in DISTRIBUTIONS:
            raise ValueError(f"JitteredRig: dist must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
        self.dist = dist
        self.jitter_seed = _seed("JitteredRig", jitter_seed, "jitter_seed")
        self._sample_delay = None   # set by reset, which MaglevRig.__init__ calls
        super().__init__(*args, **kwargs)

    def reset(self, seed: int | None = None, jitter_seed: int | None = None) -> None:
        """As MaglevRig.reset; the delay streams restart too (from ``jitter_seed`` if given)."""
        if jitter_seed is not None:
            self.jitter_seed = _seed("JitteredRig", jitter_seed, "jitter_seed")
        base = np.random.PCG64(self.jitter_seed)
        self._sample_delay = _DelayStream(np.random.Generator(base), self.dist, self.sample_us * 1e-6,
                                          _MAX_FRACTION * self.dt)
        self._act_delay = _DelayStream(np.random.Generator(np.random.PCG64(self.jitter_seed).jumped()),
                                       self.dist, self.delay_us * 1e-6, MAX_DELAY_PERIODS * self.dt)
        self._delta = 0.0          # delay of the held sample after its nominal instant
        self._u_prev = 0.0         # the voltage on the coil now
        self._pending = deque()    # (instant, volts) written but not yet acting, in order
        self.last_actuation = 0.0  # a_k of the last write, s
        super().reset(seed)

    def step(self, volts: float) -> None:
        """Queue ``volts`` to act at a_k; integrate to the next (delayed) sample instant through the
        actuations that fall before it; take the sample."""
        dt = self.dt
        k = self._k
        tk = k * dt
        d0 = self._delta
        tau = self._act_delay.next()
        a = tk + (tau if tau > d0 else d0)
        if a < self.last_actuation:
            a = self.last_actuation            # first in, first out
        d1 = self._sample_delay.next()
        k += 1
        pl = self.plant
        s = self.t
        if d1 == 0.0 and a == tk and not self._pending:
            pl.step(volts, dt, tk)             # the plain lockstep period, bit for bit
            self._u_prev = volts
            self.t = k * dt
        else:
            s1 = k * dt + d1
            pending = self._pending
            pending.append((a, volts))
            u = self._u_prev
            while pending and pending[0][0] <= s1:
                at, v = pending.popleft()
                if at > s:
                    pl.step(u, at - s, s)
                    s = at
                u = v
            pl.step(u, s1 - s, s)
            self._u_prev = u
            self.t = s1
        self.last_actuation = a
        self._delta = d1
        self._k = k
        self._sample()
