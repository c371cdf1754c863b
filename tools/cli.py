"""The ``maglev`` command line: one console script, one module per subcommand.

Each subcommand module is imported only when that subcommand runs (so ``maglev check`` does not pay
for matplotlib or pinocchio) and exposes two functions:

    add_arguments(parser: argparse.ArgumentParser) -> None
    main(args: argparse.Namespace) -> int          # exit status

Errors that a user can act on are raised as ``tools.cli.UsageError`` (or any exception deriving from
``ValueError``/``OSError``/``TimeoutError`` and the project's own error trees); they are printed as one
line on stderr and give exit status 2 (usage) or 1 (runtime). ``MAGLEV_TRACEBACK=1`` shows the trace.
"""
from __future__ import annotations

import argparse
import importlib
import os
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
}


class UsageError(ValueError):
    """A bad command-line value or configuration: shown as one line, exit status 2."""


def _load(name: str):
    module, _ = SUBCOMMANDS[name]
    return importlib.import_module(module)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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
        print(f"maglev: cannot load subcommand: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(_load(args.command).main(args) or 0)
    except KeyboardInterrupt:
        print("maglev: interrupted (Ctrl-C); outputs were driven to 0 V", file=sys.stderr)
        return 130
    except UsageError as exc:
        if os.environ.get("MAGLEV_TRACEBACK"):
            raise
        print(f"maglev {args.command}: {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError, TimeoutError, RuntimeError) as exc:
        if os.environ.get("MAGLEV_TRACEBACK"):
            raise
        cause = f" (caused by {type(exc.__cause__).__name__}: {exc.__cause__})" if exc.__cause__ else ""
        print(f"maglev {args.command}: {type(exc).__name__}: {exc}{cause}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    # `python -m tools.cli` runs this file as __main__: dispatch through the imported module, so the
    # UsageError the subcommands raise (tools.cli's) is the one main() catches.
    from tools.cli import main as _main
    sys.exit(_main())
