"""The port of a HIL link: one client per port (flock + TIOCEXCL), and non-blocking reads and writes.

Both link backends (maglev.drivers.hil_serial, maglev.drivers.hil_can's direct slcan lines) read and
write a raw tty this way, so that neither ever blocks longer than its own deadline.
"""
from __future__ import annotations

import errno
import os
import select

from .errors import DaqBusyError


def lock_exclusive(fd: int, link_name: str, tty_exclusive: bool = True) -> None:
    """One client per port: flock it (holds for root too) and mark the tty exclusive (TIOCEXCL)."""
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise DaqBusyError(f"{link_name}: the rig is in use: another controller has this port open") from None
    if tty_exclusive:
        mark_tty_exclusive(fd)


def mark_tty_exclusive(fd: int) -> None:
    """TIOCEXCL: further unprivileged opens of the tty fail with EBUSY."""
    import fcntl
    import termios

    try:
        fcntl.ioctl(fd, termios.TIOCEXCL)
    except OSError:   # not a tty (a socket:// URL, ...): the lock is all there is
        pass


def release_exclusive(fd: int) -> None:
    """Undo TIOCEXCL before closing: it outlives the close, and would lock out the next controller."""
    import fcntl
    import termios

    try:
        fcntl.ioctl(fd, termios.TIOCNXCL)
    except OSError:
        pass


def read_tty(fd: int, timeout: float) -> bytes:
    """What a non-blocking tty holds, after waiting up to timeout for it; b"" when nothing came.

    select comes first because with VMIN = VTIME = 0 (pyserial's setting) an empty tty reads b"":
    after a readable select that means a hang-up, raised as EIO."""
    if not select.select([fd], [], [], timeout if timeout > 0.0 else 0.0)[0]:
        return b""
    try:
        data = os.read(fd, 65536)
    except BlockingIOError:
        return b""
    if not data:
        raise OSError(errno.EIO, "end of file")
    return data


def write_tty(fd: int, data: bytes, timeout: float) -> None:
    """All of data into a non-blocking tty, waiting up to timeout whenever it takes nothing.

    TimeoutError when the output stays blocked that long; other OSErrors as os.write raises them."""
    view = data   # a memoryview only if a write is cut: a frame goes in one write, as a rule
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            if not select.select([], [fd], [], timeout)[1]:
                raise TimeoutError(f"output blocked {timeout * 1e3:.3g} ms") from None
            continue
        if n == len(view):
            return
        view = memoryview(view)[n:]
