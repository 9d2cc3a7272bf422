"""The ``evertcal`` command line: one parser, one explicit list of subcommand modules.

Each module of :data:`COMMANDS` defines ``register(sub)``, which adds its
subparsers (and their ``func``) to the sub-parser action ``sub``; shared
argument helpers live in :mod:`evertcal.cli.args`. A module imports heavy
packages (PyMC, dask) inside its command functions only, and its choices are
read from the modules that own them when argparse needs them. Values on the
command line carry their units (``--load 0.155N``); JSON output is in SI units
and written by :mod:`evertcal.jsonout` alone.
"""

from __future__ import annotations

import argparse
import sys

from .. import __version__
from . import (
    bench,
    calibrate,
    contact,
    demo,
    design,
    forward,
    predict,
    report,
    sbc,
    study,
    sweep,
)

__all__ = ["COMMANDS", "build_parser", "main", "run"]

#: The subcommand modules, in the order ``evertcal --help`` lists them.
COMMANDS = (forward, bench, calibrate, demo, predict, contact, report, sbc, sweep, study, design)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``evertcal`` command."""
    parser = argparse.ArgumentParser(
        prog="evertcal",
        description="Bayesian calibration of the inflated-beam model of everted and straight tubes",
    )
    parser.add_argument("--version", action="version", version=f"evertcal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        parser.exit(2, f"evertcal {args.command}: error: {err}\n")
    except KeyboardInterrupt:
        print(f"\nevertcal {args.command}: interrupted", file=sys.stderr, flush=True)
        return 130


def run() -> None:
    """The console entry point: :func:`main`, then exit with its code.

    After an interrupt has been answered (exit 130) further SIGINTs are ignored, so that
    one a sampler's threads deliver late, or a second Ctrl-C, cannot turn the exit into a
    death by signal while the interpreter shuts down.
    """
    import os
    import signal

    try:
        code = main()
    except KeyboardInterrupt:  # one that came after the command had answered its own
        code = 130
    if code == 130:
        # nothing is left to do but say so: flush and leave now, so that no KeyboardInterrupt
        # raised late (a signal tripped inside C code, run at interpreter shutdown) can turn
        # the exit into a death by SIGINT
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(130)
    raise SystemExit(code)
