"""The live scope of a run (or of the emulator's truth), and the tap that feeds it (``maglev scope``,
``maglev run --scope`` / ``--tap``; the command line is maglev.cli.scope).

The stream is JSON over UDP, one flat object per datagram with a ``timestamp`` in seconds (maglev.hil.tap),
which PlotJuggler's UDP server reads as it is. A run's objects carry the log's columns by their CSV
names, plus ``e`` (the tracking error the metrics score: true h - h_r where the rig has a truth,
measured h - h_r on a real card) and ``period_error_us`` (the slot's start minus its deadline, as in
timing.json); the emulator's carry its truth (h_true, h_dot_true, u_applied, Delta_true,
disturbance). docs/scope.md has the fields, the PlotJuggler set-up and the design.

Nothing of this runs in the control period. The period already writes each row to the log's shared
ring (maglev.realtime.logstream), and the executive stores each slot's period error beside it; the publisher is
a process of its own that maps the same memory read-only, takes the new rows every TAP_S, and sends
every row due at the stream's rate (200 per second by default). The viewer is another process: it
binds the port, drains it before each frame and draws at FPS frames/s with blitting, the axes and
their limits drawn only when the data leaves them (or has shrunk inside them for a while).

    stream   the format: tap URLs (Target), the object of a log row
    tap      the publisher process beside the log writer (Tap)
    view     the figure (Scope) and its canvases
    viewer   the viewer process: the socket, the frame loop, ``maglev scope`` itself (show, Viewer)
    bench    the drawing loop's frames/s on a synthetic stream
"""
