"""Lockstep round trips of a HIL link with the driver and the emulator in one process and one thread,
for profiles and instruction counts: what `maglev bench` (link_rtt_us) times across two processes,
without the scheduler in the figures.

    python -m maglev.bench.link_profile serial 2000              # CPU per round trip, both sides together
    python -m maglev.bench.link_profile can 2000 --profile       # cProfile, sorted by own time
    valgrind --tool=callgrind --callgrind-out-file=/dev/null python -m maglev.bench.link_profile can 2000
        # instructions: run it with 0 and with N round trips; (Ir(N) - Ir(0)) / N is one round trip

Each round trip is the driver's write_ao on the coil (hil-serial, or hil-can over slcan with
direct=1, truth=0 as in bench_link) through a real pty: the driver's wait for the sample first lets
the emulator take one loop turn on what arrived, then reads the answer. Both sides run their own
code; only the emulator's select loop (Emulator.run) is replaced by that one turn.
"""
from __future__ import annotations

import argparse
import os
import select
import sys
import time

WARMUP = 200


def open_pair(kind: str):
    """(emulator, driver) of a lockstep rig (case 1, seed 0) over a fresh pty, in this process."""
    from maglev.drivers.hil_can import HilCanDAQ
    from maglev.drivers.hil_serial import HilSerialDAQ
    from maglev.hil.emulator import Emulator
    from maglev.hil.faults import Faults
    from maglev.hil.links import open_link
    from maglev.hil.rig import MaglevRig

    link = open_link(kind, None, Faults(None, seed=0))
    emu = Emulator(lambda case: MaglevRig(case=case, seed=0, dt=1e-3), link, case=1)
    fd = link.fileno()
    emu.send_status()
    link.flush(time.monotonic())
    base = HilSerialDAQ if kind == "serial" else HilCanDAQ

    class Pumped(base):
        def _poll(self, timeout: float) -> None:
            # The emulator's turn, when our bytes reached it, before the driver looks for the answer.
            if select.select([fd], [], [], min(max(timeout, 0.0), 0.01))[0]:
                emu.turn(time.monotonic(), True)
            super()._poll(timeout)

    target = link.url.partition(":")[2]
    return emu, Pumped(target, timeout=1.0, truth=False)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m maglev.bench.link_profile", description=__doc__.split("\n\n")[0])
    p.add_argument("link", choices=("serial", "can"))
    p.add_argument("n", type=int, help="round trips after the warm-up (0: the warm-up only)")
    p.add_argument("--profile", action="store_true", help="print cProfile's top 30 by own time")
    args = p.parse_args(argv)
    if args.n < 0:
        p.error("n must be >= 0")
    emu, daq = open_pair(args.link)
    try:
        coil, write = daq.coil_channel, daq.write_ao
        for _ in range(WARMUP):
            write(coil, 1.0)

        def run():
            for _ in range(args.n):
                write(coil, 1.0)

        if args.profile:
            import cProfile
            import pstats

            prof = cProfile.Profile()
            prof.runcall(run)
            pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(30)
        else:
            t0 = os.times()
            run()
            t1 = os.times()
            n = max(args.n, 1)
            print(f"{args.link}: {args.n} round trips, user {(t1.user - t0.user) / n * 1e6:.1f} us, "
                  f"system {(t1.system - t0.system) / n * 1e6:.1f} us per round trip (both sides)")
    finally:
        daq.close()
        emu.link.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
