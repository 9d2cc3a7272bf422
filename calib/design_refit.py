"""Refits where a candidate's reweighting degenerates: bridge sampling and a stratified utility.

:mod:`evertcal.calib.design_core` updates the runs' draws by importance weights,
one simulated outcome at a time, and flags an outcome whose Pareto k is above
ArviZ's threshold: the reweighted draws then no longer stand for the updated
posterior, and a candidate with many such outcomes (``refit_advised``) is ranked
on a broken approximation. :func:`refit_candidate` replaces the approximation
where it broke, for a seeded random subset of at most ``m`` of a candidate's
flagged outcomes per run that simulated them:

1. The outcome's tube (:func:`evertcal.calib.design_study.outcome_rows`) is added
   to the run's own data, and the run is refitted with its own settings
   (:func:`evertcal.calib.fit.calibrate`; for ``discriminate`` both runs, since
   the outcome's evidence is needed under each law).
2. ``discriminate``: the outcome's evidence under run X, log p_X(y | D), is the log
   ratio of the normalising constants of the refit's posterior and the run's. The
   refit's unnormalised posterior is the run's times the outcome's likelihood
   p(y | theta) (:func:`evertcal.calib.design_core.outcome_loglik`, the tube's own
   modulus integrated out), so Meng and Wong's (1996) optimal bridge estimator
   needs nothing but that likelihood at both sets of draws
   (:func:`bridge_log_evidence`). Where the outcome moves the posterior far, the
   refit's draws cover the region where its likelihood lives, which the run's
   draws alone (importance sampling) miss.
   ``allowable`` and ``modulus``: the refit's draws give the updated band of the
   allowable and the updated log-modulus posterior directly.
3. The candidate's utility becomes a stratified estimate per source run a:
   U_a = (1 - phi_a) mean(unflagged values) + phi_a mean(refitted values), phi_a
   the flagged share, with Monte Carlo error
   sqrt((1 - phi_a)^2 var_U / n_U + phi_a^2 var_R / n_R); U = sum_a pi_a U_a. The
   refitted outcomes are a random sample of the flagged ones, so the flagged
   stratum's mean is estimated without bias; the refits' own sampling error is
   left out (it is small against var_R / n_R for a few hundred draws).

Bridge sampling's p(y | theta) is :func:`~evertcal.calib.design_core.outcome_loglik`,
the likelihood the refit's model gives the tube with its own modulus (and, for a
straight tube near its hinge, its own collapse factor) integrated out.

The refits take the fit engine's compile-once path (:class:`TubeRefitter`, over
:class:`evertcal.calib.refit.Refitter`): one model per run and candidate is built
on the run's data plus the candidate's tube padded to its whole step plan (every
step but the last held, the last collapsed). An outcome that collapsed at step k
fills the tube's first k deflections and its collapse bracket (copied from the
loader's own reading of the outcome's rows) and gives the later deflections weight
0, so the padded model's log-density is that of the model built on the outcome's
rows (tested at fixed points). An outcome that survived the whole plan has one more
held step than the template, and falls back to :func:`evertcal.calib.fit.calibrate`;
so do settings the refit path cannot build (:func:`evertcal.calib.refit.supported`).

Numpy and scipy; PyMC only through the refits.
"""

from __future__ import annotations

import numpy as np
from scipy import special

__all__ = [
    "TubeRefitter",
    "bridge_log_evidence",
    "outcome_values",
    "refit_candidate",
    "stratified",
]

_LOG = np.log


def bridge_log_evidence(ll_old, ll_new, *, tol: float = 1e-10, max_iter: int = 1000) -> float:
    """The evidence log p(y | D) from the outcome's log-likelihood at old and refitted draws.

    With q_new(theta) = q_old(theta) p(y | theta), the ratio r = Z_new / Z_old is p(y | D).
    Meng and Wong's iteration, l = p(y | theta), n_1 draws of the new posterior, n_2 of
    the old, s_i = n_i / (n_1 + n_2):

        r <- [mean_old l / (s_1 l + s_2 r)] / [mean_new 1 / (s_1 l + s_2 r)],

    in logs throughout. It starts from the harmonic estimate 1 / mean_new(1 / l).
    """
    old = np.asarray(ll_old, dtype=np.float64).ravel()
    new = np.asarray(ll_new, dtype=np.float64).ravel()
    if old.size < 2 or new.size < 2:
        raise ValueError(f"need >= 2 draws of each posterior, got {old.size} and {new.size}")
    if not np.isfinite(new).all():
        raise ValueError("the refit's draws give the outcome zero likelihood somewhere")
    n2, n1 = old.size, new.size
    ls1, ls2 = _LOG(n1 / (n1 + n2)), _LOG(n2 / (n1 + n2))
    logr = -(special.logsumexp(-new) - _LOG(n1))
    for _ in range(max_iter):
        num = special.logsumexp(old - np.logaddexp(ls1 + old, ls2 + logr)) - _LOG(n2)
        den = special.logsumexp(-np.logaddexp(ls1 + new, ls2 + logr)) - _LOG(n1)
        step = num - den
        if abs(step - logr) < tol:
            return float(step)
        logr = step
    return float(logr)


def stratified(values, flagged, refitted) -> tuple[float, float]:
    """(mean, Monte Carlo error) of a source's values, the flagged stratum from its refits.

    ``values`` (n,) the reweighted per-outcome values, ``flagged`` (n,) bool, ``refitted``
    the refitted values of a random subset of the flagged outcomes (>= 2 of them, unless
    none are flagged).
    """
    values = np.asarray(values, dtype=np.float64)
    flagged = np.asarray(flagged, dtype=bool)
    refitted = np.asarray(refitted, dtype=np.float64)
    n = values.size
    phi = flagged.mean()
    kept = values[~flagged]
    if phi == 0.0:
        return float(values.mean()), float(values.std(ddof=1) / np.sqrt(n))
    if refitted.size < 2:
        raise ValueError(
            f"need >= 2 refitted outcomes for the flagged stratum, got {refitted.size}"
        )
    mean = phi * refitted.mean()
    var = phi**2 * refitted.var(ddof=1) / refitted.size
    if kept.size:
        mean += (1.0 - phi) * kept.mean()
        if kept.size > 1:
            var += (1.0 - phi) ** 2 * kept.var(ddof=1) / kept.size
    return float(mean), float(np.sqrt(var))


def outcome_values(d, i: int, a: int) -> np.ndarray:
    """The goal's per-outcome values of candidate i's outcomes from run a, reweighted."""
    from .design_core import _logmeanexp, weighted_quantiles

    ll = d.ll[i]
    if d.goal == "discriminate":
        b = 1 - a
        v = _logmeanexp(ll[(a, a)]) - _logmeanexp(ll[(a, b)])
        return np.where(np.isnan(v), 0.0, v)
    x = d.target_values[a]
    lw, _ = d.psis([i], (a, a))
    if d.goal == "modulus":
        return _kl(x, np.exp(lw))
    q0 = weighted_quantiles(x, np.full(x.size, -np.log(x.size)))
    q1 = weighted_quantiles(x, lw)
    return 1.0 - (q1[1] - q1[0]) / (q0[1] - q0[0])


def _kl(x, w):
    """KL(Normal(weighted x) || Normal(x)) per row of weights w (the reweighted posterior)."""
    m0, v0 = x.mean(), x.var()
    m1 = w @ x
    v1 = np.maximum(w @ (x * x) - m1 * m1, 1e-300)
    return 0.5 * (v1 / v0 + (m1 - m0) ** 2 / v0 - 1.0 - np.log(v1 / v0))


def flagged_outcomes(d, i: int, a: int) -> np.ndarray:
    """Outcomes of candidate i from run a whose update of any run has Pareto k too high."""
    from .crossval import good_k

    flags = []
    for key in d.ll[i]:
        if key[0] != a:
            continue
        _, k = d.psis([i], key)
        flags.append(~(k <= good_k(d.ll[i][key].shape[-1])))  # NaN k: degenerate, flagged
    return np.any(flags, axis=0)


def _with_tube(run, candidate, outcome, j: int):
    """The run's own data with outcome j's tube added (in SI, through the loader)."""
    import pandas as pd
    import xarray as xr

    from ..datasets import load
    from .design_study import outcome_rows

    ds = run["evertcal_data"].to_dataset()
    rows = outcome_rows(candidate, outcome, j, f"{candidate.material}-{candidate.construction}-new")
    tensile = ds["tensile_modulus"].values[ds["material"].values == candidate.material]
    materials = None
    if tensile.size and np.isfinite(tensile[0]):
        materials = pd.DataFrame(
            {"material": [candidate.material], "tensile_modulus_MPa": [tensile[0] / 1e6]}
        )
    new = load(rows, materials=materials)
    new = new.assign_coords(row=new["row"] + int(ds["row"].max()) + 1)
    both = xr.concat([ds, new[list(ds.data_vars)]], dim="obs", data_vars="all", coords="all")
    both.attrs = dict(ds.attrs) | {"source": f"{ds.attrs.get('source', '')} + a design tube"}
    both.attrs["sha256"] = ""
    return both


class TubeRefitter:
    """Refits of ``run``'s data with one tube of ``candidate`` added, compiled once.

    ``fit(outcome, j, **sampler)`` returns the refit's DataTree for outcome ``j`` (its
    ``attrs["refit_path"]`` says ``"compiled once"`` or ``"calibrate"`` and why).
    """

    def __init__(self, run, candidate):
        from .fit import run_settings
        from .refit import Refitter, supported

        self.run, self.candidate = run, candidate
        self.settings = run_settings(run)
        self.name = f"{candidate.material}-{candidate.construction}-new"
        self.n_steps = int(candidate.steps()["load"].size)
        s = self.n_steps
        template = {  # every step but the last held, the last collapsed
            "y": np.full((1, s), 1e-3),
            "held": (np.arange(s) < s - 1)[None, :],
            "k": np.array([s - 1]),
        }
        self.template = _with_tube(run, candidate, template, 0)
        from .model import prepare

        md = prepare(self.template)
        self.reason = supported(md, self.settings)
        self.why = self.reason  # why the last outcome is not refitted on this model
        self.refitter = None if self.reason else Refitter(md, self.settings)

    def padded(self, outcome, j: int):
        """(ModelData of the template's structure, weights) for outcome ``j``, or None.

        :func:`evertcal.calib.refit.pad` of the loader's reading of the outcome's rows:
        the tube's deflections and bracket filled in, the template's later steps at
        weight 0. None (``why`` says why) where the outcome outlasts the plan or is not
        of the template's structure.
        """
        from .model import prepare
        from .refit import pad

        self.why = self.reason
        if self.refitter is None:
            return None
        if int(outcome["k"][j]) >= self.n_steps:
            self.why = "the tube outlasted its plan: one more held step than the template"
            return None
        try:
            return pad(
                self.refitter.data, prepare(_with_tube(self.run, self.candidate, outcome, j))
            )
        except ValueError as err:
            self.why = str(err)
            return None

    def fit(self, outcome, j: int, *, seed: int = 0, draws=300, tune=300, chains=2):
        """The refit of outcome ``j``: compiled once where the padding applies, else calibrate."""
        from .fit import calibrate

        padded = self.padded(outcome, j)
        sampler = {"draws": int(draws), "tune": int(tune), "chains": int(chains)}
        if padded is None:
            ds = _with_tube(self.run, self.candidate, outcome, j)
            tree = calibrate(ds, self.settings, seed=seed, progress=False, **sampler)
            tree.attrs["refit_path"] = f"calibrate ({self.why})"
            return tree
        md, weights = padded
        tree = self.refitter.fit(md, weights=weights, seed=seed, **sampler)
        tree.attrs["refit_path"] = "compiled once"
        return tree


def refit_candidate(
    d, runs, i: int, m: int, *, fit_kwargs: dict, seed: int = 0, progress=None
) -> dict:
    """Candidate i's utility with at most ``m`` flagged outcomes per source run refitted.

    Returns ``utility``, ``mc_error`` (stratified, module docstring), ``p_decisive`` and
    its error for ``discriminate``, and ``refit``: per source run the number of outcomes,
    flagged and refitted, the fits made and the reweighted utility it replaces.
    """
    from .design_core import DECISIVE, group_draws, outcome_loglik

    if isinstance(m, bool) or not isinstance(m, int) or m < 2:
        raise ValueError(f"refit must be an integer >= 2 (outcomes per run), got {m!r}")
    say = progress or (lambda msg: None)
    c = d.candidates[i]
    rng = np.random.default_rng([seed, i])
    probs = np.asarray(d.probs, dtype=np.float64)
    parts, errs, decisive, per_source, fits = [], [], [], [], 0
    tubes: dict = {}
    for a in range(len(runs)):
        values = outcome_values(d, i, a)
        flags = flagged_outcomes(d, i, a)
        pick = np.flatnonzero(flags)
        if pick.size > m:
            pick = np.sort(rng.choice(pick, size=m, replace=False))
        if 0 < pick.size < 2:  # one flagged outcome: no variance from one refit
            pick = np.array([], dtype=int)
            flags = np.zeros_like(flags)
        outcome = d.outcomes[i][a]
        redone, dec_redone = [], []
        for j in pick:
            lp = {}
            for b in range(len(runs)):
                if d.goal != "discriminate" and b != a:
                    continue
                say(f"refit {c.label()}: outcome {j} of the {d.names[a]} law, run {d.names[b]}")
                if b not in tubes:  # compiled once per run for this candidate
                    tubes[b] = TubeRefitter(runs[b], c)
                tree = tubes[b].fit(outcome, int(j), seed=seed + 1 + int(j), **fit_kwargs)
                fits += 1
                one = {k: v[j : j + 1] for k, v in outcome.items()}
                if d.goal == "discriminate":
                    p_new = group_draws(tree, c.material, c.construction)
                    ll_new = outcome_loglik(p_new, c, one)[0]
                    lp[b] = bridge_log_evidence(d.ll[i][(a, b)][j], ll_new)
                else:
                    redone.append(_refit_value(d, tree, a))
            if d.goal == "discriminate":
                v = lp[a] - lp[1 - a]
                redone.append(v)
                post = special.expit(v + np.log(probs[a] / probs[1 - a]))
                dec_redone.append(float(post >= DECISIVE))
        u, e = stratified(values, flags, np.asarray(redone))
        parts.append(u)
        errs.append(e)
        if d.goal == "discriminate":
            post = special.expit(values + np.log(probs[a] / probs[1 - a]))
            decisive.append(stratified((post >= DECISIVE).astype(float), flags, dec_redone))
        per_source.append(
            {
                "law": d.names[a],
                "outcomes": int(values.size),
                "flagged": int(flags.sum()),
                "refitted": int(pick.size),
                "reweighted_utility": float(values.mean()),
            }
        )
    out = {
        "utility": float(probs @ np.asarray(parts)),
        "mc_error": float(np.sqrt(np.sum((probs * np.asarray(errs)) ** 2))),
        "refit": {"fits": fits, "sources": per_source, "sampler": dict(fit_kwargs)},
    }
    if d.goal == "discriminate":
        out["p_decisive"] = float(probs @ np.array([u for u, _ in decisive]))
        out["p_decisive_error"] = float(
            np.sqrt(np.sum((probs * np.array([e for _, e in decisive])) ** 2))
        )
    return out


def _refit_value(d, tree, a: int) -> float:
    """The goal's value of one refit: the band's shrinkage or the information gain."""
    from .design import _goal_values

    x_new = _goal_values(d.goal, d.target, [tree], [None])[0]
    x = d.target_values[a]
    if d.goal == "modulus":
        m0, v0 = x.mean(), x.var()
        m1, v1 = x_new.mean(), x_new.var()
        return float(0.5 * (v1 / v0 + (m1 - m0) ** 2 / v0 - 1.0 - np.log(v1 / v0)))
    q0 = np.quantile(x, [0.05, 0.95], method="hazen")
    q1 = np.quantile(x_new, [0.05, 0.95], method="hazen")
    return float(1.0 - (q1[1] - q1[0]) / (q0[1] - q0[0]))
