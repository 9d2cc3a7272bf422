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

The physics record
------------------
:func:`record` states, in words, which physics a run was fitted with: loads (the
tip load; self-weight on with its range of w, or neglected), geometry (small
rotation unless a geometry option says otherwise), error models (the iid noise
groups; the errors-in-variables of pressure and radius) and discrepancy (none
unless a discrepancy option says otherwise). :func:`evertcal.calib.fit.calibrate`
saves it with the run (``attrs["physics"]``); :func:`run_record` reads it, or
rebuilds it from the saved settings and data of a run written before it existed.
The geometry and discrepancy entries read ``Settings.geometry`` and
``Settings.discrepancy`` when those options exist.

The slope, profile-marker and obstacle terms are weightless only: a dataset
with w > 0 on their rows raises ``ValueError`` under ``"data"`` rather than
fitting them with the wrong physics.

Beyond the hinge the deflection is capped as the weightless model's is: where the
root moment reaches XI_CAP pi p R^3 / pi (of the scaled law) it is evaluated at the
pressure that brings the root back to the cap, y = s p L^2 / (E t k) F(k A / s, k B / s)
with k = XI_CAP / ((A + B) / s); at w = 0 this is today's pref h(XI_CAP) exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["describe", "record", "run_record", "weighted_data", "weighted_tip_mean"]

PHYSICS_COLUMNS = ("loads", "geometry", "error_models", "discrepancy")
"""The physics record's entries: one column each of the report's physics table."""


def weighted_data(data, settings):
    """``data`` with the collapse brackets of ``settings.self_weight``; checks the terms.

    Under ``"off"`` the data are returned unchanged. Under ``"data"`` the collapse
    term's bracket ends ``lo``, ``hi`` become the weighted root-moment fractions
    (Q L + w L^2 / 2) / (pi p R^3) recorded by :func:`evertcal.calib.model.prepare`.
    """
    if settings.self_weight == "off":
        return data
    for name, term in (("slope", data.slope), ("profile", data.profile)):
        if term and np.any(term["weight"] > 0):
            raise ValueError(
                f"self_weight='data' covers the sweep tip deflections and the collapse "
                f"brackets; the {name} term's rows have weight_per_length > 0 "
                f"(up to {float(term['weight'].max())!r} N/m), which that term does not "
                "model: leave those rows out, or use self_weight='off'"
            )
    if data.obstacle and np.any(data.obstacle["weight"] > 0):
        raise ValueError(
            "self_weight='data' covers the sweep tip deflections and the collapse "
            "brackets; the obstacle term's rows have weight_per_length > 0, which that "
            "term does not model: leave those rows out, or use self_weight='off'"
        )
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
    geometry = getattr(settings, "geometry", None)
    if geometry in (None, "", "small-rotation", "small_rotation"):
        return "small rotation (eq. 1 of the seed)"
    return str(geometry)


def _error_models(settings) -> str:
    noise = (
        "iid Normal noise per material x construction"
        if settings.noise_groups == "group"
        else "iid Normal noise per material"
    )
    eiv = []
    if settings.pressure_accuracy > 0:
        eiv.append(f"pressure per sweep, accuracy {settings.pressure_accuracy / 1e3:.4g} kPa")
    if settings.radius_accuracy > 0:
        eiv.append(f"radius per specimen, accuracy {settings.radius_accuracy * 1e3:.4g} mm")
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
        "error_models": _error_models(settings),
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
