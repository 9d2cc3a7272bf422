"""The environment-interaction inverse: the force on an obstacle and the tube's shape, with bands.

A tube of known length L and pressure p is pushed sideways at its tip by an
obstacle to a measured tip displacement d (the seed, "Estimating Curvature from
Environmental Interaction" and "Pose Estimation from Environment"). The tip
load Q that the obstacle carries, the deflection profile y(x), the tip slope
and the tip pose follow from the calibrated model, one posterior draw at a time:

1. The tube. ``specimen="new"`` (default): a new tube of the group, drawn from
   the run's population laws: log E ~ Normal(log modulus[m],
   specimen_modulus_scatter), log f ~ Normal(log collapse_factor[m, c],
   collapse_scatter) and, under the displacement collapse law, log d_c ~
   Normal(log displacement_threshold[m, c], spread). ``specimen="typical"``: the
   group's median tube, E = modulus[m], f = collapse_factor[m, c],
   d_c = displacement_threshold[m, c]. A specimen's name: that calibrated tube's
   own posterior E and f. Its wrinkle scale is
   s = smoothmax(1, f) = 1 + 0.005 softplus((f - 1) / 0.005), and it deflects as
   eq. 1 of the seed at the pressure p s, as in the model.
2. The true displacement: the measured one plus Normal(0, sigma_d) noise,
   truncated to (0, L) (the obstacle pushes; the tip cannot move sideways by more
   than the tube is long). sigma_d is the run's marker noise ``sigma_marker``
   (the model ties an imposed tip displacement to the deflection law with it),
   else the tip noise ``sigma[material]``, or the caller's ``noise``.
3. Held or buckled. The tube buckles when the displacement reaches its collapse
   condition under the run's collapse law: the load law when the load it would
   need, Q(d) = ``forward.load_from_tip_deflection(d, L, p s, R, t, E)``, reaches
   f pi p R^3 / L; the displacement law when d >= d_c. A displacement at or beyond
   the hinge of the deflection law, ``forward.max_tip_deflection(L, p s, t, E)``
   (finite only under the seed's printed eqs. 8-9, the seed's "theoretical
   maximum"), always buckles it. Under eq. 1 that hinge lies at infinity, so it
   is the collapse law, as calibrated, that says where a tube buckles.

   * Held: Q = Q(d); y(x), the tip slope and the tip pose are those of the
     deflection law at that load.
   * Buckled: the seed's straight line from the root to the propped tip,
     y(x) = d (1 - x / L), tip slope d / L. A buckled tube carries no more than
     the moment at which it collapsed, so the force on the obstacle is the load
     at its collapse condition: f pi p R^3 / L (load law) or Q(min(d_c, d_max))
     (displacement law). At the hinge that is ``forward.collapse_load(L, p s, R)``.

Self-weight. A run fitted with it (``Settings.self_weight = "data"``) gives the
tube its group's weight w (:func:`evertcal.calib.draws.group_weight`). The
obstacle then displaces the tip in the direction of gravity, and d is measured
from the tube's unloaded, sagging state, as the data are: Q(d) solves
y(Q, w) - y(0, w) = d (``forward.load_from_tip_deflection(..., weight_per_length=w)``),
the profile, slope and pose are the forward model's from that state, the load law
buckles the tube when the root moment Q L + w L^2 / 2 reaches f pi p R^3 (so it
carries (f pi p R^3 - w L^2 / 2) / L), and the hinge is at Q L + w L^2 / 2 =
pi p s R^3. A buckled tube's displacement from its sagging state is the seed's
straight line d (1 - x / L): a rigid rotation about the root hinge.

The draws of one call share the tube (step 1) across all displacements, so a
vector of displacements reads as one tube pushed to several displacements; the
noise of step 2 is independent per displacement.

Depends on :mod:`evertcal.forward` and :mod:`evertcal.calib.predict`; never
imports PyMC.
"""

from __future__ import annotations

import json

import numpy as np
import xarray as xr
from scipy.special import betaincinv, ndtr, ndtri

from ..forward import (
    deflection_profile,
    load_from_tip_deflection,
    max_tip_deflection,
    tip_deflection,
    tip_pose,
    tip_slope,
)
from ..forward._validate import as_float, positive
from .draws import STATS, new_tube, posterior_parameters, smoothmax1, specimen_factor
from .draws import draw_index as _draw_index
from .draws import flatten as _flat
from .draws import posterior as _posterior
from .kernels import summarise as _summarise
from .ranges import RANGE_MARGIN, check_pairs
from .ranges import extrapolation as _range_flags

__all__ = ["MARKER_SPACING", "SPECIMENS", "STATS", "contact", "default_positions"]

MARKER_SPACING = 0.0254  # m; the seed's markers, every 2.54 cm from the tip
SPECIMENS = ("new", "typical")


def default_positions(length: float) -> np.ndarray:
    """Marker positions x (m from the tip): the tip and every 2.54 cm up to the root.

    Examples
    --------
    >>> default_positions(0.1).tolist()
    [0.0, 0.0254, 0.0508, 0.0762]
    """
    L = float(positive("length", length, "m"))
    k = np.arange(int(np.floor(L / MARKER_SPACING + 1e-9)) + 1)
    return np.round(k * MARKER_SPACING, 12)  # 3 x 2.54 cm is 0.0762 m, not 0.07619999...


def _scalar(name: str, value, unit: str) -> float:
    arr = positive(name, value, unit)
    if arr.ndim:
        raise ValueError(
            f"{name} must be a single value in {unit}, got an array of shape {arr.shape}"
        )
    return float(arr)


def _displacements(value, length: float) -> np.ndarray:
    d = as_float("displacement", value)
    if d.ndim > 1:
        raise ValueError(
            f"displacement must be a number or a 1-D array (m), got an array of shape {d.shape}"
        )
    bad = ~(np.isfinite(d) & (d > 0) & (d < length))
    if bad.any():
        got = float(np.atleast_1d(d)[np.atleast_1d(bad)][0])
        raise ValueError(
            f"displacement must be finite and in (0, length) = (0, {length!r}) m, got {got!r}"
            + (" (did you pass mm?)" if got >= length and np.isfinite(got) else "")
        )
    return d


def _positions(value, length: float) -> np.ndarray:
    if value is None:
        return default_positions(length)
    x = as_float("positions", value)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"positions must be a non-empty 1-D array (m), got shape {x.shape}")
    bad = ~(np.isfinite(x) & (x >= 0) & (x <= length))
    if bad.any():
        raise ValueError(
            f"positions must lie in [0, length] = [0, {length!r}] m, got {float(x[bad][0])!r}"
        )
    return x


def _noise(value) -> float | None:
    if value is None:
        return None
    arr = as_float("noise", value)
    if arr.ndim or not (np.isfinite(arr) and arr >= 0):
        raise ValueError(f"noise must be a single finite value >= 0 m, got {value!r}")
    return float(arr)


def _tube(params: dict, post: xr.Dataset, index, specimen: str, rng) -> dict:
    """Per-draw modulus, collapse factor, wrinkle scale and collapse threshold of the tube."""
    n = params["modulus"].size
    z = rng.standard_normal((3, n))  # drawn in every mode, so the noise stream is the same
    if specimen == "new":  # every per-tube variation of the run (evertcal.calib.draws)
        return new_tube(params, z)
    E, f = params["modulus"], params.get("collapse_factor")
    thr = params.get("displacement_threshold")
    if specimen != "typical":  # a calibrated specimen: its own posterior
        if "specimen_log_modulus" in post:
            E = np.exp(_flat(post["specimen_log_modulus"].sel(specimen=specimen), index))
        own = specimen_factor(post, specimen, index)
        f = own if own is not None and f is not None else f
        if thr is not None:  # no specimen has its own threshold in the model
            thr = thr * np.exp(params["threshold_spread"] * z[2])
    scale = np.ones(n) if f is None else smoothmax1(f)
    return {"modulus": E, "collapse_factor": f, "wrinkle_scale": scale, "threshold": thr}


def _check_specimen(run, post: xr.Dataset, specimen, material, construction) -> str:
    if not isinstance(specimen, str):
        raise TypeError(f"specimen must be a string, got {specimen!r}")
    if specimen in SPECIMENS:
        return specimen
    names = [str(v) for v in post["specimen"].values] if "specimen" in post.coords else []
    if specimen not in names:
        shown = names[:6] + (["..."] if len(names) > 6 else [])
        raise ValueError(
            f"specimen must be one of {SPECIMENS} or a specimen of the run, got {specimen!r}; "
            f"the run's specimens are {shown}"
        )
    if "evertcal_data" in run.children:
        data = run["evertcal_data"].to_dataset()
        rows = np.flatnonzero(data["specimen"].values.astype(str) == specimen)
        group = (
            (str(data["material"].values[rows[0]]), str(data["construction"].values[rows[0]]))
            if rows.size
            else (str(material), str(construction))
        )
        if group != (str(material), str(construction)):
            raise ValueError(
                f"specimen {specimen!r} is a {group[0]}/{group[1]} tube, "
                f"not {material}/{construction}"
            )
    return specimen


def _noise_draws(post, index, material, construction, noise, n) -> tuple[np.ndarray, str]:
    if noise is not None:
        return np.full(n, noise), "the caller's noise"
    if "sigma_marker" in post:
        return _flat(post["sigma_marker"], index), "posterior sigma_marker"
    sigma = post["sigma"].sel(material=str(material))
    if "construction" in sigma.dims:  # tip noise per material x construction
        return _flat(sigma.sel(construction=str(construction)), index), "posterior sigma[group]"
    return _flat(sigma, index), "posterior sigma[material]"


def _true_displacement(d: np.ndarray, sigma: np.ndarray, length: float, rng) -> np.ndarray:
    """(k, n) draws of the true displacement: Normal(d, sigma) truncated to (0, L).

    By inversion: u uniform between the normal CDF at the two ends, x = Phi^-1(u), taken
    on the side of the median where the CDF keeps its digits (the upper tail through
    Phi(-z)). A fraction of a millisecond for 1000 draws, against about one for scipy's
    ``truncnorm.rvs``.
    """
    d = d[:, None]
    if not np.any(sigma > 0):
        return np.broadcast_to(d, (d.shape[0], sigma.size)).copy()
    scale = np.where(sigma > 0, sigma, 1.0)[None, :]
    a, b = (0.0 - d) / scale, (length - d) / scale
    u = rng.random((d.shape[0], sigma.size))
    upper = a > 0  # the whole interval above the median: invert the upper tail
    lo = np.where(upper, ndtr(-b), ndtr(a))
    hi = np.where(upper, ndtr(-a), ndtr(b))
    z = ndtri(lo + (hi - lo) * u)
    z = np.clip(np.where(upper, -z, z), a, b)
    return np.where(sigma[None, :] > 0, d + scale * z, d)


def _summary(a: np.ndarray, axis: int) -> np.ndarray:
    """Mean, 5 % and 95 % quantiles over ``axis`` (the draws), as a new last axis.

    Numpy's linear quantiles, through the compiled selection kernel of
    :mod:`evertcal.calib.predict` (a few times faster than ``np.quantile``'s partition).
    """
    moved = np.moveaxis(np.asarray(a, dtype=np.float64), axis, 0)
    rest = moved.shape[1:]
    mean, quant = _summarise(np.ascontiguousarray(moved.reshape(moved.shape[0], -1)))
    out = np.stack([mean, quant[0], quant[1]], axis=-1)
    return out.reshape((*rest, 3))


def _fraction(flags: np.ndarray) -> np.ndarray:
    """Fraction of True over the last axis, with the Jeffreys 90 % interval of that estimate."""
    n = flags.shape[-1]
    k = flags.sum(axis=-1)
    lo = np.where(k > 0, betaincinv(k + 0.5, n - k + 0.5, 0.05), 0.0)
    hi = np.where(k < n, betaincinv(k + 0.5, n - k + 0.5, 0.95), 1.0)
    return np.stack([k / n, lo, hi], axis=-1)


def _setup(run, post, material, construction, specimen, max_draws, seed, sigma_user) -> dict:
    """Everything of a contact query that depends on the group and specimen only.

    The tube's per-draw properties and the displacement noise, and a factory of the
    random generator in the state it has after the tube was drawn, so that every query
    from the same setup draws the same noise as :func:`contact` with that seed.
    """
    params = posterior_parameters(run, material, construction, max_draws=max_draws, seed=seed)
    index = _draw_index(post.sizes["chain"] * post.sizes["draw"], max_draws, seed)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    tube = _tube(params, post, index, specimen, rng)
    n = tube["modulus"].size
    sigma, noise_source = _noise_draws(post, index, material, construction, sigma_user, n)
    after = rng.bit_generator.state

    def fresh():
        g = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        g.bit_generator.state = after
        return g

    return {
        "law": params["law"],
        "weight": float(params["weight_per_length"]),
        "collapse_law": params["collapse_law"],
        "tube": tube,
        "n": n,
        "sigma": sigma,
        "noise_source": noise_source,
        "rng": fresh,
    }


def _max_deflection(L, ps, R, t, E, law, w, q_hinge):
    """The deflection at the hinge: ``forward.max_tip_deflection``, or with weight its limit.

    With self-weight, y(Q, w) - y(0, w) as the load approaches the hinge's q_hinge; it is
    +inf under eq. 1 either way, finite under the printed eqs. 8-9.
    """
    if w == 0.0:
        return max_tip_deflection(L, ps, t, E, law=law)
    if law == "comer":
        return np.full(np.broadcast(ps, E).shape, np.inf)
    near = q_hinge * (1.0 - 1e-12)
    return tip_deflection(near, L, ps, R, t, E, law=law, weight_per_length=w)


def _compute(state, rng, d, x, L, p, R, t, shape=True) -> dict:
    """Per displacement (k of them): the summaries over the draws, as plain arrays.

    ``shape=False`` leaves out the profile, the tip slope and the pose (a controller
    that asks for the force and the buckling only); the load and the buckling are the
    same either way.
    """
    law, collapse_law, tube, sigma = (
        state["law"],
        state["collapse_law"],
        state["tube"],
        state["sigma"],
    )
    d_true = _true_displacement(d, sigma, L, rng)  # (k, n)
    E, s = tube["modulus"], tube["wrinkle_scale"]
    ps = p * s  # the deflection law's pressure, per draw
    beam = (L, ps, R, t, E)
    w = state["weight"]
    wkw = {"law": law, "weight_per_length": w}  # with w > 0: from the unloaded, sagging tube
    sag = 0.5 * w * L * L  # the weight's root moment
    q_free = load_from_tip_deflection(d_true, *beam, **wkw)  # (k, n)
    q_hinge = np.maximum((np.pi * ps * R**3 - sag) / L, 0.0)  # root moment at pi p s R^3
    d_max = _max_deflection(L, ps, R, t, E, law, w, q_hinge)  # the hinge; inf under eq. 1
    # at the hinge (or where the inverse saturates at its load, under eqs. 8-9)
    hinge = (d_true >= d_max) | (q_free >= q_hinge)
    if collapse_law == "load":  # the root moment Q L + w L^2 / 2 reaches f pi p R^3
        q_collapse = np.maximum(tube["collapse_factor"] * (np.pi * p * R**3) - sag, 0.0) / L
        buckled = hinge | (q_free >= q_collapse)
    elif collapse_law == "displacement":
        d_c = np.minimum(tube["threshold"], d_max)
        q_collapse = load_from_tip_deflection(d_c, *beam, **wkw)
        buckled = hinge | (d_true >= d_c)
    else:  # a run without collapse observations: only the deflection law's own hinge
        q_collapse = q_hinge
        buckled = hinge
    q_collapse = np.broadcast_to(q_collapse, q_free.shape)
    load = np.where(buckled, q_collapse, q_free)
    if not shape:
        return {"load": _summary(load, 1), "buckled_probability": _fraction(buckled)}

    # buckled: the straight line from the root to the propped tip
    profile = d_true[..., None] * (1.0 - x / L)  # (k, n, P)
    slope = d_true / L
    theta = np.arctan(slope)
    tip_y = d_true.copy()
    held = ~buckled
    if held.any():
        n_i = np.nonzero(held)[1]
        hb = (L, ps[n_i], R, t, E[n_i])
        qh = q_free[held]
        profile[held] = deflection_profile(
            x, qh[:, None], L, hb[1][:, None], R, t, hb[4][:, None], **wkw
        )
        slope[held] = tip_slope(qh, *hb, **wkw)
        pose = tip_pose(qh, *hb, **wkw)
        tip_y[held] = pose[:, 1, 2]
        theta[held] = np.arctan2(pose[:, 1, 0], pose[:, 0, 0])
    return {
        "load": _summary(load, 1),
        "buckled_probability": _fraction(buckled),
        "profile": _summary(profile, 1),
        "tip_slope": _summary(slope, 1),
        "tip_x": np.full((d.size, 3), L),
        "tip_y": _summary(tip_y, 1),
        "tip_theta": _summary(theta, 1),
    }


def contact(
    run,
    displacement,
    length,
    pressure,
    *,
    material,
    construction,
    radius,
    thickness,
    positions=None,
    max_draws=None,
    seed=0,
    noise=None,
    specimen="new",
) -> xr.Dataset:
    """Force on an obstacle, deflection profile, tip slope and pose from a tip displacement.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run (:func:`evertcal.calib.fit.calibrate` or ``load_run``).
    displacement : float or 1-D array_like of float
        Measured tip displacement d imposed by the obstacle, in m, 0 < d < length. An
        array gives the results a leading ``displacement`` dimension.
    length, pressure : float
        Tube length L in m and gauge pressure p in Pa, both > 0.
    material, construction : str
        The group of the run the tube belongs to.
    radius, thickness : float
        Tube radius R and wall thickness t in m, both > 0.
    positions : 1-D array_like of float, optional
        Distances x from the tip (m, 0 <= x <= L) at which the profile is given;
        default: the tip and every 2.54 cm towards the root, as the seed's markers.
    max_draws : int, optional
        Use at most this many posterior draws (a seeded subset, in sampling order,
        as in :func:`evertcal.calib.predict.posterior_parameters`); default all.
    seed : int
        Seed of that subset and of the tube and noise draws; the same seed gives
        the same result.
    noise : float, optional
        Standard deviation of the displacement measurement in m (>= 0; 0 takes the
        measurement as exact). Default: the run's ``sigma_marker`` per draw, or
        ``sigma[material]`` if the run has no marker term.
    specimen : str
        ``"new"`` (default): a new tube of the group, its modulus and collapse
        condition drawn from the run's population laws (what the bands of a tube
        the run has not seen need). ``"typical"``: the group's median tube (the
        population modulus and collapse factor; narrower bands, which leave out
        the tube-to-tube scatter). Or the name of a specimen of the run: its own
        posterior modulus and collapse factor (under the displacement law its
        threshold is drawn from the population, as the model has no per-tube one).

    Returns
    -------
    xarray.Dataset
        Dimension ``stat`` = ("mean", "q05", "q95") over the posterior draws, a
        leading ``displacement`` dimension for an array input, and ``position``:

        ``load`` (N)
            Tip load, i.e. the force on the obstacle.
        ``buckled_probability``
            Fraction of draws in which the tube has buckled; its ``q05`` and ``q95``
            are the Jeffreys 90 % interval of that Monte Carlo fraction (how well the
            number of draws pins it down), not a posterior band.
        ``profile`` (m, over ``position``)
            Deflection y(x), positive in the direction of the push.
        ``tip_slope`` (1)
            -dy/dx at the tip, positive when the tip turns with the push.
        ``tip_x``, ``tip_y`` (m), ``tip_theta`` (rad)
            The tip pose in the root frame (:func:`evertcal.forward.tip_pose`): the
            translation (L, y_tip) and the rotation angle arctan(tip slope).
        ``extrapolation`` (bool)
            Whether a condition lies outside the range of the group's calibration
            data (its rows' lengths, pressures, radii, thicknesses, and tip
            deflections or imposed displacements); the reasons are in
            ``attrs["warnings"]``.

        ``attrs`` hold the conditions (SI), the group, the laws, the specimen mode,
        the number of draws, the noise source, the units and the warnings.

    Raises
    ------
    ValueError
        For a displacement that is not finite or not in (0, L), a length,
        pressure, radius or thickness that is not finite and > 0, positions
        outside [0, L], a negative noise, an unknown specimen mode, or a
        material or construction not in the run (the message lists the run's).
    TypeError
        If ``run`` is not an xarray.DataTree, or ``specimen`` not a string.

    Notes
    -----
    Held: 3 pi E t d / (p s L^2) = xi h(xi) is solved for xi = Q L / (p s R^3)
    (seed eq. 1 integrated twice; :func:`evertcal.forward.load_from_tip_deflection`).
    Buckled: y(x) = d (1 - x / L), the seed's straight-line model.
    """
    post = _posterior(run)
    ranges = check_pairs(run, [(str(material), str(construction))])
    specimen = _check_specimen(run, post, specimen, material, construction)
    L = _scalar("length", length, "m")
    p = _scalar("pressure", pressure, "Pa")
    R = _scalar("radius", radius, "m")
    t = _scalar("thickness", thickness, "m")
    d = _displacements(displacement, L)
    scalar = d.ndim == 0
    d = np.atleast_1d(d)
    x = _positions(positions, L)
    state = _setup(run, post, material, construction, specimen, max_draws, seed, _noise(noise))
    law, collapse_law = state["law"], state["collapse_law"]
    n, sigma, noise_source = state["n"], state["sigma"], state["noise_source"]
    out = _compute(state, state["rng"](), d, x, L, p, R, t)
    lead = () if scalar else ("displacement",)
    pick = (lambda a: a[0]) if scalar else (lambda a: a)
    ds = xr.Dataset(
        {
            "load": ((*lead, "stat"), pick(out["load"])),
            "buckled_probability": ((*lead, "stat"), pick(out["buckled_probability"])),
            "profile": ((*lead, "position", "stat"), pick(out["profile"])),
            "tip_slope": ((*lead, "stat"), pick(out["tip_slope"])),
            "tip_x": ((*lead, "stat"), pick(out["tip_x"])),
            "tip_y": ((*lead, "stat"), pick(out["tip_y"])),
            "tip_theta": ((*lead, "stat"), pick(out["tip_theta"])),
        },
        coords={"stat": list(STATS), "position": x, **({} if scalar else {"displacement": d})},
    )
    units = {
        "load": "N",
        "buckled_probability": "1",
        "profile": "m",
        "position": "m",
        "displacement": "m",
        "tip_slope": "1",
        "tip_x": "m",
        "tip_y": "m",
        "tip_theta": "rad",
    }
    for name, unit in units.items():
        if name in ds.variables:
            ds[name].attrs["units"] = unit

    warnings_, flags = _extrapolation(run, ranges, material, construction, d, L, p, R, t)
    ds["extrapolation"] = (lead, pick(flags))
    ds.attrs.update(
        {
            "material": str(material),
            "construction": str(construction),
            **({"displacement": float(d[0])} if scalar else {}),
            "length": L,
            "pressure": p,
            "radius": R,
            "thickness": t,
            "specimen": specimen,
            "collapse_law": collapse_law,
            "law": law,
            "draws": int(n),
            "noise_source": noise_source,
            "noise_median": float(np.median(sigma)),
            "units": json.dumps({**units, "length": "m", "pressure": "Pa"}),
            "warnings": warnings_,
        }
    )
    return ds


def _displacement_range(run, material, construction) -> tuple[float, float] | None:
    """(min, max) of the group's tip deflections and imposed displacements, collapsed included."""
    data = run["evertcal_data"].to_dataset()
    rows = (data["material"].values.astype(str) == str(material)) & (
        data["construction"].values.astype(str) == str(construction)
    )
    v = data["tip_deflection"].values[rows].astype(float) if "tip_deflection" in data else []
    v = np.asarray(v)[np.isfinite(v)]
    return (float(v.min()), float(v.max())) if v.size else None


def _extrapolation(run, ranges, material, construction, d, L, p, R, t, span=False):
    """Per-displacement flags and the warnings, as :func:`evertcal.calib.predict.predict` flags.

    A condition more than ``RANGE_MARGIN`` outside the range of the group's calibration rows
    is flagged. A displacement below the range is not: towards d = 0 the model tends to the
    classical beam, which the smallest calibrated deflections already pin.
    """
    values = {"length": L, "pressure": p, "radius": R, "thickness": t}
    flags, reasons = _range_flags(ranges, str(material), str(construction), values)
    shared = [r for r in reasons[:1] if r]
    out = np.full(d.size, bool(flags[0]))
    if ranges:
        if span is False:  # not given by the caller (a Predictor caches it)
            span = _displacement_range(run, material, construction)
        if span is not None:
            lo, hi = span
            for i in np.flatnonzero(d > hi * (1.0 + RANGE_MARGIN)):
                shared.append(
                    f"displacement {d[i]:.4g} m is above the calibrated {lo:.4g} m to {hi:.4g} m "
                    f"of {material}/{construction} (margin {RANGE_MARGIN:.0%})"
                )
                out[i] = True
    return shared, out
