"""The physics options of the calibration model, and the record of which were on.

Self-weight (``Settings.self_weight``)
--------------------------------------
``"off"`` (the default) is the seed's weightless tube: the model is exactly the
one without this option, whatever the data say. ``"data"`` uses each row's
``weight_per_length`` w (N/m) from the dataset (given per row, or from the
material's areal density and the construction's layers: see
:mod:`evertcal.datasets.schema`, "Self-weight"). The choice is a switch, not a
number, because w is a property of each tube that the data table records; a
single option value would be wrong for a table of two materials.

With self-weight on (M(x) = Q x + w x^2 / 2, :mod:`evertcal.forward.weight`):

- a tip deflection is read from the unloaded, already sagging tube, the
  forward model's default: y(Q, w) - y(0, w) = s p L^2 / (E t) F(A / s, B / s)
  with A = Q L / (p R^3), B = w L^2 / (2 p R^3), F of
  :mod:`evertcal.calib.weight_ops`, and s the specimen's wrinkle scale
  smoothmax(1, f_s) (it enters as the pressure p s, as in the weightless model,
  where h(xi / s) is the deflection at pressure p s);
- the collapse bracket of a sweep is in the root moment Q L + w L^2 / 2 as a
  fraction of pi p R^3 (collapse when it reaches the collapse moment f pi p R^3);
- the displacement law's threshold ends are the weighted deflections.

Errors in variables (``Settings.pressure_accuracy``, ``Settings.radius_accuracy``)
--------------------------------------------------------------------------------
The recorded pressure and radius are not the true ones. With an accuracy a_p > 0
(Pa; the seed's transducers read within 0.345 kPa) every sweep has its own gauge
offset, and with a_R > 0 (m) every specimen its own radius error:

    p_true = p_recorded + a_p z_sweep,    R_true = R_recorded + a_R z_specimen,
    z ~ Normal(0, 1)  (non-centred: the latents are the standard normals
    ``pressure_error_z[sweep]`` and ``radius_error_z[specimen]``).

Per sweep, not per step: an accuracy band of a pressure transducer is mostly a zero
and span offset, which persists over the minutes of one sweep (the gauge is read
again, and re-zeroed, between sweeps); the step-to-step reading noise is far
smaller and is part of the tip noise. A latent per step would add one parameter
per deflection, which the single deflection of that step cannot separate from the
tip noise; a latent per sweep is informed by all of that sweep's steps and by its
collapse bracket. Per specimen for the radius: a tube keeps its radius. The error
is additive, in the units of the stated accuracy, and Normal with that accuracy as
its standard deviation (a stated "within +-a" read as one standard deviation: the
conservative reading of a datasheet, which rarely says how many). Every term that
uses p or R (tip, slope, markers, obstacle, and the collapse brackets, whose
moment fractions Q L / (pi p R^3) move with them) uses the latent true values.
With both accuracies 0 (the default) no latent is created and the model is exactly
the one without this option. A data column ``pressure_accuracy_<unit>`` or
``radius_accuracy_<unit>`` (:mod:`evertcal.datasets.schema`) gives the accuracy of
its sweeps or specimens (the largest of their rows' values) and the Settings value
is the accuracy of the rest (:func:`accuracies`).

The physics record
------------------
:func:`record` states, in words, which physics a run was fitted with: loads (the
tip load; self-weight on with its range of w, or neglected), geometry (small
rotation unless a geometry option says otherwise), error models (the iid noise
groups; the errors-in-variables of pressure and radius) and discrepancy (none
unless a discrepancy option says otherwise). :func:`evertcal.calib.fit.calibrate`
saves it with the run (``attrs["physics"]``); :func:`run_record` reads it, or
rebuilds it from the saved settings and data of a run written before it existed.
The geometry entry reads ``Settings.straight_near_hinge``; the discrepancy entry
reads ``Settings.discrepancy`` when that option exists.

The tip-slope term takes the weight as the tip deflection does: slope(Q, w) -
slope(0, w) = p s L / (E t) G(A / s, B / s), the slope integral of the same Op
(:func:`weighted_slope_mean`). So does the profile-marker term (the profile
scene's load is known): a marker at x0 from the tip is read from the unloaded,
already sagging tube, as the tip deflection is,
y(x0; Q, w) - y(x0; 0, w) = s p L^2 / (E t) P(A / s, B / s, x0 / L), with P the
integral_r0^1 (r - r0) kappa dr of the same Op (:func:`weighted_profile_mean`).

So does the obstacle term, whose load is latent: its markers and its imposed tip
displacement are read from the sagging tube too (:func:`weighted_obstacle_means`).
Its latent is the load's scaled root moment A / s = (pi - B / s) sigmoid(u), the load's
share of what the sag leaves before collapse, rather than pi sigmoid(u) as without
weight: every u is then a standing tube with Q >= 0 (a cap, as the tip's, would leave
u a flat direction beyond it, which no data inform), and at w = 0 it is today's latent
exactly. The load Q = (A / s) s p R^3 / L (``obstacle_load``) is unchanged in form.

Beyond the hinge the deflection is capped as the weightless model's is: where the
root moment reaches XI_CAP pi p R^3 / pi (of the scaled law) it is evaluated at the
pressure that brings the root back to the cap, y = s p L^2 / (E t k) F(k A / s, k B / s)
with k = XI_CAP / ((A + B) / s); at w = 0 this is today's pref h(XI_CAP) exactly.
The slope and the markers are capped the same way (at the same k for every marker of
a step), so that at w = 0 a marker is today's pref times the profile shape at XI_CAP.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = [
    "accuracies",
    "describe",
    "latent_conditions",
    "member_brackets",
    "obstacle_sag",
    "record",
    "run_record",
    "weighted_data",
    "weighted_obstacle_means",
    "weighted_profile_mean",
    "weighted_slope_mean",
    "weighted_tip_mean",
]

PHYSICS_COLUMNS = ("loads", "geometry", "error_models", "discrepancy")
"""The physics record's entries: one column each of the report's physics table."""


def weighted_data(data, settings):
    """``data`` with the collapse brackets of ``settings.self_weight``.

    Under ``"off"`` the data are returned unchanged. Under ``"data"`` the collapse
    term's bracket ends ``lo``, ``hi`` become the weighted root-moment fractions
    (Q L + w L^2 / 2) / (pi p R^3) recorded by :func:`evertcal.calib.model.prepare`.
    """
    if settings.self_weight == "off":
        return data
    if not data.collapse:
        return data
    c = dict(data.collapse)
    c["lo"], c["hi"] = c["lo_weighted"], c["hi_weighted"]
    return dataclasses.replace(data, collapse=c)


def weighted_tip_mean(q, length, p, r, t, w, e, scale, law):
    """(y(Q, w) - y(0, w), capped scaled root moment) as PyTensor tensors (module docstring)."""
    import pytensor.tensor as pt

    from .model import XI_CAP
    from .weight_ops import weighted_deflection

    pr3 = p * r**3
    a = q * length / pr3 / scale
    b = w * length**2 / (2.0 * pr3) / scale
    tot = a + b
    k = pt.switch(tot > XI_CAP, XI_CAP / tot, 1.0)
    f = weighted_deflection(a * k, b * k, law)
    return scale * p * length**2 / (e * t * k) * f, tot * k


def weighted_profile_mean(x, q, length, p, r, t, w, e, scale, law):
    """y(x; Q, w) - y(x; 0, w) at pressure p s of markers at x from the tip, capped as the tip's.

    y = s p L^2 / (E t k) P(k A / s, k B / s, x / L)
    (:func:`evertcal.calib.weight_ops.weighted_profile`), k = 1 below the cap and
    XI_CAP / ((A + B) / s) beyond it, as :func:`weighted_tip_mean`: at w = 0 this is the
    weightless model's Q L^3 / (3 pi E t R^3) (h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x)) at
    xi_L = min(A / s, XI_CAP), r = x / L.
    """
    import pytensor.tensor as pt

    from .model import XI_CAP
    from .weight_ops import weighted_profile

    pr3 = p * r**3
    a = q * length / pr3 / scale
    b = w * length**2 / (2.0 * pr3) / scale
    tot = a + b
    k = pt.switch(tot > XI_CAP, XI_CAP / tot, 1.0)
    f = weighted_profile(a * k, b * k, x / length, law)
    return scale * p * length**2 / (e * t * k) * f


def obstacle_sag(d, scale):
    """B / s = w L^2 / (2 p R^3) / s of the obstacle steps: the sag's share of the root moment."""
    return d["weight"] * d["length"] ** 2 / (2.0 * d["pressure"] * d["radius"] ** 3) / scale


def weighted_obstacle_means(d, zeta, e, scale, law):
    """(markers, tips) of the obstacle steps from the sagging tube, at the load moments ``zeta``.

    ``zeta`` = A / s per step (the model's ``obstacle_xi``, below pi - B / s); markers
    s p L^2 / (E t) P(A / s, B / s, x / L) and tips s p L^2 / (E t) F(A / s, B / s)
    (module docstring), with E, s per step.
    """
    from .weight_ops import weighted_deflection, weighted_profile

    b = obstacle_sag(d, scale)
    st = d["step"]
    pre = scale * d["pressure"] * d["length"] ** 2 / (e * d["thickness"])
    markers = pre[st] * weighted_profile(zeta[st], b[st], d["x"] / d["length"][st], law)
    return markers, pre * weighted_deflection(zeta, b, law)


def weighted_slope_mean(q, length, p, r, t, w, e, scale, law):
    """slope(Q, w) - slope(0, w) at pressure p s, as a PyTensor tensor, capped as the tip's.

    slope = p s L / (E t) G(A / s, B / s) (:func:`evertcal.calib.weight_ops.weighted_slope`);
    beyond the cap it is evaluated at the pressure that brings the root back to XI_CAP.
    """
    import pytensor.tensor as pt

    from .model import XI_CAP
    from .weight_ops import weighted_slope

    pr3 = p * r**3
    a = q * length / pr3 / scale
    b = w * length**2 / (2.0 * pr3) / scale
    tot = a + b
    k = pt.switch(tot > XI_CAP, XI_CAP / tot, 1.0)
    return scale * p * length / (e * t * k) * weighted_slope(a * k, b * k, law)


def _weight_range(ds) -> tuple[float, float]:
    if ds is None or "weight_per_length" not in ds:
        return 0.0, 0.0
    w = np.nan_to_num(np.asarray(ds["weight_per_length"].values, dtype=float), nan=0.0)
    return (float(w.min()), float(w.max())) if w.size else (0.0, 0.0)


def _loads(settings, ds) -> str:
    lo, hi = _weight_range(ds)
    source = "" if ds is None else str(ds.attrs.get("self_weight", ""))
    if settings.self_weight == "data" and hi > 0:
        span = f"{hi:.4g} N/m" if lo == hi else f"{lo:.4g} to {hi:.4g} N/m"
        how = f", {source}" if source else ""
        return f"tip load; self-weight on (w = {span}{how}), deflections from the sagging state"
    if hi > 0:
        return (
            f"tip load; self-weight neglected (w = 0 in the model, though the data give "
            f"up to {hi:.4g} N/m)"
        )
    return "tip load; self-weight neglected (w = 0: the data give no weight per length)"


def _geometry(settings) -> str:
    near = getattr(settings, "straight_near_hinge", "scaled")
    if near == "elastica":
        return (
            "large rotation (the elastica) for sweep tip deflections; small rotation "
            "(eq. 1 of the seed) for slopes, profiles and obstacles"
        )
    if near == "hinge":
        return "small rotation (eq. 1 of the seed), plain hinge at Q_max"
    return "small rotation (eq. 1 of the seed); beyond Q_max xi_L / f scaled (f > 1)"


def _span(settings, ds, which: str, scale: float, unit: str) -> str | None:
    """The accuracies in use, in words (None when all are 0): Settings' or the data's."""
    default = float(getattr(settings, f"{which}_accuracy"))
    col = f"{which}_accuracy"
    vals = np.array([default])
    if ds is not None and col in ds:
        given = np.asarray(ds[col].values, dtype=float)
        vals = np.where(np.isfinite(given), given, default)
    if not np.any(vals > 0):
        return None
    lo, hi = float(vals.min()) * scale, float(vals.max()) * scale
    return f"accuracy {hi:.4g} {unit}" if lo == hi else f"accuracy {lo:.4g} to {hi:.4g} {unit}"


def _error_models(settings, ds=None) -> str:
    noise = (
        "iid Normal noise per material x construction"
        if settings.noise_groups == "group"
        else "iid Normal noise per material"
    )
    eiv = []
    p = _span(settings, ds, "pressure", 1e-3, "kPa")
    if p:
        eiv.append(f"pressure per sweep, {p}")
    r = _span(settings, ds, "radius", 1e3, "mm")
    if r:
        eiv.append(f"radius per specimen, {r}")
    if not eiv:
        return f"{noise}; pressure and radius exact"
    return f"{noise}; errors in variables: " + ", ".join(eiv)


def _discrepancy(settings) -> str:
    d = getattr(settings, "discrepancy", None)
    return "none" if d in (None, "", "none", "off", False) else str(d)


def record(settings, ds=None) -> dict:
    """The physics a model was fitted with, in words, one entry per :data:`PHYSICS_COLUMNS`.

    Also ``self_weight`` ("on" or "neglected") and the range of w in N/m, so that a
    reader need not parse the words.
    """
    lo, hi = _weight_range(ds)
    on = settings.self_weight == "data" and hi > 0
    return {
        "loads": _loads(settings, ds),
        "geometry": _geometry(settings),
        "error_models": _error_models(settings, ds),
        "discrepancy": _discrepancy(settings),
        "self_weight": "on" if on else "neglected",
        "weight_per_length_min_N_m": lo if on else 0.0,
        "weight_per_length_max_N_m": hi if on else 0.0,
    }


def describe(settings, ds=None) -> str:
    """One line of the physics record, for the command line."""
    r = record(settings, ds)
    return "; ".join(r[k] for k in PHYSICS_COLUMNS[:3]) + f"; discrepancy: {r['discrepancy']}"


def run_record(tree) -> dict:
    """The physics record of a saved run (rebuilt for a run saved before it existed)."""
    import json

    if "physics" in tree.attrs:
        return json.loads(tree.attrs["physics"])
    from .fit import run_settings

    ds = tree["evertcal_data"].to_dataset() if "evertcal_data" in tree.children else None
    return record(run_settings(tree), ds)


EIV_TERMS = ("tip", "slope", "profile", "obstacle")


def latent_conditions(data, settings, model):
    """``data`` with latent true pressures and radii (module docstring); unchanged at 0.

    Called inside the model's context. Creates ``pressure_error_z`` (dims ``sweep``) and
    ``radius_error_z`` (dims ``specimen``) when their accuracies are > 0, and replaces the
    terms' ``pressure`` and ``radius`` arrays by tensors; the collapse term's bracket ends
    ``lo`` and ``hi`` become tensors of the latent conditions.
    """
    a_p = accuracies(data, settings, "pressure")
    a_r = accuracies(data, settings, "radius")
    if not (a_p.any() or a_r.any()):
        return data
    import pymc as pm
    import pytensor.tensor as pt

    terms = [t for t in (getattr(data, k) for k in EIV_TERMS) if t]
    p_min = min((float(np.min(t["pressure"])) for t in terms), default=np.inf)
    if a_p.any() and not a_p.max() < 0.2 * p_min:
        raise ValueError(
            f"pressure_accuracy must be < 0.2 x the lowest recorded pressure "
            f"({0.2 * p_min!r} Pa), got {float(a_p.max())!r} Pa: an additive Normal gauge error "
            "would reach negative pressures (did you pass kPa as Pa?)"
        )
    r_min = min((float(np.min(t["radius"])) for t in terms), default=np.inf)
    if a_r.any() and not a_r.max() < 0.2 * r_min:
        raise ValueError(
            f"radius_accuracy must be < 0.2 x the smallest recorded radius "
            f"({0.2 * r_min!r} m), got {float(a_r.max())!r} m (did you pass mm as m?)"
        )
    dp = dr = None
    if a_p.any():
        model.add_coord("sweep", data.sweeps)
        dp = a_p * pm.Normal("pressure_error_z", 0.0, 1.0, dims="sweep")
    if a_r.any():
        dr = a_r * pm.Normal("radius_error_z", 0.0, 1.0, dims="specimen")

    def shift(values, sweep, spec):
        p = values["pressure"] if dp is None else values["pressure"] + dp[sweep]
        r = values["radius"] if dr is None else values["radius"] + dr[spec]
        return p, r

    changes = {}
    for name in EIV_TERMS:
        term = getattr(data, name)
        if not term:
            continue
        spec = term["step_spec"] if name == "obstacle" else term["spec"]
        p, r = shift(term, term["sweep"], spec)
        changes[name] = {**term, "pressure": p, "radius": r}
    if data.collapse:
        c = dict(data.collapse)
        weighted = settings.self_weight == "data"
        for end, key, present, absent in (
            ("held", "lo", c["has_lo"], 0.0),
            ("collapsed", "hi", c["has_hi"], np.inf),
        ):
            vals = {"pressure": c[f"pressure_{end}"], "radius": c[f"radius_{end}"]}
            p, r = shift(vals, c["sweep"], c["spec"])
            c[f"pressure_{end}"], c[f"radius_{end}"] = p, r
            moment = c[f"load_{end}"] * c[f"length_{end}"]
            if weighted:
                moment = moment + c[f"weight_{end}"] * c[f"length_{end}"] ** 2 / 2.0
            frac = moment / (np.pi * p * r**3)
            c[key] = pt.switch(present, frac, absent)
        changes["collapse"] = c
    return dataclasses.replace(data, **changes)


def accuracies(data, settings, which: str) -> np.ndarray:
    """The accuracy of each sweep's pressure (``which="pressure"``, Pa) or specimen's radius (m).

    A data column (``pressure_accuracy_<unit>``, ``radius_accuracy_<unit>``) gives it where
    its rows have a value (the largest over the sweep's or specimen's rows); elsewhere
    ``Settings.pressure_accuracy`` / ``radius_accuracy`` (default 0: exact).
    """
    default = float(getattr(settings, f"{which}_accuracy"))
    n = len(data.sweeps) if which == "pressure" else len(data.specimens)
    given = np.asarray(getattr(data, "accuracy", {}).get(which, np.full(n, np.nan)), dtype=float)
    return np.where(np.isfinite(given), given, default)


def member_brackets(c: dict, n_all: int, members: np.ndarray):
    """(lo, hi, bounded) of the load-law specimens when the bracket ends are tensors."""
    import pytensor.tensor as pt

    lo = pt.set_subtensor(pt.zeros(n_all)[c["spec"]], c["lo"])
    hi = pt.set_subtensor(pt.full((n_all,), np.inf)[c["spec"]], c["hi"])
    bounded = np.zeros(n_all, dtype=bool)
    bounded[c["spec"]] = c["has_hi"]
    return lo[members], hi[members], bounded[members]
