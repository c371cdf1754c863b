"""The fixed-rate executive: runs one control period (maglev.firmware.period.ControlPeriod, or any object
with ``step(t)``) on absolute monotonic deadlines, and measures how regular it was.

Deadlines are absolute: slot k starts at ``deadline_k = t0 + k*period``, computed from k, never by
sleeping ``period`` after the previous one, so compute time and wake-up latency never accumulate as
drift. The body is called with the slot's nominal time ``t = k*period`` (the same grid a lockstep
experiment uses), so reference and controller see identical instants in lockstep and in real time.

Wait strategies (``wait=``):

* ``"sleep"``: sleep until the deadline (re-sleeping if woken early). Costs almost no CPU beyond the
  body itself, but the start is late by the kernel's wake-up latency (timer slack, scheduling):
  tens of microseconds on an idle Linux host, milliseconds on a loaded one without SCHED_FIFO.
* ``"spin"``: sleep until ``deadline - margin``, then busy-read the clock until the deadline. The
  start is late only by one clock read (about a microsecond), provided the wake-up latency is below
  ``margin``. Costs about ``margin/period`` of a core on top of the body (for 200 us at 1 kHz: 20 %).

  Measured CPU cost (process CPU seconds per wall second, ``cpu_fraction`` in ``maglev jitter``'s
  jitter.json, 60 s at 1 kHz on the project's 2-core VM): empty body (``--baseline``) sleep 5 %,
  spin 21 %; the whole maglev period on sim:// (about 28 us of work) sleep 13 %, spin 24 %.

Overrun policy (``overrun=``), when a period starts so late that one or more whole slots have passed:

* ``"skip"``: drop the slots whose deadline has passed by at least one period (they count as misses
  and as ``skipped``) and run the current slot; the grid is kept, so the loop is back in phase at
  once. A slot that starts late but inside its own period still runs. The right choice for a real
  plant: a stale control action is worse than none, and the plant's time does not wait.
* ``"catchup"``: run every slot, late ones back to back, until the loop is in phase again. Every
  slot's body runs (the log has no gaps, t advances by exactly one period per row), at the price of
  a burst of late actuations. Only sensible when overruns are rare and short, or for lockstep
  emulators whose time advances one period per write whatever the wall clock says.

A slot is a deadline miss when its body did not finish inside its own period
(``end > deadline_k + period``) or it was skipped.

Statistics are preallocated (fixed-bin histograms in ``array``), so the timed section allocates
nothing: per slot, the period error (actual start - deadline), the compute time (body time minus
the DAQ I/O time) and the I/O time (DAQ read + write, and the emulator's truth query where there is
one, measured by wrapping the body's ``read``, ``write`` and ``truth_of``), each with
min/max/count/sum; percentiles come from the histograms (exact to one bin).

Work that allocates (draining the log ring, a progress line) goes into ``slack(k)``, a callback run
after the slot's write and its statistics, outside the timed section, and only when at least
``slack_guard`` seconds remain before the next deadline.

``errors`` (optional): an indexable of doubles, e.g. shared memory a live view reads from another
process (maglev.scope.tap). Slot k's period error is stored at ``errors[k % len(errors)]``: one store per
slot, so the view sees every slot's lateness, the late ones included, without the loop calling out.

This module's loop uses plain classes, floats and ``array`` only, so it runs on MicroPython given a
clock and a sleep (e.g. ``lambda: time.ticks_us()*1e-6``); ``cpu_time`` is host-side and is not
called on the step path. The host's real-time set-up (SCHED_FIFO, mlockall, timer slack) is no part of
a target: it is maglev.realtime.rtsetup.
"""
import gc
import time
from array import array

_INF = float("inf")

SLEEP = "sleep"
SPIN = "spin"
SKIP = "skip"
CATCHUP = "catchup"


def _default_clock():
    if hasattr(time, "monotonic"):
        return time.monotonic
    return lambda: time.ticks_us() * 1e-6  # MicroPython (wraps after ~18 min on 30-bit ticks)


class Histogram:
    """Counts of values in ``nbins`` fixed bins of ``width`` from ``lo``, plus an underflow and an
    overflow bin; exact count, sum, min and max."""

    def __init__(self, lo, width, nbins):
        if not (width > 0.0) or nbins < 1:
            raise ValueError("Histogram needs width > 0 and nbins >= 1, got width=%r nbins=%r" % (width, nbins))
        self.lo = lo
        self.width = width
        self.inv = 1.0 / width
        self.nbins = nbins
        self.counts = array("l", [0] * (nbins + 2))   # [0] underflow, [1..nbins] bins, [nbins+1] overflow
        self.reset()

    def reset(self):
        c = self.counts
        for i in range(len(c)):
            c[i] = 0
        self.n = 0
        self.sum = 0.0
        self.min = _INF
        self.max = -_INF

    def add(self, x):
        if x < self.lo:
            i = 0
        else:
            i = int((x - self.lo) * self.inv) + 1
            if i > self.nbins:
                i = self.nbins + 1
        self.counts[i] += 1
        self.n += 1
        self.sum += x
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x

    def percentile(self, q):
        """Nearest-rank q-quantile (0 < q <= 1), as the upper edge of the bin holding that rank,
        clamped to [min, max]: never below the true value and at most one bin width above it."""
        n = self.n
        if n == 0:
            return None
        qn = q * n
        rank = int(qn)
        if qn - rank > 1e-9 * n:   # ceil, without 0.999*20000 = 19980.000000000004 becoming 19981
            rank += 1
        if rank < 1:
            rank = 1
        c = self.counts
        acc = 0
        for i in range(len(c)):
            acc += c[i]
            if acc >= rank:
                break
        if i == 0:
            return self.min
        if i > self.nbins:
            return self.max
        edge = self.lo + i * self.width
        if edge > self.max:
            edge = self.max
        if edge < self.min:
            edge = self.min
        return edge

    def mean(self):
        return self.sum / self.n if self.n else None

    def edges_counts(self):
        """(bin lower edges, counts) of the in-range bins, for plotting (host side)."""
        return [self.lo + i * self.width for i in range(self.nbins)], list(self.counts[1:self.nbins + 1])


class TimingStats:
    """Period error, compute time and I/O time histograms of one run (seconds), and the miss counts."""

    def __init__(self, period, bin_s=0.25e-6, span_periods=2.0):
        nbins = int(span_periods * period / bin_s + 0.5)
        self.period = period
        self.period_error = Histogram(0.0, bin_s, nbins)
        self.compute = Histogram(0.0, bin_s, nbins)
        self.io = Histogram(0.0, bin_s, nbins)
        self.reset()

    def reset(self):
        self.period_error.reset()
        self.compute.reset()
        self.io.reset()
        self.periods = 0       # slots whose body ran
        self.misses = 0        # slots that did not finish inside their period, skipped ones included
        self.skipped = 0       # slots dropped by the skip policy
        self.max_late = 0.0    # largest lateness of a wake-up before skipping (the longest stall), s
        self.wall_s = 0.0
        self.cpu_s = None      # process CPU time over the run (host only)

    @staticmethod
    def summary_us(h):
        """p50/p99/p999/max/min/mean of a histogram, in microseconds (None when empty)."""
        def us(v):
            return None if v is None else v * 1e6
        empty = h.n == 0
        return {"p50": us(h.percentile(0.5)), "p99": us(h.percentile(0.99)), "p999": us(h.percentile(0.999)),
                "max": None if empty else h.max * 1e6, "min": None if empty else h.min * 1e6,
                "mean": us(h.mean())}

    def as_dict(self):
        """JSON-ready summary (microseconds), host side."""
        cpu_fraction = None
        if self.cpu_s is not None and self.wall_s > 0.0:
            cpu_fraction = self.cpu_s / self.wall_s
        return {
            "period_s": self.period,
            "samples": self.periods,
            "deadline_misses": self.misses,
            "skipped": self.skipped,
            "max_lateness_us": self.max_late * 1e6,
            "period_error_us": self.summary_us(self.period_error),
            "compute_us": self.summary_us(self.compute),
            "io_us": self.summary_us(self.io),
            "histogram_bin_us": self.period_error.width * 1e6,
            "wall_s": self.wall_s,
            "cpu_s": self.cpu_s,
            "cpu_fraction": cpu_fraction,
        }


class _TimedIO:
    """Wraps a body's DAQ read, write and truth query to accumulate their time (the I/O figure)."""

    def __init__(self, clock, read, write, truth=None):
        self.clock = clock
        self._read = read
        self._write = write
        self._truth = truth
        self.acc = 0.0

    def truth(self):
        c = self.clock
        t = c()
        v = self._truth()
        self.acc += c() - t
        return v

    def read(self, ch):
        c = self.clock
        t = c()
        v = self._read(ch)
        self.acc += c() - t
        return v

    def write(self, ch, v):
        c = self.clock
        t = c()
        self._write(ch, v)
        self.acc += c() - t


class Executive:
    """Runs ``body.step(t)`` at ``period`` on absolute deadlines. See the module docstring.

    clock() -> seconds (monotonic) and sleep(seconds) are injectable; tests give a fake clock that
    advances on sleep and on simulated compute time. If the body has ``read``/``write`` attributes
    (ControlPeriod does) they are wrapped to time the DAQ I/O separately from the computation.
    """

    def __init__(self, body, period, clock=None, sleep=None, wait=SLEEP, overrun=SKIP, margin=200e-6,
                 stats=None, slack=None, slack_guard=100e-6, disable_gc=True, prefetch_lead=0.0, errors=None):
        if not (period > 0.0):
            raise ValueError("Executive period must be > 0 s, got %r" % (period,))
        if not (0.0 <= prefetch_lead < period):
            raise ValueError("Executive prefetch lead must be in [0, period) s, got %r" % (prefetch_lead,))
        if wait not in (SLEEP, SPIN):
            raise ValueError("Executive wait must be 'sleep' or 'spin', got %r" % (wait,))
        if overrun not in (SKIP, CATCHUP):
            raise ValueError("Executive overrun must be 'skip' or 'catchup', got %r" % (overrun,))
        if not (0.0 <= margin < period):
            raise ValueError("Executive spin margin must be in [0, period) s, got %r" % (margin,))
        self.body = body
        self.period = period
        self.clock = clock if clock is not None else _default_clock()
        self.sleep = sleep if sleep is not None else time.sleep
        self.wait = wait
        self.overrun = overrun
        self.margin = margin
        self.stats = stats if stats is not None else TimingStats(period)
        self.slack = slack
        self.slack_guard = slack_guard
        if errors is not None and len(errors) < 1:
            raise ValueError("Executive errors needs at least one slot")
        self.errors = errors
        # A body with prefetch(t) (ControlPeriod over a realtime link) starts its sensor conversion
        # this long before each deadline, so the answer's round trip overlaps the wait, not the period.
        self.prefetch_lead = prefetch_lead
        self.prefetch = getattr(body, "prefetch", None) if prefetch_lead > 0.0 else None
        self.disable_gc = disable_gc
        self.io = None
        if hasattr(body, "read") and hasattr(body, "write"):
            truth = getattr(body, "truth_of", None)
            self.io = _TimedIO(self.clock, body.read, body.write, truth)
            body.read = self.io.read
            body.write = self.io.write
            if truth is not None:   # ControlPeriod's truth channel (emulators): I/O on a link too
                body.truth_of = self.io.truth
        self.k = 0             # next slot
        self.t0 = None
        self._stop = False

    def request_stop(self):
        """Ask the loop to return before its next slot (safe from a signal handler)."""
        self._stop = True

    def start(self, lead=None, t0=None):
        """Fix the grid: slot 0 is due at ``t0`` (a clock() value; e.g. phase-locked to a DAQ's sample
        stream) or ``lead`` seconds from now (default one period)."""
        self.t0 = t0 if t0 is not None else self.clock() + (self.period if lead is None else lead)
        self.k = 0
        self._stop = False

    def run(self, n=None, duration=None, t0=None):
        """Start a new grid (at ``t0`` if given) and run ``n`` slots (or ``duration`` seconds of slots;
        neither: until request_stop). Returns the stats. Exceptions from the body propagate."""
        if n is None and duration is not None:
            n = int(duration / self.period + 0.5)
        return self.run_slots(n, fresh=True, t0=t0)

    def run_slots(self, n=None, fresh=False, t0=None):
        """Run slots k .. k+n-1 of the current grid (n None: until request_stop); ``fresh`` (or no
        grid yet) starts a new grid, one period from now or at ``t0``, after the set-up below."""
        was_enabled = gc.isenabled() if hasattr(gc, "isenabled") else True
        if self.disable_gc:
            # Collected before the grid is fixed: a full collection can take milliseconds.
            gc.collect()
            gc.disable()
        if fresh or self.t0 is None:
            self.start(t0=t0)
        end_k = (1 << 62) if n is None else self.k + n
        cpu = cpu_time()
        w0 = self.clock()
        try:
            self._loop(end_k)
        finally:
            st = self.stats
            st.wall_s += self.clock() - w0
            c1 = cpu_time()
            if cpu is not None and c1 is not None:
                st.cpu_s = (st.cpu_s or 0.0) + (c1 - cpu)
            if self.disable_gc and was_enabled:
                gc.enable()
        return self.stats

    def _loop(self, end_k):
        # Everything the loop touches is a local; it creates no container object per slot.
        clock = self.clock
        sleep = self.sleep
        P = self.period
        t0 = self.t0
        margin = self.margin
        spin = self.wait == SPIN
        skip = self.overrun == SKIP
        st = self.stats
        h_err = st.period_error
        h_cmp = st.compute
        h_io = st.io
        io = self.io
        step = self.body.step
        slack = self.slack
        guard = self.slack_guard
        k = self.k
        pre = self.prefetch
        lead = self.prefetch_lead
        errs = self.errors
        nerrs = len(errs) if errs is not None else 0
        while k < end_k and not self._stop:
            deadline = t0 + k * P
            now = clock()
            if pre is not None:
                while now < deadline - lead:
                    sleep(deadline - lead - now)
                    now = clock()
                pre(k * P)
                now = clock()
            if spin:
                rem = deadline - margin - now
                if rem > 0.0:
                    sleep(rem)
                now = clock()
                while now < deadline:
                    now = clock()
            else:
                while now < deadline:
                    sleep(deadline - now)
                    now = clock()
            err = now - deadline
            if err > st.max_late:
                st.max_late = err
            if err >= P and skip:
                late = int(err / P)
                if late > end_k - k:   # a stall past the end of the run drops only the slots left
                    late = end_k - k
                k += late
                st.skipped += late
                st.misses += late
                if k >= end_k:
                    break
                deadline = t0 + k * P
                err = now - deadline
            if errs is not None:
                errs[k % nerrs] = err
            if io is not None:
                io.acc = 0.0
            step(k * P)
            end = clock()
            tio = io.acc if io is not None else 0.0
            h_err.add(err)
            h_io.add(tio)
            h_cmp.add(end - now - tio)
            st.periods += 1
            if end > deadline + P:
                st.misses += 1
            k += 1
            self.k = k
            if slack is not None and t0 + k * P - clock() > guard:
                slack(k)
        self.k = k


def cpu_time():
    """Process CPU time in seconds (host only; None where unavailable)."""
    f = getattr(time, "process_time", None)
    return f() if f is not None else None
