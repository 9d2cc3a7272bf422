"""The validation report of a calibration: one HTML page a researcher can put in a paper.

Built from saved runs (:mod:`evertcal.calib.fit`) and the data they were fitted
to. Sections, in order:

- Data: rows per scene and the rows each term left out.
- One section per scene that has data (none for a scene without): the
  deflection sweeps (tip deflection against the swept load, length or
  pressure, per material x construction: the data, the 50 % and 90 % posterior
  bands of the typical specimen's curve, the theoretical collapse line and the
  observed collapse steps), the profile and the obstacle (marker deflections
  against the distance from the tip, with the modelled curves and bands).
- Parameters: the posterior of every key parameter; the effective modulus per
  material and the nylon's ratio to its tensile modulus against the seed's
  25 %; the collapse factors and displacement thresholds against the seed.
- Model comparison of the two collapse laws (PSIS-LOO), when two runs are given.
- Collapse probability: P(collapse) maps over load x length with the
  allowable contour, and the predictions and allowables at the seed's conditions.
- Diagnostics: R-hat, ESS, divergences, rank plots, posterior predictive checks.
- Validation against the seed: each number the seed reports beside the same
  number computed here from the data, with the difference.
- Numerics: the forward model's error-against-run-time table and the stability checks.
- Provenance: versions, settings, data hash, dates.

The typical specimen of a group has the group's modulus ``modulus[m]`` and
wrinkle scale s = smoothmax(1, collapse_factor[m, c]) = 1 + 0.005 softplus((f - 1) / 0.005),
so its tip deflection is ``forward.tip_deflection(Q, L, p s, R, t, E)``.
Numbers are in mm, kPa, MPa and N, rounded by :mod:`evertcal.reports.rounding`.
"""

from __future__ import annotations

import html
import json
import platform
import warnings
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from ..calib.draws import group_factor, has_collapse, smoothmax1, specimen_factor
from . import plots
from .forward_report import forward_section, plot_error_curve, plot_error_vs_time
from .html import Figures, page, table
from .rounding import format_interval, format_pm

__all__ = [
    "ALPHA",
    "SCENE_TITLES",
    "SECTION_TITLES",
    "seed_conditions",
    "seed_predictions",
    "seed_validation_rows",
    "write_report",
]

SCENE_TITLES = {
    "load_sweep": "Load sweep",
    "length_sweep": "Length sweep",
    "pressure_sweep": "Pressure sweep",
    "profile": "Profile",
    "obstacle": "Obstacle",
}
"""The heading of each scene's section."""
SECTION_TITLES = {
    "data": "Data",
    "parameters": "Parameters",
    "comparison": "Model comparison",
    "probability": "Collapse probability",
    "diagnostics": "Diagnostics",
    "validation": "Validation against the seed",
    "numerics": "Numerics",
    "provenance": "Provenance",
}
"""The headings of the sections that do not belong to one scene."""
ALPHA = 0.05
"""Accepted probability of collapse of the allowables and of the maps' contour."""
MAX_DRAWS = 400  # posterior draws behind each band, map and prediction (a fixed subset)
GRID = 120  # points of each modelled curve
MAP_GRID = 70  # points per axis of a probability map

# swept variable of each sweep scene: name, factor to display units, axis label
_SWEPT = {
    "load_sweep": ("load", 1.0, "tip load, N"),
    "length_sweep": ("length", 1e3, "length, mm"),
    "pressure_sweep": ("pressure", 1e-3, "pressure, kPa"),
}
_SWEEP_SCENES = tuple(_SWEPT)
# display units of fit.summary's units: factor and symbol
_DISPLAY = {"Pa": (1e-6, "MPa"), "m": (1e3, "mm"), "rad": (1.0, "rad"), "1": (1.0, "")}
_SEED_CONSTRUCTIONS = ("everted", "straight")


def _mpl():
    import matplotlib

    matplotlib.use("Agg")


def _esc(x) -> str:
    return html.escape(str(x))


def _pm_si(mean: float, sd: float, unit: str) -> str:
    k, sym = _DISPLAY.get(unit, (1.0, unit))
    return format_pm(mean * k, sd * k, unit=sym)


def _interval_si(lo: float, hi: float, sd: float, unit: str) -> str:
    k, sym = _DISPLAY.get(unit, (1.0, unit))
    return format_interval(lo * k, hi * k, sd * k, unit=sym)


def _mean_se(x) -> tuple[float, float]:
    """Mean and its standard error.

    The error is inf for a single value (nothing measures its spread) and exactly 0 when
    the values agree to rounding (for example every sweep collapsing at the same step).
    """
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return float(x.mean()), np.inf
    sd = float(x.std(ddof=1))
    if sd <= 1e-9 * float(np.max(np.abs(x))):
        return float(x.mean()), 0.0
    return float(x.mean()), sd / np.sqrt(x.size)


def _fmt_mean(mean: float, se: float, unit: str = "") -> str:
    """``mean ± se``; values that all agree are written as such, not as an exact ``± 0``."""
    if se == 0:
        return f"{mean:.4g} {unit} (all equal)".replace("  ", " ")
    return format_pm(mean, se, unit=unit)


# --------------------------------------------------------------------------- data access


def _strs(ds, name: str) -> np.ndarray:
    return ds[name].values.astype(str)


def _scenes(ds) -> list[str]:
    present = set(_strs(ds, "scene"))
    return [s for s in SCENE_TITLES if s in present]


def _groups(ds, mask=None) -> list[tuple[str, str]]:
    mat, con = _strs(ds, "material"), _strs(ds, "construction")
    if mask is None:
        mask = np.ones(mat.size, dtype=bool)
    return sorted(set(zip(mat[mask], con[mask], strict=True)))


def _tensile(ds, material: str) -> float | None:
    """The tensile modulus of a material from the data's materials table, else the seed's."""
    if "tensile_modulus" in ds:
        v = ds["tensile_modulus"].values[_strs(ds, "material") == material]
        v = v[np.isfinite(v)]
        if v.size:
            return float(v[0])
    from evertcal.datasets.seed import reported_value

    try:
        return reported_value("tensile_modulus", material=material)
    except KeyError:
        return None


def _flat(da, index) -> np.ndarray:
    v = np.asarray(da.transpose("chain", "draw", ...).values, dtype=float)
    v = v.reshape(-1, *v.shape[2:])
    return v[index]


def _draw_index(post, max_draws: int = MAX_DRAWS, seed: int = 0) -> np.ndarray:
    n = post.sizes["chain"] * post.sizes["draw"]
    if n <= max_draws:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=max_draws, replace=False))


def _typical(tree, material: str, construction: str) -> tuple[np.ndarray, np.ndarray]:
    """Draws of the typical specimen's modulus E (Pa) and wrinkle scale s of a group."""
    post = tree["posterior"]
    idx = _draw_index(post)
    E = _flat(post["modulus"].sel(material=material), idx)
    cf = group_factor(post.to_dataset(), material, construction, idx)
    return E, (np.ones(E.size) if cf is None else smoothmax1(cf))


def _fixed(ds, rows: np.ndarray, name: str) -> float:
    v = ds[name].values[rows]
    v = v[np.isfinite(v)]
    return float(np.median(v))


# --------------------------------------------------------------------------- scene sections


def _sweep_section(tree, ds, scene: str, out: Path, figs: Figures, run_name: str) -> str:
    from evertcal.datasets import collapse_intervals

    from evertcal import forward

    var, k, xlabel = _SWEPT[scene]
    scene_rows = _strs(ds, "scene") == scene
    mat, con = _strs(ds, "material"), _strs(ds, "construction")
    collapsed = ds["collapsed"].values.astype(bool)
    y = ds["tip_deflection"].values
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # irregular sweeps warn at load time already
        ci = collapse_intervals(ds)
    ci_scene = _strs(ci, "scene") == scene
    panels, rows_out = [], []
    for m, c in _groups(ds, scene_rows):
        group = scene_rows & (mat == m) & (con == c)
        held = group & ~collapsed & np.isfinite(y)
        if not held.any():
            continue
        cond = {n: _fixed(ds, group, n) for n in ("load", "length", "pressure", "radius")}
        t = _fixed(ds, group, "thickness")
        Q, L, p, R = cond["load"], cond["length"], cond["pressure"], cond["radius"]
        theory = {
            "load": forward.collapse_load(L, p, R),
            "length": forward.collapse_length(Q, p, R),
            "pressure": forward.collapse_pressure(Q, L, R),
        }[var]
        sweeps = ci_scene & (_strs(ci, "material") == m) & (_strs(ci, "construction") == c)
        hit = sweeps & ci["outcome"].values
        cx = ci["collapsed"].values[hit]
        cy = ci["tip_deflection_held"].values[hit]
        xo = ds[var].values[held]
        lo = float(min(xo.min(), np.min(cx, initial=np.inf), theory))
        hi = float(max(xo.max(), np.max(cx, initial=0.0), theory))
        if var == "load":
            grid = np.linspace(0.0, 1.08 * hi, GRID)
        elif var == "length":
            grid = np.linspace(0.5 * lo, 1.08 * hi, GRID)
        else:
            grid = np.linspace(0.85 * lo, 1.02 * hi, GRID)
        E, s = _typical(tree, m, c)
        args = {"load": Q, "length": L, "pressure": p}
        args[var] = grid[None, :]
        p_eff = args["pressure"] * s[:, None]
        yd = forward.tip_deflection(args["load"], args["length"], p_eff, R, t, E[:, None])
        spec_codes = np.unique(_strs(ds, "specimen")[held], return_inverse=True)[1]
        panels.append(
            {
                "title": f"{m}, {c}",
                "x_obs": xo * k,
                "y_obs": y[held] * 1e3,
                "specimen": spec_codes,
                "x": grid * k,
                "bands": plots.bands(yd * 1e3),
                "theory": float(theory) * k,
                "collapse_x": cx[np.isfinite(cy)] * k,
                "collapse_y": cy[np.isfinite(cy)] * 1e3,
            }
        )
        unit = {"load": "N", "length": "mm", "pressure": "kPa"}[var]
        n_sweeps = int(sweeps.sum())
        mean_c = _mean_se(cx * k) if cx.size else None
        rows_out.append(
            [
                f"{m}, {c}",
                int(np.unique(_strs(ds, "specimen")[group]).size),
                int(held.sum()),
                f"{theory * k:.4g} {unit}",
                f"{int(hit.sum())} of {n_sweeps}",
                _fmt_mean(*mean_c, unit=unit) if mean_c else "-",
            ]
        )
    if not panels:
        return '<p class="note">No held steps with a tip deflection in this scene.</p>'
    name = f"sweep_{scene}.png"
    plots.sweep_figure(panels, xlabel, SCENE_TITLES[scene], out / name)
    fixed = {"load_sweep": "length and pressure", "length_sweep": "load and pressure"}.get(
        scene, "load and length"
    )
    text = table(
        [
            "group",
            "specimens",
            "held steps",
            "theoretical collapse",
            "sweeps collapsed",
            "collapse step, mean ± s.e.",
        ],
        rows_out,
    )
    return text + figs.figure(
        name,
        f"{SCENE_TITLES[scene]}: measured tip deflections (points, one line per specimen); the "
        f"typical specimen's posterior median with its 50 % and 90 % bands ({run_name} run; "
        f"modulus[m] and wrinkle scale smoothmax(1, collapse_factor[m, c]), at the sweep's "
        f"median {fixed}); the theoretical collapse (dashed: Q L = pi p R^3) and each "
        "sweep's collapse step (triangle, at its last held deflection).",
    )


def _profile_section(tree, ds, out: Path, figs: Figures, run_name: str) -> str:
    from evertcal import forward

    scene_rows = _strs(ds, "scene") == "profile"
    mat, con = _strs(ds, "material"), _strs(ds, "construction")
    ok = (
        scene_rows
        & ~ds["collapsed"].values.astype(bool)
        & np.isfinite(ds["position"].values)
        & np.isfinite(ds["deflection"].values)
        & np.isfinite(ds["load"].values)
    )
    keys = ("length", "load", "pressure", "radius", "thickness")
    panels = []
    for m, c in _groups(ds, ok):
        group = ok & (mat == m) & (con == c)
        conds = sorted(
            {tuple(round(float(ds[n].values[i]), 9) for n in keys) for i in np.flatnonzero(group)}
        )
        E, s = _typical(tree, m, c)
        curves = []
        for L, Q, p, R, t in conds:
            sel = group.copy()
            for n, v in zip(keys, (L, Q, p, R, t), strict=True):
                sel &= np.isclose(ds[n].values, v, rtol=1e-9, atol=0)
            x = np.linspace(0.0, L, 60)
            yd = forward.deflection_profile(x[None, :], Q, L, p * s[:, None], R, t, E[:, None])
            curves.append(
                {
                    "label": f"L = {L * 1e3:.0f} mm, Q = {Q:.3g} N",
                    "x_obs": ds["position"].values[sel] * 1e3,
                    "y_obs": ds["deflection"].values[sel] * 1e3,
                    "x": x * 1e3,
                    "bands": plots.bands(yd * 1e3),
                }
            )
        panels.append({"title": f"{m}, {c}", "curves": curves})
    if not panels:
        return '<p class="note">No marker deflections of a held tube in this scene.</p>'
    plots.profile_figure(panels, "Profile: marker deflections", out / "profile.png")
    return figs.figure(
        "profile.png",
        "Profile: measured marker deflections (points) against the distance from the tip, "
        "per beam length, with the typical specimen's posterior median and its 50 % and 90 % "
        f"bands at the known tip load ({run_name} run).",
    )


def _obstacle_section(tree, ds, out: Path, figs: Figures, run_name: str) -> str:
    from evertcal.calib.model import prepare

    from evertcal import forward

    data = prepare(ds)
    ob = data.obstacle
    post = tree["posterior"]
    mat, con = _strs(ds, "material"), _strs(ds, "construction")
    spec_all = _strs(ds, "specimen")
    idx = _draw_index(post)
    panels: dict[tuple[str, str], dict] = {}
    n_modelled = 0
    numbers: dict[str, int] = {}

    def spec_no(spec: str) -> int:
        """A specimen's number within its group (1, 2, ...), for the legends."""
        i = int(np.flatnonzero(spec_all == spec)[0])
        group = (mat == mat[i]) & (con == con[i]) & (_strs(ds, "scene") == "obstacle")
        same = list(dict.fromkeys(spec_all[group]))
        return numbers.setdefault(spec, same.index(spec) + 1)

    if ob and "obstacle_load" in post and post.sizes.get("obstacle_step") == ob["n_steps"]:
        for j in range(ob["n_steps"]):
            spec = data.specimens[ob["step_spec"][j]]
            first = int(np.flatnonzero(spec_all == spec)[0])
            m, c = mat[first], con[first]
            Q = _flat(post["obstacle_load"].isel(obstacle_step=j), idx)
            if "specimen_log_modulus" in post:
                E = np.exp(_flat(post["specimen_log_modulus"].sel(specimen=spec), idx))
            else:
                E = _flat(post["modulus"].sel(material=m), idx)
            f = specimen_factor(post.to_dataset(), spec, idx)
            s = np.ones(Q.size) if f is None else smoothmax1(f)
            L, p = ob["length"][j], ob["pressure"][j]
            R, t = ob["radius"][j], ob["thickness"][j]
            x = np.linspace(0.0, L, 60)
            yd = forward.deflection_profile(
                x[None, :], Q[:, None], L, p * s[:, None], R, t, E[:, None]
            )
            sel = ob["step"] == j
            panel = panels.setdefault((m, c), {"title": f"{m}, {c}", "curves": [], "straight": []})
            panel["curves"].append(
                {
                    "label": f"specimen {spec_no(spec)}: tip at {ob['imposed'][j] * 1e3:.0f} mm",
                    "x_obs": ob["x"][sel] * 1e3,
                    "y_obs": ob["y"][sel] * 1e3,
                    "x": x * 1e3,
                    "bands": plots.bands(yd * 1e3),
                }
            )
            n_modelled += 1
    buckled = (
        (_strs(ds, "scene") == "obstacle")
        & ds["collapsed"].values.astype(bool)
        & np.isfinite(ds["position"].values)
        & np.isfinite(ds["deflection"].values)
    )
    steps = ds["step"].values
    for spec, step in dict.fromkeys(zip(spec_all[buckled], steps[buckled], strict=True)):
        sel = buckled & (spec_all == spec) & (steps == step)
        i = int(np.flatnonzero(sel)[0])
        m, c = mat[i], con[i]
        L, tip = float(ds["length"].values[i]), float(ds["tip_deflection"].values[i])
        panel = panels.setdefault((m, c), {"title": f"{m}, {c}", "curves": [], "straight": []})
        panel["straight"].append(
            {
                "label": f"specimen {spec_no(spec)}, buckled at {tip * 1e3:.0f} mm: straight line",
                "x_obs": ds["position"].values[sel] * 1e3,
                "y_obs": ds["deflection"].values[sel] * 1e3,
                "x": np.array([0.0, L]) * 1e3,
                "y": np.array([tip, 0.0]) * 1e3,
            }
        )
    if not panels:
        return '<p class="note">No obstacle markers in these data.</p>'
    plots.profile_figure(
        [panels[g] for g in sorted(panels)], "Obstacle: marker deflections", out / "obstacle.png"
    )
    return figs.figure(
        "obstacle.png",
        f"Obstacle: measured marker deflections (points) for {n_modelled} imposed tip "
        "displacements, each with its specimen's modelled curve (posterior median, 50 % and "
        f"90 % bands, {run_name} run), whose unknown tip load is inferred with the rest; "
        "squares: markers of buckled tubes, with the straight line from the imposed tip to the "
        "root that models them.",
    )


# --------------------------------------------------------------------------- parameters

_SEED_REF = {
    "modulus_ratio[nylon]": "0.25 (Discussion: E_model = .25 E_longitudinal)",
    "collapse_factor[LDPE,everted]": "0.79 (Discussion: everted LDPE at 79 %)",
    "collapse_factor[nylon,everted]": "0.86 (Discussion: everted nylon at 86 %)",
    "collapse_factor[LDPE,straight]": "1.10 (Discussion: straight LDPE at 110 %)",
    "collapse_factor[nylon,straight]": "1.07 (Discussion: straight nylon at 107 %)",
}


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
    rows = []
    for p, v in summary.items():
        rows.append(
            [
                p,
                _pm_si(v["mean"], v["sd"], v["unit"]),
                _interval_si(v["q05"], v["q95"], v["sd"], v["unit"]),
                f"{v['r_hat']:.3f}",
                f"{v['ess_bulk']:.0f}",
                *([_truth_value(truth, p)] if truth else []),
                _SEED_REF.get(p, ""),
            ]
        )
    head = ["parameter", "mean ± sd", "90 % interval", "R-hat", "bulk ESS"]
    head += ["generator truth"] if truth else []
    return f"<h3>{_esc(name)} law: every key parameter</h3>" + table([*head, "seed"], rows)


def _seed_collapse(material: str, construction: str) -> list[tuple[str, float]]:
    """The seed's collapse numbers of a group as collapse factors, labelled by source."""
    from evertcal.datasets.seed import implied_collapse_factors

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


def _seed_displacement(material: str, construction: str) -> list[tuple[str, float]]:
    from evertcal.datasets.seed import reported

    df = reported(si=True)
    hit = df[
        (df["quantity"] == "collapse_displacement")
        & (df["material"] == material)
        & (df["construction"] == construction)
    ]
    names = {"load_sweep": "load", "length_sweep": "length", "pressure_sweep": "pressure"}
    pairs = zip(hit["scene"], hit["value"], strict=True)
    return [(f"seed, {names.get(s, s)} sweep", float(v)) for s, v in pairs]


def _q5(x) -> list[float]:
    return [float(v) for v in np.quantile(x, plots.BAND_QUANTILES)]


def _parameters_section(runs: dict, ds, truth, out: Path, figs: Figures) -> str:
    from evertcal.calib import fit

    groups = _groups(ds)
    materials = sorted({m for m, _ in groups})
    parts = []
    # effective modulus and the nylon ratio
    first_name, first = next(iter(runs.items()))
    post = first["posterior"]
    rows, fig_rows = [], []
    for m in materials:
        E = post["modulus"].sel(material=m).values.reshape(-1)
        tensile = _tensile(ds, m)
        ratio = E / tensile if tensile else None
        refs = [(f"tensile {tensile / 1e6:.0f} MPa", tensile / 1e6)] if tensile else []
        seed_ratio = ""
        if m == "nylon" and tensile:
            from evertcal.datasets.seed import reported_value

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
        + f'<p class="note">From the {_esc(first_name)} run. The seed finds the nylon\'s '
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
            seed = _seed_collapse(m, c)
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
                seed_d = _seed_displacement(m, c)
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


def _comparison_section(comparison: dict) -> str:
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
        f"<b>{_esc(best)}</b> law is {verdict} preferred over the {_esc(other)} law on these "
        f"data.{note}</p>"
    )


# --------------------------------------------------------------------------- collapse probability


def seed_conditions(ds, material: str) -> dict:
    """The seed's nominal conditions (SI) for predictions: Q, L, p, and R, t from the data.

    The load, length and pressure are the seed's (0.155 N, 0.357 m, 10.34 kPa); the
    radius and wall thickness are the medians of the material's rows in ``ds``.
    """
    from evertcal.datasets.seed import reported_value

    rows = _strs(ds, "material") == material
    return {
        "load": reported_value("load"),
        "length": reported_value("length"),
        "pressure": reported_value("pressure"),
        "radius": _fixed(ds, rows, "radius"),
        "thickness": _fixed(ds, rows, "thickness"),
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
    from evertcal.calib import predict

    out = []
    for law, tree in runs.items():
        for m, c in _groups(ds):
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
        '<p class="note">Outside the calibrated range: ' + _esc("; ".join(flags)) + "</p>"
        if flags
        else ""
    )
    return (
        f"<h3>At the seed's conditions ({_esc(cond)})</h3>"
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


def _probability_section(runs: dict, ds, out: Path, figs: Figures, predictions, alpha) -> str:
    from evertcal.calib import predict

    from evertcal import forward

    parts = []
    p_run = _fixed(ds, np.ones(ds.sizes["obs"], dtype=bool), "pressure")
    L_all = ds["length"].values
    Q_all = ds["load"].values[np.isfinite(ds["load"].values)]
    L_grid = np.linspace(0.5 * np.nanmin(L_all), 1.3 * np.nanmax(L_all), MAP_GRID)
    for law, tree in runs.items():
        panels = []
        for m, c in _groups(ds):
            rows = (_strs(ds, "material") == m) & (_strs(ds, "construction") == c)
            R, t = _fixed(ds, rows, "radius"), _fixed(ds, rows, "thickness")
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


# --------------------------------------------------------------------------- diagnostics


def _ppc_groups(tree, ds, scene: str):
    """Observed and replicated deflections (mm) of one scene, grouped by material x construction."""
    from evertcal.calib.model import prepare

    var = {"profile": "marker", "obstacle": "obstacle_marker"}.get(scene, "tip")
    if var not in tree["posterior_predictive"]:
        return None
    data = prepare(ds)
    term = {"tip": data.tip, "marker": data.profile, "obstacle_marker": data.obstacle}[var]
    if not term:
        return None
    rows = term["obs"]
    keep = _strs(ds, "scene")[rows] == scene
    rep = tree["posterior_predictive"][var].values.reshape(-1, len(rows))
    if not keep.any() or rep.shape[1] != len(rows):
        return None
    rep = rep[:, keep] * 1e3
    obs = term["y"][keep] * 1e3
    lo, med, hi = np.quantile(rep, [0.05, 0.5, 0.95], axis=0)
    mats = _strs(ds, "material")[rows][keep]
    cons = _strs(ds, "construction")[rows][keep]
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
    from evertcal.calib.fit import KEY_PARAMETERS

    post = tree["posterior"]
    skip = {"modulus_ratio"}  # a fixed multiple of modulus: the same ranks
    return [v for v in KEY_PARAMETERS if v in post and v not in skip]


def _diagnostics_section(runs: dict, ds, out: Path, figs: Figures) -> str:
    import arviz as az
    from evertcal.calib import fit, ppc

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
    for scene in _scenes(ds):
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
            parts.append(f"<h4>{_esc(SCENE_TITLES[scene])}</h4>" + "".join(scene_figs))
    return "".join(parts)


# --------------------------------------------------------------------------- validation


def _parse_at(at: str) -> tuple[str, float] | None:
    """``"length=0.254 m"`` -> ("length", 0.254) in SI; ``"buckled=1"`` -> ("buckled", 1)."""
    if not at or at == "all":
        return None
    key, _, text = at.partition("=")
    if key == "buckled":
        return key, float(text)
    from evertcal.datasets.schema import registry

    return key, float(registry().Quantity(text).to_base_units().magnitude)


def _rows_of(ds, scene: str, material: str, construction: str) -> np.ndarray:
    mask = (
        _strs(ds, "scene") == scene
        if scene != "all"
        else np.isin(_strs(ds, "scene"), _SWEEP_SCENES)
    )
    if material not in ("", "all"):
        mask &= _strs(ds, "material") == material
    if construction not in ("", "all"):
        mask &= _strs(ds, "construction") == construction
    return mask


def _tensile_per_row(ds, rows: np.ndarray) -> np.ndarray | None:
    mats = _strs(ds, "material")[rows]
    out = np.empty(mats.size)
    for m in set(mats):
        e = _tensile(ds, m)
        if e is None:
            return None
        out[mats == m] = e
    return out


def _cond(ds, rows, names=("load", "length", "pressure", "radius", "thickness")):
    return [ds[n].values[rows] for n in names]


def _tip_mae(ds, scene, m, c):
    from evertcal import forward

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
    return (*_mean_se(err), note)


def _collapse_ratio(ds, ci, scene, m, c):
    sel = (
        np.isin(_strs(ci, "scene"), _SWEEP_SCENES)
        if scene == "all"
        else (_strs(ci, "scene") == scene)
    )
    if m not in ("", "all"):
        sel &= _strs(ci, "material") == m
    if c not in ("", "all"):
        sel &= _strs(ci, "construction") == c
    sel &= ci["outcome"].values & np.isfinite(ci["moment_fraction_collapsed"].values)
    if not sel.any():
        return None
    mf = ci["moment_fraction_collapsed"].values[sel]
    if scene == "pressure_sweep":
        ratio = 1.0 / mf  # p / p_min at the collapsed step
    else:
        ratio = mf  # Q / Q_max or L / L_max, and the collapse factor for the averages
    return (*_mean_se(ratio), f"{int(sel.sum())} sweeps, at the collapsed step")


def _collapse_displacement(ds, ci, scene, m, c, sd: bool):
    sel = (_strs(ci, "scene") == scene) & (_strs(ci, "material") == m)
    sel &= (_strs(ci, "construction") == c) & ci["outcome"].values
    y = ci["tip_deflection_held"].values[sel]
    y = y[np.isfinite(y)]
    if y.size == 0 or (sd and y.size < 2):
        return None
    if sd:
        s = float(y.std(ddof=1))
        return s, s / np.sqrt(2.0 * (y.size - 1)), f"{y.size} sweeps"
    return (*_mean_se(y), f"{y.size} sweeps, last held step")


def _profile_errors(ds, m, c, at, quantity):
    from evertcal import forward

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
        return (*_mean_se(np.abs(y[ok] - model[ok])), f"{int(ok.sum())} markers")
    if quantity == "tip_deflection_relative_error":
        model = forward.tip_deflection(Q, L, p, R, t, E)
        ok = np.isfinite(model) & (y != 0)
        return (*_mean_se(np.abs(y[ok] - model[ok]) / np.abs(y[ok])), f"{int(ok.sum())} tips")
    if quantity == "tip_slope_error" and "tip_slope" in ds:
        slope = ds["tip_slope"].values[rows]
        model = forward.tip_slope(Q, L, p, R, t, E)
        ok = np.isfinite(slope) & np.isfinite(model)
        if ok.any():
            return (*_mean_se(np.abs(slope[ok] - model[ok])), f"{int(ok.sum())} tips")
    return None


def _obstacle_steps(ds, m, c, buckled: bool):
    rows = _rows_of(ds, "obstacle", m, c)
    rows &= ds["collapsed"].values.astype(bool) if buckled else ~ds["collapsed"].values.astype(bool)
    rows &= np.isfinite(ds["position"].values) & np.isfinite(ds["deflection"].values)
    rows &= np.isfinite(ds["tip_deflection"].values)
    spec, step = _strs(ds, "specimen"), ds["step"].values
    keys = list(dict.fromkeys(zip(spec[rows], step[rows], strict=True)))
    return [rows & (spec == a) & (step == b) for a, b in keys]


def _obstacle_errors(ds, m, c, at, quantity):
    from evertcal import forward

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
        return (*_mean_se(rel), f"{len(rel)} steps; sum |error| / sum |deflection|")
    return (*_mean_se(np.concatenate(abs_err)), f"{len(abs_err)} steps")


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
    from evertcal.datasets import collapse_intervals
    from evertcal.datasets.seed import reported

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ci = collapse_intervals(ds)
    scenes = set(_scenes(ds))
    df = reported(si=True)
    out = []
    for rec in df.itertuples(index=False):
        if rec.quantity not in _VALIDATED:
            continue
        scene = rec.scene
        # the averages over all experiments ("all") are over the sweep scenes
        if not (scenes & set(_SWEEP_SCENES) if scene == "all" else scene in scenes):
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


def _maxima_table() -> str:
    from .seed_maxima import seed_maxima

    rows, worst = [], {}
    for s in seed_maxima():
        cells = [s["scene"], s["at"], f"{s['seed_m'] * 1e3:.4g} mm"]
        for law in ("comer", "seed-eq8"):
            y = s[law]
            worst[law] = max(worst.get(law, 0.0), abs(s[f"{law}_rel_diff"]))
            cells += [
                f"{y * 1e3:.4g} mm" if np.isfinite(y) else "inf (no finite maximum)",
                f"{100 * s[f'{law}_rel_diff']:+.1f} %" if np.isfinite(y) else "-",
            ]
        rows.append(cells)
    best = min(worst, key=worst.get)
    names = {
        "comer": "eq. 1 (sin 2 theta0, 'comer')",
        "seed-eq8": "eqs. 8-9 (sin theta0, 'seed-eq8')",
    }
    other = next(law for law in worst if law != best)
    verdict = (
        f"<p><b>{_esc(names[best])}</b> reproduces the seed's theoretical maximum displacements "
        f"(largest difference {100 * worst[best]:.1f} %); {_esc(names[other])} "
        + (
            "gives no finite maximum: its tip deflection grows without bound as the load "
            "approaches Q_max (a hinge forms at the root)."
            if not np.isfinite(worst[other])
            else f"differs by up to {100 * worst[other]:.1f} %."
        )
        + " The seed's maxima therefore come from its eqs. 8-9, not from eq. 1.</p>"
        if best == "seed-eq8"
        else f"<p><b>{_esc(names[best])}</b> comes closest (largest difference "
        f"{100 * worst[best]:.1f} %).</p>"
    )
    return (
        "<h3>Theoretical maximum displacement (LDPE, seed conditions, tensile modulus)</h3>"
        + table(
            ["scene", "at", "seed", "eq. 1", "eq. 1 - seed", "eqs. 8-9", "eqs. 8-9 - seed"],
            rows,
            left=2,
        )
        + verdict
    )


def _validation_section(ds) -> str:
    rows = []
    for r in seed_validation_rows(ds):
        unit = r["unit"]
        seed = f"{r['seed']:.4g} {unit}"
        if r["here"] is None:
            here, diff = "-", "-"
        else:
            here = _fmt_mean(r["here"], r["se"], unit=unit)
            diff = _fmt_mean(r["here"] - r["seed"], r["se"], unit=unit)
        group = ", ".join(x for x in (r["material"], r["construction"]) if x)
        rows.append([r["quantity"], r["scene"], group, r["at"], seed, here, diff, r["note"]])
    return (
        table(
            ["quantity", "scene", "group", "at", "seed", "here ± s.e.", "here - seed", "from"],
            rows,
            left=4,
        )
        + '<p class="note">"here": the same number computed from these data, ± its standard '
        "error over the steps, sweeps or markers it averages (± inf from a single one). Errors "
        "are of eq. 1 at the tensile modulus, as in the seed; collapse percentages are the swept "
        "variable at the collapsed step over its theoretical value, and the averages over all "
        "experiments are mean collapse factors (Q L / pi p R^3 at collapse); collapse "
        "displacements are the tip deflections at the last held step. Relative obstacle errors "
        "are sum |error| / sum |deflection| per step, a definition the seed does not state.</p>"
        + _maxima_table()
    )


# --------------------------------------------------------------------------- numerics, provenance


def _numerics_section(forward_results: dict, out: Path, figs: Figures) -> str:
    plot_error_vs_time(forward_results, out / "forward_error_vs_time.png")
    plot_error_curve(forward_results, out / "forward_error_curve.png")
    figs.register("forward_error_vs_time.png")
    figs.register("forward_error_curve.png")
    parts = []
    for heading, body in forward_section(forward_results):
        parts.append(f"<h3>{_esc(heading)}</h3>" + figs.inline(body))
    if forward_results.get("quick"):
        parts.insert(
            0,
            '<p class="note">From the quick forward benchmark (smaller sizes; the timings are '
            "indicative).</p>",
        )
    return "".join(parts)


def _version(pkg: str) -> str:
    try:
        return version(pkg)
    except PackageNotFoundError:
        return "not installed"


def _provenance_section(runs: dict, ds, extra: dict | None) -> str:
    rows = [
        ["report created (UTC)", datetime.now(UTC).isoformat(timespec="seconds")],
        ["data", ds.attrs.get("source", "")],
        ["data SHA-256", ds.attrs.get("sha256", "")],
        ["python", platform.python_version()],
    ]
    pkgs = ("evertcal", "numpy", "scipy", "xarray", "pymc", "pytensor", "arviz", "nutpie")
    rows += [[pkg, _version(pkg)] for pkg in (*pkgs, "matplotlib")]
    rows += [[k, v] for k, v in (extra or {}).items()]
    for n, t in runs.items():
        same = t.attrs.get("data_sha256", "") == ds.attrs.get("sha256", "")
        rows += [
            [f"run {n}: created (UTC)", t.attrs.get("created_utc", "")],
            [f"run {n}: evertcal", t.attrs.get("evertcal_version", "")],
            [f"run {n}: settings", t.attrs.get("settings", "")],
            [f"run {n}: sampler", t.attrs.get("sampler", "")],
            [
                f"run {n}: data SHA-256",
                t.attrs.get("data_sha256", "") + ("" if same else " (not the data above)"),
            ],
        ]
    return table(["item", "value"], rows, left=2)


# --------------------------------------------------------------------------- the page


def _data_section(runs: dict, ds) -> str:
    scenes = _scenes(ds)
    sc = _strs(ds, "scene")
    rows = []
    for s in scenes:
        sel = sc == s
        rows.append(
            [
                SCENE_TITLES[s],
                int(sel.sum()),
                int(np.unique(_strs(ds, "specimen")[sel]).size),
                ", ".join(f"{m}/{c}" for m, c in _groups(ds, sel)),
            ]
        )
    text = table(["scene", "rows", "specimens", "groups"], rows, left=1)
    first = next(iter(runs.values()))
    excluded = json.loads(first.attrs.get("excluded_rows", "{}"))
    if excluded:
        text += "<p>Left out of every term, with the reason:</p>" + table(
            ["reason", "rows"], [[k, v] for k, v in excluded.items()]
        )
    return text


def write_report(
    out: Path,
    runs: dict,
    ds,
    comparison: dict | None = None,
    forward_results: dict | None = None,
    truth: dict | None = None,
    *,
    predictions: list[dict] | None = None,
    alpha: float = ALPHA,
    embed: bool = False,
    provenance: dict | None = None,
    progress=None,
) -> Path:
    """Write ``out/index.html`` with its figures beside it (or embedded) and return its path.

    Parameters
    ----------
    out : path
        Output directory (created).
    runs : dict of str to xarray.DataTree
        The calibration runs by name (usually their collapse law), all fitted to ``ds``.
        The first one (or the LOO-preferred one, when ``comparison`` is given) draws the
        deflection bands.
    ds : xarray.Dataset
        The loaded data the runs were fitted to (:func:`evertcal.datasets.load`).
    comparison : dict, optional
        :func:`evertcal.calib.fit.compare` of the runs; computed here when two or more
        runs are given and it is not.
    forward_results : dict, optional
        :func:`evertcal.bench.forward.run` (read from ``evertcal bench forward --out``);
        the Numerics section needs it.
    truth : dict, optional
        The generator's truth of synthetic data, shown beside the posteriors.
    predictions : list of dict, optional
        Rows of the predictions table; by default computed from the runs at the seed's
        conditions (:func:`seed_conditions`).
    alpha : float
        Accepted probability of collapse of the allowables and the maps' contour.
    embed : bool
        Embed the figures in the page as data URIs (one self-contained file).
    provenance : dict, optional
        Extra provenance rows (for example the command line).
    progress : callable, optional
        Called with a short message before each section.
    """
    from evertcal.calib import fit

    if not runs:
        raise ValueError("write_report needs at least one run, got none")
    _mpl()
    say = progress or (lambda msg: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = Figures(out, embed=embed)
    if comparison is None and len(runs) >= 2:
        say("comparing the runs by PSIS-LOO")
        try:
            comparison = fit.compare(runs)
        except (ValueError, KeyError) as err:  # KeyError: runs without collapse brackets
            comparison = {"error": str(err)}
    best = (
        comparison["ranking"][0]
        if comparison and "ranking" in comparison and comparison["ranking"][0] in runs
        else next(iter(runs))
    )
    primary = runs[best]
    sections: list[tuple[str, str]] = [(SECTION_TITLES["data"], _data_section(runs, ds))]
    for scene in _scenes(ds):
        say(f"section: {SCENE_TITLES[scene]}")
        if scene in _SWEPT:
            body = _sweep_section(primary, ds, scene, out, figs, best)
        elif scene == "profile":
            body = _profile_section(primary, ds, out, figs, best)
        else:
            body = _obstacle_section(primary, ds, out, figs, best)
        sections.append((SCENE_TITLES[scene], body))
    say("section: parameters")
    sections.append((SECTION_TITLES["parameters"], _parameters_section(runs, ds, truth, out, figs)))
    if comparison and "ranking" in comparison:
        sections.append((SECTION_TITLES["comparison"], _comparison_section(comparison)))
    elif comparison:
        sections.append(
            (
                SECTION_TITLES["comparison"],
                f'<p class="note">No comparison: {_esc(comparison["error"])}</p>',
            )
        )
    # a run without collapse observations has no collapse probability: no such section
    with_collapse = {law: t for law, t in runs.items() if has_collapse(t)}
    if with_collapse:
        say("section: collapse probability")
        if predictions is None:
            predictions = seed_predictions(with_collapse, ds, alpha)
        sections.append(
            (
                SECTION_TITLES["probability"],
                _probability_section(with_collapse, ds, out, figs, predictions, alpha),
            )
        )
    say("section: diagnostics")
    sections.append((SECTION_TITLES["diagnostics"], _diagnostics_section(runs, ds, out, figs)))
    say("section: validation against the seed")
    sections.append((SECTION_TITLES["validation"], _validation_section(ds)))
    if forward_results:
        sections.append((SECTION_TITLES["numerics"], _numerics_section(forward_results, out, figs)))
    sections.append((SECTION_TITLES["provenance"], _provenance_section(runs, ds, provenance)))
    index = out / "index.html"
    index.write_text(page("evertcal: calibration report", sections), encoding="utf-8")
    return index
