"""The CAN link's bus load: the DBC's worst-case bit count of one control period (docs/protocol.md's
tables, written by tools/dev/protocol_doc). Arithmetic for the documentation; no link uses it.
"""
from __future__ import annotations

from .dbc import database
from .truth import CAN_SIGNALS

# Frames each control period puts on the bus, by message, with one AI channel: lockstep answers the
# coil command; realtime adds the conversion request. HIL_Status comes on top, at its cycle time.
PERIOD_FRAMES = {"lockstep": ("HIL_Command", "HIL_Sample"),
                 "realtime": ("HIL_Control", "HIL_Command", "HIL_Sample")}
TRUTH_FRAMES = tuple(f"HIL_Truth_{s}" for s in CAN_SIGNALS)


def frame_bits(dlc: int, stuffing: bool = True) -> int:
    """Bits of one classic CAN base frame (11-bit id) with `dlc` data bytes, intermission included.

    47 + 8 dlc bits unstuffed: SOF, id, RTR, IDE, r0, DLC, data, CRC (34 + 8 dlc bits, the part bit
    stuffing applies to), CRC delimiter, ACK slot and delimiter, 7 EOF, 3 intermission. Worst-case
    stuffing adds one bit per 4 after the first of those 34 + 8 dlc (the bound of Davis et al., 2007)."""
    n = 34 + 8 * dlc
    return 13 + n + ((n - 1) // 4 if stuffing else 0)


def bus_load(mode: str, truth: bool, rate_hz: float = 1000.0, bitrate: float = 1e6) -> dict:
    """One control period's traffic from the DBC: frames, bits (nominal and worst-case stuffing),
    and what they need at `rate_hz` against `bitrate`."""
    db = database()
    names = PERIOD_FRAMES[mode] + (TRUTH_FRAMES if truth else ())
    msgs = [db.get_message_by_name(n) for n in names]
    status = db.get_message_by_name("HIL_Status")
    status_per_period = 1.0 / (status.cycle_time * 1e-3 * rate_hz)
    nominal = sum(frame_bits(m.length, False) for m in msgs) + status_per_period * frame_bits(status.length, False)
    worst = sum(frame_bits(m.length) for m in msgs) + status_per_period * frame_bits(status.length)
    return {"mode": mode, "truth": truth, "frames": len(msgs) + status_per_period,
            "bits_nominal": nominal, "bits_worst": worst,
            "mbit_s_nominal": nominal * rate_hz / 1e6, "mbit_s_worst": worst * rate_hz / 1e6,
            "load_worst": worst * rate_hz / bitrate}
