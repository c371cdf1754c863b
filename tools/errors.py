"""The errors of the maglev package, and the one-line form the command line prints them in.

Library code raises these (and the DAQ tree of maglev.drivers.errors, the gain and rig-file errors);
only the command line maps them to exit statuses (maglev.cli).
"""
from __future__ import annotations

import contextlib
import importlib
import re

from .drivers.errors import DaqRangeError, DaqValueError


class UsageError(ValueError):
    """A bad command-line value or configuration: shown as one line, exit status 2."""

# The optional packages, each with the extra of pyproject.toml that installs it. The core never
# imports them; a command that needs one asks ``require`` before it starts.
EXTRAS = {"pinocchio": "robot", "scipy": "mat"}


def require(module: str, what: str):
    """``module`` (a key of EXTRAS) imported, or a UsageError saying that ``what`` needs it and
    how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        if exc.name != module:   # the package is there but broken: say what broke
            raise UsageError(f"{what} needs {module}, which cannot be imported: {exc}") from None
        raise UsageError(f"{what} needs {module}, which is not installed: "
                         f"pip install 'maglev-ftdo[{EXTRAS[module]}]'") from None


_CLASS_PREFIX = re.compile(r"\b[A-Z][A-Za-z0-9_]*(?:Error|Exception|Trip|Aborted|Interrupt|Exit):\s*")
_ERRNO = re.compile(r"\[Errno \d+\]\s*")


def message_of(exc: BaseException) -> str:
    """One line: the exception's text and that of each cause not already in it, no class names."""
    parts = []
    seen = set()
    e = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        text = " ".join(_ERRNO.sub("", _CLASS_PREFIX.sub("", str(e))).split())
        if text and not any(text in p for p in parts):
            parts.append(text)
        e = e.__cause__ or (None if e.__suppress_context__ else e.__context__)
    if isinstance(exc, MemoryError) and not parts:
        return "out of memory"
    return "; ".join(parts) or "failed without a message"


@contextlib.contextmanager
def refused_before_run():
    """Around what a command does before its run starts (open the DAQ, configure its channels): a
    DAQ value error there is about the URL or the options, so it becomes a UsageError (exit status 2).
    The same error once the run is going is about what the rig did, and stays a DAQ error (1)."""
    try:
        yield
    except DaqRangeError:
        raise
    except DaqValueError as exc:
        raise UsageError(str(exc)) from exc
