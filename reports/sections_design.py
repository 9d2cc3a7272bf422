"""The report's section on what to measure next: the best candidates and the utility map.

Takes the results of :func:`evertcal.calib.design.design` (computed by the caller,
as the demo does) and draws them; computes nothing itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import plots
from .html import Figures, table
from .report_common import esc

__all__ = ["design_panels", "design_rows", "design_section", "utility_label"]

_G0 = 9.80665  # standard gravity: loads are shown as hung masses (g), as the seed gives them
_X = {
    "pressure": ("pressure, kPa", 1e-3),
    "length": ("length, m", 1.0),
    "load": ("load, g", 1e3 / _G0),
}
_LABEL = {
    "discriminate": "expected log Bayes factor, nats",
    "allowable": "expected shrinkage of the 90 % band",
    "modulus": "expected information gain, nats",
}


def utility_label(goal: str) -> str:
    """The axis label of a goal's utility."""
    return _LABEL[goal]


def _show(key: str, value: float) -> str:
    label, k = _X[key]
    return f"{key} {value * k:.4g} {label.split(', ')[1]}"


def design_panels(result: dict) -> list[dict]:
    """Panels for :func:`evertcal.reports.plots.utility_figure`: per group and scene.

    The x axis is the pressure where it varies in the panel, else the length, else the
    load; the other varying conditions make the series.
    """
    groups: dict = {}
    for row in result["candidates"]:
        key = (row["material"], row["construction"], row["scene"])
        groups.setdefault(key, []).append(row)
    panels = []
    for (m, c, scene), rows in groups.items():
        fixed = [k for k in ("pressure", "length", "load") if k in rows[0]]
        varying = [k for k in fixed if len({r[k] for r in rows}) > 1] or fixed[:1]
        x_key, others = varying[0], varying[1:]
        series: dict = {}
        for r in rows:
            series.setdefault(tuple(r[k] for k in others), []).append(r)
        out = []
        for key, rs in sorted(series.items()):
            rs = sorted(rs, key=lambda r: r[x_key])
            out.append(
                {
                    "label": ", ".join(_show(k, v) for k, v in zip(others, key, strict=True)),
                    "x": np.array([r[x_key] for r in rs]) * _X[x_key][1],
                    "utility": np.array([r["utility"] for r in rs]),
                    "mc_error": np.array([r["mc_error"] for r in rs]),
                }
            )
        panels.append(
            {"title": f"{m} {c}, {scene.replace('_', ' ')}", "xlabel": _X[x_key][0], "series": out}
        )
    return panels


def design_rows(result: dict, n: int = 3) -> list[list[str]]:
    """Table rows of the best ``n`` candidates: conditions, utility, error, both collapses."""
    rows = []
    for i, r in enumerate(result["candidates"][:n], 1):
        cond = ", ".join(_show(k, r[k]) for k in ("load", "length", "pressure") if k in r)
        u = f"{r['utility']:.3g} ± {r['mc_error']:.2g}"
        if "p_decisive" in r:
            u += f" (P decisive {r['p_decisive']:.2f})"
        coll = "; ".join(
            f"{law}: {v['moment_fraction']:.2f} Q_max"
            if np.isfinite(v["moment_fraction"])
            else f"{law}: no collapse"
            for law, v in r["collapse"].items()
        )
        flag = f"{r['pareto_k_max']:.2f}" + (" (refit advised)" if r["refit_advised"] else "")
        rows.append(
            [str(i), f"{r['material']} {r['construction']} {r['scene']}", cond, u, coll, flag]
        )
    return rows


HEADER = [
    "#",
    "candidate",
    "fixed conditions",
    "utility ± MC error",
    "simulated collapse (median moment fraction)",
    "max Pareto k",
]


def design_section(results: dict, out: Path, figs: Figures) -> str:
    """HTML of the section: per goal, the best three candidates and the utility map."""
    parts = [
        "<p>Which tube to test next. Each candidate sweep on a new tube is simulated per "
        "posterior draw; the draws are reweighted by each simulated outcome's likelihood "
        "(PSIS, Pareto k checked), and the goal's utility is averaged over the outcomes "
        "(<code>evertcal design</code>; the estimators are described in "
        "<code>evertcal.calib.design_core</code>). The error is the Monte Carlo error of "
        "that average. For deciding the law, <em>decisive</em> means the updated "
        "probability of the true law reaches 0.95, from even odds.</p>"
    ]
    for goal, result in results.items():
        name = f"design_{goal}.png"
        plots.utility_figure(design_panels(result), utility_label(goal), Path(out) / name)
        target = result.get("target") or {}
        what = {
            "discriminate": "deciding the collapse law (load against displacement)",
            "allowable": f"the {target.get('solve_for', 'load')} allowable of "
            f"{target.get('material', '')} {target.get('construction', '')}",
            "modulus": f"the modulus of {target.get('material', '')}",
        }[goal]
        parts.append(f"<h3>Best three for {esc(what)}</h3>")
        parts.append(table(HEADER, design_rows(result), left=3))
        parts.append(
            figs.figure(
                name,
                f"{utility_label(goal)} over the candidate grid "
                f"({result['n_sim']} simulated outcomes per law, error bars: "
                "Monte Carlo error)",
            )
        )
    return "\n".join(parts)
