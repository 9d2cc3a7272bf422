"""Predictions from a calibration run: posterior draws -> evaluate -> predict.

For a new specimen of a (material, construction) group, each posterior draw
gives the typical specimen's tip deflection and the probability that a new
specimen collapses (the one definition of a new tube is in
:mod:`evertcal.calib.draws`; the formulas are in :mod:`evertcal.calib.predict`).
:func:`evaluate` is the inner loop over draws x conditions; :func:`predict`
summarises it over many conditions in chunks, in threads
(:mod:`evertcal.calib.kernels`), and flags conditions outside the calibrated
range (:mod:`evertcal.calib.ranges`).

Numpy only; never imports PyMC.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
import xarray as xr
from scipy.special import ndtr

from ..forward import deflection_factor, tip_deflection
from ..forward._validate import as_float
from .draws import STATS, discrepancy_factor, posterior_parameters
from .fit import run_settings
from .kernels import map_tasks, summarise
from .ranges import (
    CONDITIONS,
    RANGE_MARGIN,
    UNITS,
    check_pairs,
    condition_arrays,
    extrapolation,
)

__all__ = ["CHUNK_ELEMENTS", "NO_COLLAPSE", "evaluate", "predict"]

CHUNK_ELEMENTS = 1 << 18  # draws x conditions per chunk: 2 MB per float64 array, cache-sized
NO_COLLAPSE = (
    "collapse probability not available: the run has no collapse observations "
    "(its table has no 'collapsed' column)"
)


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
    (:func:`evertcal.forward.tip_deflection` at pressure p s), times the group's
    exp(delta(xi_L)) of each draw where the run has a discrepancy term. Under the load law
    P = Phi((log(Q L / (pi p R^3)) - log f) / collapse_scatter); under the displacement
    law P = Phi((log y - log d) / collapse_spread), which is 1 where y is infinite:
    a new tube's threshold and modulus both vary (see :mod:`evertcal.calib.draws`).
    With a self-weight w > 0 in ``params`` (a run fitted with it) y is
    :func:`evertcal.forward.tip_deflection` with ``weight_per_length=w`` at pressure p s,
    measured from the sagging tube, and the load law's moment fraction is
    (Q L + w L^2 / 2) / (pi p R^3).

    Cost per draw x condition: the compiled universal function h, scipy's ``ndtr`` and a
    few in-place SIMD passes (a log, products); two output arrays and no other
    temporary of that size. (A fused compiled pass was slower: numba's scalar ``erfc``
    and ``log`` cost more than numpy's vectorised ``log`` and scipy's ``ndtr``.)
    """
    (Q, L, p, R, t), shape = condition_arrays(load, length, pressure, radius, thickness)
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

    w = float(params.get("weight_per_length", 0.0))
    if w > 0.0:  # self-weight: y(Q, w) - y(0, w) at pressure p s, root moment Q L + w L^2 / 2
        y = tip_deflection(
            Q[None, :], L[None, :], p[None, :] * s[:, None], R[None, :], t[None, :],
            E[:, None], law=params["law"], weight_per_length=w,
        )  # fmt: skip
        if law == "load":
            with np.errstate(divide="ignore"):
                log_m = np.log((Q * L + 0.5 * w * L * L) / (np.pi * p * R**3))
        prob = np.empty((n, xi.size))
    else:
        prob = np.empty((n, xi.size))
        np.divide(xi[None, :], s[:, None], out=prob)
        y = deflection_factor(prob, params["law"])  # h(xi / s): +inf at and beyond the hinge
        y *= pref[None, :]
        y *= inv_e[:, None]
        tiny = (pref == 0.0) & (Q > 0.0)  # underflowed prefactor: inf at the hinge, not 0 * inf
        if tiny.any():
            cols = y[:, tiny]
            y[:, tiny] = np.where(np.isnan(cols), np.inf, cols)
    factor = discrepancy_factor(params, xi)  # the group's exp(delta(xi_L)), shared by new tubes
    if factor is not None:
        y *= factor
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
    condition_arrays(*(out[k] for k in CONDITIONS))  # raises naming a bad value
    return out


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
    ranges = check_pairs(run, pairs)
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
        f, r = extrapolation(ranges, m, c, {k: cols[k][idx] for k in CONDITIONS})
        flags[idx] = f
        reasons[idx] = r

    def work(task):
        params, sel = task
        prob, y = evaluate(params, *(cols[k][sel] for k in CONDITIONS))
        for name, x in (("collapse_probability", prob), ("tip_deflection", y)):
            mean, quant = summarise(x)
            out[name][sel, 0] = mean
            out[name][sel, 1:] = quant.T

    map_tasks(work, tasks, workers)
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
