"""The report's diagnostics section: R-hat, ESS, divergences, rank plots, PPC."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import plots
from .html import Figures, table
from .report_common import SCENE_TITLES, esc
from .validation import scenes_of, strs

__all__ = ["STUDY_SECTION", "diagnostics_section"]

STUDY_SECTION = "When the world is not the model"
"""The README section with the misspecification study's table (the adequacy note cites it)."""


def _ppc_groups(tree, ds, scene: str):
    """Observed and replicated deflections (mm) of one scene, grouped by material x construction."""
    from ..calib.model import prepare

    var = {"profile": "marker", "obstacle": "obstacle_marker"}.get(scene, "tip")
    if var not in tree["posterior_predictive"]:
        return None
    data = prepare(ds)
    term = {"tip": data.tip, "marker": data.profile, "obstacle_marker": data.obstacle}[var]
    if not term:
        return None
    rows = term["obs"]
    keep = strs(ds, "scene")[rows] == scene
    rep = tree["posterior_predictive"][var].values.reshape(-1, len(rows))
    if not keep.any() or rep.shape[1] != len(rows):
        return None
    rep = rep[:, keep] * 1e3
    obs = term["y"][keep] * 1e3
    lo, med, hi = np.quantile(rep, [0.05, 0.5, 0.95], axis=0)
    mats = strs(ds, "material")[rows][keep]
    cons = strs(ds, "construction")[rows][keep]
    groups = []
    for m, c in sorted(set(zip(mats, cons, strict=True))):
        sel = (mats == m) & (cons == c)
        groups.append(
            {
                "label": f"{m}, {c}",
                "median": med[sel],
                "lo": lo[sel],
                "hi": hi[sel],
                "obs": obs[sel],
            }
        )
    coverage = float(np.mean((obs >= lo) & (obs <= hi)))
    return groups, coverage, int(obs.size)


def _rank_vars(tree) -> list[str]:
    from ..calib.fit import KEY_PARAMETERS

    post = tree["posterior"]
    skip = {"modulus_ratio"}  # a fixed multiple of modulus: the same ranks
    return [v for v in KEY_PARAMETERS if v in post and v not in skip]


def diagnostics_section(runs: dict, ds, out: Path, figs: Figures) -> str:
    """R-hat, ESS, divergences, rank plots and posterior predictive checks."""
    import arviz as az

    from ..calib import fit, ppc

    rows = []
    for n, t in runs.items():
        d = fit.diagnostics(t)
        names = _rank_vars(t)
        ess_tail = az.ess(t, var_names=names, method="tail")
        tail = min(float(np.nanmin(ess_tail[v].values)) for v in names)
        warn = "; ".join(fit.diagnostic_warnings(d)) or "all pass"
        sampler = json.loads(t.attrs.get("sampler", "{}"))
        rows.append(
            [
                n,
                f"{sampler.get('chains', '?')} x {sampler.get('draws', '?')}",
                f"{d['max_r_hat']:.3f}",
                f"{d['min_ess_bulk']:.0f}",
                f"{tail:.0f}",
                d["divergences"],
                (warn, "pass") if warn == "all pass" else (warn, "fail"),
            ]
        )
    parts = [
        table(
            [
                "run",
                "chains x draws",
                "max R-hat",
                "min bulk ESS",
                "min tail ESS",
                "divergences",
                "verdict",
            ],
            rows,
        )
        + f'<p class="note">Over the key parameters; thresholds R-hat &lt;= '
        f"{fit.THRESHOLDS['r_hat']} and bulk ESS &gt;= {fit.THRESHOLDS['ess_bulk']}.</p>"
    ]
    parts.append("<h3>Rank plots</h3>")
    for n, t in runs.items():
        name = f"rank_{n}.png"
        plots.rank_figure(t, _rank_vars(t), out / name)
        parts.append(
            figs.figure(
                name,
                f"{n} run: fractional-rank ECDF differences per chain (ArviZ plot_rank); chains "
                "that sample the same posterior stay inside the band and cross each other.",
            )
        )
    parts.append("<h3>Posterior predictive checks</h3>")
    cov_rows = []
    pit_figs = []
    for law, tree in runs.items():
        for var, row in ppc.deflection_coverage(tree).items():
            cov_rows.append(
                [law, var, row["n"], f"{row['coverage50']:.2f}", f"{row['coverage90']:.2f}"]
            )
        for label, get in (("collapse", ppc.collapse_pit), ("tip", ppc.held_out_pit)):
            try:
                pit = get(tree)
            except ValueError:
                continue
            name = f"{label}_pit_{law}.png"
            plots.pit_figure(pit["pit"], pit["ks_pvalue"], f"{law} law, {label}", out / name)
            pit_figs.append(figs.figure(name, f"{label} PIT, {law} law", small=True))
    parts.append(
        table(["law", "term", "n", "50 % coverage", "90 % coverage"], cov_rows, left=2)
        + '<p class="note">Coverage: the share of observations inside their 50 % and 90 % '
        "posterior predictive intervals. Calibration: the randomised PIT of each collapse "
        "bracket under the population law, and the LOO-PIT of each tip deflection (the step "
        "held out), should follow the diagonal.</p>" + "".join(pit_figs)
    )
    parts.append(_adequacy_table(runs))
    for scene in scenes_of(ds):
        scene_figs = []
        for law, tree in runs.items():
            res = _ppc_groups(tree, ds, scene)
            if res is None:
                continue
            groups, coverage, n = res
            name = f"ppc_{law}_{scene}.png"
            title = f"{SCENE_TITLES[scene]}: observed against replicated"
            plots.ppc_figure(groups, title, out / name)
            scene_figs.append(
                figs.figure(
                    name,
                    f"{law} law: {100 * coverage:.0f} % of {n} observations inside their 90 % "
                    "predictive band",
                    small=True,
                )
            )
        if scene_figs:
            parts.append(f"<h4>{esc(SCENE_TITLES[scene])}</h4>" + "".join(scene_figs))
    return "".join(parts)


def _adequacy_table(runs: dict) -> str:
    """Per group: the tip deflections' posterior predictive p-values, flagged groups marked."""
    from ..calib import adequacy

    rows = []
    for law, tree in runs.items():
        if not all(g in tree.children for g in ("observed_data", "posterior_predictive")):
            continue
        for r in adequacy.check(tree):
            flag = "MISFIT: " + "; ".join(r["reasons"]) if r["flagged"] else "-"
            rows.append(
                [law, f"{r['material']}, {r['construction']}", r["n"]]
                + [f"{r['p_' + k]:.3f}" for k in adequacy.STATISTICS]
                + [flag]
            )
    if not rows:
        return ""
    flagged = sum(row[-1] != "-" for row in rows)
    return (
        "<h3>Model adequacy per group</h3>"
        + table(["law", "group", "n", "p trend in xi", "p tails", "p scale", "flag"], rows, left=2)
        + '<p class="note">Posterior predictive p-values of three test statistics of the tip '
        "deflections per material and construction (calib/adequacy.py): the residuals' "
        "correlation with xi_L (two-sided), their largest size in predictive sds and their mean "
        f"square. A group is flagged below p = {adequacy.FLAG_P}: its numbers rest on a law that "
        f"does not describe those tubes. {flagged} flagged. How often it fires on data from "
        "worlds outside the model, and what each such world does to the moduli and their "
        f"intervals, is in the README's section &ldquo;{STUDY_SECTION}&rdquo; "
        "(evertcal study misspecification).</p>"
    )
