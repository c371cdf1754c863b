"""sim://maglev: lockstep with the emulated rig, options and keyword overrides, determinism, hot-path cost."""
from __future__ import annotations

import gc

import pytest

from maglev import drivers
from maglev.drivers import DaqValueError
from maglev.drivers.rig import RigMap
from maglev.hil.params import PlantParams, SensorParams
from maglev.hil.truth import Truth


def test_lockstep_one_coil_write_is_one_period():
    with drivers.open_daq("sim://maglev?dt=0.002") as daq:
        assert daq.truth().t == 0.0
        codes = {daq.read_ai_code(0) for _ in range(5)}  # sample-and-hold: reads never advance
        assert len(codes) == 1 and daq.truth().t == 0.0
        daq.write_ao(1, 3.0)  # not the coil: no step
        assert daq.truth().t == 0.0
        for k in range(1, 4):
            daq.write_ao(0, 4.5)
            truth = daq.truth()
            assert isinstance(truth, Truth) and truth.t == pytest.approx(k * 0.002)
            assert truth.u_applied == 4.5
        assert daq.truth().h < 0.026  # full coil lifts the ball off the stand


def test_non_coil_ao_does_not_touch_the_plant():
    with drivers.open_daq("sim://maglev") as daq:
        daq.write_ao(0, 2.0)
        daq.write_ao(1, 2.5)
        truth = daq.truth()
        assert truth.t == 0.001 and truth.u_applied == pytest.approx(1638 * 5.0 / 4095, rel=1e-12)


def test_same_seed_same_codes_other_seed_other_codes():
    def run(seed):
        with drivers.open_daq(f"sim://maglev?seed={seed}") as daq:
            out = []
            for k in range(200):
                out.append(daq.read_ai_code(0))
                out.append(daq.read_ai_code(4))
                daq.write_ao(0, 3.0 + 0.001 * k)
            return out

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_url_options_and_keyword_overrides():
    daq = drivers.open_daq("sim://maglev?case=2&seed=3&dt=0.002", case=1, dt=None)
    assert (daq.emulator.case, daq.emulator.seed, daq.emulator.dt) == (1, 3, 0.002)
    daq.close()
    plant = PlantParams(h0=0.01)
    with drivers.open_daq("sim://maglev", plant=plant, sensor=SensorParams(noise_v=0.0)) as daq:
        assert daq.truth().h == 0.01
        assert daq.read_ai(0) == drivers.PCI1711.ai.to_phys(drivers.PCI1711.ai.from_phys(-2.6 + 2.0, 1), 1)
    with drivers.open_daq("sim://maglev?ai_channel=3&ao_channel=1", rig_map=RigMap(ai_channel=5)) as daq:
        assert (daq.sensor_channel, daq.coil_channel) == (3, 1)
        assert (daq.emulator.ai_channel, daq.emulator.ao_channel) == (3, 1)
        daq.write_ao(1, 1.0)
        assert daq.truth().t == 0.001


def test_rig_file_in_the_url_and_keywords_over_it(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("[plant]\nh0 = 0.02\n[sensor]\nnoise_v = 0.0\n[daq]\nai_channel = 2\nao_channel = 1\n")
    with drivers.open_daq(f"sim://maglev?rig={rig}") as daq:
        assert daq.truth().h == 0.02 and daq.sensor_channel == 2 and daq.coil_channel == 1
    with drivers.open_daq(f"sim://maglev?rig={rig}", plant=PlantParams(h0=0.015), ai_channel=4) as daq:
        assert daq.truth().h == 0.015 and daq.sensor_channel == 4 and daq.emulator.sensor_params.noise_v == 0.0


def test_a_higher_resolution_sensor_adc_changes_the_board_maxdata():
    with drivers.open_daq("sim://maglev", sensor=SensorParams(ai_bits=16)) as daq:
        assert daq.board.ai.maxdata == 65535
        code = daq.read_ai_code(0)
        assert 0 < code < 65535 and daq.read_ai(0) == -5.0 + code * 10.0 / 65535


@pytest.mark.parametrize("url,kwargs,match", [
    ("sim://elsewhere", {}, "unknown sim target 'elsewhere'; valid: maglev"),
    ("sim://maglev?case=3", {}, "disturbance case must be 0, 1 or 2, got 3"),
    ("sim://maglev?dt=-1", {}, "dt: must satisfy > 0"),
    ("sim://maglev", {"sensor": "loud"}, "sensor must be a maglev.hil.params.SensorParams"),
    ("sim://maglev", {"plant": 3}, "params must be a PlantParams"),
    ("sim://maglev", {"rig_map": {"ai_channel": 1}}, "rig_map must be a maglev.drivers.rig.RigMap"),
])
def test_bad_sim_options(url, kwargs, match):
    with pytest.raises(DaqValueError, match=match):
        drivers.open_daq(url, **kwargs)


def test_hot_path_allocates_no_container():
    """What a call costs is measured by maglev bench (driver_call_us); here, that it creates nothing."""
    with drivers.open_daq("sim://maglev") as daq:
        read, write = daq.read_ai, daq.write_ao
        gc.collect()
        gc.disable()
        try:
            before = gc.get_count()[0]
            for _ in range(1000):
                read(0)
                write(0, 2.0)
            grown = gc.get_count()[0] - before
        finally:
            gc.enable()
        assert grown < 5  # no container created per call (a noise block refill may add one)
