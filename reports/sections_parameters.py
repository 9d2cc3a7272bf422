"""The report's parameter and model-comparison sections."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..calib.draws import group_factor
from . import plots
from .html import Figures, table
from .report_common import esc, interval_si, pm_si
from .rounding import format_interval, format_pm
from .validation import (
    groups_of,
    seed_collapse_displacements,
    seed_collapse_factors,
    seed_parameter_references,
    tensile_modulus_of,
)

__all__ = ["comparison_section", "parameters_section"]


def _truth_value(truth: dict | None, name: str) -> str:
    if not truth:
        return ""
    base, _, idx = name.partition("[")
    keys = idx.rstrip("]").split(",") if idx else []
    try:
        if base == "modulus":
            return f"{truth['modulus'][keys[0]] / 1e6:.4g} MPa"
        if base == "modulus_ratio":
            return f"{truth['modulus_ratio'][keys[0]]:.4g}"
        if base == "collapse_factor":
            spec = truth["collapse"][keys[0]][keys[1]]
            if spec["law"] == "load":
                return f"{spec['collapse_factor']['realized_mean']:.4g}"
            implied = np.mean(list(spec["implied_collapse_factor"].values()))
            return f"(displacement law; implied {implied:.3g})"
        if base == "displacement_threshold":
            spec = truth["collapse"][keys[0]][keys[1]]
            if spec["law"] == "displacement":
                return f"{spec['displacement_threshold']['realized_mean'] * 1e3:.4g} mm"
            return "(load law)"
        if base == "sigma":
            return f"{truth['noise']['tip_deflection_sd'] * 1e3:.3g} mm"
        if base == "sigma_marker":
            return f"{truth['noise']['marker_deflection_sd'] * 1e3:.3g} mm"
        if base == "specimen_modulus_scatter":
            return f"{truth['specimen_log_modulus_sd']:.3g}"
    except (KeyError, IndexError):
        return ""
    return ""


def _parameter_table(name: str, summary: dict, truth: dict | None) -> str:
    seed = seed_parameter_references()
    rows = []
    for p, v in summary.items():
        rows.append(
            [
                p,
                pm_si(v["mean"], v["sd"], v["unit"]),
                interval_si(v["q05"], v["q95"], v["sd"], v["unit"]),
                f"{v['r_hat']:.3f}",
                f"{v['ess_bulk']:.0f}",
                *([_truth_value(truth, p)] if truth else []),
                seed.get(p, ""),
            ]
        )
    head = ["parameter", "mean ± sd", "90 % interval", "R-hat", "bulk ESS"]
    head += ["generator truth"] if truth else []
    return f"<h3>{esc(name)} law: every key parameter</h3>" + table([*head, "seed"], rows)


def _q5(x) -> list[float]:
    return [float(v) for v in np.quantile(x, plots.BAND_QUANTILES)]


def parameters_section(runs: dict, ds, truth, out: Path, figs: Figures) -> str:
    """Posteriors of the key parameters, against the seed and the generator."""
    from ..calib import fit

    groups = groups_of(ds)
    materials = sorted({m for m, _ in groups})
    parts = []
    # effective modulus and the nylon ratio
    first_name, first = next(iter(runs.items()))
    post = first["posterior"]
    rows, fig_rows = [], []
    for m in materials:
        E = post["modulus"].sel(material=m).values.reshape(-1)
        tensile = tensile_modulus_of(ds, m)
        ratio = E / tensile if tensile else None
        refs = [(f"tensile {tensile / 1e6:.0f} MPa", tensile / 1e6)] if tensile else []
        seed_ratio = ""
        if m == "nylon" and tensile:
            from ..datasets.seed import reported_value

            r_seed = reported_value("effective_modulus_ratio", material="nylon")
            refs.append((f"seed: {r_seed:.0%} of tensile", r_seed * tensile / 1e6))
            seed_ratio = f"{r_seed:.2f}"
        rows.append(
            [
                m,
                format_pm(E.mean() / 1e6, E.std(ddof=1) / 1e6, unit="MPa"),
                format_interval(
                    *np.quantile(E / 1e6, [0.05, 0.95]), E.std(ddof=1) / 1e6, unit="MPa"
                ),
                f"{tensile / 1e6:.4g} MPa" if tensile else "-",
                format_pm(ratio.mean(), ratio.std(ddof=1)) if ratio is not None else "-",
                seed_ratio,
                format_pm(ratio.mean() - float(seed_ratio), ratio.std(ddof=1))
                if seed_ratio
                else "",
            ]
        )
        fig_rows.append({"material": m, "draws": E / 1e6, "refs": refs})
    plots.modulus_figure(fig_rows, out / "modulus.png")
    parts.append(
        "<h3>Effective bending modulus</h3>"
        + table(
            [
                "material",
                "modulus, mean ± sd",
                "90 % interval",
                "tensile",
                "ratio to tensile",
                "seed ratio",
                "ratio - seed",
            ],
            rows,
        )
        + f'<p class="note">From the {esc(first_name)} run. The seed finds the nylon\'s '
        "effective modulus near 25 % of its longitudinal tensile modulus (Discussion).</p>"
        + figs.figure("modulus.png", "Posterior of the effective modulus per material.")
    )
    # collapse factors and thresholds
    cf_rows, cf_fig = [], []
    thr_rows, thr_fig = [], []
    for law, tree in runs.items():
        p = tree["posterior"]
        for m, c in groups:
            f = group_factor(p.to_dataset(), m, c)
            if f is None:  # a threshold group (or no collapse data): it has no factor
                continue
            seed = seed_collapse_factors(m, c)
            all_seed = next((v for label, v in seed if label.endswith("all experiments")), None)
            sd = f.std(ddof=1)
            cf_rows.append(
                [
                    law,
                    f"{m}, {c}",
                    format_pm(f.mean(), sd),
                    format_interval(*np.quantile(f, [0.05, 0.95]), sd),
                    "; ".join(f"{lab[6:]} {v:.3f}" for lab, v in seed) or "-",
                    format_pm(f.mean() - all_seed, sd) if all_seed is not None else "-",
                ]
            )
            cf_fig.append({"label": f"{m}, {c}", "q": _q5(f), "run": law, "seed": seed})
            thr = p["displacement_threshold"] if "displacement_threshold" in p else None
            # the threshold's construction axis: the constructions the displacement law governs
            axis = (
                next((d for d in thr.dims if d.endswith("construction")), None)
                if thr is not None
                else None
            )
            if axis is not None and c in thr[axis].values.astype(str):
                d = thr.sel({"material": m, axis: c}).values.reshape(-1)
                seed_d = seed_collapse_displacements(m, c)
                mean_seed = float(np.mean([v for _, v in seed_d])) if seed_d else None
                sd_d = d.std(ddof=1) * 1e3
                thr_rows.append(
                    [
                        law,
                        f"{m}, {c}",
                        format_pm(d.mean() * 1e3, sd_d, unit="mm"),
                        format_interval(*np.quantile(d * 1e3, [0.05, 0.95]), sd_d, unit="mm"),
                        "; ".join(f"{lab[6:]} {v * 1e3:.3g} mm" for lab, v in seed_d) or "-",
                        format_pm(d.mean() * 1e3 - mean_seed * 1e3, sd_d, unit="mm")
                        if mean_seed is not None
                        else "-",
                    ]
                )
                thr_fig.append(
                    {
                        "label": f"{m}, {c}",
                        "q": _q5(d * 1e3),
                        "run": law,
                        "seed": [(lab, v * 1e3) for lab, v in seed_d],
                    }
                )
    plots.collapse_factor_figure(
        cf_fig, out / "collapse_factors.png", "collapse factor (critical moment / pi p R^3)"
    )
    parts.append(
        "<h3>Collapse factors</h3>"
        + table(
            ["run", "group", "mean ± sd", "90 % interval", "seed (as factors)", "mean - seed all"],
            cf_rows,
            left=2,
        )
        + '<p class="note">The collapse factor is the critical root moment as a fraction of '
        "pi p R^3. The seed's collapse percentages of loads and lengths are factors as they "
        "stand; those of pressures are their inverse (a collapse at 120 % of p_min is a factor "
        "of 1/1.2).</p>"
        + figs.figure(
            "collapse_factors.png",
            "Collapse factors: posterior median, 50 % (thick) and 90 % (thin) intervals per run, "
            "with the seed's numbers (open markers).",
        )
    )
    if thr_rows:
        plots.collapse_factor_figure(thr_fig, out / "thresholds.png", "displacement threshold, mm")
        parts.append(
            "<h3>Displacement thresholds (displacement-law run)</h3>"
            + table(
                [
                    "run",
                    "group",
                    "mean ± sd",
                    "90 % interval",
                    "seed collapse displacements",
                    "mean - seed mean",
                ],
                thr_rows,
                left=2,
            )
            + '<p class="note">Only the constructions the displacement law governs (the run\'s '
            "threshold_constructions) have a threshold; a group that collapses only at its own "
            "hinge leaves it unconstrained above, and its posterior there follows the prior.</p>"
            + figs.figure(
                "thresholds.png",
                "Displacement thresholds: posterior intervals, with the seed's mean tip "
                "deflections at the last held step (open markers).",
            )
        )
    parts.extend(_parameter_table(n, fit.summary(t), truth) for n, t in runs.items())
    return "".join(parts)


# --------------------------------------------------------------------------- comparison


def comparison_section(comparison: dict) -> str:
    """PSIS-LOO comparison of the collapse laws."""
    rows = [
        [
            n,
            f"{comparison['elpd_loo'][n]:.1f}",
            f"{comparison['p_loo'][n]:.1f}",
            format_pm(comparison["elpd_diff"][n], comparison["dse"][n]),
            f"{comparison['weight'][n]:.3f}",
            f"{comparison['pareto_k_max'][n]:.2f}",
        ]
        for n in comparison["ranking"]
    ]
    best, other = comparison["ranking"][:2]
    diff, dse = comparison["elpd_diff"][other], comparison["dse"][other]
    verdict = "clearly" if abs(diff) > 2 * dse else "not clearly (within 2 standard errors)"
    kmax = max(comparison["pareto_k_max"].values())
    note = (
        f" Some Pareto k exceed 0.7 (max {kmax:.2f}): the PSIS estimate of those sweeps is "
        "unreliable, and the difference should be read with that in mind."
        if kmax > 0.7
        else ""
    )
    return (
        table(["law", "elpd_loo", "p_loo", "elpd_diff ± se", "weight", "max Pareto k"], rows)
        + f"<p>PSIS-LOO on the collapse brackets (one observation per sweep). The "
        f"<b>{esc(best)}</b> law is {verdict} preferred over the {esc(other)} law on these "
        f"data.{note}</p>"
    )


def cv_section(cv: dict) -> str:
    """Exact grouped cross-validation of two runs (:func:`evertcal.calib.crossval.compare_cv`)."""
    a, b = cv["names"]
    from ..calib.crossval import table_rows

    rows = []
    for r in table_rows(cv):
        verdict = r["verdict"] + ("; same law in both runs" if r["same_law"] else "")
        group = f"{r['material']} {r['construction']}".strip()
        rows.append(
            [
                "where the laws differ" if group == "laws differ" else group,
                str(r["n_specimens"]),
                f"{r['elpd'][a]:.1f}",
                f"{r['elpd'][b]:.1f}",
                format_pm(r["diff"], r["se"]),
                verdict,
            ]
        )
    total = cv.get("differing") or cv["total"]
    best = total["better"] or "neither law"
    verdict = "decisively" if total["decisive"] else "not decisively (within 2 standard errors)"
    return (
        table(["group", "specimens", f"elpd {a}", f"elpd {b}", f"{a} - {b} ± se", "verdict"], rows)
        + f"<p>Exact grouped cross-validation ({esc(cv['cv'])}, {cv['n_folds']} refits per law): "
        "each fold's specimens are left out, both laws are refitted on the rest, and the "
        "left-out specimens' deflections and collapse brackets are scored as new tubes of "
        "their group. Over the specimens the two runs treat differently "
        f"<b>{esc(best)}</b> is preferred {verdict} (in groups with the same law in both "
        "runs a difference is the refits' noise and the shared parameters'); this verdict, "
        "not the "
        "PSIS-LOO table above, is the one to read where Pareto k is high. The standard "
        "error is over held-out specimens and leaves out the refits' Monte Carlo error.</p>"
    )
