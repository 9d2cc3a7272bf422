"""The simulation-based calibration report: per law a JSON file and a rank-ECDF figure, one page.

Built from the results of :func:`evertcal.calib.sbc.run` (one dict per collapse law),
as ``evertcal sbc`` writes them.
"""

from __future__ import annotations

from pathlib import Path

from ..jsonout import write as write_json
from .html import page, table

__all__ = ["ecdf_figure", "page_html", "seconds", "write_outputs"]


def seconds(value) -> str:
    """A wall time in s for the tables, ``n/a`` when it was not measured."""
    return "n/a" if value is None else f"{value:.0f} s"


def ecdf_figure(res: dict, path: Path) -> None:
    """Plot one law's rank ECDFs minus uniform with their simultaneous bands, to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..calib.sbc import ecdf_band

    n_ranks = res["n_ranks"]
    labels = res["quantities"]
    n = len(res["replications"])
    # the band at the per-quantity level of the verdict: leaving it is a failure
    band = ecdf_band(n, n_ranks, alpha=res["alpha_each"])
    band95 = ecdf_band(n, n_ranks, alpha=0.05)
    ncols = min(len(labels), 3)
    nrows = -(-len(labels) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    for ax, label in zip(axes.flat, labels, strict=False):
        r = np.asarray(res["ranks"][label])
        z = band["z"]
        ecdf = (r[:, None] < np.round(z * n_ranks)[None, :]).mean(axis=0)
        ax.fill_between(z, band["lower"] - z, band["upper"] - z, step="mid", color="C0", alpha=0.15)
        ax.fill_between(
            z, band95["lower"] - z, band95["upper"] - z, step="mid", color="C0", alpha=0.25
        )
        ax.step(z, ecdf - z, where="mid", color="k", lw=1.3)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_title(f"{label}\np = {res['uniformity'][label]['p_value']:.3f}", fontsize=9)
        ax.set_xlabel("fractional rank")
        ax.set_ylabel("ECDF - uniform")
    for ax in list(axes.flat)[len(labels) :]:
        ax.set_visible(False)
    fig.suptitle(
        f"SBC, {res['settings']['collapse_law']} law: rank ECDFs, simultaneous 95 % band "
        f"(dark) and verdict band at {res['alpha_each']:.2g} (light)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def page_html(results: dict, figures: dict) -> str:
    """The HTML page of every law's tables and figures (``figures``: law -> image file)."""
    sections = [
        (
            "What this checks",
            "<p>Each replication draws every parameter from the model's priors, simulates "
            "load sweeps with the model's likelihood, loads them with the data pipeline, fits "
            "them with <code>calibrate</code> and ranks the true values among 99 thinned "
            "posterior draws. A calibrated inference gives uniform ranks and nominal interval "
            "coverage. See <code>evertcal.calib.sbc</code>.</p>",
        )
    ]
    for law, res in results.items():
        verdict = ("PASSED", "pass") if res["passed"] else ("FAILED", "fail")
        rows = []
        for q in res["quantities"]:
            u = res["uniformity"][q]
            cov = {c["nominal"]: c for c in res["coverage"][q]}
            rows.append(
                [q, f"{u['p_value']:.3f}"]
                + [
                    f"{c['empirical']:.2f} [{c['band'][0]:.2f}, {c['band'][1]:.2f}]"
                    for c in cov.values()
                ]
            )
        head = ["quantity", "uniformity p"] + [
            f"{c['nominal']:.0%} interval coverage [binomial band at {res['alpha_each']:.2g}]"
            for c in res["coverage"][res["quantities"][0]]
        ]
        ess = min(r["min_ess_bulk"] for r in res["replications"])
        info = (
            f"<p><span class='{verdict[1]}'>{verdict[0]}</span> at family-wise "
            f"alpha = {res['alpha']} (each test at {res['alpha_each']:.2g}). "
            f"{len(res['replications'])} replications; acceptance rate "
            f"{res['acceptance_rate']:.2f}; {res['divergences']} divergent transitions in "
            f"all; smallest bulk ESS of a ranked quantity {ess:.0f}, and "
            f"{len(res.get('low_ess_replications', []))} replications with a bulk ESS "
            f"below the {res['n_ranks'] - 1} ranked draws (their ranks are kept); wall time "
            f"{seconds(res['wall_s'])}.</p>"
        )
        fails = "".join(f"<li>{f}</li>" for f in res["failures"])
        body = (
            info
            + table(head, rows)
            + (f"<ul>{fails}</ul>" if fails else "")
            + f'<img src="{figures[law]}" alt="rank ECDFs, {law} law">'
        )
        sections.append((f"{law} collapse law", body))
    return page("evertcal: simulation-based calibration", sections)


def write_outputs(results: dict[str, dict], out: Path) -> Path:
    """Write each law's JSON and ECDF figure and one HTML page into ``out``; return the page."""
    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    for law, res in results.items():
        write_json(res, out / f"sbc_{law}.json")
        figures[law] = f"sbc_{law}_ecdf.png"
        ecdf_figure(res, out / figures[law])
    index = out / "sbc.html"
    index.write_text(page_html(results, figures), encoding="utf-8")
    return index
