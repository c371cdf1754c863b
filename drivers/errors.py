"""The DAQ exception tree: one root, each leaf also a built-in exception so generic handlers work.

    DaqError(Exception)
    +-- DaqValueError(DaqError, ValueError)       a bad value, channel, range, option or URL
    |   +-- DaqRangeError                         an AI code at 0 or maxdata: the input is out of range
    +-- DaqClosedError(DaqError, ValueError)      I/O on a closed DAQ (ValueError, as for closed files)
    +-- DaqTimeoutError(DaqError, TimeoutError)   no answer within the deadline
    +-- DaqLinkError(DaqError, ConnectionError)   the link to a remote rig broke or sent garbage
    |   +-- DaqProtocolError                      a malformed, corrupted or out-of-sequence frame
    |   +-- DaqBusyError                          the rig is in use by another controller
    +-- DaqFaultError(DaqError, RuntimeError)     the rig reported a fault (watchdog trip, frozen sensor)
    +-- DaqDeviceError(DaqError, OSError)         the device (comedi card) reported an error
    +-- DaqLibraryError(DaqError, OSError)        a backend's library is missing or unusable

Raise only the leaves (never DaqError itself) so the command line, which knows the built-in bases,
prints every DAQ failure as one line. Translate lower-level exceptions with ``raise ... from exc``.
"""
from __future__ import annotations


class DaqError(Exception):
    """Root of every error raised by ``drivers``."""


class DaqValueError(DaqError, ValueError):
    """A value the board or the backend cannot take (channel, range, volts, option, URL)."""


class DaqRangeError(DaqValueError):
    """An AI reading at code 0 or maxdata: the true voltage is outside the selected range."""


class DaqClosedError(DaqError, ValueError):
    """An operation on a DAQ that has been closed."""


class DaqTimeoutError(DaqError, TimeoutError):
    """The device or the link did not answer within its deadline."""


class DaqLinkError(DaqError, ConnectionError):
    """The link to a remote rig (serial, CAN) is down or unusable."""


class DaqProtocolError(DaqLinkError):
    """A frame on the link was malformed, corrupted or out of sequence."""


class DaqBusyError(DaqLinkError):
    """The rig is in use: another controller holds the link or its session."""


class DaqFaultError(DaqError, RuntimeError):
    """The rig itself reported a fault: its watchdog cut the coil, or its sensor froze."""


class DaqDeviceError(DaqError, OSError):
    """The device itself reported an error (e.g. a comedi call failed)."""


class DaqLibraryError(DaqError, OSError):
    """A backend's native library or Python module cannot be loaded."""
