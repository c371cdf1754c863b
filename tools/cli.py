"""The ``maglev`` command line: one console script, one module per subcommand.

Each subcommand module is imported only when that subcommand runs (so ``maglev check`` does not pay
for matplotlib) and exposes two functions:

    add_arguments(parser: argparse.ArgumentParser) -> None
    main(args: argparse.Namespace) -> int          # exit status

Exit status, the same for every subcommand:

    0    done
    1    the run failed, or a fault aborted it (outputs kept; the line says why)
    2    bad arguments, file, configuration or URL: refused before anything started
    130  Ctrl-C

Every error is one line on stderr, ``maglev SUB: message``, without a traceback or a class name. A
command marks the moment its run starts with ``run_started()``: a DAQ value error before it is about
the URL or the options (2), after it about what the rig did (1). ``MAGLEV_TRACEBACK=1`` shows the trace.
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import sys

# name -> (module, one-line help). The order is the order of ``maglev --help``.
SUBCOMMANDS = {
    "experiment": ("tools.experiment", "run the paper's two-stage maglev experiment (case 1 or 2) and write metrics, logs, figures"),
    "run": ("tools.run", "run one controller in real time against any DAQ URL"),
    "jitter": ("tools.jitter", "measure loop timing jitter, or sweep injected jitter against tracking quality"),
    "hil": ("tools.hil_cmd", "the hardware-in-the-loop emulator process (maglev hil serve ...)"),
    "check": ("tools.check", "open a DAQ, read the configured channels (volts and metres), write 0 V"),
    "robot": ("tools.robot", "run the 3-DOF manipulator simulation (paper Section IV.A)"),
    "bench": ("tools.bench", "benchmark the controller step, the experiment and the links; write JSON"),
    "estimators": ("tools.estimators", "choose each controller's velocity estimator by one procedure (maglev estimators scan)"),
    "plot": ("tools.plot", "redraw a finished experiment's figures from its CSV logs and metrics.json"),
    "pil": ("tools.pil", "processor-in-the-loop: the firmware on MicroPython (stand-in or a board) against the emulator"),
    "firmware": ("tools.firmware_cmd", "build the files a MicroPython board needs (maglev firmware bundle ...)"),
    "sweep": ("tools.sweep", "Monte Carlo and gain sweeps of the experiment on Dask (local cluster or --scheduler)"),
    "scope": ("tools.scope", "the live scope of a run or of the emulator's truth (UDP JSON stream, PlotJuggler-readable)"),
}

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

# Bounds of the shared option types: a period below a microsecond or above a second is a typo on
# this rig, and a run longer than 1e6 s (11.6 days) is one too (run without --duration until Ctrl-C).
DT_MIN_S, DT_MAX_S = 1e-6, 1.0
DURATION_MAX_S = 1e6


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


_started = False


def run_started() -> None:
    """Mark that the command's run has started: from now on a DAQ value error is a fault (1)."""
    global _started
    _started = True


# ------------------------------------------------------------------------------ argparse types

def _integer(text: str, lo: int) -> int:
    try:
        v = int(text)
    except ValueError:
        v = None
    if v is None or v < lo:
        raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}")
    return v


def seed(text: str) -> int:
    """--seed: an integer >= 0 (the PCG64 seeds of the emulated rig)."""
    return _integer(text, 0)


def positive_int(text: str) -> int:
    """A count: an integer >= 1."""
    return _integer(text, 1)


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds, got {text!r}")
    return v


def dt_s(text: str) -> float:
    """--dt: a control period in [1 us, 1 s]."""
    v = _finite(text)
    if not DT_MIN_S <= v <= DT_MAX_S:
        raise argparse.ArgumentTypeError(f"must be a period between {DT_MIN_S:g} and {DT_MAX_S:g} s, got {text!r}")
    return v


def duration_s(text: str) -> float:
    """--duration: seconds, > 0 and at most DURATION_MAX_S."""
    v = _finite(text)
    if not 0.0 < v <= DURATION_MAX_S:
        raise argparse.ArgumentTypeError(f"must be > 0 and at most {DURATION_MAX_S:g} s, got {text!r}")
    return v


def daq_url(text: str) -> str:
    """--daq: a URL of a known scheme (its options are checked when it is opened)."""
    from drivers import BACKENDS

    scheme, sep, _ = text.partition(":")
    if not sep or scheme.lower() not in BACKENDS:
        what = f"unknown scheme {scheme + ':'!r}" if sep else "no scheme"
        raise argparse.ArgumentTypeError(f"{text!r} has {what}; valid schemes: "
                                         + ", ".join(f"{s}:" for s in BACKENDS))
    return text


def check(kind, text, option):
    """Apply one of the types above outside argparse (to a value a command computes or defaults
    itself): the same refusal, as a UsageError."""
    try:
        return kind(text)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{option} {text}: {exc}") from None


class Parser(argparse.ArgumentParser):
    """argparse, but a refusal is one line (and a pointer to --help) instead of usage + error."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


# ------------------------------------------------------------------------------ error reporting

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


def exit_status(exc: BaseException) -> int:
    """The status an exception that reached the command line gives (see the module docstring)."""
    from drivers import DaqRangeError, DaqValueError
    from drivers.rig import RigFileError
    from firmware_py.params import GainError

    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, (UsageError, RigFileError, GainError)):
        return EXIT_USAGE
    if isinstance(exc, DaqValueError) and not isinstance(exc, DaqRangeError) and not _started:
        return EXIT_USAGE
    return EXIT_FAILED


def _load(name: str):
    module, _ = SUBCOMMANDS[name]
    return importlib.import_module(module)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = Parser(
        prog="maglev",
        description="Finite-time disturbance observer + NFTSM control for a PCI-1711 maglev rig.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    # Only the subcommand being run is imported; the others show their one-line help.
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, (_, helptext) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        if name == wanted:
            _load(name).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    global _started
    _started = False
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(argv)
    except ImportError as exc:
        print(f"maglev: cannot load subcommand: {message_of(exc)}", file=sys.stderr)
        return EXIT_USAGE
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:   # a refusal (2) or --help (0): a status to return, as for any command
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(_load(args.command).main(args) or 0)
    except KeyboardInterrupt:
        print(f"maglev {args.command}: interrupted (Ctrl-C)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:   # every error, a bug's included, is one line; MAGLEV_TRACEBACK shows where
        if os.environ.get("MAGLEV_TRACEBACK"):
            raise
        name = " ".join(filter(None, (args.command, getattr(args, "hil_command", None))))
        print(f"maglev {name}: {message_of(exc)}", file=sys.stderr)
        return exit_status(exc)


if __name__ == "__main__":  # pragma: no cover
    # Run the importable tools.cli, not this __main__ copy: the subcommands raise tools.cli.UsageError,
    # which a second copy of the class would not catch as its own.
    from tools.cli import main as _main
    sys.exit(_main())
