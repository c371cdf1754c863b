"""The real-time path on a host: the loop against a DAQ and what measures it.

session           the real-time session of ``maglev run``: Session, its outputs, its progress line
logstream         the streamed log: a writer process drains the period's ring to the CSV
jitter            the loop's timing on this machine, and the lockstep sweep of injected jitter
rtsetup           best-effort SCHED_FIFO, mlockall, timer slack, CPU affinity of a host process
hilserve          the emulated rig served over a serial or CAN link (what ``maglev hil serve`` runs)
emulator_process  ``maglev hil serve`` as a child process: spawn, read its URL, stop (one policy)
linkbench         the links' round trip against spawned emulators, and a raw pty's
soak              many realtime runs against realtime emulators, as counts; an emulator nobody reads
rsswatch          the resident memory of a command's process tree over a long run (python -m ...rsswatch)
"""
