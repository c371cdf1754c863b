"""maglev check --daq URL [--rig FILE] [--all]: the first thing to run on a real rig.

Opens the DAQ, reads the position sensor's AI channel (code, volts, and metres through the rig's
calibration, checked against the safety window), writes 0 V to the coil and closes (which drives every
output to 0 V again). With --all it also reads every other AI channel and the DI lines. Exit 0 when
the sensor reads inside its range and the safety window; otherwise one line on stderr and exit 1.
"""
from __future__ import annotations

import argparse

from maglev.drivers import DaqRangeError, DaqValueError, open_daq
from maglev.errors import refused_before_run
from maglev.options import daq_url
from maglev.config.rigfile import bundled_rigs, load_rig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--daq", required=True, type=daq_url, metavar="URL",
                        help="DAQ URL: sim://maglev, comedi:/dev/comedi0, hil-serial:PORT, "
                             "hil-can:INTERFACE:CHANNEL")
    parser.add_argument("--rig", default=None, metavar="FILE",
                        help="rig TOML file, or a bundled rig's name (" + ", ".join(bundled_rigs())
                             + "); default: the built-in defaults")
    parser.add_argument("--all", action="store_true", help="also read every other AI channel and the DI lines")


def main(args: argparse.Namespace) -> int:
    rig = load_rig(args.rig)
    with refused_before_run():   # a bad option of the URL is refused here (exit status 2)
        daq = open_daq(args.daq, rig=rig)
    cal, safety = rig.calibration, rig.safety
    with daq:
        s, c = daq.sensor_channel, daq.coil_channel
        print(f"{daq.url}: {daq.board.name} ({type(daq).__name__})")
        code = daq.read_ai_code(s)
        rng = daq.ai_range(s)
        where = f"AI {s:<2} sensor  code {code:4d}"
        problem = None
        try:
            volts = daq.ai_volts(s, code)
        except DaqRangeError as exc:
            print(f"  {where}  OUT OF RANGE ({rng}, {daq.ai_aref(s)})")
            problem = exc
        else:
            h = cal.metres(volts)
            inside = safety.h_in_window(h)
            window = f"{safety.h_min_m * 1e3:g}..{safety.h_max_m * 1e3:g} mm"
            print(f"  {where}  {volts:+8.4f} V ({rng}, {daq.ai_aref(s)})  h = {h * 1e3:7.3f} mm  "
                  + ("inside" if inside else "OUTSIDE") + f" the safety window {window}")
            if not inside:
                problem = DaqValueError(
                    f"AI {s}: {volts:+.4f} V -> h = {h * 1e3:.3f} mm is outside the safety window {window}: "
                    f"check the sensor wiring and the [calibration] of the rig file")
        if args.all:
            for ch in range(daq.board.ai.n_channels):
                if ch != s:
                    k = daq.read_ai_code(ch)
                    r = daq.ai_range(ch)
                    text = (f"{daq.ai_volts(ch, k):+8.4f} V" if 0 < k < daq.board.ai.maxdata
                            else "OUT OF RANGE")
                    print(f"  AI {ch:<2}         code {k:4d}  {text} ({r})")
            print(f"  DI lines       0x{daq.read_di():04X}")
        daq.write_ao(c, 0.0)
        print(f"  AO {c:<2} coil    wrote 0 V ({daq.ao_range(c)}): coil off")
    if problem is not None:
        raise problem
    print("ok")
    return 0
