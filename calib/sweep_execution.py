"""Execution of a design sweep: the reduction over draws and the dask tasks.

Each chunk of the grid is one dask task (``xarray.apply_ufunc(...,
dask="parallelized")``) that evaluates its conditions against all draws, in
blocks of at most :data:`BLOCK_ELEMENTS` values (:func:`chunk_statistics`),
and keeps per condition only the statistics of
:data:`evertcal.calib.sweep_store.STATISTICS` (:func:`reduce_draws`). The
reductions run over each condition's draws alone, so a condition's statistics
do not depend on the chunking. A second task per chunk writes it into the
store; the client marks it done as each write returns.
"""

from __future__ import annotations

import math
import time

import numpy as np
import xarray as xr

from .cluster import _limit_compiled_threads
from .draws import QUANTILES, quantiles
from .prediction import evaluate
from .ranges import CONDITIONS
from .sweep_grid import LONG_NAMES, Grid
from .sweep_store import STAT_ATTRS, STATISTICS, _chunk_grid, _region, _write_region

__all__ = [
    "BLOCK_ELEMENTS",
    "chunk_statistics",
    "quantile",
    "reduce_draws",
]

BLOCK_ELEMENTS = 2**21  # draws x conditions per evaluate() call inside a task (16 MiB per array)


def quantile(a, q: float, axis: int = 0) -> np.ndarray:
    """Quantile over one axis by linear interpolation, extended to +inf; never NaN.

    Parameters
    ----------
    a : array_like of float
        Values; +inf allowed, NaN and -inf not.
    q : float
        Probability in [0, 1].
    axis : int
        The axis reduced (the draws).

    Returns
    -------
    numpy.ndarray
        The linear-rule quantile (Hyndman-Fan type 7, numpy's default method): at
        h = (n - 1) q, lo + g (hi - lo) with lo, hi the order statistics floor(h) and
        floor(h) + 1 and g = h - floor(h), computed in numpy's floating-point steps (so
        equal to ``np.quantile`` where all values are finite). Where hi is +inf the value
        is +inf for g > 0 and lo for g = 0; where lo = hi (two +inf included) it is lo.

    Raises
    ------
    ValueError
        If ``q`` is outside [0, 1] or ``a`` holds NaN or -inf.
    """
    a = np.asarray(a, dtype=np.float64)
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1], got {q!r}")
    if np.isnan(a).any() or np.isneginf(a).any():
        raise ValueError("a must not contain NaN or -inf; the allowed range is (-inf, +inf]")
    return quantiles(a, axis, (q,), numpy_steps=True)[0]


def reduce_draws(collapse_probability, tip_deflection) -> np.ndarray:
    """The sweep's statistics over draws (axis 0) of :func:`predict.evaluate`'s output.

    Parameters
    ----------
    collapse_probability, tip_deflection : numpy.ndarray, shape (n_draws, *C)
        Per draw and condition, as returned by :func:`evertcal.calib.predict.evaluate`.
        Never NaN; the deflection may be +inf.

    Returns
    -------
    numpy.ndarray, shape (*C, len(STATISTICS))
        The statistics in the order of :data:`STATISTICS`: mean and :data:`QUANTILES`
        (:func:`quantile`) of each output, then the fraction of draws with an infinite
        deflection.

    Notes
    -----
    Each output is first copied to (condition, draw) order, so that every reduction runs
    over contiguous draws: the partition for the quantiles is then several times faster
    than over strided draws, and the mean is numpy's pairwise sum of each condition's
    draws whatever the number of conditions. A condition's statistics therefore do not
    depend on how the grid is chunked.
    """
    prob = np.asarray(collapse_probability, dtype=np.float64)
    y = np.asarray(tip_deflection, dtype=np.float64)
    shape = prob.shape[1:]
    out = np.empty((math.prod(shape), len(STATISTICS)))
    for j, a in enumerate((prob, y)):
        b = np.ascontiguousarray(a.reshape(a.shape[0], -1).T)  # (conditions, draws)
        out[:, 3 * j] = b.mean(axis=-1)  # +inf for y where any draw is at its hinge
        for i, value in enumerate(quantiles(b, -1, QUANTILES, numpy_steps=True)):
            out[:, 3 * j + 1 + i] = value
        if j == 1:
            out[:, 6] = np.count_nonzero(np.isposinf(b), axis=-1) / b.shape[-1]
    return out.reshape((*shape, len(STATISTICS)))


def chunk_statistics(
    params: dict, load, length, pressure, radius, thickness, *, block: int | None = None
) -> np.ndarray:
    """Evaluate conditions against all draws and reduce over draws, block by block.

    Parameters
    ----------
    params : dict
        From :func:`evertcal.calib.predict.posterior_parameters` (n draws).
    load, length, pressure, radius, thickness : array_like of float
        Conditions in SI units, broadcasting to a shape C (see ``predict.evaluate``).
    block : int, optional
        Conditions per ``evaluate`` call; default ``BLOCK_ELEMENTS // n`` (at least 1),
        so the temporaries hold about ``BLOCK_ELEMENTS`` values whatever C is.

    Returns
    -------
    numpy.ndarray, shape (*C, len(STATISTICS))
        As :func:`reduce_draws` of ``predict.evaluate`` over all of C at once.
    """
    arrays = [np.asarray(a, dtype=np.float64) for a in (load, length, pressure, radius, thickness)]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    flat = [np.broadcast_to(a, shape).reshape(-1) for a in arrays]
    n = np.asarray(params["modulus"]).size
    size = math.prod(shape)
    if block is None:
        block = max(1, BLOCK_ELEMENTS // max(n, 1))
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ValueError(f"block must be an integer >= 1, got {block!r}")
    out = np.empty((size, len(STATISTICS)))
    for start in range(0, size, block):
        stop = min(start + block, size)
        prob, y = evaluate(params, *(f[start:stop] for f in flat))
        out[start:stop] = reduce_draws(prob, y)
    return out.reshape((*shape, len(STATISTICS)))


def _kernel(*arrays, names, fixed, varying, collapse_law, law, block):
    """The dask task: ``arrays`` are the varying conditions' blocks, then (parameter, draw)."""
    _limit_compiled_threads()
    *blocks, table = arrays
    params = {name: table[j] for j, name in enumerate(names)}
    params["collapse_law"] = collapse_law
    params["law"] = law
    cond = dict(fixed)
    cond.update(zip(varying, blocks, strict=True))
    return chunk_statistics(params, *(cond[k] for k in CONDITIONS), block=block)


# --------------------------------------------------------------------------- chunking


def _lazy(grid: Grid, params: dict, keys: list[str], chunks, table):
    """The whole sweep as dask: the Dataset (the store's template) and the statistics.

    The statistics are stacked over (*grid.dims, "statistic"): one apply_ufunc task per
    chunk, which reduces over all draws of its conditions.
    """
    inputs = [
        xr.DataArray(grid.conditions[d].values, dims=d).chunk({d: c})
        for d, c in zip(grid.dims, chunks, strict=True)
    ]
    stats = xr.apply_ufunc(
        _kernel,
        *inputs,
        table,
        input_core_dims=[[]] * len(inputs) + [["parameter", "sample"]],
        output_core_dims=[["statistic"]],
        dask="parallelized",
        output_dtypes=[np.float64],
        dask_gufunc_kwargs={"output_sizes": {"statistic": len(STATISTICS)}},
        kwargs={
            "names": keys,
            "fixed": grid.fixed(),
            "varying": list(grid.dims),
            "collapse_law": params["collapse_law"],
            "law": params["law"],
            "block": None,
        },
    ).transpose(*grid.dims, "statistic")
    ds = xr.Dataset()
    for j, name in enumerate(STATISTICS):
        unit, long_name = STAT_ATTRS[name]
        ds[name] = stats.isel(statistic=j, drop=True)
        ds[name].attrs = {"units": unit, "long_name": long_name}
    for name, c in grid.conditions.items():
        attrs = {"units": c.unit, "long_name": LONG_NAMES[name]}
        if c.varying:
            ds = ds.assign_coords({name: xr.DataArray(c.values, dims=name, attrs=attrs)})
        else:
            ds = ds.assign_coords({name: xr.DataArray(c.values[0], attrs=attrs)})
    return ds, stats


class _Counter:
    """Progress as chunks finish: calls ``progress(info)`` with running totals."""

    def __init__(self, progress, total: int, done: int, evaluations_per_condition: int):
        self.progress = progress
        self.total = total
        self.done = done
        self.computed = 0
        self.indices: list[int] = []
        self.evaluations = 0
        self.per_condition = evaluations_per_condition
        self.start = time.perf_counter()

    def finished(self, index: int, conditions: int) -> None:
        self.done += 1
        self.computed += 1
        self.indices.append(index)
        self.evaluations += conditions * self.per_condition
        if self.progress is not None:
            self.progress(
                {
                    "chunk": index,
                    "done": self.done,
                    "total": self.total,
                    "computed": self.computed,
                    "evaluations": self.evaluations,
                    "elapsed": time.perf_counter() - self.start,
                }
            )


def _run_chunks(client, stats, grid, chunks, todo, target, done_array, counter) -> None:
    """Compute and write the chunks ``todo``; mark each one done once its write returned.

    Each chunk is one block of the apply_ufunc graph ``stats`` (a dask array over
    (*grid.dims, statistic)), followed by a task that writes it into its region of the
    store. The graph is optimised once and all writes are submitted together; the
    scheduler runs them as workers free up, and ``done[i]`` is set on the client as each
    write completes, so an interruption loses at most the chunks in flight.
    """
    import dask
    import distributed

    if not todo:
        return
    grid_of_chunks = _chunk_grid(grid.shape, chunks)
    blocks = stats.to_delayed(optimize_graph=True)  # one Delayed per chunk
    writes, info = [], {}
    for i in todo:
        position = tuple(int(p) for p in np.unravel_index(i, grid_of_chunks))
        region = _region(i, grid.dims, grid.shape, chunks)
        key = f"sweep-write-{target[1]}-{i}"  # unique per store and chunk
        writes.append(
            dask.delayed(_write_region, pure=True)(
                blocks[(*position, 0)],
                target,
                tuple(region[d] for d in grid.dims),
                dask_key_name=key,
            )
        )
        info[key] = (i, math.prod(r.stop - r.start for r in region.values()))
    futures = client.compute(writes)
    try:
        for future in distributed.as_completed(futures):
            future.result()  # a task's error is raised here
            i, conditions = info[future.key]
            done_array[i] = True
            counter.finished(i, conditions)
    except BaseException:
        client.cancel(futures)
        raise
