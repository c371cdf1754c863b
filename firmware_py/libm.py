"""Elementary functions of the step path: exp, log, pw (power), sin, cos.

Two sets with the same names. NATIVE is the platform's libm (``math``), the fastest on CPython.
PORTABLE is built from IEEE-754 +, -, *, / and the exact ``ldexp``/``frexp`` only, after fdlibm's
algorithms, so it gives the same bits on every IEEE double machine. Libms do not: MicroPython's
WebAssembly build differs from glibc by one ulp on about 0.05 % of exp/pow and 2.5 % of sin/cos
arguments (measured, tests/micropython), and one ulp in the observer's state is enough for a trace
to diverge bit-wise. A target that must reproduce the host's numbers exactly therefore runs PORTABLE,
and so does the host when it checks that target.

Selection happens once, at import: MicroPython always takes PORTABLE; CPython takes NATIVE unless the
environment variable MAGLEV_LIBM=portable is set.
"""
import math
import sys

_ldexp = math.ldexp
_frexp = math.frexp
_INF = float("inf")

# exp: fdlibm e_exp.c (|error| < 1 ulp).
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08


def p_exp(x):
    if x != x:
        return x
    if x > 709.782712893384:
        raise OverflowError("math range error")
    if x < -745.1332191019412:
        return 0.0
    k = int(x * _INV_LN2 + (0.5 if x >= 0.0 else -0.5))
    hi = x - k * _LN2_HI
    lo = k * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    return _ldexp(y, k)


# log: fdlibm e_log.c.
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_SQRT_HALF = 0.70710678118654752440


def p_log(x):
    if not x > 0.0:
        if x == 0.0:
            raise ValueError("math domain error")
        if x != x:
            return x
        raise ValueError("math domain error")
    if x == _INF:
        return x
    m, e = _frexp(x)            # x = m 2^e, 0.5 <= m < 1
    if m < _SQRT_HALF:
        m *= 2.0
        e -= 1
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    r = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7))) + w * (_LG2 + w * (_LG4 + w * _LG6))
    hfsq = 0.5 * f * f
    return e * _LN2_HI - ((hfsq - (s * (hfsq + r) + e * _LN2_LO)) - f)


def p_pw(x, y):
    """x ** y for x >= 0 (the step path raises only magnitudes to powers). Relative error about
    |y ln x| * 1.1e-16: below 1e-14 for every power the controllers take."""
    if x > 0.0:
        return p_exp(y * p_log(x))
    if x == 0.0:
        return 0.0 if y > 0.0 else (1.0 if y == 0.0 else _INF)
    raise ValueError("pw: negative base %r" % (x,))


# sin, cos: Cody-Waite reduction by pi/2 (fdlibm's three-part constants, good to |x| ~ 1e5 rad,
# ~ a day of reference time) and fdlibm's kernels on [-pi/4, pi/4].
_INV_PIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


def _ksin(x):
    z = x * x
    return x + z * x * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))


def _kcos(x):
    z = x * x
    r = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * r)


def _sin_quadrant(x, shift):
    """sin(x + shift * pi/2): the reduction and the quadrant in one place (cos is shift = 1)."""
    if not (-1e5 < x < 1e5):
        raise ValueError("portable sin/cos: |x| = %r rad is beyond the reduction's range (1e5)" % (x,))
    k = int(x * _INV_PIO2 + (0.5 if x >= 0.0 else -0.5))
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    n = (k + shift) & 3
    if n == 0:
        return _ksin(r)
    if n == 1:
        return _kcos(r)
    if n == 2:
        return -_ksin(r)
    return -_kcos(r)


def p_sin(x):
    return _sin_quadrant(x, 0)


def p_cos(x):
    return _sin_quadrant(x, 1)


def _portable_wanted():
    if sys.implementation.name == "micropython":
        return True
    import os
    choice = os.environ.get("MAGLEV_LIBM", "native")
    if choice not in ("native", "portable"):
        raise ValueError("MAGLEV_LIBM=%r: must be 'native' or 'portable'" % (choice,))
    return choice == "portable"


PORTABLE = _portable_wanted()
if PORTABLE:
    exp, log, pw, sin, cos = p_exp, p_log, p_pw, p_sin, p_cos
else:
    exp, log, pw, sin, cos = math.exp, math.log, math.pow, math.sin, math.cos
NAME = "portable" if PORTABLE else "native"
