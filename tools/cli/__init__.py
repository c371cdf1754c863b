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
DAQ value error before a run starts is about the URL or the options: the library turns it into a
UsageError (maglev.errors.refused_before_run, 2); after it, it is about what the rig did (1).
``MAGLEV_TRACEBACK=1`` shows the trace.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import UsageError, message_of

# name -> (module, one-line help). The order is the order of ``maglev --help``.
SUBCOMMANDS = {
    "experiment": ("maglev.cli.experiment", "run the paper's two-stage maglev experiment (case 1 or 2) and write metrics, logs, figures"),
    "run": ("maglev.cli.run", "run one controller in real time against any DAQ URL"),
    "jitter": ("maglev.cli.jitter", "measure loop timing jitter, or sweep injected jitter against tracking quality"),
    "hil": ("maglev.cli.hil", "the hardware-in-the-loop emulator process (maglev hil serve ...)"),
    "check": ("maglev.cli.check", "open a DAQ, read the configured channels (volts and metres), write 0 V"),
    "robot": ("maglev.cli.robot", "run the 3-DOF manipulator simulation (paper Section IV.A)"),
    "bench": ("maglev.cli.bench", "benchmark the controller step, the experiment and the links; write JSON"),
    "estimators": ("maglev.cli.estimators", "choose each controller's velocity estimator by one procedure (maglev estimators scan)"),
    "plot": ("maglev.cli.plot", "redraw a finished experiment's figures from its CSV logs and metrics.json"),
    "pil": ("maglev.cli.pil", "processor-in-the-loop: the firmware on MicroPython (stand-in or a board) against the emulator"),
    "firmware": ("maglev.cli.firmware", "build the files a MicroPython board needs (maglev firmware bundle ...)"),
    "sweep": ("maglev.cli.sweep", "Monte Carlo and gain sweeps of the experiment on Dask (local cluster or --scheduler)"),
    "scope": ("maglev.cli.scope", "the live scope of a run or of the emulator's truth (UDP JSON stream, PlotJuggler-readable)"),
}

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130







class Parser(argparse.ArgumentParser):
    """argparse, but a refusal is one line (and a pointer to --help) instead of usage + error."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def exit_status(exc: BaseException) -> int:
    """The status an exception that reached the command line gives (see the module docstring)."""
    from maglev.drivers.rig import RigFileError
    from maglev.firmware.params import GainError

    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, (UsageError, RigFileError, GainError)):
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
