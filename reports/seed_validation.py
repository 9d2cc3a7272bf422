"""The seed's reported numbers beside the same numbers computed from the data.

:func:`seed_validation_rows` takes every number of ``seed_reported.csv`` that
the data can reproduce (tip-deflection errors at the tensile modulus, collapse
ratios and displacements, profile and obstacle errors) and computes it here.
"""

from __future__ import annotations

import warnings

import numpy as np

from .report_common import SWEEP_SCENES, mean_se
from .validation import scenes_of, strs, tensile_modulus_of

__all__ = ["seed_validation_rows"]


def _parse_at(at: str) -> tuple[str, float] | None:
    """``"length=0.254 m"`` -> ("length", 0.254) in SI; ``"buckled=1"`` -> ("buckled", 1)."""
    if not at or at == "all":
        return None
    key, _, text = at.partition("=")
    if key == "buckled":
        return key, float(text)
    from ..datasets.schema import registry

    return key, float(registry().Quantity(text).to_base_units().magnitude)


def _rows_of(ds, scene: str, material: str, construction: str) -> np.ndarray:
    mask = (
        strs(ds, "scene") == scene if scene != "all" else np.isin(strs(ds, "scene"), SWEEP_SCENES)
    )
    if material not in ("", "all"):
        mask &= strs(ds, "material") == material
    if construction not in ("", "all"):
        mask &= strs(ds, "construction") == construction
    return mask


def _tensile_per_row(ds, rows: np.ndarray) -> np.ndarray | None:
    mats = strs(ds, "material")[rows]
    out = np.empty(mats.size)
    for m in set(mats):
        e = tensile_modulus_of(ds, m)
        if e is None:
            return None
        out[mats == m] = e
    return out


def _cond(ds, rows, names=("load", "length", "pressure", "radius", "thickness")):
    return [ds[n].values[rows] for n in names]


def _tip_mae(ds, scene, m, c):
    from .. import forward

    rows = _rows_of(ds, scene, m, c) & ~ds["collapsed"].values.astype(bool)
    rows &= np.isfinite(ds["tip_deflection"].values) & np.isfinite(ds["load"].values)
    if not rows.any():
        return None
    E = _tensile_per_row(ds, rows)
    if E is None:
        return None
    model = forward.tip_deflection(*_cond(ds, rows), E)
    ok = np.isfinite(model)
    if not ok.any():
        return None
    err = np.abs(ds["tip_deflection"].values[rows][ok] - model[ok])
    note = f"{int(ok.sum())} steps" + (
        f" ({int((~ok).sum())} beyond the theoretical collapse left out)" if (~ok).any() else ""
    )
    return (*mean_se(err), note)


def _collapse_ratio(ds, ci, scene, m, c):
    sel = (
        np.isin(strs(ci, "scene"), SWEEP_SCENES) if scene == "all" else (strs(ci, "scene") == scene)
    )
    if m not in ("", "all"):
        sel &= strs(ci, "material") == m
    if c not in ("", "all"):
        sel &= strs(ci, "construction") == c
    sel &= ci["outcome"].values & np.isfinite(ci["moment_fraction_collapsed"].values)
    if not sel.any():
        return None
    mf = ci["moment_fraction_collapsed"].values[sel]
    if scene == "pressure_sweep":
        ratio = 1.0 / mf  # p / p_min at the collapsed step
    else:
        ratio = mf  # Q / Q_max or L / L_max, and the collapse factor for the averages
    return (*mean_se(ratio), f"{int(sel.sum())} sweeps, at the collapsed step")


def _collapse_displacement(ds, ci, scene, m, c, sd: bool):
    sel = (strs(ci, "scene") == scene) & (strs(ci, "material") == m)
    sel &= (strs(ci, "construction") == c) & ci["outcome"].values
    y = ci["tip_deflection_held"].values[sel]
    y = y[np.isfinite(y)]
    if y.size == 0 or (sd and y.size < 2):
        return None
    if sd:
        s = float(y.std(ddof=1))
        return s, s / np.sqrt(2.0 * (y.size - 1)), f"{y.size} sweeps"
    return (*mean_se(y), f"{y.size} sweeps, last held step")


def _profile_errors(ds, m, c, at, quantity):
    from .. import forward

    rows = _rows_of(ds, "profile", m, c) & ~ds["collapsed"].values.astype(bool)
    rows &= np.isfinite(ds["position"].values) & np.isfinite(ds["deflection"].values)
    rows &= np.isfinite(ds["load"].values)
    parsed = _parse_at(at)
    if parsed is not None:
        rows &= np.abs(ds["length"].values - parsed[1]) < 5e-4
    if quantity != "marker_error_mean":
        rows &= np.abs(ds["position"].values) < 1e-9  # the tip marker
    if not rows.any():
        return None
    E = _tensile_per_row(ds, rows)
    if E is None:
        return None
    x = ds["position"].values[rows]
    Q, L, p, R, t = _cond(ds, rows)
    y = ds["deflection"].values[rows]
    if quantity == "marker_error_mean":
        model = forward.deflection_profile(x, Q, L, p, R, t, E)
        ok = np.isfinite(model)
        return (*mean_se(np.abs(y[ok] - model[ok])), f"{int(ok.sum())} markers")
    if quantity == "tip_deflection_relative_error":
        model = forward.tip_deflection(Q, L, p, R, t, E)
        ok = np.isfinite(model) & (y != 0)
        return (*mean_se(np.abs(y[ok] - model[ok]) / np.abs(y[ok])), f"{int(ok.sum())} tips")
    if quantity == "tip_slope_error" and "tip_slope" in ds:
        slope = ds["tip_slope"].values[rows]
        model = forward.tip_slope(Q, L, p, R, t, E)
        ok = np.isfinite(slope) & np.isfinite(model)
        if ok.any():
            return (*mean_se(np.abs(slope[ok] - model[ok])), f"{int(ok.sum())} tips")
    return None


def _obstacle_steps(ds, m, c, buckled: bool):
    rows = _rows_of(ds, "obstacle", m, c)
    rows &= ds["collapsed"].values.astype(bool) if buckled else ~ds["collapsed"].values.astype(bool)
    rows &= np.isfinite(ds["position"].values) & np.isfinite(ds["deflection"].values)
    rows &= np.isfinite(ds["tip_deflection"].values)
    spec, step = strs(ds, "specimen"), ds["step"].values
    keys = list(dict.fromkeys(zip(spec[rows], step[rows], strict=True)))
    return [rows & (spec == a) & (step == b) for a, b in keys]


def _obstacle_errors(ds, m, c, at, quantity):
    from .. import forward

    parsed = _parse_at(at)
    buckled = quantity.startswith("straight_line")
    steps = _obstacle_steps(ds, m, c, buckled)
    if parsed is not None and parsed[0] == "buckled":
        k = int(parsed[1])
        steps = steps[k - 1 : k]
    elif parsed is not None:
        steps = [s for s in steps if abs(ds["tip_deflection"].values[s][0] - parsed[1]) < 5e-4]
    abs_err, rel = [], []
    for sel in steps:
        x, y = ds["position"].values[sel], ds["deflection"].values[sel]
        _, L, p, R, t = (v[0] for v in _cond(ds, sel))
        tip = float(ds["tip_deflection"].values[sel][0])
        if buckled:
            model = tip * (1.0 - x / L)  # the straight line from the imposed tip to the root
        else:
            E = _tensile_per_row(ds, sel)
            if E is None:
                return None
            Q = forward.load_from_tip_deflection(tip, L, p, R, t, E[0])
            if not np.isfinite(Q):
                continue
            model = forward.deflection_profile(x, Q, L, p, R, t, E[0])
        e = np.abs(y - model)
        abs_err.append(e)
        rel.append(e.sum() / np.abs(y).sum())
    if not abs_err:
        return None
    if quantity.endswith("relative_error"):
        return (*mean_se(rel), f"{len(rel)} steps; sum |error| / sum |deflection|")
    return (*mean_se(np.concatenate(abs_err)), f"{len(abs_err)} steps")


_VALIDATED = {
    "tip_deflection_mae": ("mm", 1e3),
    "collapse_ratio": ("%", 100.0),
    "collapse_displacement": ("mm", 1e3),
    "collapse_displacement_sd": ("mm", 1e3),
    "marker_error_mean": ("mm", 1e3),
    "tip_deflection_relative_error": ("%", 100.0),
    "tip_slope_error": ("rad", 1.0),
    "marker_relative_error": ("%", 100.0),
    "straight_line_error_mean": ("mm", 1e3),
    "straight_line_relative_error": ("%", 100.0),
}


def seed_validation_rows(ds) -> list[dict]:
    """Every summary number the seed reports beside the same number computed from ``ds``.

    The seed's tip-deflection, marker and obstacle errors are of the model at the
    *tensile* modulus (from the data's materials table, else the seed's), under eq. 1,
    as the seed computed them; collapse percentages are the swept variable at the
    collapsed step over its theoretical value (Q / Q_max, L / L_max, p / p_min), and the
    averages over all experiments are mean collapse factors; collapse displacements are
    the tip deflections at the last held step.

    Returns
    -------
    list of dict
        One per seed number whose scene has data: ``quantity``, ``scene``, ``material``,
        ``construction``, ``at``, ``unit`` (display), ``seed`` and, where the data allow,
        ``here`` and ``se`` (display units) and ``note``; ``here`` is None where the
        data have no such rows.
    """
    from ..datasets import collapse_intervals
    from ..datasets.seed import reported

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ci = collapse_intervals(ds)
    scenes = set(scenes_of(ds))
    df = reported(si=True)
    out = []
    for rec in df.itertuples(index=False):
        if rec.quantity not in _VALIDATED:
            continue
        scene = rec.scene
        # the averages over all experiments ("all") are over the sweep scenes
        if not (scenes & set(SWEEP_SCENES) if scene == "all" else scene in scenes):
            continue
        unit, k = _VALIDATED[rec.quantity]
        m, c, at = rec.material, rec.construction, rec.at
        q = rec.quantity
        if q == "tip_deflection_mae":
            res = _tip_mae(ds, scene, m, c)
        elif q == "collapse_ratio":
            res = _collapse_ratio(ds, ci, scene, m, c)
        elif q in ("collapse_displacement", "collapse_displacement_sd"):
            res = _collapse_displacement(ds, ci, scene, m, c, sd=q.endswith("_sd"))
        elif scene == "profile":
            res = _profile_errors(ds, m, c, "" if at == "all" else at, q)
        else:
            res = _obstacle_errors(ds, m, c, "" if at == "all" else at, q)
        row = {
            "quantity": q,
            "scene": scene,
            "material": m,
            "construction": c,
            "at": at,
            "unit": unit,
            "seed": float(rec.value) * k,
            "here": None,
            "se": None,
            "note": "not in these data",
        }
        if res is not None:
            row.update(here=res[0] * k, se=res[1] * k, note=res[2])
        out.append(row)
    return out
