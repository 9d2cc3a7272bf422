"""Exact grouped cross-validation by refitting: held-out specimens scored as new tubes.

PSIS-LOO approximates leave-one-out from one fit. On the collapse brackets it
fails (Pareto k far above ArviZ's threshold in the groups the collapse-law
question turns on), so :func:`compare_cv` refits instead: each fold leaves out
whole specimens, refits :func:`evertcal.calib.fit.calibrate` on the rest with the
same settings, and scores every left-out specimen as a new tube of its
(material, construction) group. Where a run's settings allow (nutpie, in this
process, no discrepancy term, no errors in variables) its folds are fitted through
one compiled model of :mod:`evertcal.calib.refit` with weights 0 on the fold's
specimens, which is the same posterior without compiling per fold; otherwise each
fold is a ``calibrate`` call (``result["refits"]["path"]`` says which and why).

Folds
-----
``"specimen"``: leave one specimen out (one fold per scored specimen);
``"kfold:K"``: K folds of specimens, stratified by material x construction
(within each group the specimens are shuffled with ``seed`` and dealt to the
folds in turn, continuing across groups, so fold sizes differ by at most one).
Only specimens with a scored observation (tip deflections or a collapse
bracket) are dealt to folds; the others (obstacle specimens in the bundled
data) stay in every training set.

The score of a held-out specimen
--------------------------------
Per posterior draw s of the refit, with the tube's own variations integrated
out (the definition of a new tube in :mod:`evertcal.calib.draws`)::

    p_s = E_tube[ prod_i Normal(y_i | mu_i(E_new, scale_new), sigma_s) * P_s(brackets | tube) ]

and elpd = log mean_s p_s. The tip deflections y_i of a tube and its collapse
brackets are scored jointly, since they share the tube.

- log E_new = log modulus_s + specimen_modulus_scatter_s z_E. The deflections
  scale as 1 / E_new at a fixed wrinkle scale, so the forward model is
  evaluated once per draw (and wrinkle scale) at E = 1. z_E is integrated by
  adaptive Gauss-Hermite (``nodes`` points): centred and scaled at the
  Gauss-Newton mode of the deflections' likelihood times the tube prior. A
  tube's deflections pin its modulus to about 1 % while the tube scatter is
  about 10 %, so nodes placed on the prior alone would miss the peak.
- Load law: log f_new = log collapse_factor_s + collapse_scatter_s z_f, wrinkle
  scale smoothmax(1, f_new), and P(bracket | f_new) = 1[lo < f_new <= hi] in
  moment fraction. The indicator is integrated exactly: Gauss-Legendre
  (``factor_nodes`` points, 64) in the normal CDF between Phi(z_lo) and Phi(z_hi)
  (in the upper tail, in the survival function), with total weight
  Phi(z_hi) - Phi(z_lo). Near the hinge a straight tube's deflections move
  steeply with its wrinkle scale: 16 nodes were off by up to 2 in log p on a
  straight load sweep, 64 and 256 agreed to 2e-4. A specimen with several
  brackets has one f_new, inside all of them (their intersection), as in the model.
- Displacement law (threshold constructions): wrinkle scale 1, and each
  bracket has P = Phi-interval of log d_new ~ Normal(log displacement_threshold_s,
  spread_s) between the logs of that tube's modelled deflections at the held
  and collapsed steps (1 / E_new times those at E = 1; xi capped at the model's
  ``XI_CAP``; an absent end is 0 or infinity), spread = sqrt(threshold_scatter^2
  + threshold_resolution^2) (:func:`evertcal.calib.likelihood.interval_logp_np`).
- Everything is accumulated in log space (logsumexp).

The physics options, scored as the run fitted them
--------------------------------------------------
- Self-weight (``Settings.self_weight = "data"``, :mod:`evertcal.calib.physics`): each
  held-out row keeps its own weight per length w from the data, as in the fit. Its
  deflection is y(Q, w) - y(0, w) (:func:`evertcal.forward.tip_deflection` with
  ``weight_per_length=w`` at pressure p s, capped where (Q L + w L^2 / 2) / (p s R^3)
  reaches XI_CAP, as the model caps it), which still scales as 1 / E, so the modulus
  quadrature above is unchanged; the load law's brackets are in the root moment
  (Q L + w L^2 / 2) / (pi p R^3), and the displacement law's ends are the weighted
  deflections. With w = 0 on every row the score is the weightless one.
- ``straight_near_hinge``: ``"scaled"`` (the default) is the wrinkle scale
  smoothmax(1, f_new) above; ``"hinge"`` is the plain law, s = 1 for every tube, so
  the deflections do not depend on f_new and the joint score is the deflections' times
  the bracket probability. ``"elastica"``: the tube's deflections are the elastica's,
  y = L Y(Q L / (p R^3), p L / (E_new t)) with wrinkle scale 1 (as the model), which does
  not scale as 1 / E: it is evaluated at every modulus node (the compiled solver,
  vectorized over draws and nodes), the nodes centred by Gauss-Newton on the elastica's
  own u-derivative -L beta dY/dbeta; the joint score under the load law is the
  deflections' times the bracket probability, and the displacement law's ends are the
  elastica's deflections at each node.
- Discrepancy (``"hsgp"``): each draw's exp(delta_g(xi_L)) multiplies the deflections
  (:func:`evertcal.calib.draws.discrepancy_factor`), shared with the group.
- Errors in variables (``pressure_accuracy``, ``radius_accuracy`` or a data column): a
  new tube's own gauge offset per sweep and radius error are new draws of their prior,
  integrated out jointly with its modulus and collapse factor
  (:mod:`evertcal.calib.heldout_eiv`): adaptive Gauss-Hermite in the latents (``eiv_nodes``
  per latent, 8), centred and scaled by a Laplace approximation and re-fitted to the
  plain score at 5 nodes per latent. Where the 5-node and the refined rule differ by
  more than ``AGH_TOL`` (0.02 in log p) no Gaussian fits the integrand (a straight
  tube's held loads beyond Q_max under the scaled law put a spike and a cliff in z
  where the wrinkle scale meets 1): one latent is then integrated by Gauss-Legendre
  (``DENSE_NODES``, 256) over its support, and more than one is refused. Refused too:
  more than ``MAX_EIV_DIMS`` (3) latents per specimen, and errors in variables with a
  discrepancy term (its xi_L would move with the latents).

Not scored: marker deflections of profile and obstacle scenes, and tip slopes.
They are left out of every held-out score (a marginal score of the rest, the
same for both laws), and they still inform every refit that trains on their
specimen.

The comparison
--------------
:func:`compare_cv` sums the per-specimen elpd over all held-out specimens and
per material x construction, with the paired difference between two runs and
its standard error sqrt(n var(diff_i)) over the specimens, and says which run
is better and whether decisively (|diff| > 2 se).

PSIS-LOO reliability
--------------------
:func:`loo_reliability` says whether a run's PSIS-LOO has Pareto k above
ArviZ's threshold for its number of draws S, min(1 - 1 / log10(S), 0.7)
(``good_k`` of ``az.loo``'s result), so that no verdict rests on a broken
approximation.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import xarray as xr
from scipy import special

from ..forward import tip_deflection
from . import heldout_eiv, physics
from .cluster import connect, map_indexed
from .draws import (
    discrepancy_factor,
    draw_index,
    flatten,
    posterior,
    posterior_parameters,
    smoothmax1,
)
from .fit import calibrate, run_settings
from .likelihood import interval_logp_np
from .model import XI_CAP, Settings, prepare
from .refit import Refitter, pad, supported

__all__ = [
    "CV_DEFAULTS",
    "compare_cv",
    "cv_recommendation",
    "good_k",
    "heldout_score",
    "loo_reliability",
    "make_folds",
    "parse_cv",
    "scored_specimens",
    "summarize",
]

CV_DEFAULTS = {"draws": 500, "tune": 500, "chains": 2}
"""Sampler settings of each refit unless given: modest, there are many refits."""
NODES = 16
FACTOR_NODES = 64  # Gauss-Legendre nodes in f_new: near the hinge a straight tube's
# deflections move steeply with its wrinkle scale, and 16 nodes were off by up to 2 in
# log p on a straight load sweep (64 and 256 agreed to 2e-4; see the tests)
EIV_NODES = 8  # adaptive Gauss-Hermite nodes per latent gauge offset / radius error
REFINE_NODES = 5  # per latent: the plain scores that the Gaussian is re-fitted to
AGH_TOL = 0.02  # |log p| between the 5-node and the refined rule above which z is dense
DENSE_NODES, DENSE_PANELS = 256, 1  # Gauss-Legendre in z over its support (composite)
MAX_EIV_DIMS = 3  # latent conditions per held-out specimen (8^3 plain scores at most)
AUTO_K = 5  # ``--cv auto`` runs kfold:5 when PSIS-LOO is unreliable


def parse_cv(text: str) -> tuple[str, int | None]:
    """``"specimen"``, ``"kfold:K"`` or ``"auto"`` as (kind, K); K is None but for kfold."""
    text = str(text).strip()
    if text in ("specimen", "auto"):
        return text, None
    head, _, tail = text.partition(":")
    if head == "kfold":
        try:
            k = int(tail)
        except ValueError:
            k = 0
        if k >= 2:
            return "kfold", k
        raise ValueError(f"kfold needs an integer number of folds >= 2 (kfold:5), got {text!r}")
    raise ValueError(f"cv must be 'specimen', 'kfold:K' or 'auto', got {text!r}")


def _specimen_groups(ds: xr.Dataset) -> dict[str, tuple[str, str]]:
    spec = ds["specimen"].values.astype(str).tolist()
    mat = ds["material"].values.astype(str).tolist()
    con = ds["construction"].values.astype(str).tolist()
    out: dict[str, tuple[str, str]] = {}
    for s, m, c in zip(spec, mat, con, strict=True):
        out.setdefault(s, (m, c))
    return out


def scored_specimens(ds: xr.Dataset) -> list[str]:
    """The specimens with a scored observation (tip deflections or a collapse bracket)."""
    data = prepare(ds)
    idx = set()
    for term in (data.tip, data.collapse):
        if term:
            idx |= {int(i) for i in term["spec"]}
    return [str(s) for i, s in enumerate(data.specimens) if i in idx]


def make_folds(ds: xr.Dataset, cv: str = "kfold:5", seed: int = 0) -> list[list[str]]:
    """The held-out specimens of each fold; every scored specimen is in exactly one.

    ``"specimen"``: one fold per scored specimen, in order of appearance.
    ``"kfold:K"``: K folds stratified by material x construction and seeded (see the
    module docstring). Raises ValueError for an unknown ``cv`` (``"auto"`` included:
    it is resolved by :func:`compare_cv`), or K above the number of scored specimens.
    """
    kind, k = parse_cv(cv)
    if kind == "auto":
        raise ValueError("cv 'auto' chooses whether to refit; make_folds needs specimen or kfold:K")
    specs = scored_specimens(ds)
    if not specs:
        raise ValueError("the data hold no tip deflection or collapse bracket to score")
    if kind == "specimen":
        return [[s] for s in specs]
    if k > len(specs):
        raise ValueError(
            f"kfold:{k} needs at least {k} scored specimens, the data have {len(specs)}"
        )
    group = _specimen_groups(ds)
    strata: dict[tuple[str, str], list[str]] = {}
    for s in specs:
        strata.setdefault(group[s], []).append(s)
    rng = np.random.default_rng(seed)
    folds: list[list[str]] = [[] for _ in range(k)]
    start = 0
    for key in sorted(strata):
        members = strata[key]
        for j, i in enumerate(rng.permutation(len(members))):
            folds[(start + j) % k].append(members[i])
        start += len(members)
    order = {s: i for i, s in enumerate(specs)}
    return [sorted(f, key=order.__getitem__) for f in folds]


def _subset(ds: xr.Dataset, specimens, keep: bool, label: str) -> xr.Dataset:
    mask = np.isin(ds["specimen"].values.astype(str), list(specimens))
    out = ds.isel(obs=np.flatnonzero(mask if keep else ~mask))
    # the data differ from the file's: its hash no longer describes them
    out.attrs = {**ds.attrs, "source": f"{ds.attrs.get('source', '')} ({label})", "sha256": ""}
    return out


# --- the new-tube score --------------------------------------------------------------


def _flat_sigma(post: xr.Dataset, material: str, construction: str, index=None) -> np.ndarray:

    sig = post["sigma"]
    sel = {"material": material}
    if "construction" in sig.dims:
        sel["construction"] = construction
    return flatten(sig.sel(sel), index)


def _take(values, rows, lead: int) -> np.ndarray:
    """A term's column at ``rows``: (n,), or (S, 1.., n) for per-draw conditions (S, rows).

    Per-draw columns are the latent true conditions of :mod:`evertcal.calib.heldout_eiv`;
    ``lead`` is the number of axes of the result's draw-side shape (S, ..., n).
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        return v[rows]
    v = v[:, rows]
    return v.reshape((v.shape[0],) + (1,) * (lead - 2) + (v.shape[-1],))


def _elastica_model(term: dict, rows, opts: dict, end: str = "", params: dict | None = None):
    """The elastica's tip deflection and its u-derivative as a function of u = log E_new.

    y = L Y(A, beta), A = Q L / (p R^3), beta = p L / (E t) (the model's
    ``straight_near_hinge="elastica"``: wrinkle scale 1, :mod:`evertcal.calib.model`), so
    dy / du = -L beta dY/dbeta. Returns ``model(u)`` -> (y, dy/du), each of shape
    u.shape + (rows,), from the compiled solver (:func:`evertcal.calib.elastica_op.
    elastica_values`); a discrepancy run's exp(delta_g(xi_L)) multiplies both.
    """
    from .elastica_op import elastica_values

    def model(u):
        u = np.asarray(u, dtype=np.float64)
        lead = u.ndim + 1
        q, length, p, r, t = (
            _take(term[f"{k}{end}"], rows, lead)
            for k in ("load", "length", "pressure", "radius", "thickness")
        )
        a = q * length / (p * r**3)
        beta = p * length / t * np.exp(-u)[..., None]
        y, _, dy_db = elastica_values(a, beta, opts["law"])
        y, dy = length * y, -length * beta * dy_db
        factor = None if params is None else discrepancy_factor(params, a)
        if factor is not None:
            factor = factor.reshape((factor.shape[0],) + (1,) * (lead - 2) + factor.shape[1:])
            y, dy = y * factor, dy * factor
        return y, dy

    return model


def _unit_deflection(
    term: dict, rows, scale, opts: dict, end: str = "", params: dict | None = None
) -> np.ndarray:
    """Modelled tip deflection at E = 1 for wrinkle scale ``scale`` (S, ..., 1), rows last.

    The model's xi_L / s is capped at XI_CAP (huge but finite near the hinge): the
    pressure is raised to at least Q L / (R^3 XI_CAP), which is the same thing. With
    self-weight (``opts["weighted"]``, :mod:`evertcal.calib.physics`) the deflection is
    y(Q, w) - y(0, w) = s p L^2 / (E t) F(A / s, B / s) with the row's w, which is
    :func:`evertcal.forward.tip_deflection` with ``weight_per_length=w`` at pressure p s,
    and its cap on the root moment (A + B) / s <= XI_CAP is the pressure raised to at
    least (Q L + w L^2 / 2) / (R^3 XI_CAP); either way y scales as 1 / E. A run with a
    discrepancy term multiplies it by each draw's exp(delta_g(xi_L)), which the held-out
    tube shares with its group (:mod:`evertcal.calib.draws`).
    """
    q, length, p, r, t, w = (
        _take(term[f"{k}{end}"], rows, np.ndim(scale))
        for k in ("load", "length", "pressure", "radius", "thickness", "weight")
    )
    if opts["weighted"] and np.any(w > 0):
        moment = q * length + 0.5 * w * length**2
        p_eff = np.maximum(p * scale, moment / (r**3 * XI_CAP))
        y = tip_deflection(q, length, p_eff, r, t, 1.0, law=opts["law"], weight_per_length=w)
    else:
        p_eff = np.maximum(p * scale, q * length / (r**3 * XI_CAP))
        y = tip_deflection(q, length, p_eff, r, t, 1.0, law=opts["law"])
    factor = None if params is None else discrepancy_factor(params, q * length / (p * r**3))
    if factor is None:
        return y
    return y * factor.reshape((factor.shape[0],) + (1,) * (y.ndim - 2) + factor.shape[1:])


def _gauss_newton_centre(a, y, sigma, m, tau, iters=4, model=None):
    """Mode and variance in u = log E of prod_i Normal(y_i | a_i e^-u, sigma) Normal(u | m, tau).

    ``a`` (..., n) and ``y`` (n,); ``sigma``, ``m``, ``tau`` of shape (...). Gauss-Newton
    steps from the likelihood's own Gaussian approximation combined with the prior; the
    prior (m, tau^2) where there are no deflections, and (m, 0) where tau is 0. With
    ``model`` (u -> (mu, dmu/du), the elastica's :func:`_elastica_model`) the means are
    the model's, not a e^-u: ``a`` is then its 1 / E reading at the prior's centre,
    a = mu(m) e^m, the start, and 8 steps are taken.
    """
    fixed = tau <= 0
    prior_prec = 1.0 / np.where(fixed, 1.0, tau) ** 2
    if np.shape(y)[-1] == 0:
        return m + 0.0 * tau, np.where(fixed, 0.0, tau**2)
    if model is not None:
        return _model_centre(model, y, sigma, m, tau, fixed, prior_prec)
    s2 = sigma**2
    saa = (a * a).sum(-1)
    say = (a * y).sum(-1)
    good = say > 0
    w = np.where(good, say / np.where(good, saa, 1.0), np.exp(-m))
    prec_lik = np.where(good, w * w * saa / s2, 0.0)
    u = (prec_lik * -np.log(w) + prior_prec * m) / (prec_lik + prior_prec)
    for _ in range(iters):
        mu = a * np.exp(-u)[..., None]
        grad = -((y - mu) * mu).sum(-1) / s2 - (u - m) * prior_prec
        curv = (mu * mu).sum(-1) / s2 + prior_prec
        u = u + np.clip(grad / curv, -0.5, 0.5)
    mu = a * np.exp(-u)[..., None]
    var = 1.0 / ((mu * mu).sum(-1) / s2 + prior_prec)
    return np.where(fixed, m, u), np.where(fixed, 0.0, var)


def _model_centre(model, y, sigma, m, tau, fixed, prior_prec, iters=8):
    """:func:`_gauss_newton_centre` for deflections mu(u) that are not a e^-u."""
    s2 = sigma**2
    a = model(m)[0] * np.exp(m)[..., None]
    say = (a * y).sum(-1)
    good = say > 0
    w = np.where(good, say / np.where(good, (a * a).sum(-1), 1.0), np.exp(-m))
    u = np.clip(-np.log(w), m - 5 * tau - 0.5, m + 5 * tau + 0.5)
    for _ in range(iters):
        mu, dmu = model(u)
        grad = ((y - mu) * dmu).sum(-1) / s2 - (u - m) * prior_prec
        curv = (dmu * dmu).sum(-1) / s2 + prior_prec
        u = u + np.clip(grad / curv, -0.5, 0.5)
    _, dmu = model(u)
    var = 1.0 / ((dmu * dmu).sum(-1) / s2 + prior_prec)
    return np.where(fixed, m, u), np.where(fixed, 0.0, var)


def _integrate_modulus(a, y, sigma, m, tau, bracket_fn, nodes, model=None):
    """Log E_z_E[prod_i N(y_i | a_i / E_new, sigma) * bracket(E_new)] over the tube modulus.

    ``a`` (..., n): deflections at E = 1; ``sigma``, ``m`` (log modulus), ``tau``
    (modulus scatter) of shape (...); ``bracket_fn(u)`` the log bracket probability at
    u = log E_new (shape (..., nodes)), or None. Adaptive Gauss-Hermite (module
    docstring). Returns (log joint, log deflections alone), each of shape (...). With
    ``model`` (the elastica, :func:`_elastica_model`) the deflections at each node are
    ``model(u)``, not a e^-u, and ``a`` is unused.
    """
    x, wts = np.polynomial.hermite.hermgauss(nodes)
    c, v = _gauss_newton_centre(a, y, sigma, m, tau, model=model)
    sd = np.sqrt(v)[..., None]
    u = c[..., None] + np.sqrt(2.0) * sd * x  # (..., nodes)
    m_, tau_ = m[..., None], tau[..., None]
    fixed = tau_ <= 0  # no tube scatter: the one modulus, at every node
    t = np.where(fixed, 1.0, tau_)
    ratio = -0.5 * ((u - m_) / t) ** 2 + x**2 + 0.5 * np.log(np.where(fixed, 1.0, sd / t) ** 2)
    log_w = np.log(wts / np.sqrt(np.pi)) + np.where(fixed, 0.0, ratio)
    n = np.shape(y)[-1]
    sig = sigma[..., None]
    if model is None:
        # sum_i (y_i - a_i e^-u)^2 = Syy - 2 e^-u Say + e^-2u Saa: the rows summed once,
        # not at every node (exact algebra; rounding in the cancellation leaves about
        # 1e-16 Syy / sigma^2 in the log-likelihood, far under the score's Monte Carlo error)
        e = np.exp(-u)
        syy, say, saa = (y * y).sum(-1), (a * y).sum(-1)[..., None], (a * a).sum(-1)[..., None]
        sq = np.maximum(syy - 2.0 * e * say + e * e * saa, 0.0)
    else:
        sq = ((y - model(u)[0]) ** 2).sum(-1)
    ll = -0.5 * sq / sig**2 - n * (np.log(sig) + 0.5 * np.log(2 * np.pi))
    tip = special.logsumexp(log_w + ll, axis=-1)
    if bracket_fn is None:
        return tip, tip
    return special.logsumexp(log_w + ll + bracket_fn(u), axis=-1), tip


def _cdf_nodes(z_lo, z_hi, nodes):
    """Gauss-Legendre nodes z (S, nodes) in the standard normal CDF between z_lo and z_hi.

    The weights (nodes,) sum to 1: the nodes integrate E[g(z) | z_lo < z <= z_hi]. In
    the upper tail they are placed in the survival function, where the CDF keeps no
    digits.
    """
    x, w = np.polynomial.legendre.leggauss(nodes)
    t = 0.5 * (1.0 + x)
    with np.errstate(invalid="ignore"):  # -inf + inf: the whole line, either side will do
        upper = (z_lo + z_hi > 0)[:, None]
    a_lo, a_hi = special.ndtr(z_lo)[:, None], special.ndtr(z_hi)[:, None]
    b_lo, b_hi = special.ndtr(-z_hi)[:, None], special.ndtr(-z_lo)[:, None]
    with np.errstate(divide="ignore"):
        z = np.where(
            upper,
            -special.ndtri(b_lo + (b_hi - b_lo) * t),
            special.ndtri(a_lo + (a_hi - a_lo) * t),
        )
    # a bracket so far in a tail that its probability underflows: nodes at its end
    return np.clip(z, -38.0, 38.0), 0.5 * w


def _group_draws(run, material, construction, max_draws, seed):
    params = posterior_parameters(run, material, construction, max_draws=max_draws, seed=seed)
    post = posterior(run)
    n = post.sizes["chain"] * post.sizes["draw"]

    params["sigma"] = _flat_sigma(post, material, construction, draw_index(n, max_draws, seed))
    return params


def heldout_score(
    run: xr.DataTree,
    heldout: xr.Dataset,
    *,
    nodes: int = NODES,
    factor_nodes: int = FACTOR_NODES,
    eiv_nodes: int = EIV_NODES,
    max_draws=None,
    seed: int = 0,
) -> list[dict]:
    """Per-draw log score of each held-out specimen in ``heldout`` as a new tube of its group.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run fitted without these specimens (any run whose groups include
        theirs; the test uses a posterior made by hand).
    heldout : xarray.Dataset
        The held-out specimens' rows, as loaded.
    nodes, factor_nodes : int
        Quadrature nodes in the tube's modulus (adaptive Gauss-Hermite) and in its
        collapse factor under the load law (Gauss-Legendre in the CDF).
    eiv_nodes : int
        Adaptive Gauss-Hermite nodes per latent gauge offset and radius error of a run
        with errors in variables (:mod:`evertcal.calib.heldout_eiv`; ``eiv_nodes^d``
        plain scores for d latents, at most :data:`MAX_EIV_DIMS`).
    max_draws, seed
        As in :func:`evertcal.calib.draws.posterior_parameters`.

    Returns
    -------
    list of dict
        One per specimen with a scored observation: ``specimen``, ``material``,
        ``construction``, ``collapse_law``, ``n_tip``, ``n_brackets``, and per draw
        (1-D arrays) ``logp`` (deflections and brackets jointly), ``logp_tip``
        (deflections alone) and ``logp_collapse`` (brackets alone); ``elpd``,
        ``elpd_tip``, ``elpd_collapse`` are log mean_s exp of each.
    """
    for label, value, low in (
        ("nodes", nodes, 2),
        ("factor_nodes", factor_nodes, 2),
        ("eiv_nodes", eiv_nodes, 1),
    ):
        if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < low:
            raise ValueError(f"{label} must be an integer >= {low}, got {value!r}")
    settings = run_settings(run)
    data = physics.weighted_data(prepare(heldout), settings)
    a_p = physics.accuracies(data, settings, "pressure")  # per sweep, Pa
    a_r = physics.accuracies(data, settings, "radius")  # per specimen, m
    opts = {
        "law": settings.law,
        "weighted": settings.self_weight == "data",
        "hinge": settings.straight_near_hinge == "hinge",
        "elastica": settings.straight_near_hinge == "elastica",
    }
    cache: dict = {}
    rows = []
    tip, col = data.tip, data.collapse
    for i, name in enumerate(data.specimens):
        t_rows = np.flatnonzero(tip["spec"] == i) if tip else np.zeros(0, int)
        c_rows = np.flatnonzero(col["spec"] == i) if col else np.zeros(0, int)
        if not t_rows.size and not c_rows.size:
            continue
        m = str(data.materials[data.spec_material[i]])
        c = str(data.constructions[data.spec_construction[i]])
        if (m, c) not in cache:
            cache[m, c] = _group_draws(run, m, c, max_draws, seed)
        p = cache[m, c]
        nn = (nodes, factor_nodes)
        dims = heldout_eiv.latent_dims(tip, t_rows, col, c_rows, a_p, a_r, i)
        if not dims:
            lp, lp_tip, lp_col = _specimen_logp(p, tip, t_rows, col, c_rows, opts, nn)
        else:
            _check_latents(name, dims, p)
            lp, lp_tip, lp_col = _eiv_logp(
                p, tip, t_rows, col, c_rows, opts, nn, dims, eiv_nodes, name
            )
        n_draws = lp.size
        rows.append(
            {
                "specimen": name,
                "material": m,
                "construction": c,
                "collapse_law": p["collapse_law"],
                "n_tip": int(t_rows.size),
                "n_brackets": int(c_rows.size),
                "logp": lp,
                "logp_tip": lp_tip,
                "logp_collapse": lp_col,
                **{
                    f"elpd{k}": float(special.logsumexp(v) - np.log(n_draws))
                    for k, v in (("", lp), ("_tip", lp_tip), ("_collapse", lp_col))
                },
            }
        )
    return rows


def _check_latents(name, dims, params):
    if len(dims) > MAX_EIV_DIMS:
        raise ValueError(
            f"specimen {name!r} has {len(dims)} latent conditions (gauge offsets of its "
            f"sweeps and its radius error); grouped cross-validation integrates at most "
            f"{MAX_EIV_DIMS} per held-out specimen ({EIV_NODES}^{MAX_EIV_DIMS} plain scores)"
        )
    if params.get("discrepancy") is not None:
        raise ValueError(
            "a run with both a discrepancy term and errors in variables cannot be scored by "
            "grouped cross-validation yet: the discrepancy's xi_L would move with each "
            f"latent condition of specimen {name!r} (pressure_accuracy and radius_accuracy "
            "must be 0, or discrepancy off)"
        )


def _specimen_logp(p, tip, t_rows, col, c_rows, opts, nodes):
    """Per-draw log p_s of one specimen: (joint, deflections alone, brackets alone).

    The conditions may be per draw (arrays (S, rows): a node of the latent conditions,
    :func:`_eiv_logp`); a bracket whose ends cross at such a node scores -inf there.
    """
    nodes, f_nodes = nodes
    S = p["modulus"].size
    y = tip["y"][t_rows] if t_rows.size else np.zeros(0)
    m, tau, sigma = np.log(p["modulus"]), p["modulus_scatter"], p["sigma"]
    zeros = np.zeros(S)
    elastica = opts.get("elastica", False)
    if p["collapse_law"] == "load":
        # the wrinkle scale smoothmax(1, f_new) moves the deflections: f_new is
        # integrated over the bracket (its whole law where there is none); the
        # elastica's deflections do not move with it (wrinkle scale 1)
        lo, hi = 0.0, np.inf
        if c_rows.size:
            lo = np.max(_take(col["lo"], c_rows, 2), axis=-1)
            hi = np.min(_take(col["hi"], c_rows, 2), axis=-1)
        if elastica:
            whole = _elastica_tip(p, tip, t_rows, y, opts, nodes)
        else:
            whole = _load_tip(p, tip, t_rows, y, opts, nodes, f_nodes, 0.0, np.inf)
        ok = lo < hi
        if not np.any(ok):  # brackets that do not overlap: no one tube has them all
            return np.full(S, -np.inf), whole, np.full(S, -np.inf)
        if not c_rows.size:
            return whole, whole, zeros
        none = 0.0
        if not np.all(ok):
            lo, hi, none = (
                np.where(ok, lo, 0.0),
                np.where(ok, hi, np.inf),
                np.where(ok, 0.0, -np.inf),
            )
        log_pb = interval_logp_np(lo, hi, p["collapse_factor"], p["collapse_scatter"]) + none
        given = whole if elastica else _load_tip(p, tip, t_rows, y, opts, nodes, f_nodes, lo, hi)
        return log_pb + given, whole, log_pb
    model = a = None
    if elastica:
        model = _elastica_model(tip, t_rows, opts, params=p)
    else:
        a = _unit_deflection(tip, t_rows, np.ones((S, 1)), opts, params=p)
    if p["collapse_law"] != "displacement" or not c_rows.size:
        joint, _ = _integrate_modulus(a, y, sigma, m, tau, None, nodes, model)
        return joint, joint, zeros
    ends = []
    for end, present, absent in (("held", "has_lo", 0.0), ("collapsed", "has_hi", np.inf)):
        if elastica:
            ends.append((_elastica_model(col, c_rows, opts, f"_{end}", p), col[present][c_rows]))
        else:
            unit = _unit_deflection(col, c_rows, np.ones((S, 1)), opts, f"_{end}", p)  # (S, b)
            ends.append(np.where(col[present][c_rows], unit, absent))
    thr = p["displacement_threshold"][:, None, None]
    spread = p["threshold_spread"][:, None, None]

    def bracket_fn(u):
        if elastica:  # the elastica's ends at each node of E_new
            (lo_m, has_lo), (hi_m, has_hi) = ends
            lo_y = np.where(has_lo, lo_m(u)[0], 0.0)
            hi_y = np.where(has_hi, hi_m(u)[0], np.inf)
            return interval_logp_np(lo_y, hi_y, thr, spread).sum(-1)
        e = np.exp(-u)[..., None]  # (S, nodes, 1): every deflection scales as 1 / E_new
        return interval_logp_np(ends[0][:, None] * e, ends[1][:, None] * e, thr, spread).sum(-1)

    joint, alone = _integrate_modulus(a, y, sigma, m, tau, bracket_fn, nodes, model)
    none = np.zeros((S, 0))
    col_alone, _ = _integrate_modulus(none, np.zeros(0), sigma, m, tau, bracket_fn, nodes)
    return joint, alone, col_alone


def _elastica_tip(p, tip, t_rows, y, opts, nodes):
    """Log E[prod_i N(y_i | L Y(A_i, beta_i(E_new)), sigma)] per draw (wrinkle scale 1)."""
    if not t_rows.size:
        return np.zeros(p["modulus"].size)
    model = _elastica_model(tip, t_rows, opts, params=p)
    m, tau, sigma = np.log(p["modulus"]), p["modulus_scatter"], p["sigma"]
    return _integrate_modulus(None, y, sigma, m, tau, None, nodes, model)[0]


def _eiv_logp(p, tip, t_rows, col, c_rows, opts, nodes, dims, eiv_nodes, name=""):
    """:func:`_specimen_logp` with the tube's latent conditions ``dims`` integrated out.

    Adaptive Gauss-Hermite in the latents z (:mod:`evertcal.calib.heldout_eiv`): nodes
    centred and scaled at the Laplace approximation of the deflections' likelihood
    times the tube's priors (modulus and z), the wrinkle scale at the collapse
    factor's median in the bracket; one plain score of every draw per node. The
    brackets alone are integrated on the prior's nodes (c = 0, L = I): without the
    deflections, the latents keep their prior.
    """
    S = p["modulus"].size
    y = tip["y"][t_rows] if t_rows.size else np.zeros(0)
    m, tau, sigma = np.log(p["modulus"]), p["modulus_scatter"], p["sigma"]
    weighted = opts["weighted"]
    scale = np.ones((S, 1))
    if p["collapse_law"] == "load" and not (opts["hinge"] or opts["elastica"]):
        lo = float(np.max(col["lo"][c_rows])) if c_rows.size else 0.0
        hi = float(np.min(col["hi"][c_rows])) if c_rows.size else np.inf
        cf, scat = p["collapse_factor"], p["collapse_scatter"]
        with np.errstate(divide="ignore"):
            z_lo = (np.log(lo) - np.log(cf)) / scat
            z_hi = (np.log(max(hi, lo * (1 + 1e-9))) - np.log(cf)) / scat
        z_med, _ = _cdf_nodes(z_lo, z_hi, 1)  # (S, 1): Gauss-Legendre's one node, the median
        scale = smoothmax1(cf[:, None] * np.exp(scat[:, None] * z_med))

    def mean(u, z):
        tip_z, _ = heldout_eiv.shift_terms(tip, {}, dims, z, weighted)
        if opts["elastica"]:
            return _elastica_model(tip_z, t_rows, opts, params=p)(u)[0]
        return _unit_deflection(tip_z, t_rows, scale, opts, params=p) * np.exp(-u)[:, None]

    d = len(dims)

    def scores(z):
        parts = []
        for k in range(z.shape[1]):
            tip_k, col_k = heldout_eiv.shift_terms(tip, col, dims, z[:, k], weighted)
            parts.append(_specimen_logp(p, tip_k, t_rows, col_k, c_rows, opts, nodes)[:2])
        return parts

    def integrate(z, log_w):
        parts = scores(z)
        return tuple(
            special.logsumexp(np.stack([q[i] for q in parts], axis=-1) + log_w, axis=-1)
            for i in range(2)
        )

    c, chol = heldout_eiv.laplace_centre(mean, y, sigma, m, tau, d)
    first = None
    if t_rows.size:  # the plain score at a few nodes: a quadratic fit re-centres them
        z, log_w = heldout_eiv.hermite_nodes(c, chol, REFINE_NODES)
        parts = np.stack([q[0] for q in scores(z)], axis=-1)
        first = special.logsumexp(parts + log_w, axis=-1)
        c, chol = heldout_eiv.refine(z, parts, c, chol)
    joint, alone = integrate(*heldout_eiv.hermite_nodes(c, chol, eiv_nodes))
    if first is not None and np.max(np.abs(joint - first)) > AGH_TOL:
        # an integrand that no Gaussian fits (a straight tube's near-hinge spike and
        # cliff under the scaled law): composite Gauss-Legendre in z over its support
        if d > 1:
            raise ValueError(
                f"specimen {str(name)!r}: its {d} latent conditions give an integrand that "
                f"adaptive Gauss-Hermite does not resolve (two rules differ by "
                f"{float(np.max(np.abs(joint - first))):.3g} in log p, more than "
                f"{AGH_TOL}); grouped cross-validation integrates such a tube in one latent "
                "only (set radius_accuracy 0, or give its sweeps no pressure accuracy)"
            )

        def log_integrand(zv):  # log phi(z) g(z) at one z per draw
            return scores(zv[:, None, None])[0][0] - 0.5 * zv**2

        lo_z, hi_z = heldout_eiv.support(log_integrand, c[:, 0])
        joint, alone = integrate(*heldout_eiv.legendre_nodes(lo_z, hi_z, DENSE_NODES, DENSE_PANELS))
    if not c_rows.size:
        return joint, alone, np.zeros(S)
    z0, log_w0 = heldout_eiv.hermite_nodes(
        np.zeros((S, d)), np.broadcast_to(np.eye(d), (S, d, d)), eiv_nodes
    )
    none = np.zeros(0, dtype=int)
    col_alone = []
    for k in range(z0.shape[1]):
        tip_k, col_k = heldout_eiv.shift_terms(tip, col, dims, z0[:, k], weighted)
        col_alone.append(_specimen_logp(p, tip_k, none, col_k, c_rows, opts, nodes)[2])
    col_alone = special.logsumexp(np.stack(col_alone, axis=-1) + log_w0, axis=-1)
    return joint, alone, col_alone


def _load_tip(p, tip, t_rows, y, opts, nodes, f_nodes, lo, hi):
    """Log E[prod_i N(y_i | .) | lo < f_new <= hi] of a load-law tube, per draw."""
    S = p["modulus"].size
    if not t_rows.size:
        return np.zeros(S)
    cf, scat = p["collapse_factor"], p["collapse_scatter"]
    with np.errstate(divide="ignore"):
        z_lo = (np.log(lo) - np.log(cf)) / scat
        z_hi = (np.log(hi) - np.log(cf)) / scat
    z, w = _cdf_nodes(z_lo, z_hi, f_nodes)  # (S, nf), (nf,)
    scale = smoothmax1(cf[:, None] * np.exp(scat[:, None] * z))
    if opts["hinge"]:  # the plain law: the deflections do not move with f_new
        scale = np.ones_like(scale)
    a = _unit_deflection(tip, t_rows, scale[..., None], opts, params=p)  # (S, nf, n)
    col = (slice(None), None)
    tip_f, _ = _integrate_modulus(
        a, y, p["sigma"][col], np.log(p["modulus"])[col], p["modulus_scatter"][col], None, nodes
    )
    return special.logsumexp(np.log(w) + tip_f, axis=-1)


# --- PSIS-LOO reliability ----------------------------------------------------------


def good_k(n_draws: int) -> float:
    """ArviZ's Pareto k threshold for S draws: min(1 - 1 / log10(S), 0.7) (0.7 for S <= 1)."""
    return min(1.0 - 1.0 / np.log10(n_draws), 0.7) if n_draws > 1 else 0.7


def loo_reliability(run: xr.DataTree, var_name: str = "collapse") -> dict:
    """Whether a run's PSIS-LOO of ``var_name`` can be trusted: Pareto k against ArviZ's threshold.

    Returns ``{"var_name", "n_draws", "good_k", "pareto_k_max", "n_bad", "n",
    "reliable", "message"}``; ``good_k`` is the ``good_k`` of ``az.loo``'s result (the
    formula of :func:`good_k` where ArviZ gives none), ``n_bad`` the number of
    observations above it. An undefined k (a constant log-likelihood, an outcome that is
    certain under every draw) counts as 0, as in :func:`evertcal.calib.comparison`.
    """
    import arviz as az

    if "log_likelihood" not in run.children or var_name not in run["log_likelihood"]:
        raise ValueError(f"the run has no log-likelihood {var_name!r} to approximate LOO with")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Pareto-k warning is what this reports
        loo = az.loo(run, var_name=var_name, pointwise=True)
    post = run["posterior"]
    n_draws = int(post.sizes["chain"] * post.sizes["draw"])
    threshold = getattr(loo, "good_k", None)
    threshold = float(threshold) if threshold is not None else good_k(n_draws)
    k = np.nan_to_num(np.asarray(loo.pareto_k, dtype=float).ravel(), nan=0.0)
    n_bad = int(np.count_nonzero(k > threshold))
    k_max = float(k.max()) if k.size else 0.0
    message = (
        f"PSIS-LOO of {var_name!r} is reliable (max Pareto k {k_max:.2f} <= {threshold:.2f} "
        f"for {n_draws} draws)"
        if not n_bad
        else f"PSIS-LOO of {var_name!r} is unreliable: {n_bad} of {k.size} observations have "
        f"Pareto k above {threshold:.2f} (ArviZ's threshold for {n_draws} draws; max "
        f"{k_max:.2f}); no verdict should rest on it: compare by refitting (--cv kfold:5 or "
        "--cv specimen)"
    )
    return {
        "var_name": var_name,
        "n_draws": n_draws,
        "good_k": threshold,
        "pareto_k_max": k_max,
        "n_bad": n_bad,
        "n": int(k.size),
        "reliable": not n_bad,
        "message": message,
    }


def cv_recommendation(runs: dict[str, xr.DataTree]) -> dict:
    """PSIS-LOO reliability of each run, and whether a comparison should refit instead.

    Returns ``{"reliability": {name: loo_reliability(...)}, "refit": bool, "messages":
    [...]}``, ``refit`` true when any run's PSIS-LOO is unreliable (``--cv auto`` then
    runs the grouped refits).
    """
    rel = {k: loo_reliability(t) for k, t in runs.items()}
    bad = [f"{k}: {r['message']}" for k, r in rel.items() if not r["reliable"]]
    return {"reliability": rel, "refit": bool(bad), "messages": bad}


# --- the comparison ----------------------------------------------------------------


def _as_settings(runs_or_settings, ds):
    """Names, settings and the data from runs (DataTree) or Settings, as given."""
    if not isinstance(runs_or_settings, dict):
        runs_or_settings = {
            (v.collapse_law if isinstance(v, Settings) else run_settings(v).collapse_law): v
            for v in runs_or_settings
        }
    if len(runs_or_settings) != 2:
        raise ValueError(
            f"compare_cv needs exactly two runs or settings (with distinct names), "
            f"got {len(runs_or_settings)}"
        )
    settings, data = {}, None
    for name, v in runs_or_settings.items():
        if isinstance(v, Settings):
            settings[name] = v
        elif isinstance(v, xr.DataTree):
            settings[name] = run_settings(v)
            if data is None and "evertcal_data" in v.children:
                data = v["evertcal_data"].to_dataset()
        else:
            raise TypeError(f"{name!r}: expected a run (DataTree) or Settings, got {type(v)!r}")
    if ds is None:
        ds = data
    if ds is None:
        raise ValueError("no data: pass ds, or runs that carry their evertcal_data")
    trees = [v for v in runs_or_settings.values() if isinstance(v, xr.DataTree)]
    shas = {str(t.attrs.get("data_sha256", "")) for t in trees}
    if len(shas) > 1:
        raise ValueError(f"the runs were fitted to different data: {sorted(shas)}")
    return settings, ds


def _check_fold(train: xr.Dataset, held: xr.Dataset, fold: int) -> None:
    have = (
        set(train["material"].values.astype(str).tolist()),
        set(train["construction"].values.astype(str).tolist()),
    )
    for key, axis in (("material", 0), ("construction", 1)):
        missing = sorted(set(held[key].values.astype(str).tolist()) - have[axis])
        if missing:
            raise ValueError(
                f"fold {fold} leaves out every specimen of {key} {missing}: its refit has no "
                f"such {key} to score them with (use more specimens, or fewer folds)"
            )


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = a - b
    n = d.size
    with np.errstate(invalid="ignore"):
        se = float(np.sqrt(n * d.var(ddof=1))) if n > 1 else float("inf")
    return float(d.sum()), se


def _verdict(names, diff, se):
    if not np.isfinite(diff):
        better = names[0] if diff > 0 else names[1]
        return better, True
    better = names[0] if diff > 0 else names[1]
    return (better if diff != 0 else None), bool(abs(diff) > 2 * se)


def summarize(pointwise: list[dict], names: list[str], n_folds: int, cv: str) -> dict:
    """The table of :func:`compare_cv` from its per-specimen rows (see there)."""
    a, b = names

    def row(sel):
        ea = np.array([r["elpd"][a] for r in sel])
        eb = np.array([r["elpd"][b] for r in sel])
        diff, se = _paired(ea, eb)
        better, decisive = _verdict(names, diff, se)
        laws = [r.get("collapse_law", {}) for r in sel]
        return {
            "n_specimens": len(sel),
            # the runs treat these tubes alike: a difference is then the refits' Monte
            # Carlo noise and what the shared parameters learn from the other groups
            "same_law": bool(laws) and all(len(set(v.values())) == 1 for v in laws if v),
            "elpd": {a: float(ea.sum()), b: float(eb.sum())},
            "diff": diff,
            "se": se,
            "better": better,
            "decisive": decisive,
        }

    groups = list(dict.fromkeys((r["material"], r["construction"]) for r in pointwise))
    by_group = []
    for m, c in groups:
        sel = [r for r in pointwise if (r["material"], r["construction"]) == (m, c)]
        by_group.append({"material": m, "construction": c, **row(sel)})
    # the specimens the two runs treat differently (another collapse law): where a
    # difference can be the runs', not the refits' noise or the shared parameters'
    apart = [r for r in pointwise if len(set(r.get("collapse_law", {}).values())) > 1]
    return {
        "cv": cv,
        "names": list(names),
        "n_folds": n_folds,
        "total": row(pointwise),
        "differing": row(apart) if apart else None,
        "by_group": by_group,
        "pointwise": pointwise,
    }


def table_rows(cv: dict) -> list[dict]:
    """The rows a CV table shows: the total, the laws' own comparison, then each group.

    Each is the summary row of :func:`summarize` with ``material`` and ``construction``
    (``"total"``, or ``"laws"`` / ``"differ"`` for ``differing``) and ``verdict``: the
    better run, or ``"undecided"``, with ``" (not decisive)"`` unless decisive.
    """
    rows = [{"material": "total", "construction": "", **cv["total"]}]
    if cv.get("differing"):
        rows.append({"material": "laws", "construction": "differ", **cv["differing"]})
    rows += cv["by_group"]
    return [
        r | {"verdict": (r["better"] or "undecided") + ("" if r["decisive"] else " (not decisive)")}
        for r in rows
    ]


def _refit_scores(
    train: xr.Dataset,
    held: xr.Dataset,
    settings: Settings,
    seed: int,
    *,
    draws: int,
    tune: int,
    chains: int,
    sampler: str,
    nodes: int,
    factor_nodes: int,
    refitter: Refitter | None = None,
    data=None,
    weights: dict | None = None,
) -> list[dict]:
    """One refit of :func:`compare_cv` and its held-out scores: one task on a cluster.

    With ``refitter`` (the run's compiled model of the whole data, :mod:`evertcal.calib.
    refit`) the fold is a data swap, weights 0 on ``held``'s specimens, and a sample;
    ``data`` and ``weights`` are then the whole data padded into the refitter's template
    (:func:`evertcal.calib.refit.pad`), or None for the refitter's own data. Without a
    refitter, a :func:`evertcal.calib.fit.calibrate` of ``train``. Returns per held-out
    specimen the fields of :func:`heldout_score` that the table uses, without the
    per-draw arrays (which would only travel back to be dropped).
    """
    if refitter is not None:
        held_specs = list(dict.fromkeys(held["specimen"].values.astype(str).tolist()))
        tree = refitter.fit(
            data,
            leave_out=held_specs,
            weights=weights,
            draws=draws,
            tune=tune,
            chains=chains,
            seed=seed,
        )
    else:
        tree = calibrate(
            train,
            settings,
            draws=draws,
            tune=tune,
            chains=chains,
            seed=seed,
            sampler=sampler,
            progress=False,
        )
    return _table_fields(heldout_score(tree, held, nodes=nodes, factor_nodes=factor_nodes))


def _refit_path(settings: Settings, ds: xr.Dataset, sampler: str, dask_client) -> str | None:
    """Why a run's folds cannot go through one :class:`~evertcal.calib.refit.Refitter`."""
    if dask_client is not None:
        return "the refits run as dask tasks, and a compiled model does not travel"
    if sampler != "nutpie":
        return f"sampler {sampler!r} (the refit path samples with nutpie)"
    return supported(prepare(ds), settings)


def _padded(refitters, settings, ds, scheduler, workers, client) -> dict:
    """Per run given a template's refitter: the data padded into it, and the weights."""
    if not refitters:
        return {}
    if scheduler is not None or client is not None or (workers or 1) > 1:
        raise ValueError("refitters are compiled models of this process; they cannot go to dask")
    unknown = sorted(set(refitters) - set(settings))
    if unknown:
        raise ValueError(f"refitters: {unknown} are not among the runs {sorted(settings)}")
    md = prepare(ds)
    out = {}
    for name, refitter in refitters.items():
        if refitter.settings.to_dict() != settings[name].to_dict():
            raise ValueError(
                f"refitters[{name!r}] was compiled for other settings than the run's "
                f"({refitter.settings.to_dict()} vs {settings[name].to_dict()})"
            )
        out[name] = pad(refitter.data, md)
    return out


def _table_fields(rows: list[dict]) -> list[dict]:
    keep = (
        "specimen",
        "material",
        "construction",
        "collapse_law",
        "n_tip",
        "n_brackets",
        "elpd",
        "elpd_tip",
        "elpd_collapse",
    )
    return [{key: r[key] for key in keep} for r in rows]


def compare_cv(
    runs_or_settings,
    ds: xr.Dataset | None = None,
    cv: str = "kfold:5",
    *,
    draws: int = CV_DEFAULTS["draws"],
    tune: int = CV_DEFAULTS["tune"],
    chains: int = CV_DEFAULTS["chains"],
    seed: int = 0,
    sampler: str = "nutpie",
    nodes: int = NODES,
    factor_nodes: int = FACTOR_NODES,
    progress=None,
    scheduler: str | None = None,
    workers: int | None = None,
    client=None,
    refitters: dict[str, Refitter] | None = None,
) -> dict:
    """Exact grouped cross-validation of two runs (or settings) by refitting each fold.

    Parameters
    ----------
    runs_or_settings : dict or sequence
        Two runs (DataTree; their settings are reused) or two :class:`Settings`, by name
        (a sequence is named by collapse law).
    ds : xarray.Dataset, optional
        The data; by default the runs' own ``evertcal_data``.
    cv : str
        ``"specimen"`` (leave one specimen out) or ``"kfold:K"`` (see :func:`make_folds`);
        ``"auto"`` refits with kfold:5 only when a run's PSIS-LOO is unreliable
        (:func:`cv_recommendation`), and otherwise returns None (given Settings,
        there is no PSIS-LOO to judge: it refits).
    draws, tune, chains, seed, sampler
        Of each refit (:func:`evertcal.calib.fit.calibrate`); fold k uses ``seed + k``.
    nodes, factor_nodes : int
        Quadrature nodes in the tube's modulus and collapse factor
        (:func:`heldout_score`).
    progress : callable, optional
        Called with a line of text before each refit (in this process), or as each
        refit finishes (on a dask client).
    scheduler, workers, client
        Where the refits run, one per dask task (:func:`evertcal.calib.cluster.connect`):
        a running scheduler's address, a local cluster of ``workers`` (2 or more)
        single-threaded processes, or a client (left open). By default, and with
        ``workers=1``, one after the other in this process. Each refit's seed is
        ``seed + k`` for fold k wherever it runs, and the results are gathered in fold
        order, so the table is the same.
    refitters : dict, optional
        Per run name, a compiled :class:`~evertcal.calib.refit.Refitter` of a *template*
        of this experiment (its sweeps held at least as long as the data's, the same
        settings), which the data are padded into (:func:`evertcal.calib.refit.pad`), so
        that many datasets of one experiment share one compilation (the power study).
        Raises ValueError when a refitter's settings are not its run's, or the data do
        not fit its template. In this process only.

    Returns
    -------
    dict or None
        ``cv``, ``names``, ``n_folds``, ``folds`` (held-out specimens), ``total`` and
        ``by_group`` (per material x construction: ``n_specimens``, ``elpd`` per run,
        ``diff`` = first minus second, its paired ``se`` over held-out specimens,
        ``better`` and ``decisive`` = |diff| > 2 se, ``same_law``: both runs apply the
        same collapse law to these tubes, so a difference, decisive or not, is the refits'
        Monte Carlo noise and the shared parameters, not the law; the se over specimens
        does not include the refits' Monte Carlo error), ``differing`` (the same fields
        over the specimens the two runs give different collapse laws, the comparison of
        the laws themselves; None if there are none), ``pointwise`` (per held-out
        specimen: group, fold, ``n_tip``, ``n_brackets``, ``elpd``, ``elpd_tip``,
        ``elpd_collapse`` per run), ``refit_s`` (wall time of the refits) and
        ``settings`` of the refits. None for ``"auto"`` when PSIS-LOO is reliable.
    """
    kind, _ = parse_cv(cv)
    settings, ds = _as_settings(runs_or_settings, ds)
    names = list(settings)
    if kind == "auto":
        trees = {k: v for k, v in dict(runs_or_settings).items() if isinstance(v, xr.DataTree)}
        if len(trees) == 2 and not cv_recommendation(trees)["refit"]:
            return None
        cv = f"kfold:{AUTO_K}"
    folds = make_folds(ds, cv, seed=seed)
    start = time.perf_counter()
    pointwise: dict[str, dict] = {}
    splits = []
    for k, held_specs in enumerate(folds):  # every fold checked before the first refit
        train = _subset(ds, held_specs, keep=False, label=f"{cv} fold {k}: training")
        held = _subset(ds, held_specs, keep=True, label=f"{cv} fold {k}: held out")
        _check_fold(train, held, k)
        splits.append((train, held))
    fit_kw = {
        "draws": draws,
        "tune": tune,
        "chains": chains,
        "sampler": sampler,
        "nodes": nodes,
        "factor_nodes": factor_nodes,
    }
    jobs = [(k, name) for k in range(len(folds)) for name in names]
    items = [(*splits[k], settings[name], seed + k) for k, name in jobs]
    padded = _padded(refitters, settings, ds, scheduler, workers, client)
    with connect(scheduler, workers, client) as dask_client:
        # one compiled model per run, every fold a data swap (calib/refit.py), where it can
        paths = {name: _refit_path(settings[name], ds, sampler, dask_client) for name in names}
        if dask_client is None:
            scores, own = [], dict(refitters or {})
            for (k, name), item in zip(jobs, items, strict=True):
                if progress is not None:
                    progress(
                        f"fold {k + 1}/{len(folds)}: refitting {name} without "
                        f"{len(folds[k])} specimen(s)"
                    )
                if paths[name] is None and name not in own:  # compiled at its first fit
                    own[name] = Refitter(ds, settings[name])
                data, weights = padded.get(name, (None, None))
                scores.append(
                    _refit_scores(
                        *item, refitter=own.get(name), data=data, weights=weights, **fit_kw
                    )
                )
        else:

            def finished(i, _res, done, total):
                if progress is not None:
                    k, name = jobs[i]
                    progress(
                        f"fold {k + 1}/{len(folds)}: refitted {name} without "
                        f"{len(folds[k])} specimen(s) ({done}/{total} refits done)"
                    )

            scores = map_indexed(
                dask_client, _refit_scores, items, name="cv", progress=finished, **fit_kw
            )
    for (k, name), rows in zip(jobs, scores, strict=True):  # in fold order, wherever they ran
        for r in rows:
            out = pointwise.setdefault(
                r["specimen"],
                {
                    "specimen": r["specimen"],
                    "material": r["material"],
                    "construction": r["construction"],
                    "fold": k,
                    "n_tip": r["n_tip"],
                    "n_brackets": r["n_brackets"],
                    "collapse_law": {},
                    "elpd": {},
                    "elpd_tip": {},
                    "elpd_collapse": {},
                },
            )
            out["collapse_law"][name] = r["collapse_law"]
            for key in ("elpd", "elpd_tip", "elpd_collapse"):
                out[key][name] = r[key]
    rows = [r for r in pointwise.values() if len(r["elpd"]) == 2]
    result = summarize(rows, names, len(folds), cv)
    result["folds"] = folds
    result["refit_s"] = time.perf_counter() - start
    result["refits"] = {
        "draws": draws,
        "tune": tune,
        "chains": chains,
        "sampler": sampler,
        # per run: "refit" (one compiled model, calib/refit.py) or why each fold compiled
        "path": {
            k: ("refit" + (" (padded into a template)" if k in padded else ""))
            if v is None
            else f"calibrate: {v}"
            for k, v in paths.items()
        },
    }
    result["settings"] = {k: s.to_dict() for k, s in settings.items()}
    return result
