"""Design allowables: the load, length or pressure at which P(collapse) = alpha.

Per posterior draw the solution is closed form (load law) or a bisection in
xi_L (displacement law; for a run fitted with self-weight, a bisection in the
unknown itself, the deflection measured from the sagging tube); the posterior
predictive allowable, where the draw-averaged collapse probability equals alpha,
is found by a vectorised bisection in log x between the smallest and the largest
per-draw solution.

Numpy only; never imports PyMC.
"""

from __future__ import annotations

import numpy as np
import xarray as xr
from scipy.special import ndtri

from ..forward import deflection_factor, load_from_tip_deflection, tip_deflection
from .draws import STATS, posterior_parameters, quantiles
from .prediction import evaluate
from .ranges import CONDITIONS, UNITS, check_pairs, condition_arrays, extrapolation

__all__ = ["SOLVE_FOR", "allowable", "per_draw_allowable"]

SOLVE_FOR = ("load", "length", "pressure")
_BISECT_RTOL = 4e-16  # bisection in log x stops when hi / lo - 1 is below this
_BISECT_MAX = 200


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


def _weighted_threshold(solve_for, ystar, Q, L, ps, R, t, E, w, law, s):
    """Each draw's solution of y(Q, w) - y(0, w) = y* at pressure p s, with self-weight w.

    The deflection measured from the sagging tube (:func:`evertcal.forward.tip_deflection`)
    rises with Q and with L and falls with p, and is +inf where the root moment
    Q L + w L^2 / 2 reaches pi p s R^3 (the hinge), so a geometric bisection between
    0 and that end finds the one root. The pressure is bracketed above by twice the
    hinge pressure, where the root moment is pi p s R^3 / 2 and neither state wrinkles:
    there the deflection is the classical Q L^3 / (3 pi E t R^3), independent of p, so a
    threshold at or below it is reached at any pressure (+inf). A tube that its weight
    alone brings to the hinge has allowable load 0.
    """
    parts = {"Q": Q, "L": L, "ps": ps, "R": R, "t": t, "E": E, "ystar": ystar}
    shape = np.broadcast_shapes(*(v.shape for v in parts.values() if v is not None))
    flat = {k: None if v is None else np.broadcast_to(v, shape).ravel() for k, v in parts.items()}
    g = {k: v for k, v in flat.items() if k not in ("Q", "L", "ps")}

    def ratio(q, length, pressure, live):  # y(Q, w) - y(0, w) over y*, at the live rows
        y = tip_deflection(
            q, length, pressure, g["R"][live], g["t"][live], g["E"][live],
            law=law, weight_per_length=w,
        )  # fmt: skip
        return y / g["ystar"][live]

    every = np.ones(int(np.prod(shape)), dtype=bool)
    if solve_for == "load":
        L, ps = flat["L"], flat["ps"]
        hi = (np.pi * ps * g["R"] ** 3 - 0.5 * w * L * L) / L  # the hinge's load
        out = np.zeros_like(hi)
        ok = hi > 0.0
        out[ok] = _bisect(
            lambda q, live: ratio(q, L[ok][live], ps[ok][live], np.flatnonzero(ok)[live]),
            hi[ok] * 1e-12, hi[ok], increasing=True, target=1.0,
        )  # fmt: skip
        return out.reshape(shape)
    if solve_for == "length":
        Q, ps = flat["Q"], flat["ps"]
        c = np.pi * ps * g["R"] ** 3
        hi = 2.0 * c / (Q + np.sqrt(Q * Q + 2.0 * w * c))  # root of w L^2 / 2 + Q L = c
        out = _bisect(
            lambda x, live: ratio(Q[live], x, ps[live], live),
            hi * 1e-9, hi, increasing=True, target=1.0,
        )  # fmt: skip
        return out.reshape(shape)
    Q, L = flat["Q"], flat["L"]
    s_flat = np.broadcast_to(s, shape).ravel()
    root = Q * L + 0.5 * w * L * L
    lo = root / (np.pi * g["R"] ** 3)  # the hinge's p s
    classical = Q * L**3 / (3.0 * np.pi * g["E"] * g["t"] * g["R"] ** 3)
    out = np.full(every.size, np.inf)
    ok = classical < g["ystar"]
    idx = np.flatnonzero(ok)
    ps = _bisect(
        lambda x, live: ratio(Q[idx][live], L[idx][live], x, idx[live]),
        lo[ok], 2.0 * lo[ok], increasing=False, target=1.0,
    )  # fmt: skip
    out[ok] = ps / s_flat[ok]  # the gauge pressure: the tube sees p s
    return out.reshape(shape)


def per_draw_allowable(params, solve_for, z, given):
    """Each draw's solution of P_draw = alpha, shape (n, c); +inf where none exists."""
    Q, L, p, R, t = (None if given[k] is None else given[k][None, :] for k in CONDITIONS)
    law = params["law"]
    s = params["wrinkle_scale"][:, None]
    if params["collapse_law"] == "load":
        # P = Phi((log(Q L / (pi p R^3)) - log f) / c) = alpha at the moment fraction
        # m* = f exp(c z), z = Phi^-1(alpha): closed form in each variable
        m = (params["collapse_factor"] * np.exp(params["collapse_scatter"] * z))[:, None]
        w = float(params.get("weight_per_length", 0.0))
        if w > 0.0:  # self-weight: the root moment Q L + w L^2 / 2 reaches m pi p R^3
            if solve_for == "load":  # 0 where the weight alone reaches it
                return np.maximum(np.pi * p * R**3 * m - 0.5 * w * L * L, 0.0) / L
            if solve_for == "length":  # the positive root of w L^2 / 2 + Q L - m pi p R^3
                c = np.pi * p * R**3 * m
                return 2.0 * c / (Q + np.sqrt(Q * Q + 2.0 * w * c))
            return (Q * L + 0.5 * w * L * L) / (np.pi * R**3 * m)
        if solve_for == "load":
            return np.pi * p * R**3 * m / L
        if solve_for == "length":
            return np.pi * p * R**3 * m / Q
        return Q * L / (np.pi * R**3 * m)
    # displacement law: the typical deflection reaches y* = d exp(collapse_spread z), where a
    # new tube (its own threshold and modulus) collapses with probability alpha
    ystar = (params["displacement_threshold"] * np.exp(params["collapse_spread"] * z))[:, None]
    E = params["modulus"][:, None]
    w = float(params.get("weight_per_length", 0.0))
    if w > 0.0:
        ps = None if p is None else p * s
        return _weighted_threshold(solve_for, ystar, Q, L, ps, R, t, E, w, law, s)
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
    ranges = check_pairs(run, [(str(material), str(construction))])
    placeholder = {k: (1.0 if v is None else v) for k, v in given.items()}
    (Q, L, p, R, t), _ = condition_arrays(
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
    if params["collapse_law"] == "displacement" and params.get("discrepancy") is not None:
        # the per-draw inversions below solve the law's own deflection for the threshold
        raise ValueError(
            "allowables under the displacement law are not available for a run with a "
            "discrepancy term (discrepancy='hsgp'): its deflection is not the law's alone"
        )
    z = float(ndtri(a))
    per = per_draw_allowable(params, solve_for, z, cond)  # (n, c)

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
    band = quantiles(per, axis=0)
    data = np.stack([value, band[0], band[1]], axis=-1)
    values = {k: v for k, v in cond.items() if v is not None}
    values[solve_for] = value
    flags, reasons = extrapolation(ranges, str(material), str(construction), values)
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
