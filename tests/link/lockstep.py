"""The lockstep pattern the bit-exactness tests drive every link with, and its sim:// reference."""
from maglev import drivers


def drive(daq, n):
    """n periods of a fixed coil-command pattern: each period's (AI code, truth)."""
    out = []
    for k in range(n):
        daq.write_ao(0, 1.0 + 3.0 * ((k * 37) % 101) / 100.0)
        out.append((daq.read_ai_code(0), tuple(daq.truth())))
    return out


def reference(n):
    """drive() on the in-process rig, case 1, seed 0: what every link must give bit for bit."""
    with drivers.open_daq("sim://maglev?case=1&seed=0") as sim:
        return drive(sim, n)
