"""maglev.bench.link_profile: the one-process round trips that profiles and instruction counts are taken on."""
from __future__ import annotations

import pytest

from maglev.bench import link_profile


@pytest.mark.parametrize("kind", ["serial", "can"])
def test_each_write_is_one_lockstep_period_answered_in_the_same_call(kind):
    emu, daq = link_profile.open_pair(kind)
    try:
        k0 = emu.k
        for i in range(1, 21):
            daq.write_ao(daq.coil_channel, 1.0 + 0.05 * i)
            assert emu.k == k0 + i and daq._period == emu.k   # the answer is in before write_ao returns
        assert abs(emu.rig.ao_out_volts[emu.rig.ao_channel] - 2.0) < 5e-3   # the last command reached the plant
        assert emu.link.peer_errors() == 0 and daq.stats["timeouts"] == 0
    finally:
        daq.close()
        emu.link.close()


def test_main_prints_the_cost_per_round_trip(capsys):
    assert link_profile.main(["serial", "5"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("serial: 5 round trips, user ") and "per round trip (both sides)" in out
