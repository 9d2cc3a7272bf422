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
format. Depends on :mod:`evertcal.calib.predict`, xarray, dask.distributed and
zarr; never imports PyMC.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from . import predict
from .ranges import calibrated_ranges, extrapolation

__all__ = [
    "BLOCK_ELEMENTS",
    "CONDITIONS",
    "QUANTILES",
    "SCHEMA",
    "STATISTICS",
    "Condition",
    "Grid",
    "GridError",
    "SweepError",
    "chunk_shape",
    "chunk_statistics",
    "default_chunk",
    "load_grid",
    "make_client",
    "parse_grid",
    "quantile",
    "reduce_draws",
    "sweep",
]

SCHEMA = "evertcal.sweep/1"
CONDITIONS = predict.CONDITIONS  # load, length, pressure, radius, thickness
KINDS = {
    "load": "force",
    "length": "length",
    "pressure": "pressure",
    "radius": "length",
    "thickness": "length",
}
SI_UNITS = {"load": "N", "length": "m", "pressure": "Pa", "radius": "m", "thickness": "m"}
LONG_NAMES = {
    "load": "tip load Q",
    "length": "tube length L",
    "pressure": "gauge pressure p",
    "radius": "tube radius R",
    "thickness": "wall thickness t",
}
QUANTILES = (0.05, 0.95)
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
BLOCK_ELEMENTS = 2**21  # draws x conditions per evaluate() call inside a task (16 MiB per array)
TASK_EVALUATIONS = 2**23  # default draws x conditions per task (1-2 s on one core here)
MIN_TASKS = 16  # the default chunk splits a grid into at least this many tasks where it can
_RANGE_KEYS = ("start", "stop", "num", "unit", "spacing")
_TOP_KEYS = ("material", "construction", *CONDITIONS)


class GridError(ValueError):
    """A grid specification is malformed; the message names the key and the value."""


class SweepError(ValueError):
    """A sweep store cannot be created or resumed (another run or grid, not a sweep store)."""


# --------------------------------------------------------------------------- grid


@dataclass(frozen=True)
class Condition:
    """One quantity of the grid: its values in SI units, and whether it is a grid dimension."""

    name: str
    values: np.ndarray  # 1-D, SI units
    varying: bool  # a range or a list (a dimension), not a scalar

    @property
    def unit(self) -> str:
        """The SI unit of the values."""
        return SI_UNITS[self.name]


@dataclass(frozen=True)
class Grid:
    """A grid of conditions for one (material, construction) group: an outer product.

    The dimensions are the varying quantities, in the order the specification gives
    them; fixed quantities are scalars.
    """

    material: str
    construction: str
    conditions: dict[str, Condition]

    @property
    def dims(self) -> tuple[str, ...]:
        """Names of the varying quantities, in grid order."""
        return tuple(n for n, c in self.conditions.items() if c.varying)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values along each dimension."""
        return tuple(self.conditions[d].values.size for d in self.dims)

    @property
    def size(self) -> int:
        """Number of conditions."""
        return math.prod(self.shape)

    def fixed(self) -> dict[str, float]:
        """The scalar (non-varying) quantities, in SI units."""
        return {n: float(c.values[0]) for n, c in self.conditions.items() if not c.varying}

    def _describe(self, values) -> dict:
        # the grid's identity and dims, with ``values(c)`` describing each condition's values
        return {
            "material": self.material,
            "construction": self.construction,
            "dims": list(self.dims),
            "conditions": {
                n: {"unit": c.unit, "varying": c.varying, **values(c)}
                for n, c in self.conditions.items()
            },
        }

    def canonical(self) -> dict:
        """A plain, JSON-able description in SI units (what the grid hash is taken of)."""
        return self._describe(lambda c: {"values": [float(v) for v in c.values]})

    def summary(self) -> dict:
        """A short description (sizes and ends, SI units), for a store's attributes."""
        return self._describe(
            lambda c: {
                "size": int(c.values.size),
                "first": float(c.values[0]),
                "last": float(c.values[-1]),
            }
        )

    def sha256(self) -> str:
        """SHA-256 of the canonical description (values to full precision)."""
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def _parse_value(text, kind: str, name: str) -> float:
    from evertcal.units import parse

    if isinstance(text, bool) or not isinstance(text, str | int | float):
        raise GridError(
            f"{name}: expected a quantity with a unit such as '10.34 kPa', got {text!r}"
        )
    try:
        return parse(str(text), kind, name)
    except ValueError as err:
        raise GridError(str(err)) from None


def _number(spec: Mapping, key: str, name: str) -> float:
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GridError(
            f"{name}.{key} must be a number (in {name}.unit), got {value!r}; "
            "the unit goes in the 'unit' key"
        )
    if not math.isfinite(value):
        raise GridError(f"{name}.{key} must be finite, got {value!r}")
    return float(value)


def _range(spec: Mapping, name: str) -> np.ndarray:
    unknown = [k for k in spec if k not in _RANGE_KEYS]
    if unknown:
        raise GridError(
            f"{name}: unknown key {unknown[0]!r} in a range; the keys are "
            f"start, stop, num, unit and optionally spacing"
        )
    for key in ("start", "stop", "num", "unit"):
        if key not in spec:
            raise GridError(f"{name}: a range needs {key!r} (keys: start, stop, num, unit)")
    start, stop = _number(spec, "start", name), _number(spec, "stop", name)
    num = spec["num"]
    if isinstance(num, bool) or not isinstance(num, int) or num < 2:
        raise GridError(
            f"{name}.num must be an integer >= 2, got {num!r} (a scalar gives a single value)"
        )
    unit = spec["unit"]
    if not isinstance(unit, str) or not unit.strip():
        raise GridError(f"{name}.unit must be a unit string such as 'kPa', got {unit!r}")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise GridError(f"{name}.spacing must be 'linear' or 'log', got {spacing!r}")
    if spacing == "log" and not (start > 0 and stop > 0):
        raise GridError(
            f"{name}: log spacing needs start > 0 and stop > 0, got start={start!r}, stop={stop!r}"
        )
    kind = KINDS[name]
    a = _parse_value(f"{start!r} {unit}", kind, f"{name}.start")
    b = _parse_value(f"{stop!r} {unit}", kind, f"{name}.stop")
    return np.geomspace(a, b, num) if spacing == "log" else np.linspace(a, b, num)


def _condition(name: str, spec) -> Condition:
    kind = KINDS[name]
    if isinstance(spec, Mapping):
        values, varying = _range(spec, name), True
    elif isinstance(spec, list):
        if not spec:
            raise GridError(f"{name}: the list of values is empty")
        values = np.array([_parse_value(v, kind, f"{name}[{i}]") for i, v in enumerate(spec)])
        varying = True
    else:
        values, varying = np.array([_parse_value(spec, kind, name)]), False
    if not np.all(np.isfinite(values)):
        raise GridError(f"{name} must be finite, got {float(values[~np.isfinite(values)][0])!r}")
    unit = SI_UNITS[name]
    low = float(values.min())
    if name == "load":
        if low < 0:
            raise GridError(f"load must be >= 0 N, got {low!r} N; the allowed range is [0, inf)")
    elif low <= 0:
        raise GridError(
            f"{name} must be > 0 {unit}, got {low!r} {unit}; the allowed range is (0, inf)"
        )
    return Condition(name, values.astype(np.float64), varying)


def parse_grid(spec, source: str = "grid") -> Grid:
    """Build a :class:`Grid` from a parsed YAML mapping.

    Parameters
    ----------
    spec : mapping
        Keys ``material`` and ``construction`` (strings) and, for each of ``load``,
        ``length``, ``pressure``, ``radius`` and ``thickness``, one of

        - a scalar with a unit string, e.g. ``"10.34 kPa"`` or ``"15.8 g"`` (a mass is a
          weight under standard gravity);
        - a range ``{start, stop, num, unit, spacing}``: ``num`` >= 2 values from ``start``
          to ``stop`` (numbers in ``unit``), ``spacing`` ``linear`` (default) or ``log``;
        - a list of unit strings.

        Ranges and lists are the grid's dimensions, in the order they appear; the grid
        is their outer product. Loads must be >= 0, the other quantities > 0.
    source : str
        Where the specification came from, for error messages.

    Returns
    -------
    Grid

    Raises
    ------
    GridError
        Naming the key and the offending value: a missing or unknown key, a value
        without a unit or with a unit of the wrong kind, a malformed range, a value
        out of range, or a grid with no varying quantity.
    """
    if not isinstance(spec, Mapping):
        raise GridError(f"{source}: expected a mapping of keys {list(_TOP_KEYS)}, got {spec!r}")
    unknown = [k for k in spec if k not in _TOP_KEYS]
    if unknown:
        raise GridError(f"{source}: unknown key {unknown[0]!r}; the keys are {list(_TOP_KEYS)}")
    missing = [k for k in _TOP_KEYS if k not in spec]
    if missing:
        raise GridError(f"{source}: missing key {missing[0]!r}; every grid needs {list(_TOP_KEYS)}")
    for key in ("material", "construction"):
        if not isinstance(spec[key], str) or not spec[key]:
            raise GridError(f"{key} must be a non-empty string, got {spec[key]!r}")
    order = [k for k in spec if k in CONDITIONS]
    conditions = {name: _condition(name, spec[name]) for name in order}
    grid = Grid(str(spec["material"]), str(spec["construction"]), conditions)
    if not grid.dims:
        raise GridError(
            f"{source}: no quantity varies; give at least one as a range or a list "
            "(a list of one value gives a single condition)"
        )
    return grid


def load_grid(path) -> tuple[Grid, str]:
    """Read a grid YAML file; returns the grid and the file's text (kept with the results)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise GridError(f"{path}: no such grid file")
    text = path.read_text()
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise GridError(f"{path}: not valid YAML ({err})") from None
    return parse_grid(spec, source=str(path)), text


# --------------------------------------------------------------------------- reduction


def _order_positions(n: int, q: float) -> tuple[int, int, float]:
    """Lower and upper order statistic and weight of the linear rule at probability q.

    numpy's floating-point steps for method="linear" (virtual index n q + (1 - q) - 1), so
    finite results equal ``np.quantile``'s bit for bit.
    """
    h = n * q + (1.0 - q) - 1.0
    k = min(max(math.floor(h), 0), n - 1)
    return k, min(k + 1, n - 1), h - k


def _interpolate(lo: np.ndarray, hi: np.ndarray, g: float) -> np.ndarray:
    """Numpy's two-sided lerp between order statistics, with +inf taken as a limit."""
    if g <= 0.0:
        return lo
    with np.errstate(invalid="ignore"):
        diff = hi - lo  # +inf - +inf is NaN: replaced by lo below
        value = lo + diff * g if g < 0.5 else hi - diff * (1.0 - g)
        value = np.where(np.isposinf(hi), np.inf, value)  # hi - inf (1 - g) would be NaN
    return np.where(lo == hi, lo, value)


def _quantiles_last(b: np.ndarray, qs) -> list[np.ndarray]:
    """Quantiles over the last (contiguous) axis of ``b``, from one partition."""
    n = b.shape[-1]
    positions = [_order_positions(n, q) for q in qs]
    kth = sorted({k for lo, hi, _ in positions for k in (lo, hi)})
    part = np.partition(b, kth, axis=-1)
    return [_interpolate(part[..., lo], part[..., hi], g) for lo, hi, g in positions]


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
    b = np.ascontiguousarray(np.moveaxis(a, axis, -1))
    return _quantiles_last(b, [q])[0]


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
        for i, value in enumerate(_quantiles_last(b, QUANTILES)):
            out[:, 3 * j + 1 + i] = value
        if j == 1:
            out[:, 6] = np.count_nonzero(np.isposinf(b), axis=-1) / b.shape[-1]
    return out.reshape((*shape, len(STATISTICS)))


def _limit_compiled_threads() -> None:
    """One core per dask thread: the compiled forward kernels would otherwise use them all."""
    numba = sys.modules.get("numba")
    if numba is not None:
        numba.set_num_threads(1)  # thread-local in numba's threading layers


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
        prob, y = predict.evaluate(params, *(f[start:stop] for f in flat))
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


# --------------------------------------------------------------------------- cluster


def make_client(scheduler: str | None = None, workers: int | None = None, *, processes=True):
    """A ``dask.distributed`` client: on a remote scheduler, or on a new local cluster.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, e.g. ``"tcp://10.0.0.5:8786"``; it is passed to
        ``distributed.Client`` as given. ``None`` starts a ``LocalCluster``.
    workers : int, optional
        Local cluster only: number of single-threaded workers (default: one per CPU).
    processes : bool
        Local cluster only: workers in processes (default) or threads of this process.

    Returns
    -------
    distributed.Client
        Closing it also closes a local cluster it started.

    Raises
    ------
    ValueError
        If ``workers`` is not a positive integer, or is given with a ``scheduler``.
    """
    import distributed

    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if scheduler is not None:
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise ValueError(
                f"scheduler must be an address such as tcp://host:8786, got {scheduler!r}"
            )
        if workers is not None:
            raise ValueError(
                f"workers={workers!r} applies to a local cluster only; a remote scheduler "
                f"({scheduler}) has the workers it has"
            )
        return distributed.Client(scheduler)
    cluster = distributed.LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=processes,
        dashboard_address=":0",  # any free port: two clusters on one machine must not clash
    )
    client = distributed.Client(cluster)
    client._sweep_cluster = cluster  # closed with the client by _close
    return client


def _close(client) -> None:
    """Close a client and the local cluster it started.

    Every result is in the store by then, so a worker process that is slow to exit (its
    interpreter's teardown on busy cores) is killed without the nanny's warning.
    """
    import logging

    cluster = getattr(client, "_sweep_cluster", None)
    client.close()
    if cluster is not None:
        nanny = logging.getLogger("distributed.nanny")
        level = nanny.level
        nanny.setLevel(logging.ERROR)
        try:
            cluster.close()
        finally:
            nanny.setLevel(level)


# --------------------------------------------------------------------------- store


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


def _version() -> str:
    from evertcal import __version__

    return __version__
