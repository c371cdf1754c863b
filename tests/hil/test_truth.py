"""One truth schema (maglev.hil.truth): the in-process record, the serial message, the CAN frames and
the live tap are all made from its field list, and keep the layouts they had."""
import struct

from maglev.hil import can_codec, can_load, truth, wire
from maglev.hil.rig import MaglevRig
from maglev.hil.truth import Truth


def test_every_form_has_the_fields_in_one_order():
    assert truth.FIELDS == ("t", "h", "h_dot", "delta_true", "u_applied", "d")
    assert Truth._fields == truth.FIELDS == wire.TruthMsg._fields[2:]
    assert wire.TruthMsg._fields[:2] == ("seq", "period")
    assert len(can_codec.ID_TRUTH) == len(truth.FIELDS)
    assert can_codec.TRUTH_SIGNALS == truth.CAN_SIGNALS == ("T", "H", "HDot", "DeltaTrue", "UApplied", "D")
    assert can_load.TRUTH_FRAMES == tuple(f"HIL_Truth_{s}" for s in truth.CAN_SIGNALS)


def test_the_serial_payload_is_the_period_and_a_float64_per_field():
    tr = Truth(1.25, 0.015, -0.5, 0.75, 3.5, -1.0)
    _, payload = wire.encode_payload(wire.TruthMsg(3, 9, *tr))
    assert payload == struct.pack("<I6d", 9, *tr)


def test_the_can_frames_carry_one_field_each_in_order():
    tr = Truth(1.25, 0.015, -0.5, 0.75, 3.5, -1.0)
    frames = can_codec.CanEncoder().truth(tr)
    assert [i for i, _ in frames] == list(can_codec.ID_TRUTH)
    assert [struct.unpack("<d", d)[0] for _, d in frames] == list(tr)


def test_the_live_tap_keeps_its_keys():
    rig = MaglevRig(case=1, seed=1)
    for _ in range(30):
        rig.step(4.0)
    tr = rig.truth
    assert tr.tap() == {"timestamp": tr.t, "h_true": tr.h, "h_dot_true": tr.h_dot, "u_applied": tr.u_applied,
                        "Delta_true": tr.delta_true, "disturbance": tr.d}
