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

Third-party backends register through the entry-point group ``maglev.daq`` (as python-can's
``can.interface`` does): the entry point's name is the URL scheme, its value the backend's
``module:Class``, a subclass of maglev.drivers.base.DAQ. In a distribution's pyproject.toml:

    [project.entry-points."maglev.daq"]
    mydaq = "mydaq.backend:MyDAQ"        # then open_daq("mydaq:...") opens it

Built-in and installed schemes go through the same lookup (backend_class). The installed entry points
are read only when a URL's scheme is not built in, so opening a built-in scheme costs nothing extra.
A clash: built-ins win. An entry point named like a built-in scheme is ignored, so a URL that works
today names the same backend whatever else is installed (the sim:// results and a real card's
comedi: do not change with a third-party install). Two installed distributions that register the same
new scheme are an error when that scheme is opened (DaqLibraryError naming both): there is no rule to
pick one, so neither is picked.
"""
from __future__ import annotations

import importlib

from .base import DAQ
from .board import PCI1711, Board, Range, Subdevice
from .errors import (DaqBusyError, DaqClosedError, DaqDeviceError, DaqError, DaqFaultError, DaqLibraryError,
                     DaqLinkError, DaqProtocolError, DaqRangeError, DaqTimeoutError, DaqValueError)

__all__ = [
    "BACKENDS", "ENTRY_POINT_GROUP", "open_daq", "accepted_options", "backend_class", "url_scheme",
    "DAQ", "PCI1711", "Board", "Range", "Subdevice",
    "DaqError", "DaqValueError", "DaqRangeError", "DaqClosedError", "DaqTimeoutError", "DaqLinkError",
    "DaqProtocolError", "DaqBusyError", "DaqFaultError", "DaqDeviceError", "DaqLibraryError",
]

#: URL scheme -> "module:Class" of each built-in backend, imported on first use.
BACKENDS = {
    "sim": "maglev.drivers.sim:SimDAQ",
    "comedi": "maglev.drivers.comedi:ComediDAQ",
    "hil-serial": "maglev.drivers.hil_serial:HilSerialDAQ",
    "hil-can": "maglev.drivers.hil_can:HilCanDAQ",
}

#: The entry-point group of third-party backends: name = URL scheme, value = "module:Class".
ENTRY_POINT_GROUP = "maglev.daq"


def _installed() -> dict:
    """scheme -> the ``maglev.daq`` entry points of that name, for the schemes not built in."""
    from importlib.metadata import entry_points

    found: dict = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name.lower() not in BACKENDS:
            found.setdefault(ep.name.lower(), []).append(ep)
    return found


def _entries(scheme: str) -> list[tuple[str, str]]:
    """(who registers it, "module:Class") of the backends of a lowercase scheme: the built-in one, else
    every installed one (more than one is a clash, refused when the scheme is opened)."""
    if scheme in BACKENDS:
        return [("maglev-ftdo", BACKENDS[scheme])]
    return sorted((ep.dist.name if ep.dist else "?", ep.value) for ep in _installed().get(scheme, ()))


def _valid_schemes() -> str:
    return "valid schemes: " + ", ".join(f"{s}:" for s in (*BACKENDS, *_installed()))


def _load(scheme: str, entries: list[tuple[str, str]]) -> type[DAQ]:
    if len(entries) > 1:
        who = "; ".join(f"{dist}: {spec}" for dist, spec in entries)
        raise DaqLibraryError(f"the {scheme}: DAQ scheme is registered by several installed distributions "
                              f"({who}) in the {ENTRY_POINT_GROUP} entry points: uninstall all but one")
    ((_, spec),) = entries
    module_name, _, class_name = spec.partition(":")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as exc:
        raise DaqLibraryError(f"the {scheme}: DAQ backend ({spec}) cannot be loaded: {exc}") from exc
    if not (isinstance(cls, type) and issubclass(cls, DAQ)):
        raise DaqLibraryError(f"the {scheme}: DAQ backend ({spec}) is not a subclass of maglev.drivers.DAQ")
    return cls


def backend_class(scheme: str) -> type[DAQ]:
    """The DAQ class registered for a URL scheme, built in or installed (imported now)."""
    entries = _entries(scheme)
    if not entries:
        raise DaqValueError(f"unknown DAQ URL scheme {scheme!r}; {_valid_schemes()}")
    return _load(scheme, entries)


def _url_entries(url) -> tuple[str, list[tuple[str, str]]]:
    if not isinstance(url, str):
        raise DaqValueError(f"a DAQ URL must be a string, got {type(url).__name__}")
    scheme, sep, _ = url.partition(":")
    entries = _entries(scheme.lower()) if sep else []
    if not entries:
        what = f"unknown scheme {scheme + ':'!r}" if sep else "no scheme"
        raise DaqValueError(f"DAQ URL {url!r} has {what}; {_valid_schemes()}")
    return scheme.lower(), entries


def url_scheme(url: str) -> str:
    """The scheme of a DAQ URL (lowercase) that a backend, built in or installed, has; else a
    DaqValueError naming the valid schemes. Imports no backend: a command checks its --daq with it."""
    return _url_entries(url)[0]


def _url_backend(url) -> type[DAQ]:
    return _load(*_url_entries(url))


def open_daq(url: str, **kwargs) -> DAQ:
    """Open the DAQ a URL names; keyword arguments override the URL's options (see maglev.drivers.base).
    An option the backend does not take is an error: filter with accepted_options(url)."""
    return _url_backend(url).from_url(url, **kwargs)


def accepted_options(url: str) -> frozenset[str]:
    """The options (URL or keyword) the backend of this URL takes, e.g. to pass the experiment's
    case/seed/dt/plant only where they mean something."""
    return _url_backend(url).option_names()
