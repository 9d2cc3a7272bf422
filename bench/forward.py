"""Forward-model benchmark: error against run time of every solver, and the stability checks.

Measured in one run, so every speed target is a ratio against a baseline timed
in the same process (machine drift cancels):

* ``fast`` against ``ode`` (the seed's ode45 route) per evaluation;
* ``fast`` over 1e6 wrinkled configurations against ``np.exp`` over 1e6 values;
* ``load_from_tip_deflection`` against ``tip_deflection`` over 1e6 configurations;
* ``tip_deflection`` with self-weight (``weight_per_length > 0``) against the
  w = 0 fast path over 1e6 wrinkled configurations (issue 11: at most 5x);
* the large-rotation solver (``elastica_tip``, a compiled Newton solve of its length equation)
  against the small-rotation fast path over the same wrinkled configurations,
  per evaluation, with the solver's own residual and iteration count;
* the elastica with self-weight (``elastica_tip(..., weight_per_length=w)``, collocation
  and false position on the root moment) against the weightless elastica over
  configurations with the same root moments.

Errors are relative to a 60-digit mpmath reference at a fixed sample of xi_L
(``bench/data/forward_reference.json``, made by ``tools/make_reference.py``).
"""

from __future__ import annotations

import json
import math
import os
import time
from importlib import resources

import numpy as np

from .. import forward
from ..forward import solvers, universal
from ..reports.seed_maxima import seed_conditions, seed_maxima

__all__ = [
    "SEED",
    "TARGETS",
    "elastica_ratios",
    "elastica_weight_ratios",
    "run",
    "stability_checks",
    "weight_ratios",
]

# The seed's conditions, from evertcal.datasets (the seed table), in SI units.
SEED = seed_conditions()

TARGETS = {
    "fast_vs_ode_speedup_min": 1e4,
    "fast_vs_exp_ratio_max": 20.0,
    "inverse_vs_forward_ratio_max": 10.0,
    "weighted_vs_weightless_ratio_max": 5.0,
}


def _reference():
    text = resources.files("evertcal.bench").joinpath("data/forward_reference.json").read_text()
    rows = json.loads(text)["rows"]
    xi = np.array([r["xi"] for r in rows])
    ref = {
        (law, q): np.array([float(r[f"{q}:{law}"]) for r in rows])
        for law in forward.universal.LAWS
        for q in ("h", "g")
    }
    return xi, ref


def _best_time(fn, repeat: int = 5, number: int = 1) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def _wrinkled_configs(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    R = np.full(n, SEED["radius"])
    t = np.full(n, SEED["thickness"])
    E = rng.uniform(50e6, 300e6, n)
    p = rng.uniform(5e3, 28e3, n)
    L = rng.uniform(0.2, 0.5, n)
    Q = forward.collapse_load(L, p, R) * rng.uniform(0.5 + 1e-3, 1 - 1e-6, n)
    return Q, L, p, R, t, E


def accuracy_rows(quick: bool = False) -> list[dict]:
    """Error against the reference and time per evaluation, per method and law."""
    xi, ref = _reference()
    rows = []
    n_fast = 10**5 if quick else 10**6
    Q, L, p, R, t, E = _wrinkled_configs(n_fast)
    for law in forward.universal.LAWS:
        for method in ("fast", "quad", "ode", "poly5"):
            errs, failed = [], 0
            for q in ("h", "g"):
                if method == "fast":
                    f = (universal.deflection_factor if q == "h" else universal.slope_factor)(
                        xi, law
                    )
                else:
                    sub = xi[::3] if quick else xi
                    f = np.full(xi.shape, np.nan)
                    for i, x in enumerate(xi):
                        if x not in sub:
                            continue
                        try:
                            f[i] = solvers.universal(x, law=law, method=method, quantity=q)
                        except RuntimeError:
                            failed += 1
                ok = np.isfinite(f)
                errs.append(np.abs(f[ok] / ref[law, q][ok] - 1.0))
            err = np.concatenate(errs)
            if method == "fast":
                seconds = _best_time(
                    lambda law=law: forward.tip_deflection(Q, L, p, R, t, E, law=law), repeat=5
                ) / len(Q)
            else:
                pts = [1.7, 2.4, 3.0] if quick else [1.7, 2.1, 2.6, 3.0, 3.1]
                seconds = _best_time(
                    lambda law=law, m=method, pts=pts: solvers.universal(
                        np.array(pts), law=law, method=m
                    ),
                    repeat=2,
                ) / len(pts)
            rows.append(
                {
                    "method": method,
                    "law": law,
                    "max_rel_error": float(err.max()),
                    "median_rel_error": float(np.median(err)),
                    "seconds_per_eval": float(seconds),
                    "points": int(err.size),
                    "failures": int(failed),
                }
            )
    return rows


def error_curve() -> dict:
    """Relative error of ``fast`` against the reference across xi_L, with the conditioning bound."""
    xi, ref = _reference()
    out = {"xi": xi.tolist(), "condition_bound": (xi / (2 * (np.pi - xi)) * 2**-52).tolist()}
    for law in forward.universal.LAWS:
        h = universal.deflection_factor(xi, law)
        out[law] = np.abs(h / ref[law, "h"] - 1.0).tolist()
    return out


def ratios(quick: bool = False) -> dict:
    """The three speed ratios of the forward issue, measured in this run."""
    n = 10**5 if quick else 10**6
    Q, L, p, R, t, E = _wrinkled_configs(n, seed=1)
    forward.tip_deflection(Q[:10], L[:10], p[:10], R[:10], t[:10], E[:10])  # compile, if any
    y = forward.tip_deflection(Q, L, p, R, t, E)
    forward.load_from_tip_deflection(y[:10], L[:10], p[:10], R[:10], t[:10], E[:10])
    t_exp = _best_time(lambda: np.exp(L), repeat=7)
    t_fast = _best_time(lambda: forward.tip_deflection(Q, L, p, R, t, E), repeat=7)
    t_inv = _best_time(lambda: forward.load_from_tip_deflection(y, L, p, R, t, E), repeat=7)
    pts = np.array([1.7, 2.4, 3.0])
    t_ode = _best_time(lambda: solvers.universal(pts, method="ode"), repeat=1) / len(pts)
    roundtrip = forward.load_from_tip_deflection(y, L, p, R, t, E)
    return {
        "n": n,
        "exp_seconds": t_exp,
        "fast_seconds": t_fast,
        "inverse_seconds": t_inv,
        "ode_seconds_per_eval": t_ode,
        "fast_vs_exp_ratio": t_fast / t_exp,
        "inverse_vs_forward_ratio": t_inv / t_fast,
        "fast_vs_ode_speedup": t_ode / (t_fast / n),
        "inverse_max_rel_roundtrip": float(np.max(np.abs(roundtrip / Q - 1.0))),
        "numba": universal._numba is not None,
    }


def _weight_configs(n: int, seed: int = 11):
    """Wrinkled configurations: root moment 0.5-0.999 of pi p R^3, weight's share 0-60 %.

    Returns (Q without weight, Q with weight, w, L, p, R, t, E): the weightless and the
    weighted cases have the same root moments, so both are wrinkled alike.
    """
    rng = np.random.default_rng(seed)
    L = rng.uniform(0.1, 0.6, n)
    p = rng.uniform(5e3, 3e4, n)
    R = rng.uniform(0.005, 0.02, n)
    t = rng.uniform(2e-5, 1e-4, n)
    E = rng.uniform(1e8, 1e9, n)
    moment = np.pi * p * R**3 * rng.uniform(0.5, 0.999, n)
    share = rng.uniform(0.0, 0.6, n)
    w = 2.0 * share * moment / L**2
    return moment / L, (1.0 - share) * moment / L, w, L, p, R, t, E


def weight_ratios(quick: bool = False, repeat: int = 7, n: int | None = None) -> dict:
    """Self-weight against the w = 0 fast path, over the same wrinkled configurations.

    Each call is timed best of ``repeat``, the calls interleaved so that a load spike
    hits them alike; the 1-minute load average before and after is recorded with them.
    ``n`` configurations (default 10^6, or 10^5 with ``quick``).
    """
    n = n or (10**5 if quick else 10**6)
    Q0, Q, w, L, p, R, t, E = _weight_configs(n)
    s = slice(10)
    forward.tip_deflection(Q0[s], L[s], p[s], R[s], t[s], E[s])  # compile, if any
    forward.tip_deflection(Q[s], L[s], p[s], R[s], t[s], E[s], weight_per_length=w[s])
    forward.tip_slope(Q[s], L[s], p[s], R[s], t[s], E[s], weight_per_length=w[s])
    calls = {
        "weightless": lambda: forward.tip_deflection(Q0, L, p, R, t, E),
        "weighted": lambda: forward.tip_deflection(Q, L, p, R, t, E, weight_per_length=w),
        "weighted_total": lambda: forward.tip_deflection(
            Q, L, p, R, t, E, weight_per_length=w, relative_to_unloaded=False
        ),
        "weighted_slope": lambda: forward.tip_slope(Q, L, p, R, t, E, weight_per_length=w),
    }
    load_start = os.getloadavg()
    best = dict.fromkeys(calls, math.inf)
    for _ in range(repeat):
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - t0)
    return {
        "n": n,
        "repeat": repeat,
        "numba": universal._numba is not None,
        **{f"{k}_seconds": v for k, v in best.items()},
        "weighted_vs_weightless_ratio": best["weighted"] / best["weightless"],
        "weighted_total_vs_weightless_ratio": best["weighted_total"] / best["weightless"],
        "weighted_slope_vs_weightless_ratio": best["weighted_slope"] / best["weightless"],
        "cpus": os.cpu_count(),
        "loadavg_start": round(load_start[0], 2),
        "loadavg_end": round(os.getloadavg()[0], 2),
    }


def elastica_ratios(quick: bool = False, repeat: int = 5, n: int | None = None) -> dict:
    """The elastica against the small-rotation fast path, per evaluation, in one run.

    ``n`` wrinkled configurations below Q_max (default 10^5, or 10^4 with ``quick``:
    the solver costs microseconds per element). Both calls are timed best of
    ``repeat``, interleaved. The accuracy columns are the solver's own: the relative
    residual of the length equation A = m_L + integral (sec theta - 1) dm at the
    returned root, and the Newton-bisection iterations it took; its agreement with an
    independent ODE solution and the closed-form Euler elastica is in the tests.
    """
    from ..forward import elastica as el

    n = n or (10**4 if quick else 10**5)
    Q, L, p, R, t, E = _wrinkled_configs(n, seed=5)
    s = slice(10)
    forward.elastica_tip(Q[s], L[s], p[s], R[s], t[s], E[s])  # compile, if any
    forward.tip_deflection(Q[s], L[s], p[s], R[s], t[s], E[s])
    calls = {
        "small": lambda: forward.tip_deflection(Q, L, p, R, t, E),
        "elastica": lambda: forward.elastica_tip(Q, L, p, R, t, E),
    }
    best = dict.fromkeys(calls, math.inf)
    load_start = os.getloadavg()
    for _ in range(repeat):
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - t0)
    A = Q * L / (p * R**3)
    beta = p * L / (E * t)
    d = el.elastica_dimensionless(A, beta)
    residual = np.abs(d["root_moment"] / A + d["shortening"] - 1.0)
    small = forward.tip_deflection(Q, L, p, R, t, E)
    ratio = forward.elastica_tip(Q, L, p, R, t, E).tip_deflection / small
    return {
        "n": n,
        "repeat": repeat,
        "numba": universal._numba is not None,
        "small_seconds": best["small"],
        "elastica_seconds": best["elastica"],
        "elastica_seconds_per_eval": best["elastica"] / n,
        "elastica_vs_small_ratio": best["elastica"] / best["small"],
        "max_rel_residual": float(residual.max()),
        "mean_iterations": float(d["iterations"].mean()),
        "max_iterations": int(d["iterations"].max()),
        "deflection_ratio_min": float(ratio.min()),
        "deflection_ratio_max": float(ratio.max()),
        "cpus": os.cpu_count(),
        "loadavg_start": round(load_start[0], 2),
        "loadavg_end": round(os.getloadavg()[0], 2),
    }


def elastica_weight_ratios(quick: bool = False, repeat: int = 5, n: int | None = None) -> dict:
    """The elastica with self-weight against the weightless elastica, in one run.

    ``n`` wrinkled configurations (default 2 10^4, or 2 10^3 with ``quick``) from
    :func:`_weight_configs`: the weightless case carries the whole root moment on its tip
    load, the weighted one shares it with the weight (0-60 %), so both are wrinkled alike.
    Timed best of ``repeat``, interleaved: the weighted call as measured data use it
    (``relative_to_unloaded``, two solves: loaded and unloaded) and the total (one solve).
    ``mean_evaluations`` counts the integrations of the false-position solve per element.
    """
    from ..forward import elastica as el
    from ..forward import elastica_weight as ew

    n = n or (2000 if quick else 20000)
    Q0, Q, w, L, p, R, t, E = _weight_configs(n, seed=13)
    s = slice(10)
    forward.elastica_tip(Q0[s], L[s], p[s], R[s], t[s], E[s])  # compile, if any
    forward.elastica_tip(Q[s], L[s], p[s], R[s], t[s], E[s], weight_per_length=w[s])
    calls = {
        "weightless": lambda: forward.elastica_tip(Q0, L, p, R, t, E),
        "weighted": lambda: forward.elastica_tip(Q, L, p, R, t, E, weight_per_length=w),
        "weighted_total": lambda: forward.elastica_tip(
            Q, L, p, R, t, E, weight_per_length=w, relative_to_unloaded=False
        ),
    }
    best = dict.fromkeys(calls, math.inf)
    load_start = os.getloadavg()
    for _ in range(repeat):
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - t0)
    _, cp, gmode, pmode = el._coefs("comer")
    A, B = Q * L / (p * R**3), 0.5 * w * L**2 / (p * R**3)
    rows = ew.solve_weighted(A, B, p * L / (E * t), cp, pmode, gmode)
    return {
        "n": n,
        "repeat": repeat,
        "numba": universal._numba is not None,
        **{f"{k}_seconds": v for k, v in best.items()},
        "weighted_seconds_per_eval": best["weighted_total"] / n,
        "weighted_vs_weightless_ratio": best["weighted"] / best["weightless"],
        "weighted_total_vs_weightless_ratio": best["weighted_total"] / best["weightless"],
        "mean_evaluations": float(rows[:, 4].mean()),
        "max_evaluations": int(rows[:, 4].max()),
        "cpus": os.cpu_count(),
        "loadavg_start": round(load_start[0], 2),
        "loadavg_end": round(os.getloadavg()[0], 2),
    }


def stability_checks() -> list[dict]:
    """Stiff and extreme cases; each row says what was checked and whether it held."""
    s = SEED
    base = (s["load"], s["length"], s["pressure"], s["radius"], s["thickness"], s["modulus"])
    names = ("load", "length", "pressure", "radius", "thickness", "modulus")
    rows = []

    def add(name, values, ok):
        v = np.asarray(values, dtype=float)
        rows.append({"check": name, "passed": bool(ok), "n": int(v.size)})

    decades = np.logspace(-8, 8, 161)
    for i, nm in enumerate(names):
        args = list(base)
        args[i] = base[i] * decades
        y = forward.tip_deflection(*args)
        below = forward.collapse_margin(args[0], args[1], args[2], args[3]) > 0
        add(
            f"{nm} over 16 decades: no NaN, finite below collapse",
            y,
            not np.isnan(y).any() and np.isfinite(y[below]).all(),
        )
    q = np.array([0.0, 5e-324, 1e-300, 1e-200, 1e-30])
    y = forward.tip_deflection(q, *base[1:])
    classical = q * base[1] ** 3 / (3 * np.pi * base[5] * base[4] * base[3] ** 3)
    add("Q -> 0: equals the classical beam, 0 at Q = 0", y, np.allclose(y, classical, rtol=1e-13))
    qmax = forward.collapse_load(base[1], base[2], base[3])
    frac = 1 - np.logspace(-1, -13, 300)
    y = forward.tip_deflection(qmax * frac, *base[1:])
    add(
        "Q/Q_max -> 1 - 1e-13: finite and strictly increasing",
        y,
        np.isfinite(y).all() and (np.diff(y) > 0).all(),
    )
    y = forward.tip_deflection(qmax * np.array([1.0, 1.0 + 1e-12, 2.0, 1e9]), *base[1:])
    add("at and beyond collapse: +inf, never NaN", y, np.all(y == np.inf))
    y32 = forward.tip_deflection(*(np.float32(b) for b in base))
    add("float32 inputs: float64 output, no NaN", y32, y32.dtype == np.float64 and np.isfinite(y32))
    for law in forward.universal.LAWS:
        load = qmax * np.linspace(0, 1 - 1e-9, 2001)
        y = forward.tip_deflection(load, *base[1:], law=law)
        back = forward.load_from_tip_deflection(y, *base[1:], law=law)
        err = np.abs(back[1:] / load[1:] - 1)
        add(f"inverse round trip to 1e-10 ({law})", err, err.max() <= 1e-10)
    return rows


def run(quick: bool = False, progress=print) -> dict:
    """Run every part of the forward benchmark and return a JSON-ready dict."""
    progress("forward benchmark: accuracy and time per solver ...")
    acc = accuracy_rows(quick)
    progress("forward benchmark: speed ratios ...")
    rat = ratios(quick)
    progress("forward benchmark: self-weight against the weightless path ...")
    weight = weight_ratios(quick)
    progress("forward benchmark: the elastica against the small-rotation path ...")
    large = elastica_ratios(quick)
    progress("forward benchmark: the elastica with self-weight against the weightless one ...")
    large_weight = elastica_weight_ratios(quick)
    progress("forward benchmark: seed maxima and stability checks ...")
    return {
        "accuracy": acc,
        "ratios": rat,
        "weight": weight,
        "elastica": large,
        "elastica_weight": large_weight,
        "targets": TARGETS,
        "error_curve": error_curve(),
        "seed_maxima": seed_maxima(),
        "stability": stability_checks(),
        "quick": quick,
    }
