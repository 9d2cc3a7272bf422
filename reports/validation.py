"""The report's numbers: data access, the typical specimen's bands, the seed's values, predictions.

Everything the sections show that is a computation rather than markup lives here,
so that a number is computed once: the typical specimen of a group (its posterior
modulus and wrinkle scale, through :mod:`evertcal.calib.draws`) and its deflection
bands, the seed's collapse numbers and parameter references (from
:mod:`evertcal.datasets.seed` only), and the predictions at the seed's conditions.
"""

from __future__ import annotations

import numpy as np

from ..calib.draws import discrepancy_factor, posterior_parameters
from ..datasets.seed import implied_collapse_factors, reported, reported_value
from . import plots
from .report_common import SCENE_TITLES

__all__ = [
    "ALPHA",
    "MAX_DRAWS",
    "groups_of",
    "median_of",
    "scenes_of",
    "seed_collapse_displacements",
    "seed_collapse_factors",
    "seed_conditions",
    "seed_parameter_references",
    "seed_predictions",
    "strs",
    "tensile_modulus_of",
    "typical_bands",
    "typical_specimen",
]

ALPHA = 0.05
"""Accepted probability of collapse of the allowables and of the maps' contour."""
MAX_DRAWS = 400  # posterior draws behind each band, map and prediction (a fixed subset)


def strs(ds, name: str) -> np.ndarray:
    """A data variable's values as strings."""
    return ds[name].values.astype(str)


def scenes_of(ds) -> list[str]:
    """The scenes with rows in the data, in the report's order."""
    present = set(strs(ds, "scene"))
    return [s for s in SCENE_TITLES if s in present]


def groups_of(ds, mask=None) -> list[tuple[str, str]]:
    """The sorted (material, construction) pairs of the rows in ``mask`` (default: all)."""
    mat, con = strs(ds, "material"), strs(ds, "construction")
    if mask is None:
        mask = np.ones(mat.size, dtype=bool)
    return sorted(set(zip(mat[mask], con[mask], strict=True)))


def tensile_modulus_of(ds, material: str) -> float | None:
    """The tensile modulus of a material from the data's materials table, else the seed's."""
    if "tensile_modulus" in ds:
        v = ds["tensile_modulus"].values[strs(ds, "material") == material]
        v = v[np.isfinite(v)]
        if v.size:
            return float(v[0])
    try:
        return reported_value("tensile_modulus", material=material)
    except KeyError:
        return None


def typical_specimen(tree, material: str, construction: str) -> tuple[np.ndarray, np.ndarray]:
    """Draws of the typical specimen's modulus E (Pa) and wrinkle scale s of a group.

    :data:`MAX_DRAWS` of them (a fixed subset, seed 0): the group's ``modulus`` and
    smoothmax(1, collapse_factor) (1 without a collapse factor), as
    :func:`evertcal.calib.draws.posterior_parameters` gives them.
    """
    params = posterior_parameters(tree, material, construction, max_draws=MAX_DRAWS, seed=0)
    return params["modulus"], params["wrinkle_scale"]


def typical_bands(
    tree, material, construction, load, length, pressure, radius, thickness, *, position=None
) -> dict:
    """Posterior bands (:func:`evertcal.reports.plots.bands`, mm) of the typical deflection.

    The tip deflection (``position`` None) or the deflection profile at ``position`` (m from
    the tip), per draw of :func:`typical_specimen`: ``forward.tip_deflection(Q, L, p s, R, t,
    E)``, the draws along a new first axis; with the group's self-weight when the run
    was fitted with it (:func:`evertcal.calib.draws.group_weight`), and times the group's
    exp(delta(xi_L)) where the run has a discrepancy term. The conditions broadcast
    against one another (a curve's varying condition has shape (1, n)).
    """
    from .. import forward

    params = posterior_parameters(tree, material, construction, max_draws=MAX_DRAWS, seed=0)
    E, s = params["modulus"], params["wrinkle_scale"]
    p_eff = pressure * s[:, None]
    w = params["weight_per_length"]  # 0 unless the run was fitted with self-weight
    if position is None:
        y = forward.tip_deflection(
            load, length, p_eff, radius, thickness, E[:, None], weight_per_length=w
        )
    else:
        y = forward.deflection_profile(
            position, load, length, p_eff, radius, thickness, E[:, None], weight_per_length=w
        )
    xi = np.asarray(load * length / (pressure * np.asarray(radius) ** 3), dtype=np.float64)
    factor = discrepancy_factor(params, np.broadcast_to(xi, y.shape)[0])  # axis 0: draws
    if factor is not None:
        y = y * factor
    return plots.bands(y * 1e3)


def median_of(ds, rows: np.ndarray, name: str) -> float:
    """The median of a condition over ``rows``, NaN entries skipped."""
    v = ds[name].values[rows]
    v = v[np.isfinite(v)]
    return float(np.median(v))


def seed_collapse_factors(material: str, construction: str) -> list[tuple[str, float]]:
    """The seed's collapse numbers of a group as collapse factors, labelled by source."""
    f = implied_collapse_factors()
    out = []
    labels = {"load_sweep": "load", "length_sweep": "length", "pressure_sweep": "pressure"}
    for scene in ("all", *labels):
        hit = f[(f["scene"] == scene) & (f["material"] == material)]
        hit = hit[hit["construction"] == construction]
        if len(hit):
            label = "seed, all experiments" if scene == "all" else f"seed, {labels[scene]} sweep"
            out.append((label, float(hit["collapse_factor"].iloc[0])))
    return out


def seed_collapse_displacements(material: str, construction: str) -> list[tuple[str, float]]:
    """The seed's collapse displacements (m) of a group, per sweep, labelled by source."""
    df = reported(si=True)
    hit = df[
        (df["quantity"] == "collapse_displacement")
        & (df["material"] == material)
        & (df["construction"] == construction)
    ]
    names = {"load_sweep": "load", "length_sweep": "length", "pressure_sweep": "pressure"}
    pairs = zip(hit["scene"], hit["value"], strict=True)
    return [(f"seed, {names.get(s, s)} sweep", float(v)) for s, v in pairs]


def seed_parameter_references() -> dict[str, str]:
    """The seed's value of each key parameter it reports, with its section, by parameter label.

    ``modulus_ratio[nylon]`` is the effective-to-tensile modulus ratio; each
    ``collapse_factor[m, c]`` is the seed's average over all experiments (already on the
    collapse-factor side; :func:`evertcal.datasets.seed.implied_collapse_factors`).
    """
    df = reported(si=True)
    out = {}
    for row in df[df["quantity"] == "effective_modulus_ratio"].itertuples():
        out[f"modulus_ratio[{row.material}]"] = f"{row.value:.2f} ({row.source})"
    rows = df[(df["quantity"] == "collapse_ratio") & (df["scene"] == "all")]
    for row in rows.itertuples():
        if row.material != "all":
            out[f"collapse_factor[{row.material},{row.construction}]"] = (
                f"{row.value:.2f} ({row.source})"
            )
    return out


def seed_conditions(ds, material: str) -> dict:
    """The seed's nominal conditions (SI) for predictions: Q, L, p, and R, t from the data.

    The load, length and pressure are the seed's (0.155 N, 0.357 m, 10.34 kPa); the
    radius and wall thickness are the medians of the material's rows in ``ds``.
    """
    rows = strs(ds, "material") == material
    return {
        "load": reported_value("load"),
        "length": reported_value("length"),
        "pressure": reported_value("pressure"),
        "radius": median_of(ds, rows, "radius"),
        "thickness": median_of(ds, rows, "thickness"),
    }


def seed_predictions(runs: dict, ds, alpha: float = ALPHA) -> list[dict]:
    """P(collapse), tip deflection and allowables at the seed's conditions, per run x group.

    Uses :func:`evertcal.calib.predict.predict` and :func:`~evertcal.calib.predict.allowable`
    at :func:`seed_conditions`, for every material x construction with data.

    Returns
    -------
    list of dict
        ``run``, ``material``, ``construction``, ``conditions`` (SI), and the
        ``(mean, q05, q95)`` arrays ``probability``, ``tip_deflection`` (m),
        ``allowable_load`` (N, at the seed's length and pressure) and ``allowable_length``
        (m, at its load and pressure), and ``extrapolation`` (the reason, or "").
    """
    import pandas as pd

    from ..calib import predict

    out = []
    for law, tree in runs.items():
        for m, c in groups_of(ds):
            cond = seed_conditions(ds, m)
            frame = pd.DataFrame(
                {"material": [m], "construction": [c], **{k: [v] for k, v in cond.items()}}
            )
            pr = predict.predict(tree, frame, max_draws=MAX_DRAWS)
            geo = {"radius": cond["radius"], "thickness": cond["thickness"]}
            geo.update(alpha=alpha, pressure=cond["pressure"], max_draws=MAX_DRAWS)
            a_load = predict.allowable(tree, m, c, "load", length=cond["length"], **geo)
            a_len = predict.allowable(tree, m, c, "length", load=cond["load"], **geo)
            out.append(
                {
                    "run": law,
                    "material": m,
                    "construction": c,
                    "conditions": cond,
                    "probability": pr["collapse_probability"].values[0],
                    "tip_deflection": pr["tip_deflection"].values[0],
                    "allowable_load": a_load["load"].values[0],
                    "allowable_length": a_len["length"].values[0],
                    "extrapolation": str(pr["extrapolation_reason"].values[0]),
                }
            )
    return out
