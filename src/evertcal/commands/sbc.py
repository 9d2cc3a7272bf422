"""``evertcal sbc``: simulation-based calibration of the calibration model.

Draws parameters from the model's priors, simulates load sweeps with the
model's own likelihood, fits each with the real pipeline and checks that the
true values' ranks among the posterior draws are uniform
(:mod:`evertcal.calib.sbc`). Writes, into ``--out``, per collapse law
``sbc_<law>.json`` (every rank, p-value, coverage row and timing) and
``sbc_<law>_ecdf.png`` (the rank ECDFs with their simultaneous bands), and one
``sbc.html`` with the tables and figures. One line per replication goes to
stderr. The exit status is 1 when a check fails.

The default size runs in CI (20 replications per law of 3-4 short sweeps,
2 chains x 500 draws); ``--full`` runs 200 replications with longer chains.
"""

from __future__ import annotations

import sys
from pathlib import Path

from evertcal.jsonout import dumps
from evertcal.jsonout import write as write_json

__all__ = ["register", "write_outputs"]

CI = {"reps": 20, "draws": 500, "tune": 1000}
FULL = {"reps": 200, "draws": 1000, "tune": 1000}


def _pressure(text: str) -> float:
    import argparse

    from evertcal.units import parse

    try:
        return parse(text, "pressure", "--tensile-modulus")
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def register(sub) -> None:
    """Add the ``sbc`` subparser to the sub-parser action ``sub``."""
    p = sub.add_parser(
        "sbc",
        help="simulation-based calibration: is the inference itself calibrated?",
        description="Simulation-based calibration of the calibration model: prior draws, "
        "simulated sweeps, fits, and the ranks of the truths among the posterior draws.",
    )
    p.add_argument(
        "--law",
        choices=("load", "displacement", "both"),
        default="both",
        help="collapse law to check (default both)",
    )
    p.add_argument("--out", default="out/sbc", help="output directory (default out/sbc)")
    p.add_argument(
        "--full", action="store_true", help=f"the large run: {FULL['reps']} replications"
    )
    p.add_argument("--reps", type=int, help=f"replications per law (default {CI['reps']})")
    p.add_argument("--draws", type=int, help=f"draws per chain (default {CI['draws']})")
    p.add_argument("--tune", type=int, help=f"warm-up steps per chain (default {CI['tune']})")
    p.add_argument("--chains", type=int, default=2, help="chains per fit (default 2)")
    p.add_argument(
        "--specimens", type=int, help="specimens per construction (default 2 load, 3 displacement)"
    )
    p.add_argument(
        "--tensile-modulus",
        type=_pressure,
        help="e.g. 227MPa: infer modulus_ratio through a materials table instead of modulus",
    )
    p.add_argument("--seed", type=int, default=0, help="replication i draws from (seed, i)")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes fitting at once (compilation is single-threaded: 2 on 2 cores)",
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=0.01,
        help="family-wise false-alarm rate of the verdict, per law (default 0.01)",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=_cmd_sbc)


def _cmd_sbc(args) -> int:
    from evertcal.calib import sbc

    size = FULL if args.full else CI
    reps = args.reps if args.reps is not None else size["reps"]
    sampler = sbc.Sampler(
        draws=args.draws if args.draws is not None else size["draws"],
        tune=args.tune if args.tune is not None else size["tune"],
        chains=args.chains,
    )
    laws = ("load", "displacement") if args.law == "both" else (args.law,)
    results = {}
    executor = sbc.pool(args.workers) if args.workers > 1 else None
    try:
        for law in laws:
            extra = {} if args.specimens is None else {"specimens": args.specimens}
            design = sbc.Design.default(law, tensile_modulus=args.tensile_modulus, **extra)
            print(
                f"[sbc {law}] {reps} replications, {sampler.chains} x {sampler.draws} draws, "
                f"{args.workers} worker(s)",
                file=sys.stderr,
                flush=True,
            )
            results[law] = sbc.run(
                design,
                reps,
                seed=args.seed,
                sampler=sampler,
                workers=args.workers,
                alpha=args.alpha,
                progress=sys.stderr,
                executor=executor,
            )
    except ValueError as err:
        print(f"evertcal sbc: error: {err}", file=sys.stderr)
        return 2
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    index = write_outputs(results, Path(args.out))
    if args.json:
        print(dumps(results))
    else:
        for law, res in results.items():
            print(_text_summary(law, res))
        print(f"written to {index.resolve()}")
    return 0 if all(r["passed"] for r in results.values()) else 1


def _seconds(value) -> str:
    return "n/a" if value is None else f"{value:.0f} s"


def _text_summary(law: str, res: dict) -> str:
    lines = [
        f"{law} law: {'PASSED' if res['passed'] else 'FAILED'} "
        f"({len(res['replications'])} replications, {_seconds(res['wall_s'])}, "
        f"acceptance {res['acceptance_rate']:.2f}, {res['divergences']} divergences, "
        f"{len(res.get('low_ess_replications', []))} with ESS < {res['n_ranks'] - 1})"
    ]
    for q in res["quantities"]:
        cov = " ".join(f"{c['nominal']:.0%}->{c['empirical']:.0%}" for c in res["coverage"][q])
        lines.append(f"  {q:40s} p = {res['uniformity'][q]['p_value']:.3f}  coverage {cov}")
    lines += [f"  FAIL {f}" for f in res["failures"]]
    return "\n".join(lines)


def _ecdf_figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from evertcal.calib.sbc import ecdf_band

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


def _html(results: dict, figures: dict) -> str:
    from evertcal.reports.html import page, table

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
            f"{_seconds(res['wall_s'])}.</p>"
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
        _ecdf_figure(res, out / figures[law])
    index = out / "sbc.html"
    index.write_text(_html(results, figures), encoding="utf-8")
    return index
