"""The conditions of a prediction, their calibrated ranges, and extrapolation flags.

A prediction's conditions are a tip load, a length, a gauge pressure, a radius
and a wall thickness in SI units (:data:`CONDITIONS`). A run's calibrated range
of a (material, construction) group is the span of each condition over the
group's calibration rows; a condition more than :data:`RANGE_MARGIN` outside it
is flagged as an extrapolation by every consumer (predict, allowable, contact,
sweep), in the same words.

Numpy only; never imports PyMC.
"""

from __future__ import annotations

import numpy as np

from ..forward._validate import finite, positive
from .draws import check_group

__all__ = [
    "CONDITIONS",
    "RANGE_MARGIN",
    "UNITS",
    "calibrated_ranges",
    "check_pairs",
    "condition_arrays",
    "extrapolation",
]

CONDITIONS = ("load", "length", "pressure", "radius", "thickness")
"""The numeric conditions of a prediction, in SI units (N, m, Pa, m, m)."""
UNITS = {"load": "N", "length": "m", "pressure": "Pa", "radius": "m", "thickness": "m"}
RANGE_MARGIN = 0.10
"""A condition up to 10 % outside the range of its group's calibration rows is not flagged."""


def _load(value) -> np.ndarray:
    q = finite("load", value, "N")
    if q.size and q.min() < 0:
        raise ValueError(
            f"load must be >= 0 N, got {float(q.min())!r}; the allowed range is [0, inf)"
        )
    return q


def condition_arrays(load, length, pressure, radius, thickness):
    """The five conditions validated (load >= 0, the others > 0), broadcast and flattened.

    Returns the five 1-D float64 arrays and their broadcast shape.
    """
    arrays = (
        _load(load),
        positive("length", length, "m"),
        positive("pressure", pressure, "Pa"),
        positive("radius", radius, "m"),
        positive("thickness", thickness, "m"),
    )
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    return tuple(np.broadcast_to(a, shape).reshape(-1) for a in arrays), shape


def calibrated_ranges(run) -> dict[tuple[str, str], dict[str, tuple[float, float]]]:
    """Per (material, construction): the (min, max) of each condition over its calibration rows.

    From the run's ``evertcal_data`` (all of a group's rows, collapsed ones included; NaN
    entries, such as the unknown loads of obstacle rows, are skipped). Empty when the run
    carries no data.
    """
    if "evertcal_data" not in run.children:
        return {}
    ds = run["evertcal_data"].to_dataset()
    mat = ds["material"].values.astype(str)
    con = ds["construction"].values.astype(str)
    out = {}
    for m, c in sorted(set(zip(mat, con, strict=True))):
        rows = (mat == m) & (con == c)
        ranges = {}
        for k in CONDITIONS:
            v = ds[k].values[rows].astype(float)
            v = v[np.isfinite(v)]
            if v.size:
                ranges[k] = (float(v.min()), float(v.max()))
        out[(str(m), str(c))] = ranges
    return out


def check_pairs(run, pairs) -> dict:
    """Raise for a pair not in the run (or without data); return the calibrated ranges."""
    for m, c in pairs:
        check_group(run, m, c)
    ranges = calibrated_ranges(run)
    if ranges:
        for m, c in pairs:
            if (m, c) not in ranges:
                raise ValueError(
                    f"material/construction pair ({m!r}, {c!r}) has no calibration data in the "
                    f"run (its posterior there is the prior); the run's pairs are {sorted(ranges)}"
                )
    return ranges


def _fmt(name: str, value: float) -> str:
    return f"{value:.4g} {UNITS[name]}"


def extrapolation(ranges, m, c, values: dict[str, np.ndarray], margin=RANGE_MARGIN):
    """Boolean flags and reasons for conditions outside the group's calibrated range."""
    size = np.broadcast(*values.values()).size if values else 0
    flags = np.zeros(size, dtype=bool)
    reasons = [[] for _ in range(size)]
    if not ranges:
        flags[:] = True
        for r in reasons:
            r.append("the run carries no calibration data, so its range is unknown")
        return flags, ["; ".join(r) for r in reasons]
    group = ranges[(m, c)]
    for k, v in values.items():
        if k not in group:
            continue
        lo, hi = group[k]
        # a load below the range is no extrapolation: towards Q = 0 the model tends to the
        # classical beam, which the smallest calibrated loads already pin
        low = 0.0 if k == "load" else lo * (1.0 - margin)
        v = np.broadcast_to(v, (size,))
        for i in np.flatnonzero((v < low) | (v > hi * (1.0 + margin))):
            side = "below" if v[i] < low else "above"
            reasons[i].append(
                f"{k} {_fmt(k, v[i])} is {side} the calibrated {_fmt(k, lo)} to {_fmt(k, hi)} "
                f"of {m}/{c} (margin {margin:.0%})"
            )
            flags[i] = True
    return flags, ["; ".join(r) for r in reasons]


# --------------------------------------------------------------------------- predict
