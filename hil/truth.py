"""The emulator's truth record: its one field list, from which every form of it is made.

The truth is what the emulated rig knows and a real rig does not (the true h, the true lumped
uncertainty, ...), beside the data path: for the experiment's logger and scoring only, never for the
controller. It travels as Truth (in process), as wire.TruthMsg (serial: period + these fields as
float64, in this order), as the HIL_Truth_* CAN frames (one per field, in this order: can_codec) and
as the emulator's live tap datagram (these keys).
"""
from __future__ import annotations

from typing import NamedTuple

#: (field, its CAN signal in hil/maglev.dbc, its key in the live tap, unit), in wire order.
SCHEMA = (
    ("t", "T", "timestamp", "s"),
    ("h", "H", "h_true", "m"),
    ("h_dot", "HDot", "h_dot_true", "m/s"),
    ("delta_true", "DeltaTrue", "Delta_true", "m/s^2"),
    ("u_applied", "UApplied", "u_applied", "V"),
    ("d", "D", "disturbance", "m/s^2"),
)
FIELDS = tuple(row[0] for row in SCHEMA)
CAN_SIGNALS = tuple(row[1] for row in SCHEMA)
TAP_KEYS = tuple(row[2] for row in SCHEMA)
UNITS = dict((row[0], row[3]) for row in SCHEMA)


class Truth(NamedTuple("Truth", [(name, float) for name in FIELDS])):
    """The emulator's truth at a sample instant (beside the data path; for scoring only).

    u_applied is the voltage the plant received over the period that ended at t (after saturation);
    delta_true = the free-flight lumped uncertainty (Gamma_hat*u_applied^2 - Gamma*u_coil^2)/h^2 + d, the
    stops' contact forces excluded (MaglevRig.truth); d the disturbance at t.
    """

    __slots__ = ()

    def tap(self) -> dict:
        """The live tap's datagram fields (maglev.hil.tap)."""
        return dict(zip(TAP_KEYS, self))
