"""maglev.realtime.hilserve from plain values: what it refuses before anything is served, and the
realtime plant step it derives."""
from __future__ import annotations

import pytest

from maglev.cli import exit_status
from maglev.drivers.rig import RigFileError
from maglev.errors import UsageError
from maglev.hil.params import PlantParams
from maglev.realtime.hilserve import rig_factory, serve


@pytest.mark.parametrize("kw, what", [
    ({"plant_dt": 2e-3}, r"--plant-dt 0\.002: must be in \[1e-6, --dt\]"),
    ({"baud": 115200}, r"--baud: only for --link serial with --port"),
    ({"linger_s": -1.0}, r"--linger -1\.0: must be >= 0"),
    ({"fault": "drop=2"}, r"drop"),
    ({"rig": "no-such-rig"}, r"no such bundled rig"),
])
def test_bad_values_are_refused_before_serving(kw, what, capsys):
    with pytest.raises((UsageError, RigFileError), match=what) as ei:
        serve("serial", **kw)
    # a refusal of the user's input (exit status 2 at the command line), and no URL line
    assert exit_status(ei.value) == 2
    assert capsys.readouterr().out == ""


def test_realtime_integrates_on_the_plant_step_lockstep_on_the_period():
    assert PlantParams().substeps == 4                # RK4 steps of 0.25 ms per 1 ms period
    lock = rig_factory(mode="lockstep", dt=1e-3)(1)
    assert lock.dt == 1e-3 and lock.plant_params.substeps == 4
    half = rig_factory(mode="realtime", dt=1e-3, plant_dt=5e-4)(1)
    assert half.dt == 5e-4 and half.plant_params.substeps == 2     # still 0.25 ms steps
    fine = rig_factory(mode="realtime", dt=1e-3, plant_dt=1e-4)(1)
    assert fine.dt == 1e-4 and fine.plant_params.substeps == 1     # finer than asked: never zero
