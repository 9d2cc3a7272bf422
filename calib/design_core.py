"""Experiment design, the estimators: simulated outcomes, their likelihood, reweighted draws.

For each candidate sweep (:mod:`evertcal.calib.design_candidates`) and each
run, the outcome of testing one new tube is simulated per posterior draw, and
the existing draws are reweighted by that outcome's likelihood. No model is
refitted to rank candidates; the reweighting is checked by Pareto k.

Draws
-----
Each run's draws (at most ``max_draws``, a seeded subset) are split in two: the
first ``n_sim`` simulate outcomes ("outer"), the rest are reweighted ("inner").
An outcome is never scored by the draw that made it (nested Monte Carlo with
the two sets apart). Outer draws are shared by all candidates: two candidates'
outcomes from one outer draw are two new tubes of one population, which is what
the greedy batch (``tubes``) sums over.

Simulated outcome (one per outer draw and candidate)
----------------------------------------------------
A new tube of the group, per :func:`evertcal.calib.draws.new_tube` (its own
modulus, collapse factor or threshold). At each step its deflection is
y = Q L^3 / (3 pi E_new t R^3) h(xi_L / s_new) (seed eq. 1, the run's curvature
law). It collapses at the first step where the moment fraction
m = Q L / (pi p R^3) reaches f_new (load law), where y reaches d_new
(displacement law; noise-free, as the synthetic generator), or at the hinge
m >= s_new. Held steps are observed with Normal noise sigma[material,
construction] of the draw. The outcome is the held deflections and the
collapse bracket (censored if the sweep ends first).

Likelihood of an outcome under an inner draw j (the score of a new tube, as in
:mod:`evertcal.calib.crossval`)
----------------------------------------------------------------------------------
log p_j = log E_{E_new}[ prod_held N(y_i | a_ij / E_new, sigma_j) * P_j(bracket | E_new) ],
a_ij the deflection at E = 1 with the draw's typical wrinkle scale s_j, and E_new
integrated by adaptive Gauss-Hermite (:data:`NODES` points) around the
Gauss-Newton mode, from the sufficient statistics sum y a, sum a^2, sum y^2 of
the held steps (one matrix product per candidate: vectorised over outcomes x
draws). Bracket: load law Phi-interval of log f_new ~ N(log f_j, c_j) between
the moment fractions of the last held and the collapsed step; displacement
law Phi-interval of log d_new ~ N(log d_j, threshold_spread_j) between those
steps' deflections a / E_new (:func:`evertcal.calib.likelihood.interval_logp_np`).
Where a new tube's own collapse factor can lift its wrinkle scale above 1
(under the load law, P(f_new > 1) above :data:`SCALE_SHARE` for some draw: a
straight tube near its hinge), the deflections and the bracket are integrated
jointly over f_new (:func:`_joint_loglik`: Gauss-Legendre panels in its CDF over
the bracket, closing in on the integrand's peak, since held steps near the hinge
pin the scale). Elsewhere (everted tubes, f < 1) the scale is 1 to rounding and
the two factorise. Scoring a straight tube at the draw's typical scale instead,
as this did before, gave Pareto k up to 170 and a negative expected log Bayes
factor on the bundled runs.

Update and its check
--------------------
Posterior after the outcome: draws j with weights w_j proportional to p_j,
smoothed by PSIS (ArviZ's ``arviz_stats.base.array_stats.psislw``), with
Pareto k per outcome. k above ArviZ's threshold min(1 - 1/log10(S), 0.7)
(:func:`evertcal.calib.crossval.good_k`) flags the outcome; a candidate whose
flagged share exceeds :data:`FLAG_SHARE` is flagged as needing a refit: its
ranking then rests on a broken approximation, and the decision study
(:mod:`evertcal.calib.design_study`) refits through
:func:`evertcal.calib.fit.calibrate` with the simulated tube added.

Goals (utility per candidate; mean over outcomes, Monte Carlo error sd / sqrt(n))
--------------------------------------------------------------------------------
``discriminate`` (two runs A, B with current probabilities pi_A, pi_B): the
evidence of an outcome under a run is log p_A(y) = log mean_j p_j (inner draws
of A). The utility is the expected log Bayes factor in favour of the law that
made the outcome, U = pi_A E_{y~A}[log p_A(y) - log p_B(y)] + pi_B E_{y~B}[...],
a weighted sum of two Kullback-Leibler divergences between the laws' posterior
predictive distributions of the test (>= 0, 0 for a test both predict alike).
*Decisive*: the updated probability of the true law, pi_T p_T(y) / sum_X pi_X
p_X(y), reaches :data:`DECISIVE` (0.95, posterior odds 19:1);
``p_decisive`` = sum_T pi_T P_{y~T}(decisive). The runs have no marginal
likelihood (their PSIS-LOO on the collapse brackets is unreliable), so the
current probabilities default to 1/2 each.

``allowable``: at a target (group, solved quantity, conditions), each inner
draw's own 5 % allowable (:mod:`evertcal.calib.allowables`); the 90 % band is
its weighted 5-95 % quantile width; utility = E_y[1 - width(y) / width now].

``modulus``: E_y[KL(posterior(y) || posterior)] of log modulus[material], each
as a Normal with the weighted mean and variance of the draws, in nats: the
expected information gain, exact for a linear-Gaussian update.

Numpy and scipy (and ArviZ's PSIS); never imports PyMC.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from ..forward import tip_deflection
from .crossval import good_k
from .design_candidates import Candidate
from .draws import draw_index, flatten, new_tube, posterior, posterior_parameters
from .likelihood import interval_logp_np
from .model import XI_CAP
from .ranges import CONDITIONS

__all__ = [
    "DECISIVE",
    "FLAG_SHARE",
    "GOALS",
    "NODES",
    "Design",
    "discrimination",
    "group_draws",
    "information_gain",
    "outcome_loglik",
    "psis",
    "simulate",
    "split_draws",
    "weighted_quantiles",
]

GOALS = ("discriminate", "allowable", "modulus")
DECISIVE = 0.95  # updated probability of the true law at which the comparison is decisive
FLAG_SHARE = 0.2  # a candidate is flagged when this share of its outcomes has k > good_k
NODES = 6  # Gauss-Hermite nodes in the new tube's log modulus (12 agree to 1e-3, tested)
F_NODES = 16  # Gauss-Legendre nodes per panel in a new straight tube's own collapse factor
SCALE_SHARE = 1e-3  # P(f_new > 1) above which a tube's own wrinkle scale is integrated
F_ROUNDS = 3  # refinements of the f_new panels around the integrand's peak
_CAP = 1e3  # m: a deflection beyond the hinge stands as this (its likelihood is nil)
_LOG2PI = np.log(2.0 * np.pi)


# --------------------------------------------------------------------------- draws


def group_draws(run, material, construction, index=None) -> dict:
    """:func:`posterior_parameters` of a group at draw ``index`` (all draws), with ``sigma``."""
    p = posterior_parameters(run, material, construction)
    if index is not None:
        p = {k: (v[index] if isinstance(v, np.ndarray) else v) for k, v in p.items()}
    sig = posterior(run)["sigma"]
    sel = {"material": str(material)}
    if "construction" in sig.dims:
        sel["construction"] = str(construction)
    p["sigma"] = flatten(sig.sel(sel), index)
    return p


def split_draws(run, n_sim: int, max_draws=None, seed: int = 0):
    """(outer, inner) draw indices of a run: a seeded shuffle, the first ``n_sim`` outer."""
    post = posterior(run)
    n = post.sizes["chain"] * post.sizes["draw"]
    for name, v, low in (("n_sim", n_sim, 2), ("max_draws", max_draws, 3)):
        if v is not None and (
            isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low
        ):
            raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
    keep = draw_index(n, max_draws, seed)
    keep = np.arange(n) if keep is None else keep
    if keep.size < n_sim + 2:
        raise ValueError(
            f"n_sim must leave at least 2 draws to reweight: the run gives {keep.size} draws, "
            f"n_sim is {n_sim}"
        )
    perm = np.random.default_rng(seed).permutation(keep)
    return np.sort(perm[:n_sim]), np.sort(perm[n_sim:])


def _unit(steps: dict, scale, law: str) -> np.ndarray:
    """Deflection at E = 1 per draw x step, xi_L / s capped at the model's XI_CAP (finite)."""
    q, length, p, r, t = (steps[k][None, :] for k in CONDITIONS)
    p_eff = np.maximum(p * np.asarray(scale)[:, None], q * length / (r**3 * XI_CAP))
    return tip_deflection(q, length, p_eff, r, t, 1.0, law=law)


# --------------------------------------------------------------------------- simulate


def simulate(params: dict, candidate: Candidate, rng) -> dict:
    """One outcome of ``candidate`` per draw of ``params`` (a new tube each).

    Returns ``y`` (n, S) held deflections (m; 0 at steps not held), ``held`` (n, S)
    bool, ``k`` (n,) index of the collapsed step (S: the sweep ended first).
    """
    steps = candidate.steps()
    mf = candidate.moment_fraction()
    n, S = params["modulus"].size, mf.size
    tube = new_tube(params, rng.standard_normal((3, n)))
    y = _unit(steps, tube["wrinkle_scale"], params["law"]) / tube["modulus"][:, None]
    hinge = mf[None, :] >= tube["wrinkle_scale"][:, None] * (1.0 - 1e-12)
    if params["collapse_law"] == "load":
        down = mf[None, :] >= tube["collapse_factor"][:, None]
    elif params["collapse_law"] == "displacement":
        down = y >= tube["threshold"][:, None]
    else:
        down = np.zeros_like(hinge)
    down |= hinge
    k = np.where(down.any(axis=1), down.argmax(axis=1), S)
    held = np.arange(S)[None, :] < k[:, None]
    noise = params["sigma"][:, None] * rng.standard_normal((n, S))
    return {"y": np.where(held, y + noise, 0.0), "held": held, "k": k}


# --------------------------------------------------------------------------- likelihood


def _modulus_integral(syy, sya, saa, nh, m, tau, s2, nodes: int):
    """The nodes of log E_{E_new}[prod_held N(y_i | a_i / E_new, sigma)], broadcasting.

    Adaptive Gauss-Hermite in u = log E_new ~ Normal(m, tau) around the Gauss-Newton mode,
    from the sufficient statistics sum y^2, sum y a, sum a^2 and the held count.
    """
    fixed = tau <= 0
    prior_prec = 1.0 / np.where(fixed, 1.0, tau) ** 2
    # Gauss-Newton in u = log E_new: residual sum r(u) = syy - 2 e^-u sya + e^-2u saa
    good = sya > 0
    w0 = np.where(good, sya / np.where(saa > 0, saa, 1.0), np.exp(-m))
    prec = np.where(good, w0 * w0 * saa / s2, 0.0)
    u = (prec * -np.log(np.where(good, w0, 1.0)) + prior_prec * m) / (prec + prior_prec)
    for _ in range(4):
        w = np.exp(-u)
        grad = (w * w * saa - w * sya) / s2 - (u - m) * prior_prec  # d log L / du
        curv = (w * w * saa) / s2 + prior_prec  # Gauss-Newton, as in crossval
        u = u + np.clip(grad / curv, -0.5, 0.5)
    w = np.exp(-u)
    var = 1.0 / ((w * w * saa) / s2 + prior_prec)
    u = np.where(fixed, m, u)
    sd = np.where(fixed, 0.0, np.sqrt(var))
    x, wts = np.polynomial.hermite.hermgauss(nodes)
    un = u[..., None] + np.sqrt(2.0) * sd[..., None] * x
    t = np.where(fixed, 1.0, tau)[..., None]
    log_sd = np.log(np.where(fixed, 1.0, sd) / t[..., 0])[..., None]
    ratio = -0.5 * ((un - m[..., None]) / t) ** 2 + x**2 + log_sd
    log_w = np.log(wts / np.sqrt(np.pi)) + np.where(fixed[..., None], 0.0, ratio)
    e = np.exp(-un)
    rss = np.maximum(syy[..., None] - 2.0 * e * sya[..., None] + e * e * saa[..., None], 0.0)
    s2e = s2[..., None]
    ll = -0.5 * rss / s2e - nh[..., None] * (0.5 * np.log(s2e) + 0.5 * _LOG2PI)
    return log_w, ll, e


def _scale_varies(params: dict) -> bool:
    """Whether a new tube's own collapse factor can move its wrinkle scale above 1."""
    if params["collapse_law"] != "load":
        return False
    f, c = params["collapse_factor"], params["collapse_scatter"]
    # some draw gives a new tube f_new > 1 (a wrinkle scale above 1) with probability
    # above SCALE_SHARE: below it the typical scale's error is that rare, and the joint
    # integral (F_NODES times the cost) is not worth it
    return bool(np.max(special.ndtr(np.log(f) / c)) > SCALE_SHARE)


def outcome_loglik(
    params: dict, candidate: Candidate, outcome: dict, nodes: int = NODES, f_nodes: int = F_NODES
):
    """Log-likelihood of each simulated outcome under each draw of ``params``, (n_out, n).

    See the module docstring: adaptive Gauss-Hermite in the new tube's log modulus,
    from the held steps' sufficient statistics; the collapse bracket under the run's law.
    Where the new tube's collapse factor can lift its wrinkle scale above 1 (a straight
    tube near its hinge, under the load law), the deflections and the bracket are
    integrated jointly over that factor instead (:func:`_joint_loglik`).
    """
    if _scale_varies(params):
        return _joint_loglik(params, candidate, outcome, nodes, f_nodes)
    steps = candidate.steps()
    mf = candidate.moment_fraction()
    S = mf.size
    y, held, k = outcome["y"], outcome["held"].astype(np.float64), outcome["k"]
    # (n, S) at E = 1; beyond the hinge capped at _CAP m at the draw's own modulus
    a = _unit(steps, params["wrinkle_scale"], params["law"])
    a = np.minimum(a, _CAP * params["modulus"][:, None])
    syy = (y * y).sum(1)[:, None]
    sya = y @ a.T  # (n_out, n)
    saa = held @ (a * a).T
    nh = held.sum(1)[:, None]
    m = np.log(params["modulus"])[None, :]
    tau = params["modulus_scatter"][None, :]
    s2 = params["sigma"][None, :] ** 2
    log_w, ll, e = _modulus_integral(syy, sya, saa, nh, m, tau, s2, nodes)
    law = params["collapse_law"]
    lo_i, hi_i = np.clip(k - 1, 0, S - 1), np.clip(k, 0, S - 1)
    has_lo, has_hi = (k > 0)[:, None], (k < S)[:, None]
    if law == "load":
        lo = np.where(k > 0, mf[lo_i], 0.0)[:, None]
        hi = np.where(k < S, mf[hi_i], np.inf)[:, None]
        ll = (
            ll
            + interval_logp_np(lo, hi, params["collapse_factor"], params["collapse_scatter"])[
                ..., None
            ]
        )
    elif law == "displacement":
        lo = np.where(has_lo, a[:, lo_i].T, 0.0)[..., None] * e
        hi = np.where(has_hi, a[:, hi_i].T, np.inf)[..., None] * e
        thr = params["displacement_threshold"][None, :, None]
        ll = ll + interval_logp_np(lo, hi, thr, params["threshold_spread"][None, :, None])
    with np.errstate(divide="ignore"):
        return special.logsumexp(log_w + ll, axis=-1)


def _joint_loglik(params, candidate, outcome, nodes, f_nodes, rounds: int = F_ROUNDS):
    """The load law's outcome likelihood with the new tube's own factor f_new integrated.

    p = integral_{lo < f <= hi} p(f) E_{E_new}[prod_held N(y | a(s(f)) / E_new, sigma)] df,
    log f_new ~ Normal(log f, collapse_scatter), s(f) = smoothmax(1, f), in the variable
    u = Phi((log f_new - log f) / scatter) over the bracket's CDF range, where the density
    is 1. Held steps near the hinge pin s, so the integrand is a narrow peak in u: it is
    integrated by ``f_nodes``-point Gauss-Legendre panels that close in on the peak,
    ``rounds`` times (the panels either side of it are kept): (2 rounds + 1) f_nodes nodes.
    """
    from .draws import smoothmax1

    steps = candidate.steps()
    mf = candidate.moment_fraction()
    S = mf.size
    y, held, k = outcome["y"], outcome["held"].astype(np.float64), outcome["k"]
    lo = np.where(k > 0, mf[np.clip(k - 1, 0, S - 1)], 0.0)[:, None]  # (n_out, 1)
    hi = np.where(k < S, mf[np.clip(k, 0, S - 1)], np.inf)[:, None]
    log_med = np.log(params["collapse_factor"])[None, :]
    c = params["collapse_scatter"][None, :]
    with np.errstate(divide="ignore"):
        pa = special.ndtr((np.log(np.maximum(lo, 0.0)) - log_med) / c)
        pb = special.ndtr((np.log(hi) - log_med) / c)
    q, length, p, r, t = (steps[kk] for kk in CONDITIONS)
    syy = (y * y).sum(1)[:, None, None]
    nh = held.sum(1)[:, None, None]
    m = np.log(params["modulus"])[None, :, None]
    tau = params["modulus_scatter"][None, :, None]
    s2 = params["sigma"][None, :, None] ** 2
    cap = _CAP * params["modulus"][None, :, None, None]

    def log_integrand(u):  # (n_out, n, K) CDF values -> log of the deflections' term
        u = np.clip(u, 1e-300, 1.0 - 1e-16)
        f = np.clip(
            np.exp(log_med[..., None] + c[..., None] * special.ndtri(u)),
            lo[..., None],
            hi[..., None],
        )
        p_eff = np.maximum(p * smoothmax1(f)[..., None], q * length / (r**3 * XI_CAP))
        a = np.minimum(tip_deflection(q, length, p_eff, r, t, 1.0, law=params["law"]), cap)
        sya = np.einsum("os,onks->onk", y, a)
        saa = np.einsum("os,onks->onk", held, a * a)
        log_w, ll, _ = _modulus_integral(syy, sya, saa, nh, m, tau, s2, nodes)
        with np.errstate(divide="ignore"):
            return special.logsumexp(log_w + ll, axis=-1)

    x, w = np.polynomial.legendre.leggauss(f_nodes)

    def panel(a, b):  # nodes, log values and the log integral over [a, b]
        u = a[..., None] + (b - a)[..., None] * (0.5 * (x + 1.0))
        v = log_integrand(u)
        with np.errstate(divide="ignore"):
            return u, v, special.logsumexp(v + np.log(0.5 * w * (b - a)[..., None]), axis=-1)

    a, b = np.broadcast_arrays(pa, pb)
    u, v, whole = panel(a, b)
    parts = []
    for _ in range(rounds):  # close in on the peak: keep the two panels either side of it
        g = np.argmax(v, axis=-1)[..., None]
        na = np.where(g > 0, np.take_along_axis(u, np.maximum(g - 1, 0), -1), a[..., None])[..., 0]
        nb = np.where(
            g < f_nodes - 1, np.take_along_axis(u, np.minimum(g + 1, f_nodes - 1), -1), b[..., None]
        )[..., 0]
        parts += [panel(a, na)[2], panel(nb, b)[2]]
        a, b = na, nb
        u, v, whole = panel(a, b)
    with np.errstate(divide="ignore"):
        return special.logsumexp(np.stack([*parts, whole]), axis=0)


# --------------------------------------------------------------------------- estimators


def psis(ll: np.ndarray):
    """PSIS-smoothed normalised log weights and Pareto k of log-ratios ``ll`` (..., n).

    ArviZ's ``psislw`` takes a log-likelihood as LOO uses it, whose importance ratios
    are exp(-ll) (checked in the tests); the ratios here are exp(+ll), so it gets -ll.
    """
    from arviz_stats.base import array_stats

    ll = np.asarray(ll, dtype=np.float64)
    finite = np.where(np.isfinite(ll), ll, -1e300)
    finite = finite - finite.max(axis=-1, keepdims=True)
    with warnings.catch_warnings():  # degenerate weights: k is NaN, which callers flag
        warnings.simplefilter("ignore", RuntimeWarning)
        lw, k = array_stats.psislw(-finite, axis=-1)
    lw = lw - special.logsumexp(lw, axis=-1, keepdims=True)
    return lw, np.asarray(k, dtype=np.float64)


def _logmeanexp(ll, axis=-1):
    with np.errstate(divide="ignore"):
        return special.logsumexp(ll, axis=axis) - np.log(ll.shape[axis])


def _mean_se(values, probs):
    """sum_r pi_r mean(v_r) and its Monte Carlo error sqrt(sum_r pi_r^2 var(v_r) / n_r)."""
    mean = sum(p * float(np.mean(v)) for p, v in zip(probs, values, strict=True))
    var = sum(p * p * float(np.var(v, ddof=1)) / v.size for p, v in zip(probs, values, strict=True))
    return mean, float(np.sqrt(var))


def discrimination(ll: dict, probs=(0.5, 0.5)) -> dict:
    """Expected log Bayes factor for the true law, and the probability of a decisive test.

    Parameters
    ----------
    ll : dict
        ``ll[(a, b)]`` (n_out, n_inner): log-likelihood of outcomes simulated under law
        a (0 or 1) at each inner draw of law b.
    probs : pair of float
        Current probabilities of the two laws (> 0, summing to 1).

    Returns
    -------
    dict
        ``utility`` (nats) and ``mc_error``, ``p_decisive`` and ``p_decisive_error``, and
        per law ``expected_log_bf`` (E_{y~a}[log p_a(y) - log p_b(y)]).
    """
    p = np.asarray(probs, dtype=np.float64)
    if p.shape != (2,) or np.any(p <= 0) or not np.isclose(p.sum(), 1.0):
        raise ValueError(f"probs must be two probabilities > 0 summing to 1, got {probs!r}")
    lbf, dec = [], []
    for a in (0, 1):
        b = 1 - a
        d = _logmeanexp(ll[(a, a)]) - _logmeanexp(ll[(a, b)])
        d = np.where(np.isnan(d), 0.0, d)  # both laws exclude the outcome: no evidence
        post = special.expit(d + np.log(p[a] / p[b]))
        lbf.append(d)
        dec.append((post >= DECISIVE).astype(np.float64))
    u, e = _mean_se(lbf, p)
    pd, pe = _mean_se(dec, p)
    return {
        "utility": u,
        "mc_error": e,
        "p_decisive": pd,
        "p_decisive_error": pe,
        "expected_log_bf": [float(np.mean(v)) for v in lbf],
    }


def information_gain(ll: np.ndarray, x: np.ndarray, smoothed=None) -> dict:
    """Expected KL(posterior(y) || posterior) of a parameter with draws ``x`` (n,), in nats.

    ``ll`` (n_out, n): log-likelihood of each outcome at each draw. Each distribution is
    taken as Normal with the (PSIS-)weighted mean and variance of ``x``:
    KL = (v1 / v0 + (m1 - m0)^2 / v0 - 1 - log(v1 / v0)) / 2. Returns ``utility``,
    ``mc_error`` and ``khat`` (n_out,). ``smoothed``: :func:`psis` of ``ll``, if known.
    """
    x = np.asarray(x, dtype=np.float64)
    lw, k = psis(ll) if smoothed is None else smoothed
    w = np.exp(lw)
    m0, v0 = x.mean(), x.var()
    m1 = w @ x
    v1 = np.maximum(w @ (x * x) - m1 * m1, 1e-300)
    kl = 0.5 * (v1 / v0 + (m1 - m0) ** 2 / v0 - 1.0 - np.log(v1 / v0))
    u, e = _mean_se([kl], [1.0])
    return {"utility": u, "mc_error": e, "khat": k}


def weighted_quantiles(x: np.ndarray, log_w: np.ndarray, qs=(0.05, 0.95)) -> np.ndarray:
    """Quantiles ``qs`` of draws ``x`` (n,) under each row of weights (..., n): (len(qs), ...).

    Linear interpolation of the weighted CDF at the midpoints of the sorted draws' masses
    (for equal weights, the Hazen rule).
    """
    order = np.argsort(x)
    xs = x[order]
    w = np.exp(log_w[..., order])
    w = w / w.sum(-1, keepdims=True)
    c = np.cumsum(w, axis=-1) - 0.5 * w
    out = []
    for q in qs:
        i = np.clip((c < q).sum(-1), 1, x.size - 1)
        c0 = np.take_along_axis(c, (i - 1)[..., None], -1)[..., 0]
        c1 = np.take_along_axis(c, i[..., None], -1)[..., 0]
        t = np.clip((q - c0) / np.where(c1 > c0, c1 - c0, 1.0), 0.0, 1.0)
        out.append(xs[i - 1] + t * (xs[i] - xs[i - 1]))
    return np.stack(out)


@dataclass
class Design:
    """Per-candidate log-likelihood matrices of one design problem, and its utilities.

    ``ll[c][(a, b)]`` (n_sim, n_inner): outcomes of candidate c simulated under run a,
    scored at run b's inner draws. Built by :func:`evertcal.calib.design.evaluate`.
    """

    candidates: list
    names: list
    probs: tuple
    ll: list
    inner: list  # per run: inner draw indices
    target_values: list = field(default_factory=list)  # per run: inner draws of the quantity
    goal: str = "discriminate"
    target: dict = field(default_factory=dict)
    collapse: list = field(default_factory=list)  # per candidate, per run: simulated collapse
    outcomes: list = field(default_factory=list)  # per candidate, per run: :func:`simulate`'s

    def total(self, chosen) -> dict:
        """Summed log-likelihoods of a batch of candidates (independent tubes per draw)."""
        keys = self.ll[chosen[0]].keys()
        return {key: sum(self.ll[c][key] for c in chosen) for key in keys}

    def psis(self, chosen, key) -> tuple[np.ndarray, np.ndarray]:
        """:func:`psis` of a batch's summed log-likelihood ``key``, computed once."""
        cache = self.__dict__.setdefault("_psis", {})
        name = (tuple(sorted(chosen)), key)
        if name not in cache:
            cache[name] = psis(self.total(list(chosen))[key])
        return cache[name]

    def khat(self, chosen) -> tuple[float, float]:
        """(max Pareto k, share of outcomes above ArviZ's threshold) of a batch's estimates.

        An outcome counts once, above the threshold if any estimate it enters is: its
        update under its own run, and for ``discriminate`` its evidence under the other
        run too (the other law's log p(y), whose weights degenerate first where the laws
        part). A k that cannot be estimated (NaN: the weights are too degenerate to fit
        a tail) counts as above the threshold and as infinite in the maximum.
        """
        ll = self.total(chosen)
        keys = [key for key in ll if self.goal == "discriminate" or key[0] == key[1]]
        limit = good_k(ll[next(iter(ll))].shape[-1])
        ks, bad = [], []
        for a in sorted({key[0] for key in keys}):
            k = np.stack([self.psis(chosen, key)[1] for key in keys if key[0] == a])
            k = np.where(np.isnan(k), np.inf, k)
            ks.append(k.max(axis=0))
            bad.append((k > limit).any(axis=0))
        return float(np.max(np.concatenate(ks))), float(np.mean(np.concatenate(bad)))
