"""The forward benchmark report: tables, the error-against-time plot and the error curve."""

from __future__ import annotations

from pathlib import Path

from ..jsonout import write as write_json
from .html import page, table

__all__ = ["forward_section", "plot_error_curve", "plot_error_vs_time", "read", "write"]


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_error_vs_time(results: dict, path: Path) -> None:
    """Max relative error against seconds per evaluation, one marker per method and law."""
    plt = _mpl()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    markers = {"fast": "o", "quad": "s", "ode": "^", "poly5": "D"}
    for row in results["accuracy"]:
        err = max(row["max_rel_error"], 1e-17)
        fill = "full" if row["law"] == "comer" else "none"
        ax.loglog(
            row["seconds_per_eval"],
            err,
            markers[row["method"]],
            fillstyle=fill,
            ms=8,
            label=f"{row['method']} ({row['law']})",
        )
    ax.set_xlabel("seconds per evaluation")
    ax.set_ylabel("max relative error vs 60-digit reference")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncols=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error_curve(results: dict, path: Path) -> None:
    """Relative error of ``fast`` across xi_L, against the conditioning of the problem."""
    import numpy as np

    plt = _mpl()
    c = results["error_curve"]
    dist = np.pi - np.asarray(c["xi"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for law, mk in (("comer", "o"), ("seed-eq8", "x")):
        ax.loglog(dist, np.maximum(c[law], 1e-18), mk, label=f"fast, {law}")
    ax.loglog(dist, c["condition_bound"], "k--", label="xi / (2 (pi - xi)) eps")
    ax.axhline(1e-12, color="r", lw=0.8, label="1e-12 target")
    ax.set_xlabel("pi - xi_L")
    ax.set_ylabel("relative error of h (exact results drawn at 1e-18)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}e}" if x and (abs(x) < 1e-3 or abs(x) >= 1e4) else f"{x:.{digits + 2}g}"


def _pf(ok: bool) -> tuple[str, str]:
    return ("pass", "pass") if ok else ("FAIL", "fail")


def forward_section(results: dict, img_prefix: str = "") -> list[tuple[str, str]]:
    """Report sections (heading, HTML) for the forward benchmark results."""
    acc = table(
        ["method", "law", "max rel. error", "median rel. error", "s / eval", "points", "failures"],
        [
            [
                r["method"],
                r["law"],
                _fmt(r["max_rel_error"]),
                _fmt(r["median_rel_error"]),
                _fmt(r["seconds_per_eval"]),
                r["points"],
                r["failures"],
            ]
            for r in results["accuracy"]
        ],
        left=2,
    )
    r, t = results["ratios"], results["targets"]
    ratio_rows = [
        [
            "fast vs ode, speed-up per evaluation",
            _fmt(r["fast_vs_ode_speedup"]),
            f">= {t['fast_vs_ode_speedup_min']:.0e}",
            _pf(r["fast_vs_ode_speedup"] >= t["fast_vs_ode_speedup_min"]),
        ],
        [
            f"fast over {r['n']:.0e} wrinkled configurations / np.exp",
            f"{r['fast_vs_exp_ratio']:.1f}",
            f"<= {t['fast_vs_exp_ratio_max']:.0f}",
            _pf(r["fast_vs_exp_ratio"] <= t["fast_vs_exp_ratio_max"]),
        ],
        [
            "load_from_tip_deflection / tip_deflection",
            f"{r['inverse_vs_forward_ratio']:.2f}",
            f"<= {t['inverse_vs_forward_ratio_max']:.0f}",
            _pf(r["inverse_vs_forward_ratio"] <= t["inverse_vs_forward_ratio_max"]),
        ],
    ]
    w = results.get("weight")  # absent from benchmarks saved before the self-weight path
    if w is not None:
        target = t.get("weighted_vs_weightless_ratio_max", 5.0)
        ratio = w["weighted_vs_weightless_ratio"]
        ratio_rows.append(
            [
                f"tip_deflection with self-weight / with w = 0, over {w['n']:.0e} wrinkled "
                "configurations",
                f"{ratio:.2f}",
                f"<= {target:g}",
                _pf(ratio <= target),
            ]
        )
    ratios = table(["ratio (same run)", "measured", "target", ""], ratio_rows)
    ratios += (
        f'<p class="note">np.exp over {r["n"]:.0e} values took {r["exp_seconds"] * 1e3:.2f} ms; '
        f"tip_deflection {r['fast_seconds'] * 1e3:.2f} ms; the inverse "
        f"{r['inverse_seconds'] * 1e3:.2f} ms (max round-trip error "
        f"{r['inverse_max_rel_roundtrip']:.1e}); compiled kernels: {r['numba']}.</p>"
    )
    if w is not None:
        ratios += (
            f'<p class="note">Self-weight: tip_deflection with w = 0 took '
            f"{w['weightless_seconds'] * 1e3:.2f} ms over {w['n']:.0e} configurations, with "
            f"w &gt; 0 {w['weighted_seconds'] * 1e3:.2f} ms (measured from the sagging state; "
            f"the total, {w['weighted_total_seconds'] * 1e3:.2f} ms; the tip slope, "
            f"{w['weighted_slope_seconds'] * 1e3:.2f} ms), the same root moments in both; "
            f"load average {w['loadavg_start']:.2f} to {w['loadavg_end']:.2f} on "
            f"{w['cpus']} CPUs.</p>"
        )
    seed = table(
        ["scene", "at", "seed (m)", "eq. 1, comer (m)", "eqs. 8-9 (m)", "eqs. 8-9 vs seed"],
        [
            [
                s["scene"],
                s["at"],
                f"{s['seed_m']:.4g}",
                # unbounded under eq. 1: inf, or null in a saved benchmark's strict JSON
                "inf" if s["comer"] is None else f"{s['comer']:.4g}",
                f"{s['seed-eq8']:.4g}",
                f"{100 * s['seed-eq8_rel_diff']:+.1f} %",
            ]
            for s in results["seed_maxima"]
        ],
        left=2,
    )
    seed += (
        '<p class="note">Eq. 1 as printed (sin 2 theta0) gives curvature growing like '
        "(pi - xi)^(-3/2) near collapse, so the tip deflection grows without bound as "
        "Q -> Q_max (a hinge forms at the root) and there is no finite maximum. Eqs. 8-9 as "
        "printed (sin theta0) grow only like (pi - xi)^(-1/2), which is integrable: they give "
        "a finite maximum, p L^2 h(pi) / (3 E t) with h(pi) = 2.2037, and reproduce the "
        "seed's reported maxima to the differences shown. The seed's maxima therefore come "
        "from eqs. 8-9, not from eq. 1.</p>"
    )
    stab = table(
        ["check", "n", "result"],
        [[s["check"], s["n"], _pf(s["passed"])] for s in results["stability"]],
    )
    plots = (
        f'<img src="{img_prefix}forward_error_vs_time.png" alt="error against run time">'
        f'<img src="{img_prefix}forward_error_curve.png" alt="error curve of the fast evaluator">'
    )
    sections = [
        ("Solvers: error against run time", acc + plots),
        ("Speed targets", ratios),
        ("The seed's theoretical maximum displacement", seed),
        ("Numerical stability on stiff and extreme cases", stab),
    ]
    large = _large_rotation(results)
    if large:
        sections.insert(2, ("Large rotation: the elastica's cost", large))
    return sections


def _large_rotation(results: dict) -> str:
    """The elastica rows of the benchmark (absent from benchmarks saved before them)."""
    e, w = results.get("elastica"), results.get("elastica_weight")
    rows = []
    if e is not None:
        rows.append(
            [
                f"elastica_tip / tip_deflection (small rotation), {e['n']:.0e} wrinkled "
                "configurations below Q_max",
                f"{e['elastica_vs_small_ratio']:.1f}",
                f"{e['elastica_seconds_per_eval'] * 1e6:.2f}",
                f"{e['mean_iterations']:.1f} Newton steps (max {e['max_iterations']}); length "
                f"equation residual at most {e['max_rel_residual']:.0e}",
            ]
        )
    if w is not None:
        rows.append(
            [
                f"with self-weight, measured from the sagging tube (two solves) / weightless "
                f"elastica, {w['n']:.0e} configurations",
                f"{w['weighted_vs_weightless_ratio']:.1f}",
                f"{w['weighted_seconds'] / w['n'] * 1e6:.2f}",
                f"{w['mean_evaluations']:.1f} integrations per solve (max {w['max_evaluations']})",
            ]
        )
        rows.append(
            [
                "with self-weight, the totals (one solve) / weightless elastica",
                f"{w['weighted_total_vs_weightless_ratio']:.1f}",
                f"{w['weighted_seconds_per_eval'] * 1e6:.2f}",
                "",
            ]
        )
    if not rows:
        return ""
    load = [r for r in (e, w) if r is not None]
    return table(["ratio (same run)", "measured", "µs per evaluation", "solver"], rows, left=1) + (
        '<p class="note">Each ratio is timed best of several interleaved calls in one run '
        f"(load average {min(r['loadavg_start'] for r in load):.2f} to "
        f"{max(r['loadavg_end'] for r in load):.2f} on {load[0]['cpus']} CPUs). The "
        "elastica's accuracy against an independent ODE solution is in the tests "
        "(tests/forward/test_elastica.py, test_elastica_weight.py).</p>"
    )


def read(path) -> dict:
    """The forward benchmark results saved by :func:`write` (``bench_forward.json``).

    Raises
    ------
    ValueError
        If the file cannot be read, is not JSON, or is not a forward benchmark's results.
    """
    import json

    path = Path(path)
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"--bench {path}: not a readable benchmark JSON ({err})") from None
    if not isinstance(results, dict) or "accuracy" not in results:
        raise ValueError(f"--bench {path}: not a forward benchmark (no 'accuracy' entry)")
    return results


def write(results: dict, out: Path) -> Path:
    """Write JSON, figures and index.html for the forward benchmark into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(results, out / "bench_forward.json")
    plot_error_vs_time(results, out / "forward_error_vs_time.png")
    plot_error_curve(results, out / "forward_error_curve.png")
    html = page("evertcal: forward model benchmark", forward_section(results))
    (out / "index.html").write_text(html)
    return out / "index.html"
