"""The validation report of a calibration: one HTML page a researcher can put in a paper.

Built from saved runs (:mod:`evertcal.calib.fit`) and the data they were fitted
to. Sections, in order:

- Data: rows per scene and the rows each term left out.
- Physics of each run: loads (tip load; self-weight on with its w, or neglected),
  geometry, error models (noise groups; errors in variables) and discrepancy, one
  row per run (:mod:`evertcal.reports.sections_physics`).
- One section per scene that has data (none for a scene without): the
  deflection sweeps (tip deflection against the swept load, length or
  pressure, per material x construction: the data, the 50 % and 90 % posterior
  bands of the typical specimen's curve, the theoretical collapse line and the
  observed collapse steps), the profile and the obstacle (marker deflections
  against the distance from the tip, with the modelled curves and bands).
- Parameters: the posterior of every key parameter; the effective modulus per
  material and the nylon's ratio to its tensile modulus against the seed's
  25 %; the collapse factors and displacement thresholds against the seed.
- Model comparison of the two collapse laws (PSIS-LOO, and exact grouped refits when given).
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

from pathlib import Path

import numpy as np

from ..calib.draws import has_collapse
from .forward_report import forward_section, plot_error_curve, plot_error_vs_time
from .html import Figures, page, table
from .report_common import SCENE_TITLES, SECTION_TITLES, SWEPT, esc
from .sections_design import design_section
from .sections_diagnostics import diagnostics_section
from .sections_parameters import comparison_section, cv_section, parameters_section
from .sections_physics import physics_section
from .sections_probability import probability_section
from .sections_scenes import data_section, obstacle_section, profile_section, sweep_section
from .sections_validation import provenance_section, validation_section
from .seed_validation import seed_validation_rows
from .validation import ALPHA, scenes_of, seed_conditions, seed_predictions

__all__ = [
    "ALPHA",
    "SCENE_TITLES",
    "SECTION_TITLES",
    "seed_conditions",
    "seed_predictions",
    "seed_validation_rows",
    "write_report",
]


def _mpl():
    import matplotlib

    matplotlib.use("Agg")


# ---------------------------------------------------------- benchmark results (numerics)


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
        f"<p><b>{esc(names[best])}</b> reproduces the seed's theoretical maximum displacements "
        f"(largest difference {100 * worst[best]:.1f} %); {esc(names[other])} "
        + (
            "gives no finite maximum: its tip deflection grows without bound as the load "
            "approaches Q_max (a hinge forms at the root)."
            if not np.isfinite(worst[other])
            else f"differs by up to {100 * worst[other]:.1f} %."
        )
        + " The seed's maxima therefore come from its eqs. 8-9, not from eq. 1.</p>"
        if best == "seed-eq8"
        else f"<p><b>{esc(names[best])}</b> comes closest (largest difference "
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


def _numerics_section(forward_results: dict, out: Path, figs: Figures) -> str:
    plot_error_vs_time(forward_results, out / "forward_error_vs_time.png")
    plot_error_curve(forward_results, out / "forward_error_curve.png")
    figs.register("forward_error_vs_time.png")
    figs.register("forward_error_curve.png")
    parts = []
    for heading, body in forward_section(forward_results):
        parts.append(f"<h3>{esc(heading)}</h3>" + figs.inline(body))
    if forward_results.get("quick"):
        parts.insert(
            0,
            '<p class="note">From the quick forward benchmark (smaller sizes; the timings are '
            "indicative).</p>",
        )
    return "".join(parts)


# --------------------------------------------------------------------------- the page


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
    designs: dict | None = None,
    cv: dict | None = None,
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
    designs : dict, optional
        Results of :func:`evertcal.calib.design.design` by goal; when given, the section
        on what to measure next shows their best candidates and utility maps.
    cv : dict, optional
        Exact grouped cross-validation of two runs
        (:func:`evertcal.calib.crossval.compare_cv`); when given, the comparison section
        shows it beside PSIS-LOO, and its preferred run draws the deflection bands.
    """
    from ..calib import fit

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
    verdict = None if cv is None else (cv.get("differing") or cv["total"])
    if verdict is not None and verdict["better"] in runs:
        best = verdict["better"]  # the exact refits over the approximation
    primary = runs[best]
    sections: list[tuple[str, str]] = [(SECTION_TITLES["data"], data_section(runs, ds))]
    sections.append((SECTION_TITLES["physics"], physics_section(runs)))
    for scene in scenes_of(ds):
        say(f"section: {SCENE_TITLES[scene]}")
        if scene in SWEPT:
            body = sweep_section(primary, ds, scene, out, figs, best)
        elif scene == "profile":
            body = profile_section(primary, ds, out, figs, best)
        else:
            body = obstacle_section(primary, ds, out, figs, best)
        sections.append((SCENE_TITLES[scene], body))
    say("section: parameters")
    sections.append((SECTION_TITLES["parameters"], parameters_section(runs, ds, truth, out, figs)))
    if comparison and "ranking" in comparison:
        body = comparison_section(comparison)
        if cv is not None:
            body += cv_section(cv)
        sections.append((SECTION_TITLES["comparison"], body))
    elif comparison:
        sections.append(
            (
                SECTION_TITLES["comparison"],
                f'<p class="note">No comparison: {esc(comparison["error"])}</p>',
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
                probability_section(with_collapse, ds, out, figs, predictions, alpha),
            )
        )
    say("section: diagnostics")
    sections.append((SECTION_TITLES["diagnostics"], diagnostics_section(runs, ds, out, figs)))
    say("section: validation against the seed")
    sections.append((SECTION_TITLES["validation"], validation_section(ds) + _maxima_table()))
    if forward_results:
        sections.append((SECTION_TITLES["numerics"], _numerics_section(forward_results, out, figs)))
    if designs:
        say("section: what to measure next")
        sections.append((SECTION_TITLES["design"], design_section(designs, out, figs)))
    sections.append((SECTION_TITLES["provenance"], provenance_section(runs, ds, provenance)))
    index = out / "index.html"
    index.write_text(page("evertcal: calibration report", sections), encoding="utf-8")
    return index
