"""The report's collapse-probability section: maps, predictions and allowables."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import plots
from .html import Figures, table
from .report_common import MAP_GRID, esc
from .validation import MAX_DRAWS, groups_of, median_of, strs

__all__ = ["probability_section"]


P_FLOOR = 1e-4  # probabilities below this are written as "< 0.0001"


def _fmt_number(x: float, digits: int, prob: bool) -> str:
    if prob and x < P_FLOOR:
        return f"< {P_FLOOR:g}"
    if prob and x > 1 - P_FLOOR:
        return f"> {1 - P_FLOOR:g}"
    return f"{x:.{digits}g}" if np.isfinite(x) else "inf"


def _fmt_band(stat: np.ndarray, k: float, unit: str, digits: int = 3, prob=False) -> str:
    """``mean [q05, q95] unit`` of a predict/allowable stat triple, to ``digits`` digits."""
    mean, lo, hi = (_fmt_number(float(v) * k, digits, prob) for v in stat)
    return f"{mean} [{lo}, {hi}] {unit}".strip()


def _prediction_table(predictions: list[dict], alpha: float) -> str:
    rows = []
    for r in predictions:
        rows.append(
            [
                r["run"],
                f"{r['material']}, {r['construction']}",
                _fmt_band(r["probability"], 1.0, "", prob=True),
                _fmt_band(r["tip_deflection"], 1e3, "mm"),
                _fmt_band(r["allowable_load"], 1.0, "N"),
                _fmt_band(r["allowable_length"], 1e3, "mm"),
            ]
        )
    c = predictions[0]["conditions"] if predictions else {}
    cond = (
        f"Q = {c['load']:.3g} N, L = {c['length'] * 1e3:.0f} mm, p = {c['pressure'] / 1e3:.2f} kPa"
        if c
        else ""
    )
    flags = sorted({r["extrapolation"] for r in predictions if r["extrapolation"]})
    warn = (
        '<p class="note">Outside the calibrated range: ' + esc("; ".join(flags)) + "</p>"
        if flags
        else ""
    )
    return (
        f"<h3>At the seed's conditions ({esc(cond)})</h3>"
        + table(
            [
                "run",
                "group",
                "P(collapse) [90 %]",
                "tip deflection [90 %]",
                f"allowable load, alpha = {alpha:g}",
                f"allowable length, alpha = {alpha:g}",
            ],
            rows,
            left=2,
        )
        + '<p class="note">P(collapse): the posterior predictive probability that a new '
        "specimen of the group collapses (the mean over draws) and, in brackets, the 5 % and "
        "95 % quantiles of the per-draw probability. Allowables: the load (at the seed's length "
        f"and pressure) and the length (at its load and pressure) where P(collapse) = {alpha:g}, "
        "with the quantiles of each draw's own solution.</p>" + warn
    )


def probability_section(runs: dict, ds, out: Path, figs: Figures, predictions, alpha) -> str:
    """P(collapse) maps with the allowable contour, and the predictions table."""
    from .. import forward
    from ..calib import predict

    parts = []
    p_run = median_of(ds, np.ones(ds.sizes["obs"], dtype=bool), "pressure")
    L_all = ds["length"].values
    Q_all = ds["load"].values[np.isfinite(ds["load"].values)]
    L_grid = np.linspace(0.5 * np.nanmin(L_all), 1.3 * np.nanmax(L_all), MAP_GRID)
    for law, tree in runs.items():
        panels = []
        for m, c in groups_of(ds):
            rows = (strs(ds, "material") == m) & (strs(ds, "construction") == c)
            R, t = median_of(ds, rows, "radius"), median_of(ds, rows, "thickness")
            q_mid = float(forward.collapse_load(np.median(L_all), p_run, R))
            q_top = 1.5 * max(float(np.max(Q_all, initial=0.0)), q_mid)
            Q_grid = np.linspace(0.0, q_top, MAP_GRID)
            params = predict.posterior_parameters(tree, m, c, max_draws=MAX_DRAWS)
            prob, _ = predict.evaluate(params, Q_grid[:, None], L_grid[None, :], p_run, R, t)
            panels.append(
                {
                    "title": f"{m}, {c}",
                    "load": Q_grid,
                    "length": L_grid * 1e3,
                    "probability": prob.mean(axis=0),
                    "theory": forward.collapse_load(L_grid, p_run, R),
                }
            )
        name = f"collapse_map_{law}.png"
        plots.probability_map_figure(
            panels,
            f"P(collapse) of a new specimen, {law} law, p = {p_run / 1e3:.2f} kPa",
            out / name,
            alpha,
        )
        parts.append(
            figs.figure(
                name,
                f"{law} law: posterior predictive probability that a new specimen collapses, "
                f"over tip load and length at the data's median pressure {p_run / 1e3:.2f} kPa; "
                f"white: the allowable contour P = {alpha:g}; dashed: the theoretical collapse "
                "Q L = pi p R^3.",
            )
        )
    if predictions:
        parts.append(_prediction_table(predictions, alpha))
    return "".join(parts)
