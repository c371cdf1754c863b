"""Best-effort real-time set-up of a host process (CPython on Linux): SCHED_FIFO, mlockall, timer
slack, CPU affinity. The control loop (maglev.firmware.executive) runs without it, on a target too;
``maglev run``, ``maglev jitter`` and the realtime emulator ask for it before their loop starts.
"""
import os


def realtime_setup(priority=80, cpu=-1, lock_memory=True, timer_slack_ns=1):
    """Best-effort real-time set-up of the calling process on Linux (CPython host side).

    Items, each tried independently and reported as {"granted": bool, "detail": str}:
    sched_fifo (SCHED_FIFO at ``priority``; None skips), mlockall (MCL_CURRENT|MCL_FUTURE through
    libc, so no page fault in the loop), timer_slack (prctl PR_SET_TIMERSLACK, so sleeps wake on
    time instead of up to 50 us late), cpu_affinity (pin to ``cpu``; -1 = the last allowed CPU,
    None skips). Nothing raises: a refused item (not root, no CAP_SYS_NICE, not Linux) is reported.
    """
    report = {}

    def item(name, fn):
        try:
            detail = fn()
            report[name] = {"granted": True, "detail": detail}
        except Exception as exc:  # best effort: every refusal is reported, none is fatal
            report[name] = {"granted": False, "detail": "%s: %s" % (type(exc).__name__, exc)}

    if priority is not None:
        def fifo():
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            return "SCHED_FIFO priority %d" % priority
        item("sched_fifo", fifo)

    libc = None
    try:
        import ctypes
        import ctypes.util
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    except (OSError, ImportError) as exc:
        libc_error = exc
    else:
        libc_error = None

    def need_libc():
        if libc is None:
            raise OSError("libc not loadable: %s" % (libc_error,))
        return libc

    if lock_memory:
        def mlock():
            c = need_libc()
            if c.mlockall(1 | 2) != 0:  # MCL_CURRENT | MCL_FUTURE
                e = ctypes.get_errno()
                raise OSError(e, os.strerror(e))
            return "mlockall(MCL_CURRENT|MCL_FUTURE)"
        item("mlockall", mlock)

    if timer_slack_ns is not None:
        def slack():
            c = need_libc()
            if c.prctl(29, ctypes.c_ulong(timer_slack_ns), ctypes.c_ulong(0), ctypes.c_ulong(0),
                       ctypes.c_ulong(0)) != 0:  # PR_SET_TIMERSLACK
                e = ctypes.get_errno()
                raise OSError(e, os.strerror(e))
            return "timer slack %d ns" % timer_slack_ns
        item("timer_slack", slack)

    if cpu is not None:
        def affinity():
            allowed = sorted(os.sched_getaffinity(0))
            target = allowed[-1] if cpu == -1 else cpu
            os.sched_setaffinity(0, {target})
            return "CPU %d of %s" % (target, allowed)
        item("cpu_affinity", affinity)
    return report
