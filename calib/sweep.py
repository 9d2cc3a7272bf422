"""Design sweeps: posterior draws x a grid of conditions, reduced over draws, on dask.

A design study asks, for every condition of a grid (tip load, length,
pressure, radius, wall thickness), how likely a new tube of one (material,
construction) group is to collapse and how far its tip deflects, with the
posterior uncertainty of both. With 4000 draws and 10^6 conditions that is
4e9 evaluations of :func:`evertcal.calib.predict.evaluate`; the draws x
conditions array is never materialised. Each chunk of the grid is one dask
task (``xarray.apply_ufunc(..., dask="parallelized")``) that evaluates its
conditions against all draws, in blocks of at most :data:`BLOCK_ELEMENTS`
values, and keeps per condition only

- ``collapse_probability_mean``, ``_q05``, ``_q95``: the posterior mean of
  P(collapse) and its 5 % and 95 % quantiles over draws;
- ``tip_deflection_mean``, ``_q05``, ``_q95``: the same for the typical
  specimen's tip deflection in m (+inf at and beyond its hinge);
- ``hinge_fraction``: the fraction of draws whose typical specimen is at or
  beyond its hinge (y = +inf).

So the memory of a task is (conditions per block) x draws, whatever the size of
the grid. The reductions run over each condition's draws alone, so a
condition's statistics do not depend on the chunking.

The result goes to a Zarr store created whole (``Dataset.to_zarr(compute=False)``:
shape, coordinates, units, provenance) before any chunk is computed, then
filled region by region: each task writes its own region with zarr (an xarray
``to_zarr(region=...)`` per chunk cost the client about 50 ms of store
opening). A boolean ``done`` array (one Zarr chunk per sweep chunk) records
each chunk once its write has returned; values of chunks not yet done read as
NaN. A sweep that was interrupted resumes where it stopped, recomputing only
the chunks not marked done; the store's attributes carry hashes of the draws
and of the grid, and a resume against another run, grid or chunking is
refused.

A grid file::

    material: ldpe
    construction: everted
    load: {start: 0, stop: 0.3, num: 301, unit: N}
    length: {start: 20, stop: 50, num: 61, unit: cm}
    pressure: [6.89 kPa, 10.34 kPa, 13.79 kPa]
    radius: 12.7 mm
    thickness: 0.0508 mm

Infinite deflections. The mean over draws is +inf as soon as one draw is at
its hinge (the honest mean of a distribution with mass at infinity); read it
together with ``hinge_fraction``. Quantiles use the linear rule (type 7 of
Hyndman and Fan, numpy's default) on the sorted draws, extended to +inf as a
limit: between two order statistics of which the upper is +inf the quantile
is +inf when the interpolation weight on it is positive and the lower value
when that weight is 0; between two +inf it is +inf. Results are never NaN.

The grid is read from YAML (:func:`load_grid`); see :func:`parse_grid` for the
format. This module runs a sweep and re-exports the names of the modules that do
the work: :mod:`evertcal.calib.sweep_grid` (the grid, parsed with units),
:mod:`evertcal.calib.sweep_store` (the Zarr layout, chunking and the ``done``
record) and :mod:`evertcal.calib.sweep_execution` (the reduction over draws and the
dask tasks), and the client of :mod:`evertcal.calib.cluster`. Depends on
:mod:`evertcal.calib.predict`, xarray, dask.distributed and zarr; never imports PyMC.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from . import predict
from .cluster import close_client as _close
from .cluster import make_client
from .draws import QUANTILES
from .ranges import CONDITIONS, calibrated_ranges, extrapolation
from .sweep_execution import (
    BLOCK_ELEMENTS,
    _Counter,
    _lazy,
    _run_chunks,
    chunk_statistics,
    quantile,
    reduce_draws,
)
from .sweep_grid import Condition, Grid, GridError, load_grid, parse_grid
from .sweep_store import (
    QUANTILE_RULE,
    SCHEMA,
    STATISTICS,
    TASK_EVALUATIONS,
    SweepError,
    _chunk_grid,
    _create_store,
    _open_existing,
    _params_sha256,
    _provenance,
    _stored_chunks,
    _template,
    chunk_shape,
    default_chunk,
)

__all__ = [
    "BLOCK_ELEMENTS",
    "CONDITIONS",
    "QUANTILES",
    "SCHEMA",
    "STATISTICS",
    "TASK_EVALUATIONS",
    "Condition",
    "Grid",
    "GridError",
    "SweepError",
    "chunk_shape",
    "chunk_statistics",
    "default_chunk",
    "extrapolation_warnings",
    "load_grid",
    "make_client",
    "parse_grid",
    "quantile",
    "reduce_draws",
    "sweep",
]


def extrapolation_warnings(run: xr.DataTree, grid: Grid) -> list[str]:
    """Where the grid leaves the group's calibrated range, as ``predict`` warns of it.

    One entry per condition whose smallest or largest grid value lies outside the range
    of the run's calibration rows of the grid's group by more than
    ``predict.RANGE_MARGIN`` (a load below the range is no extrapolation); empty if the
    whole grid is inside.
    """
    ranges = calibrated_ranges(run)
    m, c = grid.material, grid.construction
    if not ranges:
        return [
            "extrapolation unknown: the run carries no calibration data, so whether the "
            "grid lies inside the calibrated range cannot be checked"
        ]
    if (m, c) not in ranges:
        return []  # predict.posterior_parameters refuses the group, naming the run's pairs
    out = []
    for name, cond in grid.conditions.items():
        ends = np.array([np.min(cond.values), np.max(cond.values)], dtype=float)
        flags, reasons = extrapolation(ranges, m, c, {name: ends})
        for reason in dict.fromkeys(r for f, r in zip(flags, reasons, strict=True) if f):
            out.append(
                f"extrapolation: the grid's {reason}; the calibration does not cover those "
                "conditions, so the numbers there rest on the model's form alone"
            )
    return list(dict.fromkeys(out))


def sweep(
    run: xr.DataTree,
    grid: Grid,
    out,
    *,
    client=None,
    chunk: int | None = None,
    max_draws: int | None = None,
    seed: int = 0,
    progress: Callable[[dict], None] | None = None,
    run_path: str | None = None,
    grid_text: str | None = None,
) -> dict:
    """Run (or resume) a design sweep into a Zarr store.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run (``fit.load_run``).
    grid : Grid
        The conditions (:func:`load_grid`); its material and construction pick the group.
    out : path
        The Zarr store (a directory). Created whole first; if it exists and was made
        from the same draws, grid and chunking, its finished chunks are kept and only
        the others are computed.
    client : distributed.Client, optional
        Where to compute; default a new local cluster (:func:`make_client`), closed at
        the end. The store must be reachable at ``out`` by the workers (a local or a
        shared filesystem): each task writes its own region.
    chunk : int, optional
        At most this many conditions per task (and per Zarr chunk); default: the chunks of
        the store being resumed, else :func:`default_chunk`.
    max_draws, seed : int, optional
        Use a seeded random subset of the posterior draws (``predict.posterior_parameters``).
    progress : callable, optional
        Called with a dict (``chunk``, ``done``, ``total``, ``computed``, ``evaluations``,
        ``elapsed``) after each chunk is recorded as done.
    run_path, grid_text : str, optional
        Recorded in the store's attributes (where the run came from, the grid YAML).

    Returns
    -------
    dict
        ``path``, ``shape``, ``dims``, ``n_draws``, ``chunks`` (total), ``computed`` (list of
        the chunk indices computed now), ``skipped`` (already done), ``evaluations``
        (computed now), ``seconds`` (wall time of the computation) and
        ``evaluations_per_second``.

    Raises
    ------
    SweepError
        If ``out`` exists and is not a sweep store, or was made from another run, grid
        or chunking.
    ValueError
        From the run or the group (``predict.posterior_parameters``), or a bad ``chunk``.
    """
    import dask.array as da
    import zarr

    if not isinstance(grid, Grid):
        raise TypeError(f"grid must be a Grid (from load_grid or parse_grid), got {type(grid)!r}")
    out = Path(out)
    params = predict.posterior_parameters(
        run, grid.material, grid.construction, max_draws=max_draws, seed=seed
    )
    keys = sorted(k for k, v in params.items() if isinstance(v, np.ndarray))
    n_draws = int(np.asarray(params["modulus"]).size)
    chunks = _stored_chunks(out, grid) if chunk is None else None
    if chunks is None:
        chunks = chunk_shape(
            grid.shape, default_chunk(n_draws, grid.size) if chunk is None else chunk
        )
    n_chunks = math.prod(_chunk_grid(grid.shape, chunks))
    attrs = {
        "schema": SCHEMA,
        "evertcal_version": _version(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "material": grid.material,
        "construction": grid.construction,
        "collapse_law": str(params["collapse_law"]),
        "law": str(params["law"]),
        "n_draws": n_draws,
        "max_draws": -1 if max_draws is None else int(max_draws),
        "draw_seed": int(seed),
        "quantiles": list(QUANTILES),
        "quantile_rule": QUANTILE_RULE,
        "mean_rule": "mean over draws; +inf where any draw is at its hinge (see hinge_fraction)",
        "dims": list(grid.dims),
        "chunk_shape": list(chunks),
        "n_chunks": n_chunks,
        "grid": json.dumps(grid.summary()),
        "grid_yaml": grid_text or "",
        "run_path": run_path or "",
        "store_id": uuid.uuid4().hex,
        "inputs_sha256": _params_sha256(params, keys, grid),
        "grid_sha256": grid.sha256(),
        **_provenance(run),
    }
    table_np = np.stack([np.asarray(params[k], dtype=np.float64) for k in keys])

    own_client = client is None
    if own_client:
        client = make_client()
    table_future = None
    try:
        # a key of its own (hash=False): another sweep's scatter of the same draws must not
        # share, and on release drop, this one's copy
        table_future = client.scatter(table_np, broadcast=True, hash=False)
        table = xr.DataArray(
            da.from_delayed(table_future, shape=table_np.shape, dtype=np.float64),
            dims=("parameter", "sample"),
        )
        lazy, stats = _lazy(grid, params, keys, chunks, table)
        if out.exists():
            done = _open_existing(out, attrs)
        else:
            _create_store(_template(grid, lazy, chunks, attrs), out, chunks)
            done = np.zeros(n_chunks, dtype=bool)
        todo = [int(i) for i in np.flatnonzero(~done)]
        counter = _Counter(progress, n_chunks, int(done.sum()), n_draws)
        done_array = zarr.open_array(str(out), path="done", mode="r+")
        store_id = str(zarr.open_group(str(out), mode="r").attrs["store_id"])
        target = (str(out.resolve()), store_id)
        _run_chunks(client, stats.data, grid, chunks, todo, target, done_array, counter)
        if counter.done == n_chunks and counter.computed:
            zarr.open_group(str(out), mode="r+").attrs["completed_utc"] = datetime.now(
                UTC
            ).isoformat(timespec="seconds")
    finally:
        if table_future is not None:
            table_future.release()
        if own_client:
            _close(client)
    seconds = time.perf_counter() - counter.start
    return {
        "path": str(out),
        "dims": list(grid.dims),
        "shape": list(grid.shape),
        "n_draws": n_draws,
        "chunks": n_chunks,
        "chunk_shape": list(chunks),
        "computed": sorted(counter.indices),
        "skipped": n_chunks - len(todo),
        "evaluations": counter.evaluations,
        "seconds": seconds,
        "evaluations_per_second": counter.evaluations / seconds if seconds > 0 else 0.0,
    }


def _version() -> str:
    from .. import __version__

    return __version__
