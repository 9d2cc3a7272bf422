"""Predictions from a calibration run: collapse probability, deflection, design allowables.

For a new specimen of a (material, construction) group, each posterior draw
gives

- the tip deflection of the group's typical (median) specimen: modulus
  ``modulus[material]`` and collapse factor ``collapse_factor[m, c]``, whose
  smoothmax(1, f) scales wrinkling as in the model,
  y = forward.tip_deflection(Q, L, p s, R, t, E), +inf at and beyond the hinge;
- the probability that a new specimen collapses, with every per-tube variation of
  the run (the one definition of a new tube is in :mod:`evertcal.calib.draws`):

  * load law: P = Phi((log(Q L / (pi p R^3)) - log collapse_factor) / collapse_scatter),
    the chance that the specimen's own factor f_s lies below the root moment fraction;
  * displacement law: P = Phi((log y - log displacement_threshold) / collapse_spread),
    with collapse_spread = sqrt(threshold_scatter^2 + threshold_resolution^2 +
    specimen_modulus_scatter^2) (the new tube's threshold and its modulus both vary,
    and its deflection scales as 1 / E), and P = 1 at the hinge;
  * a run without collapse observations has no collapse probability: :func:`predict`
    leaves it out and says so, :func:`allowable` refuses.

The posterior predictive collapse probability of a new specimen is the mean of
P over the draws; the spread of P over the draws (its 5 % and 95 % quantiles)
is the epistemic uncertainty of that probability.

Layers: :func:`posterior_parameters` flattens a run's draws for one group into
plain arrays and :func:`evaluate` is the inner loop over draws x conditions
(numpy, on the compiled universal functions of :mod:`evertcal.forward`).
:func:`predict` summarises it over many conditions in chunks; :func:`allowable`
solves P(collapse) = alpha for a load, a length or a pressure.

Depends on :mod:`evertcal.forward` and :mod:`evertcal.calib.draws`; never imports PyMC.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import xarray as xr
from evertcal.forward import deflection_factor, load_from_tip_deflection
from evertcal.forward import universal as _fw_universal
from evertcal.forward._validate import as_float, finite, positive
from scipy.special import ndtr, ndtri

from .draws import (
    _lerp,
    check_group,
    draw_index,
    flatten,
    group_collapse_law,
    posterior,
    posterior_parameters,
    quantiles,
    smoothmax1,
)
from .fit import run_settings

__all__ = [
    "CONDITIONS",
    "RANGE_MARGIN",
    "STATS",
    "allowable",
    "calibrated_ranges",
    "evaluate",
    "group_collapse_law",
    "posterior_parameters",
    "predict",
    "smoothmax1",
]

CONDITIONS = ("load", "length", "pressure", "radius", "thickness")
"""The numeric conditions of a prediction, in SI units (N, m, Pa, m, m)."""
UNITS = {"load": "N", "length": "m", "pressure": "Pa", "radius": "m", "thickness": "m"}
STATS = ("mean", "q05", "q95")
"""Summary statistics over the posterior draws (the ``stat`` coordinate)."""
QUANTILES = (0.05, 0.95)
RANGE_MARGIN = 0.10
"""A condition up to 10 % outside the range of its group's calibration rows is not flagged."""
CHUNK_ELEMENTS = 1 << 18  # draws x conditions per chunk: 2 MB per float64 array, cache-sized
SOLVE_FOR = ("load", "length", "pressure")
NO_COLLAPSE = (
    "collapse probability not available: the run has no collapse observations "
    "(its table has no 'collapsed' column)"
)
_BISECT_RTOL = 4e-16  # bisection in log x stops when hi / lo - 1 is below this
_BISECT_MAX = 200


# --------------------------------------------------------------------------- compiled kernels

_numba = None
if _fw_universal._numba is not None:  # forward's switch (EVERTCAL_NO_NUMBA) applies here too
    try:
        import numba as _numba
    except ImportError:  # forward found numba, so this does not happen
        _numba = None

if _numba is not None:
    import types

    # as in evertcal.forward._numba_kernels: inf and nan kept, disk cache only under the
    # installed module name
    _OPTS = {
        "cache": __name__ == "evertcal.calib.predict",
        "fastmath": {"contract", "nsz"},
        "error_model": "numpy",
        "nogil": True,
    }
    _PARALLEL_MIN = 20_000  # below this, waking the thread pool costs more than the work

    def _twins(fn):
        """A threaded and a serial compiled version of a loop, with distinct cache names."""
        name = fn.__name__.removesuffix("_py") + "_serial"
        twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__)
        twin.__qualname__ = name
        return _numba.njit(parallel=True, **_OPTS)(fn), _numba.njit(**_OPTS)(twin)

    @_numba.njit(**_OPTS)
    def _select(a, left, right, k):
        """Floyd-Rivest selection: a[k] becomes the k-th smallest of a[left:right + 1].

        Afterwards a[left:k] <= a[k] <= a[k + 1:right + 1]. About n + min(k, n - k)
        comparisons, against some 3 n for a median-of-three quickselect. The algorithm's
        recursion (a selection in a sample range first, for a good pivot) runs on an
        explicit stack: numba cannot cache recursive functions.
        """
        lefts = np.empty(64, dtype=np.int64)
        rights = np.empty(64, dtype=np.int64)
        sampled = np.zeros(64, dtype=np.bool_)
        depth = 0
        lefts[0], rights[0] = left, right
        while depth >= 0:
            left, right = lefts[depth], rights[depth]
            if right <= left:
                depth -= 1
                continue
            if right - left > 600 and not sampled[depth]:
                sampled[depth] = True
                n = right - left + 1
                i = k - left + 1
                z = math.log(n)
                s = 0.5 * math.exp(2.0 * z / 3.0)
                sd = 0.5 * math.sqrt(z * s * (n - s) / n) * (1.0 if 2 * i >= n else -1.0)
                depth += 1
                lefts[depth] = max(left, int(k - i * s / n + sd))
                rights[depth] = min(right, int(k + (n - i) * s / n + sd))
                sampled[depth] = False
                continue
            sampled[depth] = False
            t = a[k]
            i, j = left, right
            a[left], a[k] = a[k], a[left]
            if a[right] > t:
                a[right], a[left] = a[left], a[right]
            while i < j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
                while a[i] < t:
                    i += 1
                while a[j] > t:
                    j -= 1
            if a[left] == t:
                a[left], a[j] = a[j], a[left]
            else:
                j += 1
                a[j], a[right] = a[right], a[j]
            if j <= k:
                left = j + 1
            if k <= j:
                right = j - 1
            lefts[depth], rights[depth] = left, right

    @_numba.njit(**{**_OPTS, "fastmath": False})  # no FMA: the same rounding as numpy
    def _lerp_kernel(a, b, t):
        if t == 0.0 or a == b:
            return a
        if b == math.inf:
            return math.inf
        d = b - a
        return a + d * t if t < 0.5 else b - d * (1.0 - t)

    def _summarise_py(x, ks, ts, mean, quant):
        # per column j of x (draws x conditions): the mean and the quantiles by numpy's
        # "linear" method, with ks = floor(q (n - 1)) ascending and ts the fractions. Each
        # quantile needs the k-th and (k + 1)-th smallest: one selection, and a scan of the
        # short side (below k in the lower half, above k + 1 in the upper half).
        n, c = x.shape
        for j in _numba.prange(c):
            col = np.empty(n)
            acc = 0.0
            for i in range(n):
                v = x[i, j]
                col[i] = v
                acc += v
            mean[j] = acc / n
            left = 0  # col[:left] holds no value above col[left:]
            for m in range(ks.size):
                k = ks[m]
                if ts[m] > 0.0 and 2 * k < n:
                    _select(col, left, n - 1, k + 1)
                    top = left
                    for i in range(left + 1, k + 1):
                        if col[i] > col[top]:
                            top = i
                    col[k], col[top] = col[top], col[k]
                    lo, hi = col[k], col[k + 1]
                else:
                    _select(col, left, n - 1, k)
                    lo = col[k]
                    hi = lo
                    if ts[m] > 0.0:
                        hi = col[k + 1]
                        for i in range(k + 2, n):
                            hi = min(hi, col[i])
                quant[m, j] = _lerp_kernel(lo, hi, ts[m])
                left = k

    _summarise_kernel, _summarise_kernel_serial = _twins(_summarise_py)


# --------------------------------------------------------------------------- posterior draws

_posterior = posterior
_flat = flatten
_draw_index = draw_index


# --------------------------------------------------------------------------- the inner loop


def _load(value) -> np.ndarray:
    q = finite("load", value, "N")
    if q.size and q.min() < 0:
        raise ValueError(
            f"load must be >= 0 N, got {float(q.min())!r}; the allowed range is [0, inf)"
        )
    return q


def _condition_arrays(load, length, pressure, radius, thickness):
    arrays = (
        _load(load),
        positive("length", length, "m"),
        positive("pressure", pressure, "Pa"),
        positive("radius", radius, "m"),
        positive("thickness", thickness, "m"),
    )
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    return tuple(np.broadcast_to(a, shape).reshape(-1) for a in arrays), shape


def evaluate(params: dict, load, length, pressure, radius, thickness):
    """Collapse probability and typical tip deflection per posterior draw and condition.

    Parameters
    ----------
    params : dict
        From :func:`posterior_parameters` (n draws).
    load : array_like of float
        Tip load Q in N (Q >= 0).
    length, pressure, radius, thickness : array_like of float
        L in m, gauge p in Pa, R in m, t in m, all > 0. The five broadcast to a shape C.

    Returns
    -------
    collapse_probability, tip_deflection : numpy.ndarray of float64, shape (n, *C)
        Per draw, the probability that a new specimen of the group collapses, in
        [0, 1], and the typical specimen's tip deflection in m (+inf at and beyond
        its hinge). The probability is NaN only for a run without collapse
        observations (``collapse_law == "none"``), which has none; never otherwise.

    Notes
    -----
    y = Q L^3 / (3 pi E t R^3) h(Q L / (p s R^3)) with s = smoothmax(1, collapse_factor)
    (:func:`evertcal.forward.tip_deflection` at pressure p s). Under the load law
    P = Phi((log(Q L / (pi p R^3)) - log f) / collapse_scatter); under the displacement
    law P = Phi((log y - log d) / collapse_spread), which is 1 where y is infinite:
    a new tube's threshold and modulus both vary (see :mod:`evertcal.calib.draws`).

    Cost per draw x condition: the compiled universal function h, scipy's ``ndtr`` and a
    few in-place SIMD passes (a log, products); two output arrays and no other
    temporary of that size. (A fused compiled pass was slower: numba's scalar ``erfc``
    and ``log`` cost more than numpy's vectorised ``log`` and scipy's ``ndtr``.)
    """
    (Q, L, p, R, t), shape = _condition_arrays(load, length, pressure, radius, thickness)
    E = np.asarray(params["modulus"], dtype=np.float64)
    s = np.asarray(params["wrinkle_scale"], dtype=np.float64)
    n = E.size
    lr = L / R
    xi = (Q / p) * lr / (R * R)  # xi_L at scale 1, per condition
    pref = Q * lr**3 / (3.0 * np.pi * t)  # y = pref / E h(xi / s)
    inv_e = 1.0 / E
    law = params["collapse_law"]
    with np.errstate(divide="ignore"):
        if law == "load":
            log_a = np.log(params["collapse_factor"])
            inv_b = 1.0 / np.asarray(params["collapse_scatter"], dtype=np.float64)
            log_m = np.log(xi / np.pi)  # -inf at Q = 0: probability 0
        elif law == "displacement":
            # a new tube: its own threshold and its own modulus (evertcal.calib.draws)
            log_a = np.log(params["displacement_threshold"])
            inv_b = 1.0 / np.asarray(params["collapse_spread"], dtype=np.float64)

    prob = np.empty((n, xi.size))
    np.divide(xi[None, :], s[:, None], out=prob)
    y = deflection_factor(prob, params["law"])  # h(xi / s): +inf at and beyond the hinge
    y *= pref[None, :]
    y *= inv_e[:, None]
    tiny = (pref == 0.0) & (Q > 0.0)  # an underflowed prefactor: inf at the hinge, not 0 * inf
    if tiny.any():
        cols = y[:, tiny]
        y[:, tiny] = np.where(np.isnan(cols), np.inf, cols)
    if law == "none":  # no collapse observations in the run: no collapse probability
        prob.fill(np.nan)
        return prob.reshape((n, *shape)), y.reshape((n, *shape))
    with np.errstate(divide="ignore"):
        if law == "load":
            np.subtract(log_m[None, :], log_a[:, None], out=prob)
        else:
            np.log(y, out=prob)  # -inf at y = 0, +inf at the hinge: probabilities 0 and 1
            prob -= log_a[:, None]
    prob *= inv_b[:, None]
    ndtr(prob, out=prob)
    return prob.reshape((n, *shape)), y.reshape((n, *shape))


# --------------------------------------------------------------------------- summaries


def _positions(n: int, qs=QUANTILES):
    v = np.asarray(qs, dtype=np.float64) * (n - 1)
    k = np.floor(v).astype(np.int64)
    return k, v - k


def _summarise(x: np.ndarray):
    """Mean and QUANTILES over axis 0 of (n, c): arrays (c,) and (len(QUANTILES), c)."""
    n, c = x.shape
    ks, ts = _positions(n)
    if _numba is not None:
        mean = np.empty(c)
        quant = np.empty((ks.size, c))
        kernel = _summarise_kernel if x.size >= _PARALLEL_MIN else _summarise_kernel_serial
        kernel(x, ks, ts, mean, quant)
        return mean, quant
    kth = np.unique(np.concatenate([ks, np.minimum(ks + 1, n - 1)]))
    part = np.partition(x, kth, axis=0)
    lo = part[ks]
    hi = part[np.minimum(ks + 1, n - 1)]
    return x.mean(axis=0), _lerp(lo, hi, ts[:, None])


def _quantiles(x: np.ndarray, axis=0) -> np.ndarray:
    """QUANTILES over ``axis`` (numpy's linear method, infinities kept)."""
    return quantiles(x, axis, QUANTILES)


# --------------------------------------------------------------------------- conditions, ranges


def _as_table(conditions) -> dict[str, np.ndarray]:
    """Columns of ``conditions`` (DataFrame, mapping of arrays or xarray.Dataset) as 1-D arrays."""
    required = ("material", "construction", *CONDITIONS)
    if isinstance(conditions, xr.Dataset):
        present = [k for k in required if k in conditions.variables]
        arrays = xr.broadcast(*(conditions[k] for k in present)) if present else []
        cols = {k: np.asarray(a.values).reshape(-1) for k, a in zip(present, arrays, strict=True)}
    elif isinstance(conditions, Mapping) or hasattr(conditions, "columns"):
        keys = list(conditions.columns) if hasattr(conditions, "columns") else list(conditions)
        cols = {k: np.asarray(conditions[k]) for k in required if k in keys}
    else:
        raise TypeError(
            "conditions must be a pandas DataFrame, a dict of arrays or an xarray.Dataset, "
            f"got {type(conditions)!r}"
        )
    missing = [k for k in required if k not in cols]
    if missing:
        raise ValueError(f"conditions lack {missing}; required are {list(required)} (SI units)")
    for k, v in cols.items():
        if v.ndim > 1:
            raise ValueError(f"conditions[{k!r}] must be 1-D, got shape {v.shape}")
    try:
        arrays = np.broadcast_arrays(*(np.atleast_1d(cols[k]) for k in required))
    except ValueError:
        sizes = {k: int(np.size(v)) for k, v in cols.items()}
        raise ValueError(f"conditions have columns of different lengths: {sizes}") from None
    out = dict(zip(required, arrays, strict=True))
    for k in ("material", "construction"):
        if out[k].dtype.kind not in "UOS":
            raise TypeError(f"conditions[{k!r}] must hold strings, got dtype {out[k].dtype}")
        out[k] = out[k].astype(str)
    for k in CONDITIONS:
        out[k] = as_float(k, out[k])
    _condition_arrays(*(out[k] for k in CONDITIONS))  # raises naming a bad value
    return out


def calibrated_ranges(run) -> dict[tuple[str, str], dict[str, tuple[float, float]]]:
    """Per (material, construction): the (min, max) of each condition over its calibration rows.

    From the run's ``evertcal_data`` (all of a group's rows, collapsed ones included; NaN
    entries, such as the unknown loads of obstacle rows, are skipped). Empty when the run
    carries no data.
    """
    if "evertcal_data" not in run.children:
        return {}
    ds = run["evertcal_data"].to_dataset()
    mat = ds["material"].values.astype(str)
    con = ds["construction"].values.astype(str)
    out = {}
    for m, c in sorted(set(zip(mat, con, strict=True))):
        rows = (mat == m) & (con == c)
        ranges = {}
        for k in CONDITIONS:
            v = ds[k].values[rows].astype(float)
            v = v[np.isfinite(v)]
            if v.size:
                ranges[k] = (float(v.min()), float(v.max()))
        out[(str(m), str(c))] = ranges
    return out


def _check_pairs(run, pairs) -> dict:
    """Raise for a pair not in the run (or without data); return the calibrated ranges."""
    for m, c in pairs:
        check_group(run, m, c)
    ranges = calibrated_ranges(run)
    if ranges:
        for m, c in pairs:
            if (m, c) not in ranges:
                raise ValueError(
                    f"material/construction pair ({m!r}, {c!r}) has no calibration data in the "
                    f"run (its posterior there is the prior); the run's pairs are {sorted(ranges)}"
                )
    return ranges


def _fmt(name: str, value: float) -> str:
    return f"{value:.4g} {UNITS[name]}"


def _extrapolation(ranges, m, c, values: dict[str, np.ndarray], margin=RANGE_MARGIN):
    """Boolean flags and reasons for conditions outside the group's calibrated range."""
    size = np.broadcast(*values.values()).size if values else 0
    flags = np.zeros(size, dtype=bool)
    reasons = [[] for _ in range(size)]
    if not ranges:
        flags[:] = True
        for r in reasons:
            r.append("the run carries no calibration data, so its range is unknown")
        return flags, ["; ".join(r) for r in reasons]
    group = ranges[(m, c)]
    for k, v in values.items():
        if k not in group:
            continue
        lo, hi = group[k]
        # a load below the range is no extrapolation: towards Q = 0 the model tends to the
        # classical beam, which the smallest calibrated loads already pin
        low = 0.0 if k == "load" else lo * (1.0 - margin)
        v = np.broadcast_to(v, (size,))
        for i in np.flatnonzero((v < low) | (v > hi * (1.0 + margin))):
            side = "below" if v[i] < low else "above"
            reasons[i].append(
                f"{k} {_fmt(k, v[i])} is {side} the calibrated {_fmt(k, lo)} to {_fmt(k, hi)} "
                f"of {m}/{c} (margin {margin:.0%})"
            )
            flags[i] = True
    return flags, ["; ".join(r) for r in reasons]


# --------------------------------------------------------------------------- predict


def _single_threaded_kernels() -> None:
    if _numba is not None:
        _numba.set_num_threads(1)  # thread-local: compiled loops of this thread run serially


def _map(work, tasks, workers) -> None:
    """Run ``work`` on every task, in ``workers`` threads (numpy and the kernels drop the GIL)."""
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1 or None, got {workers!r}")
    workers = min(int(workers), len(tasks))
    if workers <= 1:
        before = _numba.get_num_threads() if _numba is not None else None
        _single_threaded_kernels()
        try:
            for task in tasks:
                work(task)
        finally:
            if before is not None:
                _numba.set_num_threads(before)
        return
    with ThreadPoolExecutor(workers, initializer=_single_threaded_kernels) as pool:
        for _ in pool.map(work, tasks):
            pass


def predict(run, conditions, *, max_draws=None, chunk_size=None, workers=None) -> xr.Dataset:
    """Posterior predictive collapse probability and tip deflection for new conditions.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run.
    conditions : pandas.DataFrame, dict of array_like, or xarray.Dataset
        Columns ``material``, ``construction`` (str) and ``load`` (N, >= 0), ``length``
        (m), ``pressure`` (gauge, Pa), ``radius`` (m), ``thickness`` (m), all > 0 but the
        load; scalars broadcast against the 1-D columns.
    max_draws : int, optional
        Use at most this many posterior draws per group (a fixed random subset; see
        :func:`posterior_parameters`).
    chunk_size : int, optional
        Conditions evaluated at once; by default about 2.6e5 / draws, so that each
        draws x conditions block is about 2 MB. Memory stays a few such blocks whatever
        the number of conditions.
    workers : int, optional
        Threads that evaluate chunks side by side, each single-threaded (default: one per
        CPU). On a busy machine this wastes far less than threaded kernels, whose
        threads wait for each other at every barrier.

    Returns
    -------
    xarray.Dataset
        Over dims ``condition`` and ``stat`` = ``mean | q05 | q95``:

        ``collapse_probability`` (condition, stat)
            ``mean``: the posterior predictive probability that a new specimen collapses
            (the mean over draws); ``q05``/``q95``: the 5 % and 95 % quantiles over draws
            of the per-draw probability (the uncertainty of that probability).
        ``tip_deflection`` (condition, stat), m
            The typical specimen's tip deflection: mean and quantiles over draws.
            +inf where draws reach the hinge: the mean is +inf if any draw does, q95 if
            more than about 5 % of them do.
        ``extrapolation`` (condition), bool, and ``extrapolation_reason`` (condition), str
            Whether a condition lies outside its group's calibrated range by more than
            :data:`RANGE_MARGIN` (a load below it is not flagged), and why ("" if not).

        The conditions are coordinates along ``condition``, with ``collapse_law``, the
        law that governs each condition's group (under a displacement run, only its
        threshold constructions collapse at a displacement); attributes give units, the
        run's collapse law and the number of draws per group (``draws``, a JSON object keyed
        by "material/construction").

    Raises
    ------
    ValueError
        For a material/construction pair that is not in the run or has no calibration
        data (never answered), missing columns, or invalid conditions (the message names
        the column and the value).
    """
    cols = _as_table(conditions)
    size = cols["load"].size
    if chunk_size is not None and (
        not isinstance(chunk_size, int | np.integer)
        or isinstance(chunk_size, bool)
        or chunk_size < 1
    ):
        raise ValueError(f"chunk_size must be an integer >= 1 or None, got {chunk_size!r}")
    pairs = sorted(
        {(str(m), str(c)) for m, c in zip(cols["material"], cols["construction"], strict=True)}
    )
    ranges = _check_pairs(run, pairs)
    settings = run_settings(run)
    out = {
        name: np.empty((size, len(STATS))) for name in ("collapse_probability", "tip_deflection")
    }
    flags = np.zeros(size, dtype=bool)
    reasons = np.empty(size, dtype=object)
    laws = np.empty(size, dtype=object)
    draws = {}
    tasks = []
    for m, c in pairs:
        idx = np.flatnonzero((cols["material"] == m) & (cols["construction"] == c))
        params = posterior_parameters(run, m, c, max_draws=max_draws)
        n = params["modulus"].size
        draws[f"{m}/{c}"] = n
        laws[idx] = params["collapse_law"]
        step = chunk_size or max(1, CHUNK_ELEMENTS // n)
        tasks += [(params, idx[i : i + step]) for i in range(0, idx.size, step)]
        f, r = _extrapolation(ranges, m, c, {k: cols[k][idx] for k in CONDITIONS})
        flags[idx] = f
        reasons[idx] = r

    def work(task):
        params, sel = task
        prob, y = evaluate(params, *(cols[k][sel] for k in CONDITIONS))
        for name, x in (("collapse_probability", prob), ("tip_deflection", y)):
            mean, quant = _summarise(x)
            out[name][sel, 0] = mean
            out[name][sel, 1:] = quant.T

    _map(work, tasks, workers)
    coords = {"condition": np.arange(size), "stat": list(STATS)}
    coords.update({k: ("condition", cols[k]) for k in ("material", "construction")})
    coords.update({k: ("condition", cols[k], {"units": UNITS[k]}) for k in CONDITIONS})
    coords["collapse_law"] = ("condition", laws.astype(str))
    ds = xr.Dataset(
        {
            "collapse_probability": (
                ("condition", "stat"),
                out["collapse_probability"],
                {
                    "units": "1",
                    "long_name": "probability that a new specimen collapses",
                    "stat": "mean: posterior predictive; q05, q95: quantiles over draws",
                },
            ),
            "tip_deflection": (
                ("condition", "stat"),
                out["tip_deflection"],
                {
                    "units": "m",
                    "long_name": "tip deflection of the typical specimen",
                    "stat": "mean and quantiles over draws; +inf at and beyond the hinge",
                },
            ),
            "extrapolation": ("condition", flags),
            "extrapolation_reason": ("condition", reasons.astype(str)),
        },
        coords=coords,
        attrs={
            "collapse_law": settings.collapse_law,
            "law": settings.law,
            "range_margin": RANGE_MARGIN,
            "draws": json.dumps(draws),  # per "material/construction"
        },
    )
    if (laws == "none").all():
        ds = ds.drop_vars("collapse_probability")
        ds.attrs["note"] = NO_COLLAPSE
    return ds


# --------------------------------------------------------------------------- allowables


def _alpha(alpha) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, int | float | np.floating | np.integer):
        raise TypeError(f"alpha must be a number in (0, 1), got {alpha!r}")
    a = float(alpha)
    if not 0.0 < a < 1.0:
        raise ValueError(f"alpha must lie in (0, 1) (a probability of collapse), got {alpha!r}")
    return a


def _bisect(fun, lo, hi, *, increasing: bool, target: float):
    """Vectorised bisection in log x of a monotone ``fun`` between positive ``lo`` <= ``hi``.

    Returns the bracket end on the safe side of ``fun(x) = target``: the largest x found
    with fun(x) <= target if ``fun`` increases, the smallest such x if it decreases.
    """
    lo, hi = np.array(lo, dtype=np.float64), np.array(hi, dtype=np.float64)
    for _ in range(_BISECT_MAX):
        live = hi > lo * (1.0 + _BISECT_RTOL)
        if not live.any():
            break
        mid = np.sqrt(lo[live]) * np.sqrt(hi[live])
        mid = np.clip(mid, lo[live], hi[live])
        above = fun(mid, live) > target
        if increasing:
            hi[np.flatnonzero(live)[above]] = mid[above]
            lo[np.flatnonzero(live)[~above]] = mid[~above]
        else:
            lo[np.flatnonzero(live)[above]] = mid[above]
            hi[np.flatnonzero(live)[~above]] = mid[~above]
    return lo if increasing else hi


def _bisect_xi(fun, target, lo, hi, iterations=64):
    """Xi in [lo, hi] with fun(xi) = target for a nondecreasing ``fun``, elementwise."""
    lo = np.broadcast_to(np.asarray(lo, dtype=np.float64), target.shape).copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=np.float64), target.shape).copy()
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        above = fun(mid) > target
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return lo


def _per_draw(params, solve_for, z, given):
    """Each draw's solution of P_draw = alpha, shape (n, c); +inf where none exists."""
    Q, L, p, R, t = (None if given[k] is None else given[k][None, :] for k in CONDITIONS)
    law = params["law"]
    s = params["wrinkle_scale"][:, None]
    if params["collapse_law"] == "load":
        # P = Phi((log(Q L / (pi p R^3)) - log f) / c) = alpha at the moment fraction
        # m* = f exp(c z), z = Phi^-1(alpha): closed form in each variable
        m = (params["collapse_factor"] * np.exp(params["collapse_scatter"] * z))[:, None]
        if solve_for == "load":
            return np.pi * p * R**3 * m / L
        if solve_for == "length":
            return np.pi * p * R**3 * m / Q
        return Q * L / (np.pi * R**3 * m)
    # displacement law: the typical deflection reaches y* = d exp(collapse_spread z), where a
    # new tube (its own threshold and modulus) collapses with probability alpha
    ystar = (params["displacement_threshold"] * np.exp(params["collapse_spread"] * z))[:, None]
    E = params["modulus"][:, None]
    if solve_for == "load":
        return load_from_tip_deflection(ystar, L, p * s, R, t, E, law=law)
    if solve_for == "length":
        # y = (p s)^3 R^6 xi^3 h(xi) / (3 pi E t Q^2) with L = xi p s R^3 / Q; xi^3 h rises
        # from 0 to +inf at the hinge (which bounds the answer under the printed eqs. 8-9)
        target = 3.0 * np.pi * E * t * Q**2 * ystar / ((p * s) ** 3 * R**6)
        xi = _bisect_xi(lambda x: x**3 * deflection_factor(x, law), target, 0.0, np.pi)
        return xi * p * s * R**3 / Q
    # pressure: h(xi) = 3 pi E t R^3 y* / (Q L^3) with p = Q L / (xi s R^3); h = 1 below
    # wrinkling, so a threshold below the classical deflection is reached at any pressure
    target = 3.0 * np.pi * E * t * R**3 * ystar / (Q * L**3)
    xi = _bisect_xi(lambda x: deflection_factor(x, law), target, np.pi / 2, np.pi)
    with np.errstate(divide="ignore"):
        return np.where(target <= 1.0, np.inf, Q * L / (xi * s * R**3))


def allowable(
    run,
    material,
    construction,
    solve_for,
    *,
    alpha=0.05,
    load=None,
    length=None,
    pressure=None,
    radius,
    thickness,
    max_draws=None,
) -> xr.Dataset:
    """Design allowable: the load, length or pressure at which P(collapse) = alpha.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run.
    material, construction : str
        The group (must be in the run and have calibration data).
    solve_for : {"load", "length", "pressure"}
        The largest load (given length and pressure), the largest length (given load and
        pressure) or the smallest pressure (given load and length).
    alpha : float
        Accepted probability of collapse of a new specimen, 0 < alpha < 1.
    load, length, pressure : array_like of float, optional
        The two that are not solved for (N, m, Pa); the load must be > 0 when solving for
        length or pressure.
    radius, thickness : array_like of float
        R and t in m (> 0). All given conditions broadcast to 1-D condition sets.
    max_draws : int, optional
        Use at most this many posterior draws.

    Returns
    -------
    xarray.Dataset
        Variable ``solve_for`` over (condition, stat = ``mean | q05 | q95``), in SI units:
        ``mean`` is the posterior predictive allowable, where the draw-averaged collapse
        probability equals alpha (the bracket end on the safe side, to about 1e-15
        relative); ``q05``/``q95`` are the quantiles over draws of each draw's own
        solution of P_draw = alpha (a credible band). +inf where no finite value reaches
        alpha (a pressure, when the threshold lies below the unwrinkled deflection).
        Also ``extrapolation`` and ``extrapolation_reason`` (for the given conditions and
        the solution), the conditions as coordinates, and attributes.

    Notes
    -----
    P is monotone in each variable (rising in load and length, falling in pressure), per
    draw and so for the mixture. Under the load law each draw's solution is closed form,
    at the moment fraction f exp(c Phi^-1(alpha)); under the displacement law at the
    deflection d exp(spread Phi^-1(alpha)), through the compiled inverse for a load and a
    bisection in xi_L otherwise. The mixture solution lies between the smallest and the
    largest per-draw solution and is found by bisection in log x.
    """
    a = _alpha(alpha)
    if solve_for not in SOLVE_FOR:
        raise ValueError(f"solve_for must be one of {SOLVE_FOR}, got {solve_for!r}")
    given = {"load": load, "length": length, "pressure": pressure}
    if given[solve_for] is not None:
        raise ValueError(f"{solve_for} is solved for; do not give it (got {given[solve_for]!r})")
    for k, v in given.items():
        if k != solve_for and v is None:
            raise ValueError(f"{k} is required when solving for {solve_for}")
    ranges = _check_pairs(run, [(str(material), str(construction))])
    placeholder = {k: (1.0 if v is None else v) for k, v in given.items()}
    (Q, L, p, R, t), _ = _condition_arrays(
        placeholder["load"], placeholder["length"], placeholder["pressure"], radius, thickness
    )
    if solve_for != "load" and Q.size and Q.min() <= 0:
        raise ValueError(
            f"load must be > 0 N when solving for {solve_for} (an unloaded tube never "
            f"collapses), got {float(Q.min())!r}"
        )
    cond = {"load": Q, "length": L, "pressure": p, "radius": R, "thickness": t}
    cond[solve_for] = None
    params = posterior_parameters(run, material, construction, max_draws=max_draws)
    if params["collapse_law"] == "none":
        raise ValueError(
            "the run has no collapse observations (its table has no 'collapsed' column), "
            "so it gives no collapse probability and no allowable"
        )
    z = float(ndtri(a))
    per = _per_draw(params, solve_for, z, cond)  # (n, c)

    def mean_p(x, live):
        args = {k: (x if v is None else v[live]) for k, v in cond.items()}
        prob, _ = evaluate(params, *(args[k] for k in CONDITIONS))
        return prob.mean(axis=0)

    increasing = solve_for != "pressure"
    lo = per.min(axis=0)
    hi = per.max(axis=0)
    value = np.full(lo.shape, np.inf)
    finite_hi = np.isfinite(hi)
    if not finite_hi.all():
        # pressure under the displacement law: above p_cl no draw wrinkles, so each draw's
        # deflection and P are flat there, and P(p_cl) is the limit of P as p -> inf
        flat = np.flatnonzero(~finite_hi)
        s_min = params["wrinkle_scale"].min()
        p_cl = 2.0 * Q[flat] * L[flat] / (np.pi * s_min * R[flat] ** 3) * (1.0 + 1e-12)
        reach = mean_p(p_cl, flat) <= a  # else no pressure is enough: the value stays inf
        # a finite per-draw solution lies at or below p_cl, so the bracket is [lo, p_cl]
        hi[flat[reach]] = p_cl[reach]
        lo[flat[reach]] = np.minimum(lo[flat[reach]], p_cl[reach])
        finite_hi = np.isfinite(hi)
    idx = np.flatnonzero(finite_hi)
    if idx.size:

        def fun(x, live):
            return mean_p(x, idx[live])

        value[idx] = _bisect(fun, lo[idx], hi[idx], increasing=increasing, target=a)
    band = _quantiles(per, axis=0)
    data = np.stack([value, band[0], band[1]], axis=-1)
    values = {k: v for k, v in cond.items() if v is not None}
    values[solve_for] = value
    flags, reasons = _extrapolation(ranges, str(material), str(construction), values)
    coords = {"condition": np.arange(value.size), "stat": list(STATS)}
    coords.update(
        {k: ("condition", v, {"units": UNITS[k]}) for k, v in cond.items() if v is not None}
    )
    return xr.Dataset(
        {
            solve_for: (
                ("condition", "stat"),
                data,
                {
                    "units": UNITS[solve_for],
                    "long_name": f"{solve_for} at which P(collapse) = alpha",
                    "stat": "mean: posterior predictive solution; q05, q95: quantiles over "
                    "draws of each draw's solution",
                },
            ),
            "extrapolation": ("condition", flags),
            "extrapolation_reason": ("condition", np.asarray(reasons, dtype=str)),
        },
        coords=coords,
        attrs={
            "alpha": a,
            "solve_for": solve_for,
            "material": str(material),
            "construction": str(construction),
            "collapse_law": params["collapse_law"],
            "law": params["law"],
            "draws": int(params["modulus"].size),
        },
    )
