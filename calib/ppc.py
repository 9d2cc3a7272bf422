"""Posterior predictive checks of a saved run: coverage of the deflections, calibration of collapse.

Deflections: the share of observations inside their 50 % and 90 % posterior
predictive intervals, per scene (a calibrated model gives about 0.5 and 0.9).

Held-out steps: the LOO-PIT of every deflection (PSIS-LOO, ArviZ ``loo_pit``),
the predictive CDF at the observation with that observation left out, is
Uniform(0, 1) for a calibrated model.

Collapse steps: each sweep brackets its critical value between two steps, so
its probability integral transform under the population collapse law lies
between F(lo) and F(hi), the law's CDF at the two ends (posterior-averaged).
Drawing it uniformly in that range (the randomised PIT for censored data)
gives values that are Uniform(0, 1) when the law is calibrated.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy import stats

__all__ = ["collapse_pit", "deflection_coverage", "held_out_pit"]

_TERMS = {"tip": "tip_obs", "marker": "marker_obs", "obstacle_marker": "obstacle_marker_obs"}


def deflection_coverage(tree: xr.DataTree, scenes: np.ndarray | None = None) -> dict:
    """Empirical coverage of the 50 % and 90 % predictive intervals, per observed term."""
    out = {}
    pp, obs = tree["posterior_predictive"], tree["observed_data"]
    for var in _TERMS:
        if var not in pp:
            continue
        rep = pp[var].values.reshape(-1, obs[var].size)
        y = obs[var].values
        row = {"n": int(y.size)}
        for prob in (0.5, 0.9):
            lo, hi = np.quantile(rep, [(1 - prob) / 2, (1 + prob) / 2], axis=0)
            row[f"coverage{int(prob * 100)}"] = float(np.mean((y >= lo) & (y <= hi)))
        out[var] = row
    return out


def collapse_pit(tree: xr.DataTree, seed: int = 0) -> dict:
    """Randomised PIT of every collapse bracket and a uniformity test of them.

    Returns ``{"pit": array, "lo": array, "hi": array, "ks_pvalue": float}``.
    """
    post = tree["posterior"]
    if "collapse_cdf_lo" not in post:
        raise ValueError("this run has no collapse observations")
    lo = post["collapse_cdf_lo"].mean(("chain", "draw")).values
    hi = post["collapse_cdf_hi"].mean(("chain", "draw")).values
    u = np.random.default_rng(seed).uniform(lo, np.maximum(hi, lo))
    return {"pit": u, "lo": lo, "hi": hi, "ks_pvalue": float(stats.kstest(u, "uniform").pvalue)}


def held_out_pit(tree: xr.DataTree, var: str = "tip") -> dict:
    """LOO-PIT of every observation of ``var`` and a Kolmogorov-Smirnov test of uniformity."""
    import warnings

    import arviz as az

    if var not in tree["log_likelihood"]:
        raise ValueError(f"this run has no {var!r} observations")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pareto-k warnings; the values are still reported
        u = np.asarray(az.loo_pit(tree, var_names=[var])[var].values, dtype=float)
    return {"pit": u, "ks_pvalue": float(stats.kstest(u, "uniform").pvalue)}
