"""The report's data section and one section per scene: sweeps, profile, obstacle."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from ..calib.draws import draw_index, flatten, smoothmax1, specimen_factor
from . import plots
from .html import Figures, table
from .report_common import GRID, SCENE_TITLES, SWEPT, fmt_mean, mean_se
from .validation import MAX_DRAWS, groups_of, median_of, scenes_of, strs, typical_bands

__all__ = ["data_section", "obstacle_section", "profile_section", "sweep_section"]


def data_section(runs: dict, ds) -> str:
    """Rows per scene, and the rows each term left out."""
    scenes = scenes_of(ds)
    sc = strs(ds, "scene")
    rows = []
    for s in scenes:
        sel = sc == s
        rows.append(
            [
                SCENE_TITLES[s],
                int(sel.sum()),
                int(np.unique(strs(ds, "specimen")[sel]).size),
                ", ".join(f"{m}/{c}" for m, c in groups_of(ds, sel)),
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


def sweep_section(tree, ds, scene: str, out: Path, figs: Figures, run_name: str) -> str:
    """A sweep scene: data, the typical specimen's bands and the collapse steps."""
    from .. import forward
    from ..datasets import collapse_intervals

    var, k, xlabel = SWEPT[scene]
    scene_rows = strs(ds, "scene") == scene
    mat, con = strs(ds, "material"), strs(ds, "construction")
    collapsed = ds["collapsed"].values.astype(bool)
    y = ds["tip_deflection"].values
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # irregular sweeps warn at load time already
        ci = collapse_intervals(ds)
    ci_scene = strs(ci, "scene") == scene
    panels, rows_out = [], []
    for m, c in groups_of(ds, scene_rows):
        group = scene_rows & (mat == m) & (con == c)
        held = group & ~collapsed & np.isfinite(y)
        if not held.any():
            continue
        cond = {n: median_of(ds, group, n) for n in ("load", "length", "pressure", "radius")}
        t = median_of(ds, group, "thickness")
        Q, L, p, R = cond["load"], cond["length"], cond["pressure"], cond["radius"]
        theory = {
            "load": forward.collapse_load(L, p, R),
            "length": forward.collapse_length(Q, p, R),
            "pressure": forward.collapse_pressure(Q, L, R),
        }[var]
        sweeps = ci_scene & (strs(ci, "material") == m) & (strs(ci, "construction") == c)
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
        args = {"load": Q, "length": L, "pressure": p}
        args[var] = grid[None, :]
        bands = typical_bands(tree, m, c, args["load"], args["length"], args["pressure"], R, t)
        spec_codes = np.unique(strs(ds, "specimen")[held], return_inverse=True)[1]
        panels.append(
            {
                "title": f"{m}, {c}",
                "x_obs": xo * k,
                "y_obs": y[held] * 1e3,
                "specimen": spec_codes,
                "x": grid * k,
                "bands": bands,
                "theory": float(theory) * k,
                "collapse_x": cx[np.isfinite(cy)] * k,
                "collapse_y": cy[np.isfinite(cy)] * 1e3,
            }
        )
        unit = {"load": "N", "length": "mm", "pressure": "kPa"}[var]
        n_sweeps = int(sweeps.sum())
        mean_c = mean_se(cx * k) if cx.size else None
        rows_out.append(
            [
                f"{m}, {c}",
                int(np.unique(strs(ds, "specimen")[group]).size),
                int(held.sum()),
                f"{theory * k:.4g} {unit}",
                f"{int(hit.sum())} of {n_sweeps}",
                fmt_mean(*mean_c, unit=unit) if mean_c else "-",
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


def profile_section(tree, ds, out: Path, figs: Figures, run_name: str) -> str:
    """The profile scene: marker deflections against the typical specimen's bands."""
    scene_rows = strs(ds, "scene") == "profile"
    mat, con = strs(ds, "material"), strs(ds, "construction")
    ok = (
        scene_rows
        & ~ds["collapsed"].values.astype(bool)
        & np.isfinite(ds["position"].values)
        & np.isfinite(ds["deflection"].values)
        & np.isfinite(ds["load"].values)
    )
    keys = ("length", "load", "pressure", "radius", "thickness")
    panels = []
    for m, c in groups_of(ds, ok):
        group = ok & (mat == m) & (con == c)
        conds = sorted(
            {tuple(round(float(ds[n].values[i]), 9) for n in keys) for i in np.flatnonzero(group)}
        )
        curves = []
        for L, Q, p, R, t in conds:
            sel = group.copy()
            for n, v in zip(keys, (L, Q, p, R, t), strict=True):
                sel &= np.isclose(ds[n].values, v, rtol=1e-9, atol=0)
            x = np.linspace(0.0, L, 60)
            curves.append(
                {
                    "label": f"L = {L * 1e3:.0f} mm, Q = {Q:.3g} N",
                    "x_obs": ds["position"].values[sel] * 1e3,
                    "y_obs": ds["deflection"].values[sel] * 1e3,
                    "x": x * 1e3,
                    "bands": typical_bands(tree, m, c, Q, L, p, R, t, position=x[None, :]),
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


def obstacle_section(tree, ds, out: Path, figs: Figures, run_name: str) -> str:
    """The obstacle scene: marker deflections of tubes held at a tip displacement."""
    from .. import forward
    from ..calib.fit import run_settings
    from ..calib.model import prepare

    data = prepare(ds)
    ob = data.obstacle
    post = tree["posterior"]
    weighted = "settings" in tree.attrs and run_settings(tree).self_weight == "data"
    mat, con = strs(ds, "material"), strs(ds, "construction")
    spec_all = strs(ds, "specimen")
    idx = draw_index(post.sizes["chain"] * post.sizes["draw"], MAX_DRAWS, 0)
    panels: dict[tuple[str, str], dict] = {}
    n_modelled = 0
    numbers: dict[str, int] = {}

    def spec_no(spec: str) -> int:
        """A specimen's number within its group (1, 2, ...), for the legends."""
        i = int(np.flatnonzero(spec_all == spec)[0])
        group = (mat == mat[i]) & (con == con[i]) & (strs(ds, "scene") == "obstacle")
        same = list(dict.fromkeys(spec_all[group]))
        return numbers.setdefault(spec, same.index(spec) + 1)

    if ob and "obstacle_load" in post and post.sizes.get("obstacle_step") == ob["n_steps"]:
        for j in range(ob["n_steps"]):
            spec = data.specimens[ob["step_spec"][j]]
            first = int(np.flatnonzero(spec_all == spec)[0])
            m, c = mat[first], con[first]
            Q = flatten(post["obstacle_load"].isel(obstacle_step=j), idx)
            if "specimen_log_modulus" in post:
                E = np.exp(flatten(post["specimen_log_modulus"].sel(specimen=spec), idx))
            else:
                E = flatten(post["modulus"].sel(material=m), idx)
            f = specimen_factor(post.to_dataset(), spec, idx)
            s = np.ones(Q.size) if f is None else smoothmax1(f)
            L, p = ob["length"][j], ob["pressure"][j]
            R, t = ob["radius"][j], ob["thickness"][j]
            x = np.linspace(0.0, L, 60)
            w = float(ob["weight"][j]) if weighted else 0.0  # the run's own physics
            yd = forward.deflection_profile(
                x[None, :], Q[:, None], L, p * s[:, None], R, t, E[:, None], weight_per_length=w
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
        (strs(ds, "scene") == "obstacle")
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
