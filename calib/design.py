"""What to measure next: rank candidate tubes by how much their test is expected to tell.

:func:`design` takes one or two calibration runs (two: the load and the
displacement collapse law, fitted to the same data), a list of candidates
(:mod:`evertcal.calib.design_candidates`) and a goal, and returns the
candidates ranked by their expected utility with its Monte Carlo error. The
estimators (simulated outcomes per posterior draw, their likelihood at every
other draw, PSIS reweighting with Pareto k, and each goal's utility) are in
:mod:`evertcal.calib.design_core`, whose docstring states the modelling
choices.

Batches (``tubes`` > 1) are chosen greedily: each next candidate maximises the
utility of the batch so far plus itself, with all tubes of a batch simulated
from the same posterior draws (independent new tubes of one population), so a
candidate that tells what the batch already tells adds little and is passed
over. A candidate enters a batch at most once.

Numpy and scipy only; never imports PyMC.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtri

from .allowables import SOLVE_FOR, per_draw_allowable
from .crossval import good_k
from .design_candidates import Candidate
from .design_core import (
    FLAG_SHARE,
    GOALS,
    Design,
    discrimination,
    group_draws,
    information_gain,
    outcome_loglik,
    simulate,
    split_draws,
    weighted_quantiles,
)
from .draws import check_group, posterior
from .fit import run_settings

__all__ = ["DEFAULTS", "GOALS", "design", "evaluate", "unsupported", "utility"]

DEFAULTS = {"n_sim": 100, "max_draws": 800, "seed": 0}
"""Outcomes simulated per run and candidate, draws used per run, seed."""
REFIT_CANDIDATES = 3
"""With ``refit``: how many of the best-ranked candidates are refitted where advised."""
REFIT_SAMPLER = {"draws": 300, "tune": 300, "chains": 2}
"""Each refit's sampler (:func:`evertcal.calib.fit.calibrate`): modest, there are many."""


def d_seed(seed) -> int:
    return DEFAULTS["seed"] if seed is None else int(seed)


_TARGET_KEYS = ("material", "construction", "solve_for", "alpha", *SOLVE_FOR, "radius", "thickness")


def _check_runs(runs) -> list:
    if not isinstance(runs, list | tuple) or not 1 <= len(runs) <= 2:
        raise ValueError(f"runs must be a list of one or two runs, got {type(runs).__name__}")
    if len(runs) == 2:
        laws = [run_settings(r).collapse_law for r in runs]
        if laws[0] == laws[1]:
            raise ValueError(f"the two runs must have different collapse laws, got {laws}")
        shas = [r.attrs.get("data_sha256") for r in runs]
        if shas[0] != shas[1]:
            raise ValueError(f"the two runs were fitted to different data: {shas}")
    return list(runs)


def unsupported(run, candidates) -> str | None:
    """Why the design cannot simulate and score ``candidates`` under ``run`` (None: it can).

    The design's tube (:mod:`evertcal.calib.design_core`) is the plain model: weightless,
    at exact conditions, without a discrepancy term, and a straight tube under the
    scaled wrinkling law. A run fitted with another option would have its candidates
    scored as if that option were off, so such runs are refused rather than answered
    wrongly.
    """
    s = run_settings(run)
    if s.self_weight != "off":
        return (
            f"self_weight={s.self_weight!r}: the design's tube is simulated and scored "
            "weightless (its deflection from the sagging tube and its root moment "
            "Q L + w L^2 / 2 are not in the design yet)"
        )
    if s.discrepancy != "none":
        return f"discrepancy={s.discrepancy!r}: the design's tube has no discrepancy term"
    accurate = [w for w in ("pressure", "radius") if getattr(s, f"{w}_accuracy") > 0]
    if "evertcal_data" in run.children and not accurate:  # or a data column gives one
        data = run["evertcal_data"]
        for w in ("pressure", "radius"):
            col = data.get(f"{w}_accuracy")
            if col is not None and bool((np.nan_to_num(col.values) > 0).any()):
                accurate.append(w)
    if accurate:
        return (
            f"errors in variables ({' and '.join(accurate)} accuracy > 0): the design's tube "
            "is scored at exact conditions"
        )
    straight = any(c.construction == "straight" for c in candidates)
    if straight and s.straight_near_hinge != "scaled":
        return (
            f"straight_near_hinge={s.straight_near_hinge!r}: the design's straight tubes "
            "follow the scaled wrinkling law (an everted candidate would be fine)"
        )
    return None


def _check_target(goal, target, runs, candidates) -> dict:
    target = dict(target or {})
    unknown = [k for k in target if k not in _TARGET_KEYS]
    if unknown:
        raise ValueError(f"target: unknown key {unknown[0]!r}; the keys are {list(_TARGET_KEYS)}")
    first = candidates[0]
    target.setdefault("material", first.material)
    target.setdefault("construction", first.construction)
    for run in runs:
        check_group(run, target["material"], target["construction"])
    if goal != "allowable":
        return target
    target.setdefault("solve_for", "load")
    if target["solve_for"] not in SOLVE_FOR:
        raise ValueError(
            f"target solve_for must be one of {SOLVE_FOR}, got {target['solve_for']!r}"
        )
    target.setdefault("alpha", 0.05)
    a = target["alpha"]
    if isinstance(a, bool) or not isinstance(a, int | float) or not 0 < a < 1:
        raise ValueError(f"target alpha must lie in (0, 1), got {a!r}")
    need = [k for k in (*SOLVE_FOR, "radius", "thickness") if k != target["solve_for"]]
    missing = [k for k in need if k not in target]
    if missing:
        raise ValueError(
            f"target: the allowable goal needs {need} (SI units) besides solve_for; "
            f"missing {missing}"
        )
    for k in need:
        v = target[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"target {k} must be a number > 0 (SI units), got {v!r}")
    return target


def _goal_values(goal, target, runs, inner) -> list:
    """Per run, the inner draws of the goal's quantity (None for discriminate)."""
    if goal == "discriminate":
        return [None] * len(runs)
    out = []
    for run, idx in zip(runs, inner, strict=True):
        p = group_draws(run, target["material"], target["construction"], idx)
        if goal == "modulus":
            out.append(np.log(p["modulus"]))
            continue
        if p["collapse_law"] == "none":
            raise ValueError("the run has no collapse observations: it gives no allowable")
        given = {
            k: np.atleast_1d(float(target[k]))
            for k in (*SOLVE_FOR, "radius", "thickness")
            if k in target and k != target["solve_for"]
        }
        given[target["solve_for"]] = None
        x = per_draw_allowable(p, target["solve_for"], float(ndtri(target["alpha"])), given)[:, 0]
        if not np.all(np.isfinite(x)):
            raise ValueError(
                f"the {target['solve_for']} allowable at the target is infinite for some draws "
                "(no finite value reaches alpha there); choose another target"
            )
        out.append(x)
    return out


def evaluate(
    runs,
    candidates,
    *,
    goal="discriminate",
    target=None,
    n_sim=None,
    max_draws=None,
    seed=None,
    probs=None,
) -> Design:
    """Simulate every candidate's outcomes under each run and score them at every run's draws.

    Parameters
    ----------
    runs : list of xarray.DataTree
        One run, or two with different collapse laws fitted to the same data.
    candidates : list of Candidate
        From :func:`evertcal.calib.design_candidates.load_candidates`.
    goal : {"discriminate", "allowable", "modulus"}
        ``discriminate`` needs two runs.
    target : dict, optional
        ``material`` and ``construction`` (default: the first candidate's group); for
        ``allowable`` also ``solve_for`` (default ``"load"``), ``alpha`` (0.05) and the
        other conditions in SI units (load, length, pressure, radius, thickness).
    n_sim, max_draws, seed : int, optional
        Outcomes per run and candidate, draws per run, seed (:data:`DEFAULTS`).
    probs : pair of float, optional
        Current probabilities of the two runs' laws (default 1/2 each).
    """
    runs = _check_runs(runs)
    if goal not in GOALS:
        raise ValueError(f"goal must be one of {GOALS}, got {goal!r}")
    if goal == "discriminate" and len(runs) != 2:
        raise ValueError(
            "goal 'discriminate' needs two runs (a load-law and a displacement-law run)"
        )
    if not candidates or not all(isinstance(c, Candidate) for c in candidates):
        raise ValueError("candidates must be a non-empty list of Candidate")
    for run in runs:
        reason = unsupported(run, candidates)
        if reason:
            raise ValueError(f"the design cannot use this run: {reason}")
    for c in candidates:
        for run in runs:
            check_group(run, c.material, c.construction)
            if "sigma" not in posterior(run):
                raise ValueError(
                    "the run has no tip-deflection noise 'sigma': no deflections to simulate"
                )
    n_sim = DEFAULTS["n_sim"] if n_sim is None else n_sim
    max_draws = DEFAULTS["max_draws"] if max_draws is None else max_draws
    seed = DEFAULTS["seed"] if seed is None else seed
    probs = (1.0,) if len(runs) == 1 else (0.5, 0.5) if probs is None else tuple(probs)
    if len(runs) == 2 and (len(probs) != 2 or min(probs) <= 0 or abs(sum(probs) - 1) > 1e-9):
        raise ValueError(f"probs must be two probabilities > 0 summing to 1, got {probs!r}")
    target = _check_target(goal, target, runs, candidates)
    splits = [split_draws(r, n_sim, max_draws, seed) for r in runs]
    inner = [s[1] for s in splits]
    rng = np.random.default_rng(seed)
    lls, collapse, outcomes = [], [], []
    cache: dict = {}

    def params(r, c, which):
        key = (r, c.material, c.construction, which)
        if key not in cache:
            cache[key] = group_draws(runs[r], c.material, c.construction, splits[r][which])
        return cache[key]

    for c in candidates:
        ll, coll, outs = {}, [], []
        mf = c.moment_fraction()
        swept = c.steps()[c.swept]
        for a in range(len(runs)):
            out = simulate(params(a, c, 0), c, rng)
            outs.append(out)
            k = np.minimum(out["k"], mf.size - 1)
            done = out["k"] < mf.size
            coll.append(
                {
                    "moment_fraction": np.where(done, mf[k], np.inf),
                    c.swept: np.where(done, swept[k], np.nan),
                }
            )
            for b in range(len(runs)):
                if goal != "discriminate" and a != b:
                    continue
                ll[(a, b)] = outcome_loglik(params(b, c, 1), c, out)
        lls.append(ll)
        collapse.append(coll)
        outcomes.append(outs)
    names = [run_settings(r).collapse_law for r in runs]
    values = _goal_values(goal, target, runs, inner)
    return Design(
        list(candidates), names, probs, lls, inner, values, goal, target, collapse, outcomes
    )


def utility(d: Design, chosen) -> dict:
    """The goal's utility of a batch of candidate indices, with its Monte Carlo error."""
    ll = d.total(list(chosen))
    if d.goal == "discriminate":
        return discrimination(ll, d.probs)
    parts, errs = [], []
    for a, x in enumerate(d.target_values):
        if d.goal == "modulus":
            r = information_gain(ll[(a, a)], x, d.psis(chosen, (a, a)))
            parts.append(r["utility"])
            errs.append(r["mc_error"])
            continue
        lw, _ = d.psis(chosen, (a, a))
        flat = np.full(x.size, -np.log(x.size))
        q0 = weighted_quantiles(x, flat)
        q1 = weighted_quantiles(x, lw)
        shrink = 1.0 - (q1[1] - q1[0]) / (q0[1] - q0[0])
        parts.append(float(shrink.mean()))
        errs.append(float(shrink.std(ddof=1) / np.sqrt(shrink.size)))
    p = np.asarray(d.probs)
    return {
        "utility": float(p @ np.asarray(parts)),
        "mc_error": float(np.sqrt(np.sum((p * np.asarray(errs)) ** 2))),
        "per_law": parts,
    }


def _collapse_summary(d: Design, i: int) -> dict:
    out = {}
    c = d.candidates[i]
    for name, coll in zip(d.names, d.collapse[i], strict=True):
        mf = coll["moment_fraction"]
        fin = np.isfinite(mf)
        q = np.quantile(mf[fin], [0.05, 0.5, 0.95]) if fin.any() else [np.inf] * 3
        v = coll[c.swept][fin]
        out[name] = {
            "moment_fraction": float(q[1]),
            "moment_fraction_q05": float(q[0]),
            "moment_fraction_q95": float(q[2]),
            c.swept: float(np.median(v)) if v.size else float("inf"),
            "no_collapse_share": float(np.mean(~fin)),
        }
    return out


def design(
    runs,
    candidates,
    *,
    goal="discriminate",
    target=None,
    tubes=1,
    n_sim=None,
    max_draws=None,
    seed=None,
    probs=None,
    refit=0,
    refit_candidates=REFIT_CANDIDATES,
    refit_sampler=None,
    progress=None,
) -> dict:
    """Rank candidates by the goal's expected utility; a greedy batch of ``tubes`` of them.

    ``refit`` (0: never): for each of the ``refit_candidates`` best-ranked candidates that
    is ``refit_advised``, refit at most ``refit`` of its flagged outcomes per run and take
    its utility from them (:func:`evertcal.calib.design_refit.refit_candidate`; sampler
    ``refit_sampler``, default :data:`REFIT_SAMPLER`), then rank again. The greedy batch
    still uses the reweighting. ``progress`` is called with a line before each refit.

    Returns
    -------
    dict
        ``candidates``: one row per candidate, best first, with its conditions in SI
        units, ``utility`` and ``mc_error`` (and ``p_decisive`` with its error for
        ``discriminate``), ``pareto_k_max`` and ``flagged_share`` (the share of its
        simulated outcomes whose update has Pareto k above ArviZ's threshold),
        ``refit_advised`` (that share above :data:`~evertcal.calib.design_core.FLAG_SHARE`)
        and ``collapse``: per law, the simulated collapse (median and 5-95 % moment
        fraction Q L / (pi p R^3), the swept value's median). ``batch``: the greedy
        batch, each pick with the batch's utility so far. Plus ``goal``, ``target``,
        ``laws``, ``probs``, ``n_sim``, ``draws`` and ``units``.
    """
    if isinstance(tubes, bool) or not isinstance(tubes, int) or tubes < 1:
        raise ValueError(f"tubes must be an integer >= 1, got {tubes!r}")
    if tubes > len(candidates):
        raise ValueError(f"tubes ({tubes}) exceeds the number of candidates ({len(candidates)})")
    d = evaluate(
        runs,
        candidates,
        goal=goal,
        target=target,
        n_sim=n_sim,
        max_draws=max_draws,
        seed=seed,
        probs=probs,
    )
    rows, utility_of = [], {}
    for i, c in enumerate(candidates):
        u = utility_of[i] = utility(d, [i])
        kmax, share = d.khat([i])
        row = {**c.conditions(), "utility": u["utility"], "mc_error": u["mc_error"]}
        if goal == "discriminate":
            row["p_decisive"] = u["p_decisive"]
            row["p_decisive_error"] = u["p_decisive_error"]
        row.update(
            {
                "pareto_k_max": kmax,
                "flagged_share": share,
                "refit_advised": bool(share > FLAG_SHARE),
                "collapse": _collapse_summary(d, i),
                "index": i,
            }
        )
        rows.append(row)
    order = sorted(range(len(rows)), key=lambda i: -rows[i]["utility"])
    if refit:
        from .design_refit import refit_candidate

        if isinstance(refit, bool) or not isinstance(refit, int) or refit < 2:
            raise ValueError(
                f"refit must be 0 or an integer >= 2 (outcomes per run), got {refit!r}"
            )
        sampler = dict(REFIT_SAMPLER if refit_sampler is None else refit_sampler)
        for i in order[:refit_candidates]:
            if not rows[i]["refit_advised"]:
                continue
            r = refit_candidate(
                d, runs, i, refit, fit_kwargs=sampler, seed=d_seed(seed), progress=progress
            )
            rows[i]["reweighted"] = {k: rows[i][k] for k in ("utility", "mc_error")}
            rows[i].update({k: v for k, v in r.items() if k != "refit"})
            rows[i]["refit"] = r["refit"]
        order = sorted(range(len(rows)), key=lambda i: -rows[i]["utility"])
    batch, chosen = [], []
    for _ in range(tubes):
        left = [i for i in range(len(candidates)) if i not in chosen]
        scores = {i: utility(d, [*chosen, i]) if chosen else utility_of[i] for i in left}
        best = max(left, key=lambda i: scores[i]["utility"])
        chosen.append(best)
        batch.append(
            {
                "index": best,
                "utility": scores[best]["utility"],
                "mc_error": scores[best]["mc_error"],
            }
        )
    n_inner = [int(x.size) for x in d.inner]
    return {
        "goal": goal,
        "target": d.target,
        "laws": d.names,
        "probs": list(d.probs),
        "n_sim": int(d.ll[0][(0, 0)].shape[0]),
        "draws": n_inner,
        "good_k": [good_k(n) for n in n_inner],
        "candidates": [rows[i] for i in order],
        "batch": batch,
        "units": {
            "load": "N",
            "length": "m",
            "pressure": "Pa",
            "radius": "m",
            "thickness": "m",
            "utility": _UNITS[goal],
        },
    }


_UNITS = {
    "discriminate": "nats (expected log Bayes factor for the true law)",
    "allowable": "1 (expected relative shrinkage of the 90 % band)",
    "modulus": "nats (expected information gain on log modulus)",
}
