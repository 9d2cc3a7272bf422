"""Benchmark of design sweeps on a local dask cluster: scaling, memory, a large sweep.

Run with ``evertcal bench sweep [--quick] [--large N]``. It measures, in one run,

- throughput (evaluations per second: draws x conditions over the wall time of the
  sweep, store creation included, cluster start-up not) on 1 and on 2 local worker
  processes with the same grid, and their ratio;
- the peak resident memory of each worker process (``ru_maxrss``, on a fresh cluster
  per size) at three grid sizes a factor 10 apart, which stays flat because a task
  holds only (conditions per block) x draws values;
- one large sweep (10^9 evaluations by default) on 2 workers, with its rate.

The posterior is synthetic (:func:`synthetic_run`: 4 chains x 1000 draws near the seed's
LDPE numbers): the cost of an evaluation depends on the draws only through the share of
conditions past the hinge, which the grid (loads from 0 to past the collapse load) keeps
realistic. The machine's load average is recorded before and after each part, since
other processes share the cores. Results go to ``OUT/bench_sweep.json``.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import tempfile
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from ..calib import sweep as sw

__all__ = ["grid_of_size", "run", "synthetic_run"]

N_LOADS = 100  # the grid is N_LOADS loads x (size / N_LOADS) lengths


def synthetic_run(n_chain: int = 4, n_draw: int = 1000, seed: int = 0) -> xr.DataTree:
    """A run-shaped DataTree with lognormal draws near the seed's LDPE and nylon numbers."""
    rng = np.random.default_rng(seed)
    sh = (n_chain, n_draw)
    dims = ("chain", "draw")

    def lognormal(median, sd, extra=()):
        return rng.lognormal(np.log(median), sd, size=sh + extra)

    post = xr.Dataset(
        {
            "modulus": ((*dims, "material"), lognormal(np.array([2.27e8, 1.24e8]), 0.05, (2,))),
            "specimen_modulus_scatter": (dims, lognormal(0.05, 0.2)),
            "collapse_factor": (
                (*dims, "material", "construction"),
                lognormal(np.array([[0.9, 1.1], [0.8, 1.05]]), 0.05, (2, 2)),
            ),
            "collapse_scatter": (dims, lognormal(0.06, 0.2)),
        },
        coords={
            "chain": np.arange(n_chain),
            "draw": np.arange(n_draw),
            "material": ["ldpe", "nylon"],
            "construction": ["everted", "straight"],
        },
    )
    tree = xr.DataTree.from_dict({"posterior": post})
    tree.attrs.update(
        {
            "settings": json.dumps(
                {
                    "collapse_law": "load",
                    "law": "comer",
                    "specimen_modulus": True,
                    "threshold_resolution": 0.05,
                }
            ),
            "data_source": "synthetic benchmark posterior",
            "data_sha256": "",
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        }
    )
    return tree


def grid_of_size(size: int) -> sw.Grid:
    """A load x length grid of about ``size`` conditions (LDPE everted, seed's tube).

    Loads run from 0 to 0.3 N and lengths from 0.2 to 0.5 m at 10.34 kPa, R = 12.7 mm,
    t = 0.0508 mm: the collapse load pi p R^3 / L is 0.13-0.32 N, so part of the grid is
    past the hinge, as in a design study.
    """
    n_length = max(2, round(size / N_LOADS))  # at least 2 * N_LOADS conditions
    return sw.parse_grid(
        {
            "material": "ldpe",
            "construction": "everted",
            "load": {"start": 0.0, "stop": 0.3, "num": N_LOADS, "unit": "N"},
            "length": {"start": 0.2, "stop": 0.5, "num": n_length, "unit": "m"},
            "pressure": "10.34 kPa",
            "radius": "12.7 mm",
            "thickness": "0.0508 mm",
        }
    )


def _worker_peak_rss() -> int:
    """Peak resident set size of this process in bytes (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _one(tree, size: int, workers: int, tmp: Path, progress, label: str) -> dict:
    """A fresh local cluster: warm up, sweep ``size`` conditions, read the workers' peak RSS."""
    client = sw.make_client(workers=workers)
    try:
        warm = tmp / f"warm-{label}.zarr"
        sw.sweep(tree, grid_of_size(2 * N_LOADS), warm, client=client, max_draws=200)
        shutil.rmtree(warm)  # every worker has now loaded the compiled kernels
        grid = grid_of_size(size)
        out = tmp / f"{label}.zarr"
        load_before = _load()
        result = sw.sweep(tree, grid, out, client=client)
        peaks = client.run(_worker_peak_rss)
        shutil.rmtree(out)
    finally:
        sw._close(client)
    row = {
        "label": label,
        "workers": workers,
        "conditions": grid.size,
        "draws": result["n_draws"],
        "evaluations": result["evaluations"],
        "chunks": result["chunks"],
        "chunk_shape": result["chunk_shape"],
        "seconds": round(result["seconds"], 3),
        "evaluations_per_second": result["evaluations_per_second"],
        "worker_peak_rss_mib": sorted(round(v / 2**20, 1) for v in peaks.values()),
        "load_before": load_before,
        "load_after": _load(),
    }
    progress(
        f"{label}: {workers} worker(s), {grid.size} conditions x {result['n_draws']} draws = "
        f"{result['evaluations']:.3g} evaluations in {result['seconds']:.1f} s "
        f"({result['evaluations_per_second']:.3g}/s); worker peak RSS "
        f"{row['worker_peak_rss_mib']} MiB; load {load_before} -> {row['load_after']}"
    )
    return row


def run(quick: bool = False, large: float | None = 1e9, progress=print) -> dict:
    """Run the benchmark; returns the measured rows.

    Parameters
    ----------
    quick : bool
        Small sizes (one to two minutes): for a smoke test of the benchmark itself.
    large : float or None
        Evaluations of the large sweep (rounded to the grid); ``None`` skips it.
    progress : callable
        Receives one line per measurement.
    """
    tree = synthetic_run()
    n_draws = 4000
    # conditions of the three memory sizes: 8e5, 8e6, 4e7 evaluations (quick) or 1e7, 1e8,
    # 1e9; the scaling runs use the largest quick one, or the middle one (1e8)
    sizes = [2 * N_LOADS, 20 * N_LOADS, 100 * N_LOADS] if quick else [2_500, 25_000]
    large_size = None
    if large:
        large_size = max(2 * N_LOADS, round(large / n_draws / N_LOADS) * N_LOADS)
    if not quick:
        sizes.append(large_size or 250_000)
    base = sizes[-1] if quick else sizes[1]
    tmp = Path(tempfile.mkdtemp(prefix="evertcal-bench-sweep-"))
    out = {
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
        "n_draws": n_draws,
        "block_elements": sw.BLOCK_ELEMENTS,
        "task_evaluations": sw.TASK_EVALUATIONS,
        "load_start": _load(),
    }
    try:
        one = _one(tree, base, 1, tmp, progress, "scaling-1")
        two = _one(tree, base, 2, tmp, progress, "scaling-2")
        ratio = two["evaluations_per_second"] / one["evaluations_per_second"]
        progress(f"2 workers / 1 worker throughput: {ratio:.2f}x")
        out["scaling"] = {"one": one, "two": two, "ratio": ratio}
        # a fresh 2-worker cluster per size; the scaling run on 2 workers is the middle size
        memory = [
            two if s == base else _one(tree, s, 2, tmp, progress, f"memory-{s}") for s in sizes
        ]
        peaks = [max(r["worker_peak_rss_mib"]) for r in memory]
        progress(
            "worker peak RSS over grid sizes "
            + ", ".join(f"{r['conditions']}: {p} MiB" for r, p in zip(memory, peaks, strict=True))
        )
        out["memory"] = memory
        if large_size is not None:
            same = [r for r in memory if r["conditions"] == grid_of_size(large_size).size]
            out["large"] = same[0] if same else _one(tree, large_size, 2, tmp, progress, "large")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["load_end"] = _load()
    return out
