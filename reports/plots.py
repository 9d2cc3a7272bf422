"""Figures of the calibration report, drawn with matplotlib's Agg backend into PNG files.

Every function takes numbers that are already computed and in display units
(mm, kPa, MPa, N) and writes one PNG; none of them computes physics. The
computations live in :mod:`evertcal.reports.validation` and the section modules.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = [
    "BAND_QUANTILES",
    "bands",
    "collapse_factor_figure",
    "modulus_figure",
    "pit_figure",
    "ppc_figure",
    "probability_map_figure",
    "profile_figure",
    "rank_figure",
    "sweep_figure",
    "utility_figure",
]

BAND_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
"""Quantiles of the posterior bands: the 90 % and 50 % central intervals and the median."""
_BIG = 1e12  # stands in for an infinite deflection (beyond the hinge) inside a quantile
DPI = 100


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bands(samples: np.ndarray) -> dict[float, np.ndarray]:
    """Posterior quantiles over the first axis (draws), with ``inf`` as a huge finite number.

    A draw beyond its hinge deflects without bound; as a huge finite value it
    moves the upper quantiles off the plot instead of turning them into NaN.
    """
    s = np.where(np.isinf(samples), np.sign(samples) * _BIG, samples)
    q = np.quantile(s, BAND_QUANTILES, axis=0)
    return dict(zip(BAND_QUANTILES, q, strict=True))


def _draw_bands(ax, x, b, color, label=None):
    ax.fill_between(x, b[0.05], b[0.95], color=color, alpha=0.18, lw=0)
    ax.fill_between(x, b[0.25], b[0.75], color=color, alpha=0.35, lw=0)
    ax.plot(x, b[0.5], color=color, lw=1.4, label=label)


def _grid(n: int):
    ncols = min(n, 2)
    nrows = int(np.ceil(n / ncols))
    return nrows, ncols


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)


def sweep_figure(panels: list[dict], xlabel: str, title: str, path: Path) -> None:
    """Tip deflection against the swept variable, one panel per material x construction.

    Each panel dict has ``title``; ``x_obs``, ``y_obs`` (held steps) and
    ``specimen`` (an integer per point, for the connecting lines); ``x`` and
    ``bands`` (from :func:`bands`) of the typical specimen; ``theory`` (the
    theoretical collapse value of the swept variable); ``collapse_x`` and
    ``collapse_y`` (each sweep's collapsed step, drawn at its last held deflection).
    """
    plt = _plt()
    nrows, ncols = _grid(len(panels))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.9 * nrows), squeeze=False)
    for ax, p in zip(axes.ravel(), panels, strict=False):
        _draw_bands(ax, p["x"], p["bands"], "C0", "typical specimen (median, 50 %, 90 %)")
        for sp in np.unique(p["specimen"]):
            sel = p["specimen"] == sp
            ax.plot(p["x_obs"][sel], p["y_obs"][sel], "-", color="0.6", lw=0.6)
        ax.plot(p["x_obs"], p["y_obs"], "o", ms=3, color="k", label="measured")
        if len(p["collapse_x"]):
            ax.plot(
                p["collapse_x"],
                p["collapse_y"],
                "v",
                ms=7,
                mfc="none",
                mec="C3",
                mew=1.4,
                label="collapse step",
            )
        ax.axvline(p["theory"], color="C3", ls="--", lw=1.0, label="theoretical collapse")
        top = max(float(np.max(p["y_obs"], initial=0.0)), float(np.max(p["collapse_y"], initial=0)))
        ax.set_ylim(0.0, 1.3 * top if top > 0 else 1.0)
        ax.set_xlim(float(np.min(p["x"])), float(np.max(p["x"])))
        ax.set_xlabel(xlabel)
        ax.set_ylabel("tip deflection, mm")
        ax.set_title(p["title"], fontsize=10)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels) :]:
        ax.remove()
    axes.ravel()[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=11)
    _save(fig, path)


def profile_figure(panels: list[dict], title: str, path: Path) -> None:
    """Marker deflection against distance from the tip, one panel per material x construction.

    Each panel has ``title`` and ``curves``: dicts with ``label``, ``x_obs``,
    ``y_obs``, ``x`` and ``bands`` (modelled), and optionally ``straight``
    (``x_obs``, ``y_obs``, ``x``, ``y``: a buckled step and its straight line).
    """
    plt = _plt()
    nrows, ncols = _grid(len(panels))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.9 * nrows), squeeze=False)
    for ax, p in zip(axes.ravel(), panels, strict=False):
        for i, c in enumerate(p["curves"]):
            color = f"C{i % 10}"
            _draw_bands(ax, c["x"], c["bands"], color, c["label"])
            ax.plot(c["x_obs"], c["y_obs"], "o", ms=3, color=color, mec="k", mew=0.3)
        for s in p.get("straight", []):
            ax.plot(s["x_obs"], s["y_obs"], "s", ms=3, color="0.5")
            ax.plot(s["x"], s["y"], "--", color="0.4", lw=0.9, label=s["label"])
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.set_xlabel("distance from the tip, mm")
        ax.set_ylabel("deflection, mm")
        ax.set_title(p["title"], fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(unique.values(), unique.keys(), fontsize=6.5)
    for ax in axes.ravel()[len(panels) :]:
        ax.remove()
    fig.suptitle(title, fontsize=11)
    _save(fig, path)


def modulus_figure(rows: list[dict], path: Path) -> None:
    """Posterior histograms of the effective modulus per material, with reference lines.

    ``rows``: dicts with ``material``, ``draws`` (MPa) and ``refs``, a list of
    ``(label, MPa)`` reference values (tensile modulus, the seed's 25 %).
    """
    plt = _plt()
    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 3.4), squeeze=False)
    for ax, r in zip(axes.ravel(), rows, strict=True):
        d = np.asarray(r["draws"])
        ax.hist(d, bins=40, density=True, color="C0", alpha=0.7, label="posterior")
        lo, hi = float(d.min()), float(d.max())
        pad = 0.6 * (hi - lo)
        near = [v for _, v in r["refs"] if abs(v - 0.5 * (lo + hi)) < 4 * (hi - lo)]
        ax.set_xlim(min([lo - pad, *near]), max([hi + pad, *near]))
        left, right = ax.get_xlim()
        for i, (label, value) in enumerate(r["refs"]):
            if left <= value <= right:
                ax.axvline(value, color=f"C{i + 1}", ls="--", lw=1.2, label=label)
            else:  # off the scale: say where
                arrow = "\u2192" if value > right else "\u2190"
                ax.plot([], [], " ", label=f"{label} (off scale {arrow})")
        ax.set_xlabel("effective modulus, MPa")
        ax.set_yticks([])
        ax.set_title(r["material"], fontsize=10)
        ax.legend(fontsize=7)
    _save(fig, path)


def collapse_factor_figure(rows: list[dict], path: Path, xlabel: str) -> None:
    """A forest plot: posterior intervals per group and run, with the seed's values.

    ``rows``: dicts with ``label``, ``q`` (the five :data:`BAND_QUANTILES`),
    ``run`` (colour key) and ``seed`` (list of ``(label, value)``; may be empty).
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 0.42 * len(rows) + 1.3))
    runs = list(dict.fromkeys(r["run"] for r in rows))
    marks = {}
    for i, r in enumerate(rows):
        y = len(rows) - 1 - i
        color = f"C{runs.index(r['run'])}"
        q = r["q"]
        ax.plot([q[0], q[4]], [y, y], color=color, lw=1.2)
        ax.plot([q[1], q[3]], [y, y], color=color, lw=3.5)
        ax.plot(q[2], y, "o", color=color, ms=5, label=f"posterior ({r['run']} law)")
        for j, (label, value) in enumerate(r["seed"]):
            mk = "DxPs^"[j % 5]
            ax.plot(value, y, mk, mfc="none", mec="k", ms=6, label=label)
            marks[label] = mk
    ax.set_yticks(range(len(rows)), [r["label"] for r in reversed(rows)], fontsize=8)
    ax.set_xlabel(xlabel)
    ax.grid(axis="x", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax.legend(uniq.values(), uniq.keys(), fontsize=7, loc="best")
    _save(fig, path)


def probability_map_figure(panels: list[dict], title: str, path: Path, alpha: float) -> None:
    """P(collapse) over load x length, with the ``alpha`` allowable contour.

    Each panel has ``title``, ``load`` (N, 1-D), ``length`` (mm, 1-D),
    ``probability`` (posterior mean, shape (load, length)) and ``theory``
    (the load Q_max(L) of the theoretical collapse, per length).
    """
    plt = _plt()
    nrows, ncols = _grid(len(panels))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.4 * ncols, 4.0 * nrows), squeeze=False, layout="constrained"
    )
    mesh = None
    for ax, p in zip(axes.ravel(), panels, strict=False):
        mesh = ax.pcolormesh(
            p["length"], p["load"], p["probability"], vmin=0, vmax=1, cmap="magma", shading="auto"
        )
        cs = ax.contour(
            p["length"], p["load"], p["probability"], levels=[alpha], colors="w", linewidths=1.6
        )
        ax.clabel(cs, fmt={alpha: f"P = {alpha:g}"}, fontsize=7)
        ax.plot(p["length"], p["theory"], "c--", lw=1.0, label="theory: Q L = pi p R^3")
        ax.set_ylim(float(p["load"][0]), float(p["load"][-1]))
        ax.set_xlabel("length, mm")
        ax.set_ylabel("tip load, N")
        ax.set_title(p["title"], fontsize=10)
        ax.legend(fontsize=7, loc="upper right")
    for ax in axes.ravel()[len(panels) :]:
        ax.remove()
    if mesh is not None:
        fig.colorbar(mesh, ax=axes.ravel()[: len(panels)].tolist(), label="P(collapse)")
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def rank_figure(tree, var_names: list[str], path: Path) -> None:
    """ArviZ rank plots (fractional-rank ECDF differences with a simultaneous band)."""
    import warnings

    import arviz as az

    plt = _plt()
    post = tree["posterior"]
    panels = sum(int(post[v].size // (post.sizes["chain"] * post.sizes["draw"])) for v in var_names)
    rows = int(np.ceil(panels / 4))
    before = set(plt.get_fignums())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # small runs: band computations may warn
        pc = az.plot_rank(
            tree,
            var_names=var_names,
            backend="matplotlib",
            figure_kwargs={"figsize": (13.0, 2.9 * rows)},
        )
    new = sorted(set(plt.get_fignums()) - before)
    if new:  # room between the rows for ArviZ's two-line titles
        fig = plt.figure(new[-1])
        fig.subplots_adjust(hspace=0.9, top=1 - 0.25 / rows, bottom=0.2 / rows)
        fig.savefig(path, dpi=DPI)
    else:
        pc.savefig(path, dpi=DPI)
    for n in sorted(set(plt.get_fignums()) - before):
        plt.close(n)


def ppc_figure(groups: list[dict], title: str, path: Path) -> None:
    """Observed against replicated deflections, with each replicate's 90 % band.

    ``groups``: dicts with ``label``, ``median``, ``lo``, ``hi`` and ``obs`` in mm.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    obs_all = np.concatenate([g["obs"] for g in groups])
    top = max(max(float(np.max(g["hi"])) for g in groups), float(np.max(obs_all)))
    bottom = min(min(float(np.min(g["lo"])) for g in groups), float(np.min(obs_all)), 0.0)
    for g in groups:
        ax.errorbar(
            g["median"],
            g["obs"],
            xerr=[g["median"] - g["lo"], g["hi"] - g["median"]],
            fmt="o",
            ms=3,
            alpha=0.6,
            label=g["label"],
        )
    if top > 20 * max(float(np.median(np.abs(obs_all))), 1e-9):
        # deflections near collapse span decades: linear below 5 mm, logarithmic above
        ax.set_xscale("symlog", linthresh=5.0)
        ax.set_yscale("symlog", linthresh=5.0)
    ax.plot([bottom, top], [bottom, top], "k--", lw=0.8)
    ax.set_xlabel("replicated (posterior predictive median, 90 % band), mm")
    ax.set_ylabel("observed, mm")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    _save(fig, path)


def pit_figure(pit: np.ndarray, ks_pvalue: float, title: str, path: Path) -> None:
    """Sorted PIT values against uniform quantiles, with a 95 % Kolmogorov-Smirnov band."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.4, 3.6))
    u = np.sort(pit)
    q = (np.arange(1, u.size + 1) - 0.5) / u.size
    band = 1.36 / np.sqrt(u.size)  # the asymptotic 95 % quantile of the KS statistic
    ax.fill_between(q, q - band, q + band, color="0.85", label="95 % band")
    ax.plot(q, u, "o-", ms=3, label="PIT")
    ax.plot([0, 1], [0, 1], "k--", lw=0.8)
    ax.set_xlabel("uniform quantile")
    ax.set_ylabel("sorted PIT")
    ax.set_title(f"{title}: KS p = {ks_pvalue:.2f}", fontsize=10)
    ax.legend(fontsize=7)
    _save(fig, path)


def utility_figure(panels: list[dict], ylabel: str, path: Path) -> None:
    """A design utility over the candidate grid: one panel per group and scene.

    Each panel has ``title``, ``xlabel`` and ``series``: a list of dicts with ``label``,
    ``x``, ``utility`` and ``mc_error`` (1-D, display units), drawn as lines with
    error bars (the Monte Carlo error).
    """
    plt = _plt()
    nrows, ncols = _grid(len(panels))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(5.4 * ncols, 3.8 * nrows), squeeze=False, layout="constrained"
    )
    for ax, p in zip(axes.ravel(), panels, strict=False):
        for s in p["series"]:
            ax.errorbar(
                s["x"],
                s["utility"],
                yerr=s["mc_error"],
                marker="o",
                ms=3,
                lw=1.2,
                capsize=2,
                label=s["label"],
            )
        ax.set_xlabel(p["xlabel"])
        ax.set_ylabel(ylabel)
        ax.set_title(p["title"], fontsize=10)
        if any(s["label"] for s in p["series"]):
            ax.legend(fontsize=7)
    for ax in axes.ravel()[len(panels) :]:
        ax.remove()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
