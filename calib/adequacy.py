"""Is the model adequate, group by group? Posterior predictive checks of the tip deflections.

A calibration can fit most of its data well and one group badly: a tube whose
deflection grows faster with load than the Comer law allows, a gauge that
drifts, a sweep near the hinge. The summary's diagnostics (R-hat, ESS) cannot
see that; a posterior predictive check can (Gelman, Meng and Stern 1996,
Statistica Sinica 6, 733). For every (material, construction) group with tip
deflections, three test statistics compare the data with the run's replicated
data, ``posterior_predictive["tip"]``:

``trend``
    The correlation between the residuals e_i = y_i - E[y_rep,i] and xi_L of
    each observation: a residual that grows or falls along the load, length or
    pressure sweep (a law of the wrong shape). Two-sided.
``tails``
    max_i |e_i| / sd(y_rep,i): a residual far beyond the Normal noise model
    (an outlier, a gauge error, a misread step). One-sided (large).
``scale``
    mean_i (e_i / sd(y_rep,i))^2: residuals larger than the noise scale
    allows overall. One-sided (large).

For each statistic T, the replicate value T(y_rep^s) uses the same E[y_rep] and
sd(y_rep) as the data's, and the posterior predictive p-value is the fraction
of draws with T(y_rep^s) >= T(y) (for ``trend``, twice the smaller tail). A
group is *flagged* when any of its p-values is below :data:`FLAG_P` (0.005:
three statistics per group and a few groups per run, and posterior predictive
p-values that are conservative near 0.5 but not in the far tail). A flag names
a misfit; it does not say which mechanism caused it.

Depends on :mod:`evertcal.calib.model` (to map observations to groups) and
numpy; never imports PyMC.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .model import prepare

__all__ = ["FLAG_P", "STATISTICS", "check", "misfit_warnings"]

FLAG_P = 0.005
"""A group is flagged when a posterior predictive p-value falls below this."""
STATISTICS = ("trend", "tails", "scale")
MAX_DRAWS = 2000  # replicates used; the p-values' Monte Carlo error is then below 0.002


def _corr(e: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Pearson correlation of each row of ``e`` with ``x`` (0 where either is constant)."""
    xc = x - x.mean()
    ec = e - e.mean(axis=-1, keepdims=True)
    den = np.sqrt((ec**2).sum(axis=-1) * (xc**2).sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (ec * xc).sum(axis=-1) / den
    return np.where(den > 0, r, 0.0)


def _statistics(e: np.ndarray, sd: np.ndarray, xi: np.ndarray) -> dict[str, np.ndarray]:
    z = e / sd
    return {
        "trend": _corr(e, xi),
        "tails": np.abs(z).max(axis=-1),
        "scale": (z**2).mean(axis=-1),
    }


def check(run: xr.DataTree, *, max_draws: int = MAX_DRAWS, seed: int = 0) -> list[dict]:
    """Posterior predictive test statistics of the tip deflections, per group.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run with ``observed_data``, ``posterior_predictive`` and
        ``evertcal_data`` (as :func:`evertcal.calib.fit.calibrate` writes it).
    max_draws : int
        Replicates used (a seeded subset of the draws when there are more).
    seed : int
        Seed of that subset.

    Returns
    -------
    list of dict
        One row per (material, construction) group with at least three tip
        deflections: ``material``, ``construction``, ``n``, and per statistic of
        :data:`STATISTICS` its observed value (``<name>``) and its posterior
        predictive p-value (``p_<name>``); ``flagged`` (bool) and ``reasons``
        (list of str). Empty when the run has no tip deflections.
    """
    for group in ("observed_data", "posterior_predictive", "evertcal_data"):
        if group not in run.children:
            raise ValueError(f"the run has no {group} group; a posterior predictive check needs it")
    obs = run["observed_data"].to_dataset()
    if "tip" not in obs:
        return []
    y = np.asarray(obs["tip"].values, dtype=np.float64)
    rep = run["posterior_predictive"]["tip"]
    rep = np.asarray(rep.transpose("chain", "draw", ...).values, dtype=np.float64)
    rep = rep.reshape(-1, y.size)
    if rep.shape[0] > max_draws:
        keep = np.random.default_rng(seed).choice(rep.shape[0], size=max_draws, replace=False)
        rep = rep[np.sort(keep)]
    data = prepare(run["evertcal_data"].to_dataset())
    tip = data.tip
    if tip.get("n", 0) != y.size:
        raise ValueError(
            f"the run's {y.size} tip observations do not match the {tip.get('n', 0)} its data "
            "give; was it calibrated on other data?"
        )
    xi = tip["load"] * tip["length"] / (tip["pressure"] * tip["radius"] ** 3)
    mat = np.asarray(data.materials)[data.spec_material[tip["spec"]]]
    con = np.asarray(data.constructions)[data.spec_construction[tip["spec"]]]
    rows = []
    for m, c in sorted(set(zip(mat, con, strict=True))):
        idx = np.flatnonzero((mat == m) & (con == c))
        if idx.size < 3:
            continue
        r = rep[:, idx]
        mean, sd = r.mean(axis=0), r.std(axis=0, ddof=1)
        sd = np.where(sd > 0, sd, np.finfo(float).tiny)
        t_obs = _statistics((y[idx] - mean)[None, :], sd, xi[idx])
        t_rep = _statistics(r - mean, sd, xi[idx])
        row = {"material": str(m), "construction": str(c), "n": int(idx.size)}
        reasons = []
        for name in STATISTICS:
            value = float(t_obs[name][0])
            if name == "trend":
                upper = float(np.mean(t_rep[name] >= value))
                lower = float(np.mean(t_rep[name] <= value))
                p = min(1.0, 2.0 * min(upper, lower))
            else:
                p = float(np.mean(t_rep[name] >= value))
            row[name], row[f"p_{name}"] = value, p
            if p < FLAG_P:
                reasons.append(_REASONS[name].format(value=value, p=p))
        row["flagged"] = bool(reasons)
        row["reasons"] = reasons
        rows.append(row)
    return rows


_REASONS = {
    "trend": "residuals trend with xi_L (correlation {value:+.2f}, predictive p = {p:.3g})",
    "tails": "a residual of {value:.1f} predictive sd, beyond the noise model (p = {p:.3g})",
    "scale": "residuals {value:.2f} times the predictive variance on average (p = {p:.3g})",
}


def misfit_warnings(run: xr.DataTree) -> list[str]:
    """One warning per flagged group, naming the group and what is wrong.

    Nothing for a run without replicated data (there is nothing to check).
    """
    needed = ("observed_data", "posterior_predictive", "evertcal_data")
    if not all(g in run.children for g in needed):
        return []
    out = []
    for row in check(run):
        if row["flagged"]:
            out.append(
                f"misfit in {row['material']}/{row['construction']} ({row['n']} tip "
                f"deflections): {'; '.join(row['reasons'])}. Its numbers rest on a law that "
                "does not describe these tubes; see the model-adequacy table of the report"
            )
    return out
