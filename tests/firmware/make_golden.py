"""Regenerate tests/firmware/golden/maglev_trace.npz. Run only when the controller's numbers are meant
to change, and say why in the commit:  .venv/bin/python tests/firmware/make_golden.py

The inputs are the measured positions of a closed-loop case 1 run of the proposed controller on the
emulated rig (sim://maglev, seed 0): lift-off from the stand, the 11 mm transient, then tracking
with 12-bit quantisation and sensor noise. Every trace replays these same samples open loop."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import golden  # noqa: E402
from maglev.experiment.core import run_controller  # noqa: E402

log = run_controller("proposed", case=golden.CASE, duration=golden.N_STEPS * golden.DT, dt=golden.DT, seed=0)
h = log[:, 2].copy()
traces = {name: golden.run_cpython(name, h) for name in golden.TRACES}
golden.GOLDEN.parent.mkdir(exist_ok=True)
np.savez_compressed(golden.GOLDEN, h=h, **traces)  # load() below needs h on disk
# The portable elementary functions (firmware_py/libm.py) give other bits than glibc's: a second set.
portable = golden.run_in_subprocess("portable")
np.savez_compressed(golden.GOLDEN, h=h, **traces, **{name + "@portable": t for name, t in portable.items()})
print(f"wrote {golden.GOLDEN}: {len(h)} steps, traces {', '.join(traces)}")
