"""Independent, vectorised numpy transcriptions of the paper's equations, written from the printed
formulas (e^{...} as printed, no stable rewriting), used as the reference in the firmware tests."""
import numpy as np


def sig(x, p):
    return np.abs(x) ** p * np.sign(x)


def eps(a, b, w):
    return (b / a) ** (1.0 / (1.0 - w))


def rate7(q, a, b, eta, mu, w):
    """Right-hand side of (7) without the minus sign (= N3 of 11, N4 of 12)."""
    e = eps(a, b, w)
    return 2 * a / (1 + np.exp(-eta * (np.abs(q) - e))) * q + 2 * b / (1 + np.exp(mu * (np.abs(q) - e))) * sig(q, w)


def surface19(xe, xed, a, b, eta, mu, w):
    e = eps(a, b, w)
    return xed + 2 * a / (1 + np.exp(-eta * (np.abs(xe) - e))) * xe + 2 * b / (1 + np.exp(mu * (np.abs(xe) - e))) * sig(xe, w)


def terms22(xe, xed, a, b, eta, mu, w):
    """(22) without x_e'': the four terms in x_e'."""
    e = eps(a, b, w)
    E1 = np.exp(-eta * (np.abs(xe) - e))
    E2 = np.exp(mu * (np.abs(xe) - e))
    return (2 * a / (1 + E1) * xed
            + 2 * a * eta * xed * np.sign(xe) * E1 / (1 + E1) ** 2 * xe
            + 2 * b * w / (1 + E2) * np.abs(xe) ** (w - 1) * xed
            - 2 * b * mu * xed * E2 / (1 + E2) ** 2 * np.abs(xe) ** w)


def surface47(xe, xed, a, b, w):
    return xed + a * xe + b * sig(xe, w)


def terms47(xe, xed, a, b, w):
    return (a + b * w * np.abs(xe) ** (w - 1)) * xed


def reach26(s, a2, b2, phi, lam):
    eta2 = (phi + 1) / 2 + (phi - 1) * np.sign(np.abs(s) - 1) / 2
    mu2 = (phi + lam) / 2 + (phi - lam) * np.sign(np.abs(s) - 1) / 2
    return a2 * sig(s, eta2) + b2 * sig(s, mu2)


def fal18(e, kappa, theta):
    return np.where(np.abs(e) > theta, np.abs(e) ** kappa * np.sign(e), e / theta ** (1 - kappa))
