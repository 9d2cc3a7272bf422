"""The calibration report: parameters, model comparison, posterior predictive checks, provenance.

Built from saved runs (see :mod:`evertcal.calib.fit`); one section per scene
that has data, none for a scene without.
"""

from __future__ import annotations

import html
import json
import platform
from importlib.metadata import version
from pathlib import Path

import numpy as np

from .forward_report import forward_section, plot_error_curve, plot_error_vs_time
from .html import page, table

__all__ = ["write_report"]

_SCENE_TITLES = {
    "load_sweep": "Load sweep",
    "length_sweep": "Length sweep",
    "pressure_sweep": "Pressure sweep",
    "profile": "Profile markers",
    "obstacle": "Obstacle markers",
}
_HUMAN = {"Pa": (1e-6, "MPa"), "m": (1e3, "mm"), "1": (1.0, "")}


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pm(v: dict) -> str:
    k, unit = _HUMAN.get(v["unit"], (1.0, v["unit"]))
    sd = v["sd"] * k
    digits = max(0, -int(np.floor(np.log10(sd))) + 1) if sd > 0 else 3
    return f"{v['mean'] * k:.{digits}f} ± {sd:.{digits}f} {unit}".strip()


def _interval(v: dict) -> str:
    k, unit = _HUMAN.get(v["unit"], (1.0, v["unit"]))
    return f"[{v['q05'] * k:.4g}, {v['q95'] * k:.4g}] {unit}".strip()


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


_SEED_REF = {
    "modulus_ratio[nylon]": "0.25 (Discussion: E_model = .25 E_longitudinal)",
    "collapse_factor[LDPE,everted]": "0.79 (Discussion: everted LDPE at 79 %)",
    "collapse_factor[nylon,everted]": "0.86 (Discussion: everted nylon at 86 %)",
    "collapse_factor[LDPE,straight]": "1.10 (Discussion: straight LDPE at 110 %)",
    "collapse_factor[nylon,straight]": "1.07 (Discussion: straight nylon at 107 %)",
}


def _parameter_section(name: str, summary: dict, truth: dict | None) -> str:
    rows = []
    for p, v in summary.items():
        rows.append(
            [
                p,
                _pm(v),
                _interval(v),
                f"{v['r_hat']:.3f}",
                f"{v['ess_bulk']:.0f}",
                _truth_value(truth, p),
                _SEED_REF.get(p, ""),
            ]
        )
    return f"<h3>collapse law: {html.escape(name)}</h3>" + table(
        ["parameter", "mean ± sd", "90 % interval", "R-hat", "ESS", "generator truth", "seed"],
        rows,
    )


def _ppc_plot(tree, ds, scene: str, path: Path) -> bool:
    """Observed against replicated tip deflection (or marker deflection) for one scene."""
    plt = _mpl()
    scenes = ds["scene"].values.astype(str)
    var = {"profile": "marker", "obstacle": "obstacle_marker"}.get(scene, "tip")
    if var not in tree["posterior_predictive"]:
        return False
    from evertcal.calib.model import prepare

    data = prepare(ds)
    term = {"tip": data.tip, "marker": data.profile, "obstacle_marker": data.obstacle}[var]
    rows = term["obs"]
    keep = scenes[rows] == scene
    if not keep.any():
        return False
    rep = tree["posterior_predictive"][var].values.reshape(-1, len(rows))[:, keep]
    obs = term["y"][keep]
    lo, med, hi = np.quantile(rep, [0.05, 0.5, 0.95], axis=0)
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    mats = ds["material"].values.astype(str)[rows][keep]
    cons = ds["construction"].values.astype(str)[rows][keep]
    for m in sorted(set(mats)):
        for c in sorted(set(cons)):
            sel = (mats == m) & (cons == c)
            if sel.any():
                ax.errorbar(
                    med[sel] * 1e3,
                    obs[sel] * 1e3,
                    xerr=[(med - lo)[sel] * 1e3, (hi - med)[sel] * 1e3],
                    fmt="o",
                    ms=3,
                    alpha=0.6,
                    label=f"{m}, {c}",
                )
    top = max(float(np.max(hi)), float(np.max(obs))) * 1e3
    bottom = min(float(np.min(lo)), float(np.min(obs)), 0.0) * 1e3
    if top > 20 * max(float(np.median(np.abs(obs))) * 1e3, 1e-9):
        # deflections near collapse span decades: linear below 5 mm, logarithmic above
        ax.set_xscale("symlog", linthresh=5.0)
        ax.set_yscale("symlog", linthresh=5.0)
    ax.plot([bottom, top], [bottom, top], "k--", lw=0.8)
    ax.set_xlabel("replicated (posterior predictive median, 90 % band), mm")
    ax.set_ylabel("observed, mm")
    ax.set_title(f"{_SCENE_TITLES[scene]}: observed against replicated")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    inside = np.mean((obs >= lo) & (obs <= hi))
    path.with_suffix(".json").write_text(
        json.dumps({"coverage90": float(inside), "n": int(obs.size)})
    )
    return True


def _ppc_section(runs: dict, out: Path) -> str:
    """Coverage of the deflection terms and the collapse PIT, per run."""
    from evertcal.calib import ppc

    plt = _mpl()
    rows, figs = [], []
    for law, tree in runs.items():
        for var, row in ppc.deflection_coverage(tree).items():
            rows.append(
                [law, var, row["n"], f"{row['coverage50']:.2f}", f"{row['coverage90']:.2f}"]
            )
        for label, get in (("collapse", ppc.collapse_pit), ("tip", ppc.held_out_pit)):
            try:
                pit = get(tree)
            except ValueError:
                continue
            figs.append(_pit_plot(plt, pit, law, label, out))
    text = table(["law", "term", "n", "50 % coverage", "90 % coverage"], rows, left=2)
    text += (
        '<p class="note">Coverage: the share of observations inside their 50 % and 90 % '
        "posterior predictive intervals. Calibration: the randomised PIT of each collapse "
        "bracket under the population law, and the LOO-PIT of each tip deflection (the step "
        "held out), should follow the diagonal.</p>"
    )
    return text + "".join(figs)


def _pit_plot(plt, pit: dict, law: str, label: str, out: Path) -> str:
    """Sorted PIT values against uniform quantiles, with a 95 % Kolmogorov-Smirnov band."""
    fig, ax = plt.subplots(figsize=(4.4, 3.6))
    u = np.sort(pit["pit"])
    q = (np.arange(1, u.size + 1) - 0.5) / u.size
    band = 1.36 / np.sqrt(u.size)
    ax.fill_between(q, q - band, q + band, color="0.85", label="95 % band")
    ax.plot(q, u, "o-", ms=3, label=f"{label} PIT")
    ax.plot([0, 1], [0, 1], "k--", lw=0.8)
    ax.set_xlabel("uniform quantile")
    ax.set_ylabel("sorted PIT")
    ax.set_title(f"{law} law, {label}: KS p = {pit['ks_pvalue']:.2f}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{label}_pit_{law}.png", dpi=100)
    plt.close(fig)
    return f'<img src="{label}_pit_{law}.png" alt="{label} PIT, {law} law">'


def write_report(
    out: Path,
    runs: dict,
    ds,
    comparison: dict | None = None,
    forward_results: dict | None = None,
    truth: dict | None = None,
) -> Path:
    """Write ``out/index.html`` with its figures beside it; returns the path of the page."""
    from evertcal.calib import fit

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections: list[tuple[str, str]] = []
    scenes = [s for s in _SCENE_TITLES if s in set(ds["scene"].values.astype(str))]
    counts = {s: int(np.sum(ds["scene"].values.astype(str) == s)) for s in scenes}
    first = next(iter(runs.values()))
    excluded = json.loads(first.attrs.get("excluded_rows", "{}"))
    intro = table(["scene", "rows"], [[_SCENE_TITLES[s], n] for s, n in counts.items()])
    if excluded:
        intro += "<p>Left out of every term, with the reason:</p>" + table(
            ["reason", "rows"], [[k, v] for k, v in excluded.items()]
        )
    sections.append(("Data", intro))
    params = "".join(_parameter_section(n, fit.summary(t), truth) for n, t in runs.items())
    sections.append(("Parameters", params))
    if comparison:
        rows = [
            [
                n,
                f"{comparison['elpd_loo'][n]:.2f}",
                f"{comparison['p_loo'][n]:.2f}",
                f"{comparison['elpd_diff'][n]:.2f}",
                f"{comparison['dse'][n]:.2f}",
                f"{comparison['weight'][n]:.3f}",
                f"{comparison['pareto_k_max'][n]:.2f}",
            ]
            for n in comparison["ranking"]
        ]
        best, other = comparison["ranking"][:2]
        diff, dse = comparison["elpd_diff"][other], comparison["dse"][other]
        verdict = "clearly" if abs(diff) > 2 * dse else "not clearly (within 2 standard errors)"
        sections.append(
            (
                "Model comparison: collapse laws (PSIS-LOO on the collapse brackets)",
                table(
                    ["law", "elpd_loo", "p_loo", "elpd_diff", "dse", "weight", "max Pareto k"], rows
                )
                + f"<p>The <b>{html.escape(best)}</b> law is {verdict} preferred over the "
                f"{html.escape(other)} law on these data.</p>",
            )
        )
    for scene in scenes:
        figs = []
        for law, tree in runs.items():
            fname = f"ppc_{law}_{scene}.png"
            if _ppc_plot(tree, ds, scene, out / fname):
                cov = json.loads((out / fname).with_suffix(".json").read_text())
                figs.append(
                    f'<figure><img src="{fname}" alt="{html.escape(scene)} {law}">'
                    f"<figcaption>{law} law: {100 * cov['coverage90']:.0f} % of {cov['n']} "
                    "observations inside their 90 % predictive band</figcaption></figure>"
                )
        if figs:
            sections.append((_SCENE_TITLES[scene], "".join(figs)))
    sections.append(("Posterior predictive checks", _ppc_section(runs, out)))
    diag_rows = []
    for n, t in runs.items():
        d = fit.diagnostics(t)
        warn = "; ".join(fit.diagnostic_warnings(d)) or "all pass"
        diag_rows.append(
            [n, f"{d['max_r_hat']:.3f}", f"{d['min_ess_bulk']:.0f}", d["divergences"], warn]
        )
    sections.append(
        ("Diagnostics", table(["law", "max R-hat", "min ESS", "divergences", "verdict"], diag_rows))
    )
    if forward_results:
        plot_error_vs_time(forward_results, out / "forward_error_vs_time.png")
        plot_error_curve(forward_results, out / "forward_error_curve.png")
        sections += [(f"Numerics: {h}", b) for h, b in forward_section(forward_results)]
    prov = [
        ["evertcal", first.attrs.get("evertcal_version", "")],
        ["data", first.attrs.get("data_source", "")],
        ["data SHA-256", first.attrs.get("data_sha256", "")],
        ["created (UTC)", first.attrs.get("created_utc", "")],
        ["python", platform.python_version()],
    ] + [[pkg, version(pkg)] for pkg in ("numpy", "scipy", "pymc", "pytensor", "arviz", "nutpie")]
    for n, t in runs.items():
        prov.append([f"settings ({n})", t.attrs.get("settings", "")])
        prov.append([f"sampler ({n})", t.attrs.get("sampler", "")])
    sections.append(("Provenance", table(["item", "value"], prov, left=2)))
    index = out / "index.html"
    index.write_text(page("evertcal: calibration report", sections))
    return index
