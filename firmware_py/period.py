"""One control period of the maglev loop, and the preallocated log it writes.

    DAQ read (volts) -> calibration (metres) -> differentiator (h, h') -> reference (h_r, h_r', h_r'')
      -> controller step (u) -> DAQ write (volts) -> one log row

The same ``ControlPeriod`` is run back to back by lockstep experiments and on absolute deadlines by the
real-time executive, so the two cannot drift apart. The DAQ, the calibration and the truth source are
duck-typed (firmware_py imports nothing from drivers or hil): ``read_ai(ch) -> volts``,
``write_ao(ch, volts)``, ``metres(volts)``, ``truth() -> object with .h and .delta_true``.
"""
from array import array

# Column order of a log row; units in LOG_UNITS. h_true and Delta_true come from the truth channel
# (emulated rigs only); they are NaN when it is absent.
LOG_COLUMNS = ("t", "h_true", "h_meas", "h_ref", "u", "u_d", "Delta_hat", "Delta_true", "Delta_star", "s")
LOG_UNITS = ("s", "m", "m", "m", "V", "V^2", "m/s^2", "m/s^2", "m/s^3", "m/s")
NCOL = len(LOG_COLUMNS)
_NAN = float("nan")
# A reading unchanged this long while the coil works is a dead sensor. 0.25 s is 250 periods at 1 kHz:
# with the default rig's noise (about 0.8 of a code, rms) a live reading repeats over that many
# periods with a probability below 1e-90, and a frozen one is caught before the ball has fallen
# far (see SensorStuck).
STUCK_S = 0.25


def stuck_periods(dt):
    """The stuck-sensor window of ControlPeriod, in periods of dt."""
    n = int(STUCK_S / dt + 0.999999)
    return n if n > 2 else 2


# Slots of a shared ring's counter (an indexable of signed 64-bit ints): the producer stores how many
# rows are complete; the consumer (another process) stores how many it has drained and how many were
# overwritten before it could. One writer per slot, so no lock is needed.
COMMITTED, DRAINED, LOST = 0, 1, 2
COUNTER_SLOTS = 3


class LogRing:
    """Rows of NCOL doubles in one preallocated array. ``capacity`` rows are kept; older rows are
    overwritten when the ring wraps (a shared ring: unless its consumer took them first).

    ``buffer`` (capacity*NCOL doubles, e.g. a memoryview cast to 'd' of shared memory) and ``counter``
    (COUNTER_SLOTS int64) make the ring readable by another process: ``commit()`` publishes the rows
    filled so far, and that process drains them and keeps the DRAINED and LOST slots."""

    def __init__(self, capacity, buffer=None, counter=None):
        if capacity < 1:
            raise ValueError("LogRing capacity must be >= 1 row, got %r" % (capacity,))
        self.capacity = capacity
        if buffer is None:
            buffer = array("d", [0.0] * (capacity * NCOL))   # (array * n is CPython-only)
        elif len(buffer) < capacity * NCOL:
            raise ValueError("LogRing buffer holds %d doubles, %d rows need %d" % (len(buffer), capacity,
                                                                                     capacity * NCOL))
        self.data = buffer
        self.counter = counter
        self.written = 0     # rows ever written

    def row_offset(self):
        """Offset of the next row to fill; advances the ring."""
        off = (self.written % self.capacity) * NCOL
        self.written += 1
        return off

    def commit(self):
        """Publish that the rows up to ``written`` are complete (call after filling a row). Storing one
        int into the shared counter allocates nothing; a ring of its own has nothing to publish."""
        c = self.counter
        if c is not None:
            c[COMMITTED] = self.written

    @property
    def lost(self):
        """Rows overwritten before they were taken: a shared ring's consumer counts them; a ring of its
        own keeps its last ``capacity`` rows (the experiment reads it whole at the end)."""
        if self.counter is not None:
            return self.counter[LOST]
        return max(0, self.written - self.capacity)


class ControlPeriod:
    """One period: see the module docstring.

    Two safety checks end a run with the coil at 0 V: SafetyTrip when the measured h leaves
    ``h_window``, and SensorStuck when the sensor's reading has been bit-identical for
    ``stuck_periods`` periods while the commanded voltage moved by at least ``stuck_du`` V over them
    (a frozen or disconnected sensor: the loop is open though the numbers look calm). A live sensor's
    noise changes the 12-bit code within a few periods, and a quiet one still changes it as the
    reference moves, so only a dead input stays identical while the coil is working.
    """

    def __init__(self, daq, controller, reference, differentiator, calibration, ai_channel, ao_channel,
                 log=None, truth=True, h_window=None, stuck_periods=None, stuck_du=0.1):
        self.daq = daq
        self.read = daq.read_ai
        self.write = daq.write_ao
        self._prefetch = getattr(daq, "prefetch", None) or _no_prefetch
        self.truth_of = daq.truth if truth else None
        self.metres = calibration.metres
        self.ctrl = controller
        self.ref = reference
        self.diff = differentiator
        self.ai = ai_channel
        self.ao = ao_channel
        self.log = log
        self.h_lo, self.h_hi = h_window if h_window is not None else (-1e300, 1e300)
        self.stuck_n = stuck_periods if stuck_periods is not None else 1 << 62
        self.stuck_du = stuck_du
        self.u = 0.0
        self.h = 0.0
        self._volts = _NAN     # last reading, and the run of identical ones with the u range over it
        self._same = 0
        self._ulo = 0.0
        self._uhi = 0.0

    def prefetch(self, t):
        """Start the sensor's conversion ahead of the period at ``t`` (a DAQ that has one: a realtime
        link); the period's read then takes its answer."""
        self._prefetch(self.ai)

    def step(self, t):
        """Run one period at time ``t`` (s); returns the voltage written."""
        volts = self.read(self.ai)
        h = self.metres(volts)
        if not (self.h_lo <= h <= self.h_hi):
            self.write(self.ao, 0.0)
            raise SafetyTrip("measured h = %.6g m outside the safety window [%.6g, %.6g] m at t = %.6f s; coil set to 0 V"
                             % (h, self.h_lo, self.h_hi, t))
        if volts == self._volts:
            self._same += 1
            u = self.u
            if u < self._ulo:
                self._ulo = u
            if u > self._uhi:
                self._uhi = u
            if self._same >= self.stuck_n and self._uhi - self._ulo >= self.stuck_du:
                self.write(self.ao, 0.0)
                raise SensorStuck("the sensor on AI %d read %.6g V unchanged for %d periods while the coil "
                                  "command moved %.3g V (frozen or disconnected?) at t = %.6f s; coil set to 0 V"
                                  % (self.ai, volts, self._same, self._uhi - self._ulo, t))
        else:
            self._volts = volts
            self._same = 0
            self._ulo = self._uhi = self.u
        # The truth of this sample instant, read before the write (which, in lockstep, advances the plant).
        if self.truth_of is not None and self.log is not None:
            tr = self.truth_of()
            h_true, d_true = tr.h, tr.delta_true
        else:
            h_true = d_true = _NAN
        hd = self.diff.step(h)
        ref = self.ref
        hr = ref.eval(t)
        c = self.ctrl
        u = c.step(h, hd, hr, ref.rd, ref.rdd)
        self.write(self.ao, u)
        self.u = u
        self.h = h
        log = self.log
        if log is not None:
            d = log.data
            o = log.row_offset()
            d[o] = t
            d[o + 1] = h_true
            d[o + 2] = h
            d[o + 3] = hr
            d[o + 4] = u
            d[o + 5] = c.u_d
            d[o + 6] = c.delta_hat
            d[o + 7] = d_true
            d[o + 8] = c.delta_star
            d[o + 9] = c.s
            log.commit()
        return u


def _no_prefetch(channel):
    pass


class SafetyTrip(RuntimeError):
    """The measured position left the rig's safety window; the coil has been set to 0 V."""


class SensorStuck(SafetyTrip):
    """The sensor's reading stayed identical while the coil command moved; the coil is at 0 V."""
