"""The Zarr store of a design sweep: its layout, chunking, provenance and ``done`` record.

The store is created whole (``Dataset.to_zarr(compute=False)``: shape,
coordinates, units, provenance) before any chunk is computed, then filled
region by region: each task writes its own region with zarr. A boolean
``done`` array (one Zarr chunk per sweep chunk) records each chunk once its
write has returned; values of chunks not yet done read as NaN. The store's
attributes carry hashes of the draws and of the grid, against which a resume
is checked.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from .sweep_grid import Grid

__all__ = [
    "MIN_TASKS",
    "QUANTILE_RULE",
    "SCHEMA",
    "STATISTICS",
    "STAT_ATTRS",
    "TASK_EVALUATIONS",
    "SweepError",
    "chunk_shape",
    "default_chunk",
]

SCHEMA = "evertcal.sweep/1"
STATISTICS = (
    "collapse_probability_mean",
    "collapse_probability_q05",
    "collapse_probability_q95",
    "tip_deflection_mean",
    "tip_deflection_q05",
    "tip_deflection_q95",
    "hinge_fraction",
)
STAT_ATTRS = {
    "collapse_probability_mean": ("1", "posterior mean of P(collapse) of a new specimen"),
    "collapse_probability_q05": ("1", "5 % quantile over draws of P(collapse)"),
    "collapse_probability_q95": ("1", "95 % quantile over draws of P(collapse)"),
    "tip_deflection_mean": ("m", "posterior mean tip deflection of the typical specimen"),
    "tip_deflection_q05": ("m", "5 % quantile over draws of the tip deflection"),
    "tip_deflection_q95": ("m", "95 % quantile over draws of the tip deflection"),
    "hinge_fraction": ("1", "fraction of draws at or beyond the hinge (deflection +inf)"),
}
QUANTILE_RULE = (
    "linear interpolation between order statistics over draws (Hyndman-Fan type 7, numpy's "
    "default), extended to +inf as a limit: +inf when the weight on an infinite order "
    "statistic is positive, the lower value when it is 0; never NaN"
)
TASK_EVALUATIONS = 2**23  # default draws x conditions per task (1-2 s on one core here)
MIN_TASKS = 16  # the default chunk splits a grid into at least this many tasks where it can


class SweepError(ValueError):
    """A sweep store cannot be created or resumed (another run or grid, not a sweep store)."""


def default_chunk(n_draws: int, size: int) -> int:
    """Conditions per task by default.

    About ``TASK_EVALUATIONS`` evaluations per task, and at least ``MIN_TASKS`` tasks for
    a grid of ``size`` conditions where it has that many, so that the workers share
    small grids too. It depends on the inputs only (not on the cluster), so that a
    resume on another cluster finds the same chunks.
    """
    per_task = max(1, TASK_EVALUATIONS // max(int(n_draws), 1))
    return max(1, min(per_task, -(-int(size) // MIN_TASKS)))


def chunk_shape(shape: tuple[int, ...], chunk: int) -> tuple[int, ...]:
    """Chunk sizes along each dimension for at most ``chunk`` conditions per chunk.

    The trailing dimensions are kept whole while they fit; the next one is split into
    the fewest pieces of at most the room left, of equal size but for the last (so no
    sliver of a chunk is left over); the leading ones get size 1 (C-order blocks, so a
    chunk is contiguous in memory).

    Examples
    --------
    >>> chunk_shape((100, 100, 100), 4194)
    (1, 34, 100)
    >>> chunk_shape((10, 1000), 300)
    (1, 250)
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise ValueError(f"chunk must be an integer >= 1 (conditions per task), got {chunk!r}")
    sizes = [1] * len(shape)
    room = int(chunk)
    for i in range(len(shape) - 1, -1, -1):
        if shape[i] <= room:
            sizes[i] = max(shape[i], 1)
            room //= max(shape[i], 1)
            continue
        pieces = -(-shape[i] // room)
        sizes[i] = -(-shape[i] // pieces)
        break
    return tuple(sizes)


def _chunk_grid(shape, chunks) -> tuple[int, ...]:
    return tuple(-(-s // c) for s, c in zip(shape, chunks, strict=True))


def _region(index: int, dims, shape, chunks) -> dict[str, slice]:
    position = np.unravel_index(index, _chunk_grid(shape, chunks))
    return {
        d: slice(int(p) * c, min((int(p) + 1) * c, s))
        for d, p, c, s in zip(dims, position, chunks, shape, strict=True)
    }


def _params_sha256(params: dict, keys: list[str], grid: Grid) -> str:
    h = hashlib.sha256()
    for key in ("collapse_law", "law"):
        h.update(f"{key}={params[key]};".encode())
    h.update(f"material={grid.material};construction={grid.construction};".encode())
    for key in keys:
        a = np.ascontiguousarray(params[key], dtype=np.float64)
        h.update(f"{key}:{a.size};".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _provenance(run) -> dict:
    attrs = dict(run.attrs)
    out = {}
    for key in ("data_source", "data_sha256", "created_utc", "evertcal_version", "sampler"):
        if key in attrs:
            out[f"run_{key}"] = str(attrs[key])
    out["settings"] = str(attrs.get("settings", ""))
    return out


def _template(grid: Grid, lazy: xr.Dataset, chunks, attrs: dict) -> xr.Dataset:
    n_chunks = math.prod(_chunk_grid(grid.shape, chunks))
    ds = lazy.copy()
    import dask.array as da

    # lazy zeros: only the metadata is written, an unwritten chunk reads as its fill value
    # False, so creating the record costs nothing per chunk
    ds["done"] = xr.DataArray(
        da.zeros(n_chunks, dtype=bool, chunks=1),
        dims="chunk",
        attrs={
            "description": "True once every statistic of the chunk's region is written; "
            "chunks are numbered in C order over the chunk grid",
            "chunk_shape": list(chunks),
        },
    )
    ds.attrs = attrs
    return ds


def _create_store(template: xr.Dataset, out: Path, chunks) -> None:
    """Write the store's metadata, coordinates and ``done`` whole, then move it into place."""
    encoding = {name: {"chunks": tuple(chunks)} for name in STATISTICS}
    encoding["done"] = {"chunks": (1,)}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        template.to_zarr(tmp, mode="w", compute=False, encoding=encoding, consolidated=False)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _stored_chunks(out: Path, grid: Grid) -> tuple[int, ...] | None:
    """The chunk shape of an existing sweep store at ``out`` (to resume without --chunk)."""
    import zarr

    if not out.exists():
        return None
    try:
        stored = zarr.open_group(str(out), mode="r").attrs.get("chunk_shape")
    except Exception:  # not a store: _open_existing says so
        return None
    if (
        isinstance(stored, list)
        and len(stored) == len(grid.shape)
        and all(isinstance(c, int) and c >= 1 for c in stored)
    ):
        return tuple(stored)
    return None


def _open_existing(out: Path, attrs: dict) -> np.ndarray:
    """The ``done`` record of an existing store made from the same inputs, else SweepError."""
    import zarr

    try:
        group = zarr.open_group(str(out), mode="r")
        stored = dict(group.attrs)
    except Exception as err:  # any unreadable store: say what it is, do not touch it
        raise SweepError(f"{out}: exists but is not a readable sweep store ({err})") from None
    if stored.get("schema") != SCHEMA:
        raise SweepError(
            f"{out}: exists and is not an evertcal sweep store (schema "
            f"{stored.get('schema')!r}); remove it or choose another --out"
        )
    for key, what in (
        ("inputs_sha256", "run (posterior draws, group or laws)"),
        ("grid_sha256", "grid"),
        ("chunk_shape", "chunking (--chunk)"),
    ):
        if stored.get(key) != attrs[key]:
            raise SweepError(
                f"{out}: was made from another {what}: stored {key} {stored.get(key)!r}, "
                f"this sweep has {attrs[key]!r}; it cannot be resumed with these inputs; "
                "remove it or choose another --out"
            )
    try:
        return np.asarray(group["done"][:], dtype=bool)
    except Exception as err:
        raise SweepError(f"{out}: its chunk record 'done' is unreadable ({err})") from None


@functools.lru_cache(maxsize=4)
def _store_arrays(path: str, store_id: str) -> dict:
    """The statistics' Zarr arrays of a store, opened once per worker process and store.

    ``store_id`` is drawn when the store is created, so a store made anew at the same path
    (say with other chunks) is never written through the handles of an earlier one.
    """
    import zarr

    return {name: zarr.open_array(path, path=name, mode="r+") for name in STATISTICS}


def _write_region(block: np.ndarray, target: tuple, region: tuple) -> int:
    """Write one chunk's statistics (the last axis of ``block``) into its region."""
    arrays = _store_arrays(*target)
    for j, name in enumerate(STATISTICS):
        arrays[name][region] = block[..., j]
    return block.shape[-1]
