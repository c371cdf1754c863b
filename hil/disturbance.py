"""The external disturbance d(t) of the paper's two test cases (eqs 42, 44), added to h''.

Case 0 is none, case 1 eq (42), case 2 eq (44); each switches on at its onset (stage 2 begins).
"""
from __future__ import annotations

import math
import numbers

#: The base angular frequency pi/10 rad/s: every term of both cases is a harmonic of it.
W1 = math.pi / 10.0

#: When each case's disturbance switches on (stage 2 begins), in s: a property of the case.
DISTURBANCE_ONSET_S = {0: None, 1: 20.0, 2: 20.0}


def disturbance(case: int, t: float, t_switch: float = DISTURBANCE_ONSET_S[1], scale: float = 1.0) -> float:
    """External disturbance d(t) in m/s^2, added to h''; zero before t_switch (stage 1); ``scale``
    times the paper's amplitude (PlantParams.disturbance_scale)."""
    if case == 1:
        return (2.0 * scale) * math.sin(math.pi * t / 5.0) if t >= t_switch else 0.0  # eq (42)
    if case == 2:
        if t < t_switch:
            return 0.0
        return scale * (math.sin(math.pi * t / 10.0) + 0.8 * math.sin(math.pi * t / 5.0)
                        + 0.8 * math.sin(2.0 * math.pi * t / 5.0))  # eq (44)
    if case == 0:
        return 0.0
    raise ValueError(f"disturbance case must be 0, 1 or 2, got {case!r}")


def check_case(case) -> int:
    if isinstance(case, bool) or not isinstance(case, numbers.Integral) or case not in (0, 1, 2):
        raise ValueError(f"disturbance case must be 0, 1 or 2, got {case!r}")
    return int(case)
