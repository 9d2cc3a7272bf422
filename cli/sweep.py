"""``evertcal sweep``: a design sweep of a calibration run over a grid of conditions.

``evertcal sweep RUN.nc --grid GRID.yaml --out SWEEP.zarr`` evaluates every
posterior draw of the grid's (material, construction) group at every condition
of the grid, on a dask cluster (a local one by default, ``--scheduler`` for a
running one), and writes per condition the posterior mean and 5 %/95 %
quantiles of the collapse probability and of the tip deflection to a Zarr
store, chunk by chunk. Rerunning the same command resumes an interrupted sweep.
See :mod:`evertcal.calib.sweep`.
"""

from __future__ import annotations

import sys
import time

from .args import add_max_draws, add_seed, positive_int

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``sweep`` subparser to the sub-parser action ``sub``."""
    p = sub.add_parser(
        "sweep",
        help="posterior draws x a grid of conditions on dask, reduced over draws, to Zarr",
        description=(
            "Evaluate every posterior draw of a run at every condition of a grid (YAML) and "
            "write, per condition, the posterior mean and 5%/95% quantiles of the collapse "
            "probability and of the tip deflection to a Zarr store, chunk by chunk. Rerun the "
            "same command to resume an interrupted sweep."
        ),
    )
    p.add_argument("run", help="a calibration run (.nc) from `evertcal calibrate` / fit.save_run")
    p.add_argument("--grid", required=True, help="grid YAML: material, construction, conditions")
    p.add_argument("--out", required=True, help="the Zarr store to write or resume (a directory)")
    p.add_argument(
        "--scheduler",
        default=None,
        help="address of a running dask scheduler (e.g. tcp://host:8786); default: local cluster",
    )
    p.add_argument(
        "--workers",
        type=positive_int("--workers"),
        default=None,
        help="local cluster only: single-threaded workers (default: one per CPU)",
    )
    p.add_argument(
        "--chunk",
        type=positive_int("--chunk"),
        default=None,
        help="conditions per task and Zarr chunk (default: a resumed store's, else about "
        "8.4e6 evaluations per task and at least 16 tasks)",
    )
    add_max_draws(
        p,
        type=positive_int("--max-draws"),
        help="use a seeded random subset of this many posterior draws (default: all)",
    )
    add_seed(p, help="seed of the --max-draws subset")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)


class ProgressBar:
    """A one-line progress bar on a stream: chunks, evaluations per second, time left."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last = -1.0

    def __call__(self, info: dict) -> None:
        """Show the state after a chunk finished (``info`` from ``sweep(progress=...)``)."""
        done, total = info["done"], info["total"]
        frac = done / total if total else 1.0
        now = time.perf_counter()
        if not self.tty and done < total and now - self.last < 10.0:
            return  # a log file gets a line every 10 s, not one per chunk
        self.last = now
        rate = info["evaluations"] / info["elapsed"] if info["elapsed"] > 0 else 0.0
        left = info["elapsed"] / info["computed"] * (total - done) if info["computed"] else 0.0
        bar = "#" * round(self.width * frac)
        line = (
            f"sweep [{bar:<{self.width}}] {done}/{total} chunks {100 * frac:5.1f}% "
            f"{rate:.3g} eval/s, {_duration(left)} left"
        )
        end = "" if self.tty and done < total else "\n"
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds // 60 % 60:02d}m"


def _cmd_sweep(args) -> int:
    from pathlib import Path

    from ..calib import fit
    from ..calib import sweep as sw

    grid, text = sw.load_grid(args.grid)
    run = fit.load_run(args.run)
    # before the (long) sweep, as predict and allowable warn
    for w in sw.extrapolation_warnings(run, grid):
        print(f"WARNING: {w}", file=sys.stderr, flush=True)
    client = sw.make_client(args.scheduler, args.workers)
    bar = None if args.quiet else ProgressBar()
    try:
        result = sw.sweep(
            run,
            grid,
            Path(args.out),
            client=client,
            chunk=args.chunk,
            max_draws=args.max_draws,
            seed=args.seed,
            progress=bar,
            run_path=str(Path(args.run).resolve()),
            grid_text=text,
        )
    except KeyboardInterrupt:
        if bar is not None and bar.tty:
            print(file=bar.stream)
        print(
            f"interrupted; the finished chunks are kept in {args.out}: rerun the same command "
            "to resume",
            file=sys.stderr,
        )
        return 130
    finally:
        sw._close(client)
    shape = " x ".join(f"{d} {n}" for d, n in zip(result["dims"], result["shape"], strict=True))
    print(f"store        {result['path']}")
    print(f"grid         {shape} ({grid.material}, {grid.construction})")
    print(f"draws        {result['n_draws']}")
    print(
        f"chunks       {result['chunks']}: {len(result['computed'])} computed, "
        f"{result['skipped']} already done"
    )
    print(
        f"evaluations  {result['evaluations']:.4g} in {result['seconds']:.1f} s "
        f"({result['evaluations_per_second']:.3g}/s)"
    )
    return 0
