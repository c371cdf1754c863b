"""Processor-in-the-loop: the firmware, on MicroPython, closes the loop against the emulated rig over
a serial link; the PC relays and records (``maglev pil``, ``maglev firmware bundle``; the command
line is maglev.cli.pil and maglev.cli.firmware).

    maglev hil serve --link serial --mode lockstep   <-pty->   relay (this process)   <-tty->   target
                                                               Truth kept             LOG, REPORT kept

The target (firmware_py/target.py, from the bundle of ``maglev firmware bundle``) runs on the
WebAssembly stand-in (standin/standin.mjs under Node, its link bridged to a pty the relay's process
makes) or on a board at ``--port`` (uploaded with mpremote, the link on its USB serial port). The
relay passes the wire protocol through unchanged both ways and takes out what is its own: the
emulator's Truth of each period and the target's LOG row of each period and final REPORT. Each LOG
row joined with the Truth of its period is the experiment's log row
(maglev.firmware.period.LOG_COLUMNS); metrics.json, the CSV and the figures are written by
maglev.experiment.core's own functions. In lockstep nothing depends on timing, so the run is bit for
bit ``MAGLEV_LIBM=portable maglev experiment`` (the portable libm is what MicroPython runs).

    bundle    the files a board needs: the .mpy modules, the frozen config, main.py
    runtime   the stand-in: MicroPython's npm runtime under Node, and its command
    relay     the relay between the emulator and the target, and the log it records
    run       a run's processes (emulator, target, relay) and its outputs
    bench     the target's cost per period under the stand-in (``maglev pil --bench``)
"""
