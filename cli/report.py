"""``evertcal report``: the validation report of saved calibration runs, as one HTML page.

Reads one or more runs (from ``evertcal calibrate`` or ``evertcal demo``) and
the data they were fitted to (checked by its SHA-256), and writes
``DIR/index.html`` with its figures beside it (or embedded with ``--embed``):
one section per scene in the data, the parameters against the seed, the LOO
comparison of the collapse laws when two runs are given, collapse-probability
maps and allowables, diagnostics, the validation against the seed's numbers,
the forward model's numerics (from a saved ``evertcal bench forward``, with
``--bench``), and provenance.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``report`` subparser to the sub-parser action ``sub``."""
    p = sub.add_parser(
        "report",
        help="the validation report (HTML) of one or more calibration runs",
        description="Write DIR/index.html: the validation report of saved calibration runs "
        "of one dataset. Two runs (the load and the displacement collapse law) add their "
        "LOO comparison.",
    )
    p.add_argument("runs", nargs="+", metavar="RUN", help="calibration run files (netCDF)")
    p.add_argument("--data", required=True, help="the measurement CSV the runs were fitted to")
    p.add_argument("--materials", help="materials CSV with tensile_modulus_<unit>")
    p.add_argument("--out", required=True, help="report directory (index.html goes there)")
    p.add_argument(
        "--bench",
        metavar="FILE",
        help="forward benchmark results for the Numerics section (bench_forward.json, "
        "written by evertcal bench forward --out DIR); without it the section is left out",
    )
    p.add_argument("--alpha", type=float, default=0.05, help="accepted P(collapse), default 0.05")
    p.add_argument("--embed", action="store_true", help="embed the figures in index.html")
    p.add_argument("--quiet", action="store_true", help="no progress messages")
    p.set_defaults(func=_cmd_report)


def _names(trees, paths) -> list[str]:
    from ..calib import fit

    laws = [fit.run_settings(t).collapse_law for t in trees]
    if len(set(laws)) == len(laws):
        return laws
    stems = [Path(p).stem for p in paths]
    return stems if len(set(stems)) == len(stems) else [str(p) for p in paths]


def _argv(args) -> list[str]:
    """The command's arguments, rebuilt from the parsed ones (for the provenance)."""
    out = [*args.runs, "--data", args.data, "--out", args.out]
    for flag, value in (("--materials", args.materials), ("--bench", args.bench)):
        if value:
            out += [flag, value]
    out += ["--alpha", f"{args.alpha:g}"]
    return out + (["--embed"] if args.embed else [])


def _cmd_report(args) -> int:
    from ..calib import fit
    from ..datasets import load
    from ..reports import forward_report
    from ..reports.calibration_report import write_report

    if not 0.0 < args.alpha < 1.0:
        raise ValueError(f"--alpha must lie in (0, 1), got {args.alpha!r}")
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    say(f"loading {args.data}")
    ds = load(args.data, materials=args.materials)
    trees = []
    for path in args.runs:
        say(f"loading run {path}")
        trees.append(fit.load_run(path, data=ds))  # RunError (a ValueError) on a data mismatch
    runs = dict(zip(_names(trees, args.runs), trees, strict=True))
    # the report times nothing: the forward benchmark's results come from a file
    forward_results = forward_report.read(args.bench) if args.bench else None
    index = write_report(
        Path(args.out),
        runs,
        ds,
        forward_results=forward_results,
        alpha=args.alpha,
        embed=args.embed,
        provenance={
            "command": "evertcal report " + shlex.join(_argv(args)),
            "materials": args.materials or "",
            "forward benchmark": args.bench or "not given (evertcal report --bench FILE)",
        },
        progress=say,
    )
    print(f"report written to {index.resolve()}")
    return 0
