"""The processor-in-the-loop target application: the control loop a MicroPython board runs against
the emulated rig, over one byte stream.

    PC (maglev pil)                                   target (this module)
    RUN(law, periods, case, seed, config check)  ->   builds the controller from the frozen config
    <- CASE, RESET, AI_CONFIG, TRUTH, STATUS           the handshake of drivers/link.py
    Sample(k)                                    ->   ControlPeriod: h -> h' -> h_r -> u
    <- Command(coil code), LOG(k: the row)             one of each per period, k = 0 .. periods-1
    <- 0 V on every AO channel, RELEASE, REPORT        how the run ended, with the target's heap figures

The stream is anything with ``readinto(buf)`` and ``write(buf, n)`` (the first n bytes of buf): on a
board ``machine.UART`` or USB-CDC ``sys.stdin.buffer``/``sys.stdout.buffer``, under the stand-in a
device of the WebAssembly runtime's file system, in tests a shim. Bytes are read one at a time, since
each of those blocks differently on a longer buffer. readinto returning None (a UART's timeout) means
nothing yet, 0 means the link has closed.

Between the target and the emulator sits the PC's relay (maglev.pil.relay): it passes the wire protocol
of hil/wire.py through unchanged, keeps the emulator's Truth frames (the target has no use for them)
and the target's LOG, REPORT frames (the emulator has no use for them), and joins each LOG row with
the Truth of its period: the experiment's log row, column for column (maglev.firmware.period.LOG_COLUMNS).

The frozen config (``cfg``, a module that ``maglev firmware bundle`` writes) holds the rig's
constants and every law's gains as IEEE-754 bit patterns, so that no decimal text is parsed on the
target: DT, AI, AO, SAFE, CAL, WINDOW, STUCK, LAWS and CHECK (its CRC-32, which RUN must match).
"""
import binascii
import gc
import struct
import sys

from . import control, framing
from .differentiator import make_estimator
from .framing import CMD, CONTROL, LOG, REPORT, RUN, SAMPLE, STATUS
from .period import ControlPeriod, LogRing
from .reference import Reference

try:
    from time import ticks_diff, ticks_us
except ImportError:   # CPython
    from time import perf_counter_ns as _ns

    def ticks_us():
        return _ns() // 1000

    def ticks_diff(a, b):
        return a - b

# maglev.hil.wire's control operations and status flags (tests/pil/test_framing.py holds them equal).
OP_RESET, OP_CASE, OP_AI_CONFIG, OP_TRUTH, OP_STATUS, OP_RELEASE = 1, 2, 5, 6, 7, 9
FLAG_WATCHDOG, FLAG_FROZEN, FLAG_REALTIME, FLAG_BUSY = 1, 2, 8, 32

# REPORT.status
DONE, FAILED, REFUSED = 0, 1, 2
LOG_PAYLOAD = struct.calcsize("<I8d")
REPORT_HEAD = struct.calcsize("<BIIii")
REPORT_TEXT = 400   # bytes of the message kept
NO_HEAP = -1        # a heap figure this interpreter cannot give (CPython has no gc.mem_alloc)


def bits(hexbits):
    """The float of 16 hex digits (big-endian IEEE-754): how the frozen config writes its numbers."""
    return struct.unpack(">d", binascii.unhexlify(hexbits))[0]


def mem_alloc():
    f = getattr(gc, "mem_alloc", None)
    return f() if f is not None else NO_HEAP


class LinkClosed(Exception):
    """The stream reported end of file: the PC has gone."""


class RigFault(Exception):
    """The emulator reported a fault (watchdog, frozen sensor), a refusal, or an unusable sample."""


class Calibration:
    """Sensor volts -> metres, as maglev.drivers.rig.Calibration: h = (V - offset_v) / gain_v_per_m."""

    def __init__(self, offset_v, gain_v_per_m):
        self.offset_v = offset_v
        self.gain_v_per_m = gain_v_per_m

    def metres(self, volts):
        return (volts - self.offset_v) / self.gain_v_per_m


class LinkRig:
    """The DAQ that ControlPeriod reads and writes, over the framed link: the sensor's code -> volts
    and volts -> the coil's code as drivers/base.py converts them (comedi's rules), lockstep.

    ai: (channel, range index, lo, hi - lo, maxdata); ao: (channel, range index, lo, hi, hi - lo,
    maxdata); safe: ((channel, range index, code of 0 V), ...), coil first."""

    def __init__(self, stream, ai, ao, safe):
        self.rd = stream.readinto
        self.wr = stream.write
        self.b1 = bytearray(1)
        self.dec = framing.Decoder()
        self.enc = framing.Encoder(max(LOG_PAYLOAD, REPORT_HEAD + REPORT_TEXT))
        self.ai_ch, self.ai_rng, self.ai_lo, self.ai_span, self.ai_md = ai
        self.ao_ch, self.ao_rng, self.ao_lo, self.ao_hi, self.ao_span, self.ao_md = ao
        self.safe = safe
        self.sensor_channel = self.ai_ch
        self.coil_channel = self.ao_ch
        self.period = -1     # of the held sample
        self.code = 0        # the sensor's code in it, at range index self.rng
        self.rng = -1
        self.want = 0        # the period the next read waits for
        self.flags = 0
        self.opening = False
        self.reset_seen = False
        self.status_after = False
        self.bad_payload = 0

    # ------------------------------------------------------------------------------ frames in
    def poll(self):
        """Read up to the end of one frame and take it in; its type (negative: refused)."""
        rd = self.rd
        b1 = self.b1
        push = self.dec.push
        while True:
            n = rd(b1)
            if n is None:
                continue
            if n == 0:
                raise LinkClosed("the link closed")
            t = push(b1[0])
            if t is not None:
                break
        if t == SAMPLE:
            self._sample()
        elif t == STATUS:
            self._status()
        return t

    def _sample(self):
        b = self.dec.body
        n = self.dec.blen
        count = b[8] if n > 8 else 0
        if count == 0 or n != 9 + 4 * count:
            self.bad_payload += 1
            return
        p = b[4] | b[5] << 8 | b[6] << 16 | b[7] << 24
        if self.opening:
            # What the emulator still sent to a previous session may come first; the reset's
            # period-0 sample then counts, older or not (drivers/link.py does the same).
            if p == 0:
                self.reset_seen = True
                self.status_after = False
            if p != self.period:
                self.period = p
                self.rng = -1
        if p < self.period:
            return
        if p > self.period:
            self.period = p
            self.rng = -1
        ch = self.ai_ch
        for i in range(9, n, 4):
            if b[i] == ch:
                self.rng = b[i + 1]
                self.code = b[i + 2] | b[i + 3] << 8

    def _status(self):
        b = self.dec.body
        if self.dec.blen != 4 + 30:
            self.bad_payload += 1
            return
        f = b[8] | b[9] << 8
        self.flags = f
        self.status_after = True
        if self.opening and f & FLAG_BUSY:
            raise RigFault("the rig is in use: the emulator refused to reset it under another session")
        if f & FLAG_REALTIME:
            raise RigFault("the emulator runs in realtime mode; processor-in-the-loop needs --mode lockstep")

    # ----------------------------------------------------------------------------- frames out
    def send(self, ftype, plen):
        e = self.enc
        self.wr(e.out, e.frame(ftype, plen))

    def control(self, op, arg):
        struct.pack_into("<Bq", self.enc.body, 4, op, arg)
        self.send(CONTROL, 9)

    def command(self, channel, code, range_index):
        b = self.enc.body
        b[4] = channel
        b[5] = code & 0xFF
        b[6] = code >> 8
        b[7] = range_index
        self.send(CMD, 4)

    def log_row(self, k, d):
        """LOG: the period's row of ControlPeriod's log, less the truth columns (the PC has them)."""
        struct.pack_into("<I8d", self.enc.body, 4, k, d[0], d[2], d[3], d[4], d[5], d[6], d[8], d[9])
        self.send(LOG, LOG_PAYLOAD)

    def report(self, status, periods, heap0, heap1, text):
        b = self.enc.body
        struct.pack_into("<BIIii", b, 4, status, periods, sum(self.dec.errors) + self.bad_payload, heap0, heap1)
        raw = text.encode()[:REPORT_TEXT]
        at = 4 + REPORT_HEAD
        b[at:at + len(raw)] = raw
        self.send(REPORT, REPORT_HEAD + len(raw))

    # ------------------------------------------------------------------------------- the DAQ
    def open(self, case, seed):
        """The opening handshake of drivers/link.py, in its order: case, reset with the seed,
        the sensor's channel and range, truth on (for the PC's relay), status."""
        self.opening = True
        self.reset_seen = False
        self.status_after = False
        self.control(OP_CASE, case)
        self.control(OP_RESET, seed)
        self.control(OP_AI_CONFIG, self.ai_ch | self.ai_rng << 8 | 1 << 16)
        self.control(OP_TRUTH, 1)
        self.control(OP_STATUS, 0)
        while not (self.reset_seen and self.status_after and self.rng == self.ai_rng):
            self.poll()
        self.opening = False
        self.want = self.period

    def read_ai(self, channel):
        while self.period < self.want or self.rng != self.ai_rng:
            self.poll()
        if self.flags & (FLAG_WATCHDOG | FLAG_FROZEN):
            raise RigFault("the emulator reports %s" % ("its watchdog tripped (coil at 0 V)"
                                                        if self.flags & FLAG_WATCHDOG else "its sensor frozen"))
        code = self.code
        md = self.ai_md
        if 0 < code < md:
            return self.ai_lo + code * self.ai_span / md
        raise RigFault("AI %d reads code %d: out of range (at or past a rail)" % (channel, code))

    def write_ao(self, channel, volts):
        lo = self.ao_lo
        if not lo <= volts <= self.ao_hi:   # False for NaN
            raise RigFault("AO %d: %r V is outside %g..%g V" % (channel, volts, lo, self.ao_hi))
        self.command(channel, int((volts - lo) / self.ao_span * self.ao_md + 0.5), self.ao_rng)
        if channel == self.ao_ch:
            self.want = self.period + 1

    def safe_state(self):
        """0 V on every AO channel, coil first; take the answer to the coil's, then RELEASE."""
        p = self.period
        for ch, rng, code in self.safe:
            self.command(ch, code, rng)
        while self.period <= p:
            self.poll()
        self.control(OP_RELEASE, 0)


def controller(cfg, law):
    spec, model, estimator = cfg.LAWS[law]
    ctrl = control.MaglevController(law, control.build_axis(spec), cfg.DT, model[0], model[1], model[2])
    return ctrl, make_estimator(estimator, cfg.DT)


class Session:
    """One run's controller, period and log on a link: open(), then periods(n) as often as wanted
    (the bench drives them in parts), then the link's safe_state(). ``k`` is the next period, or the
    one that raised."""

    def __init__(self, link, cfg, law, case, seed):
        ctrl, diff = controller(cfg, law)
        self.ring = LogRing(1)
        self.period = ControlPeriod(link, ctrl, Reference(case), diff, Calibration(*cfg.CAL), link.ai_ch,
                                    link.ao_ch, log=self.ring, truth=False, h_window=cfg.WINDOW,
                                    stuck_periods=cfg.STUCK)
        self.link = link
        self.case = case
        self.seed = seed
        self.dt = cfg.DT
        self.k = 0

    def open(self):
        self.link.open(self.case, self.seed)

    def periods(self, n):
        step = self.period.step
        send = self.link.log_row
        data = self.ring.data
        dt = self.dt
        k = self.k
        try:
            for k in range(k, k + n):
                step(k * dt)
                send(k, data)
        finally:
            self.k = k
        self.k = k + 1 if n > 0 else k


def run(link, cfg, law, periods, case, seed, measure=None):
    """One run of ``law`` for ``periods`` periods; returns (status, periods done, message, heap).

    measure = (m0, m): heap = (live heap before period m0, live heap after period m0 + m - 1), each
    after gc.collect(); (NO_HEAP, NO_HEAP) without it."""
    s = Session(link, cfg, law, case, seed)
    heap = [NO_HEAP, NO_HEAP]
    try:
        s.open()
        if measure is not None:
            m0, m = measure
            s.periods(m0)
            gc.collect()
            heap[0] = mem_alloc()
            s.periods(m)
            gc.collect()
            heap[1] = mem_alloc()
            periods -= m0 + m
        s.periods(periods)
        link.safe_state()
    except LinkClosed:
        raise
    except Exception as exc:   # a trip, a fault, a refused value: the run ends at 0 V with its reason
        try:
            link.safe_state()
        except LinkClosed:
            raise
        except Exception:
            pass   # the emulator's watchdog covers a coil command that did not get through
        return FAILED, s.k, "%s at t = %.6f s (period %d)" % (exc, s.k * cfg.DT, s.k), heap
    return DONE, s.k, "", heap


class Replay:
    """A stream that plays a file of recorded emulator bytes and takes whatever is written: the cost
    bench runs the whole target path on it, link reads included, without a PC on the other side. The
    bytes stay in the file, off the heap: MicroPython's collector scans every live block for words
    that look like pointers, so a large buffer of recorded bytes would keep garbage alive by chance
    and show as heap growth that the periods did not cause."""

    def __init__(self, path):
        self.readinto = open(path, "rb").readinto

    def write(self, buf, n):
        return n


class Bench:
    """The cost of the target's periods on a replay file, in parts that the stand-in runs as separate
    top-level calls: its WebAssembly port collects garbage only between them (it cannot scan its own
    C stack, so gc.collect() inside a call frees nothing and the heap grows instead).

        b = Bench(cfg, law, path, case, seed, warm)   # open + warm periods
        b.mark()                                      # the live heap, at the top level
        b.measure(n)                                  # n periods: microseconds, bytes allocated
        b.mark()                                      # the live heap again: the same call, so the
                                                      # same compiled code is alive at both marks
        print(b.line())                               # what maglev pil --bench reads
    """

    def __init__(self, cfg, law, path, case, seed, warm):
        self.law = law
        self.session = Session(LinkRig(Replay(path), cfg.AI, cfg.AO, cfg.SAFE), cfg, law, case, seed)
        self.session.open()
        self.session.periods(warm)
        # Every result exists before the measured part, so that storing one allocates nothing.
        self.marks = [0, 0]
        self.nmarks = 0
        self.alloc = self.us = self.n = 0

    def mark(self):
        self.marks[self.nmarks] = mem_alloc()
        self.nmarks += 1

    def measure(self, n):
        a0 = mem_alloc()
        t0 = ticks_us()
        self.session.periods(n)
        self.us = ticks_diff(ticks_us(), t0)
        self.alloc = mem_alloc() - a0
        self.n = n

    def line(self):
        return "BENCH %s %d %d %d %d %d" % (self.law, self.n, self.marks[0], self.marks[1], self.alloc, self.us)


def serve(stream, cfg):
    """Wait for RUN frames on the stream and run each, until the stream closes (LinkClosed)."""
    link = LinkRig(stream, cfg.AI, cfg.AO, cfg.SAFE)
    while True:
        try:
            if link.poll() != RUN:
                continue
        except RigFault:
            continue   # a Status left from an earlier session, before any run: not this run's
        b = link.dec.body
        if link.dec.blen != 4 + 14:
            link.report(REFUSED, 0, NO_HEAP, NO_HEAP, "malformed RUN frame")
            continue
        law_i, periods, case, seed, check = struct.unpack_from("<BIBII", b, 4)
        if check != cfg.CHECK:
            link.report(REFUSED, 0, NO_HEAP, NO_HEAP, "this board's bundle (config check %08x) is not the one "
                        "the PC built for this run (%08x): upload it again" % (cfg.CHECK, check))
        elif law_i >= len(control.LAWS) or control.LAWS[law_i] not in cfg.LAWS:
            link.report(REFUSED, 0, NO_HEAP, NO_HEAP, "no controller %d in this bundle" % law_i)
        else:
            # The heap is measured over periods 1000-1999 (past every first-use allocation, which the
            # first few hundred periods make) when the run is that long, except on the WebAssembly
            # port, whose gc.collect() inside a call frees nothing (see Bench).
            measure = (1000, 1000) if periods >= 2000 and sys.platform != "webassembly" else None
            status, done, text, heap = run(link, cfg, control.LAWS[law_i], periods, case, seed, measure)
            link.report(status, done, heap[0], heap[1], text)
