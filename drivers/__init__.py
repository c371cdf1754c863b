"""PCI-1711-style data acquisition, one URL per backend.

    from maglev import drivers
    with drivers.open_daq("sim://maglev?case=1&seed=0") as daq:
        volts = daq.read_ai(0)
        daq.write_ao(0, 1.2)

Schemes (each backend's module docstring states its URL grammar):

    sim://maglev?...              the emulated rig in process, lockstep (maglev.drivers.sim)
    comedi:/dev/comedi0?...       a real PCI-1711 through libcomedi (maglev.drivers.comedi)
    hil-serial:<port or URL>      the HIL emulator over a serial link (maglev.drivers.hil_serial)
    hil-can:<interface>:<channel> the HIL emulator over CAN (maglev.drivers.hil_can)

Backends are imported only when their scheme is opened. The options every backend takes (channels,
ranges, aref, rig file) are listed in maglev.drivers.base.
"""
from __future__ import annotations

import importlib

from .base import DAQ
from .board import PCI1711, Board, Range, Subdevice
from .errors import (DaqBusyError, DaqClosedError, DaqDeviceError, DaqError, DaqFaultError, DaqLibraryError,
                     DaqLinkError, DaqProtocolError, DaqRangeError, DaqTimeoutError, DaqValueError)

__all__ = [
    "BACKENDS", "open_daq", "accepted_options", "backend_class",
    "DAQ", "PCI1711", "Board", "Range", "Subdevice",
    "DaqError", "DaqValueError", "DaqRangeError", "DaqClosedError", "DaqTimeoutError", "DaqLinkError",
    "DaqProtocolError", "DaqBusyError", "DaqFaultError", "DaqDeviceError", "DaqLibraryError",
]

#: URL scheme -> "module:Class" of its backend, imported on first use.
BACKENDS = {
    "sim": "maglev.drivers.sim:SimDAQ",
    "comedi": "maglev.drivers.comedi:ComediDAQ",
    "hil-serial": "maglev.drivers.hil_serial:HilSerialDAQ",
    "hil-can": "maglev.drivers.hil_can:HilCanDAQ",
}


def backend_class(scheme: str) -> type[DAQ]:
    """The DAQ class registered for a URL scheme (imported now)."""
    spec = BACKENDS.get(scheme)
    if spec is None:
        raise DaqValueError(f"unknown DAQ URL scheme {scheme!r}; valid schemes: "
                            + ", ".join(f"{s}:" for s in BACKENDS))
    module_name, _, class_name = spec.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise DaqLibraryError(f"the {scheme}: DAQ backend ({spec}) cannot be loaded: {exc}") from exc


def _url_backend(url) -> type[DAQ]:
    if not isinstance(url, str):
        raise DaqValueError(f"a DAQ URL must be a string, got {type(url).__name__}")
    scheme, sep, _ = url.partition(":")
    if not sep or scheme.lower() not in BACKENDS:
        what = f"unknown scheme {scheme + ':'!r}" if sep else "no scheme"
        raise DaqValueError(f"DAQ URL {url!r} has {what}; valid schemes: "
                            + ", ".join(f"{s}:" for s in BACKENDS))
    return backend_class(scheme.lower())


def open_daq(url: str, **kwargs) -> DAQ:
    """Open the DAQ a URL names; keyword arguments override the URL's options (see maglev.drivers.base).
    An option the backend does not take is an error: filter with accepted_options(url)."""
    return _url_backend(url).from_url(url, **kwargs)


def accepted_options(url: str) -> frozenset[str]:
    """The options (URL or keyword) the backend of this URL takes, e.g. to pass the experiment's
    case/seed/dt/plant only where they mean something."""
    return _url_backend(url).option_names()
