"""``evertcal demo``: the main job on the bundled defaults, ending in the validation report.

Six stages: load the bundled data, calibrate under both collapse laws, compare
them by PSIS-LOO (and by exact grouped refits, kfold:5, where PSIS-LOO's Pareto
k says it is unreliable, so that no verdict rests on it), predict at the seed's
conditions, rank candidate tubes at the seed's tube sizes
(:mod:`evertcal.calib.design`), and run the quick forward benchmark (saved as
``bench_forward.json`` in ``--out``) whose results the report shows in its
Numerics section. The demo ends with what to measure next: the best three
candidates for deciding the collapse law and for the allowable load.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..jsonout import write as write_json
from ..sampling import TUNE
from .calibrate import cv_lines, print_summary

CV = "kfold:5"
"""The demo's grouped cross-validation, where PSIS-LOO is unreliable: 5 refits per law."""

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``demo`` subparser to ``sub``."""
    p = sub.add_parser("demo", help="the main job on the bundled defaults, with its report")
    p.add_argument("--out", default="out/report", help="report directory (default out/report)")
    p.add_argument(
        "--fast", action="store_true", help="two chains instead of four, for a quick look"
    )
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from ..bench import forward as bench_forward
    from ..calib import adequacy, crossval, fit
    from ..calib.model import COLLAPSE_LAWS, Settings
    from ..datasets import default_truth, load_default
    from ..reports import forward_report
    from ..reports.calibration_report import ALPHA, seed_predictions, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_stages = 6

    def stage(i, text):
        print(f"[{i}/{n_stages}] {text}", file=sys.stderr, flush=True)

    def note(text):
        print(f"      {text}", file=sys.stderr, flush=True)

    stage(1, "loading and validating the bundled synthetic seed dataset")
    ds = load_default()
    scenes = ", ".join(sorted(set(ds["scene"].values.astype(str).tolist())))
    note(f"{ds.sizes['obs']} rows; scenes: {scenes}")
    # --fast: the quick-look choice of `evertcal bench inference`. The approximations
    # (Laplace, ADVI) misjudge the collapse scatter and P(collapse) near the collapse load
    # by 0.1-0.3; two nutpie chains were within 0.05 sd of the reference at about 60 % of
    # the default run's time (measured at 1000 warm-up steps; 300 left nutpie unadapted).
    # Both take the warm-up measured for calibrate (evertcal.sampling.TUNE).
    draws, tune, chains = (1000, TUNE, 2) if args.fast else (1000, TUNE, 4)
    runs = {}
    for law in COLLAPSE_LAWS:
        stage(2, f"calibrating under the {law} collapse law ({chains} chains x {draws} draws)")
        tree = fit.calibrate(
            ds, Settings(collapse_law=law), draws=draws, tune=tune, chains=chains, progress=False
        )
        path = fit.save_run(tree, out / f"run_{law}.nc")
        runs[law] = tree
        note(f"run written to {path}")
        for w in fit.diagnostic_warnings(fit.diagnostics(tree)):
            note(f"WARNING ({law}): {w}")
        for w in adequacy.misfit_warnings(tree):
            note(f"WARNING ({law}): {w}")
    stage(3, "comparing the collapse laws")
    comparison = fit.compare(runs)
    second = comparison["ranking"][1]
    diff, dse = comparison["elpd_diff"][second], comparison["dse"][second]
    clear = abs(diff) > 2 * dse
    note(
        f"ranking: {comparison['ranking']} (elpd difference {diff:.2f} +- {dse:.2f}: "
        + ("clear" if clear else "within 2 standard errors, not a clear preference")
        + f"; max Pareto k {max(comparison['pareto_k_max'].values()):.2f})"
    )
    # PSIS-LOO is an approximation: say when it is unreliable, and how to check by refitting
    rec = crossval.cv_recommendation(runs)
    for message in rec["messages"]:
        note(f"WARNING: PSIS-LOO unreliable for {message}")
    cv = None
    if rec["refit"]:
        # no verdict rests on a broken approximation: the exact grouped refits decide
        note(
            f"so the verdict is by exact grouped refits ({CV}: each fold's specimens left out, "
            "both laws refitted, the left-out tubes scored as new tubes of their group)"
        )
        cv = crossval.compare_cv(runs, cv=CV, progress=note)
        for line in cv_lines(cv):
            note(line)
        # the laws' verdict: over the specimens the two laws treat differently (in the
        # other groups both apply the load law, and a difference is the refits' noise)
        verdict = cv.get("differing") or cv["total"]
        clear = verdict["decisive"]
        note(
            f"verdict where the laws differ: {verdict['better'] or 'neither'}"
            + ("" if clear else " (not decisive: within 2 standard errors)")
        )
        note(f"the refits took {cv['refit_s']:.0f} s")
    # the verdict is about synthetic data: say which law its generator used per group
    laws = {
        f"{m} {c}": spec["law"]
        for m, per in default_truth()["collapse"].items()
        for c, spec in per.items()
    }
    by_threshold = [g for g, law in laws.items() if law == "displacement"]
    note(
        "the bundled data are synthetic: their generator encodes the seed's claim, a "
        f"displacement law, for {', '.join(by_threshold) or 'no group'}, and the load law for "
        "the others; this ranking shows what the comparison recovers, not how real tubes fail"
    )
    stage(4, f"collapse probabilities and allowables (alpha = {ALPHA:g}) at the seed's conditions")
    predictions = seed_predictions(runs, ds, ALPHA)
    _print_predictions(predictions)
    stage(5, "what to measure next: candidate tubes at the seed's tube sizes")
    designs = _designs(runs, note)
    stage(6, "forward benchmark and the report")
    # the report times nothing: the benchmark's results go to a file, which it reads
    bench_json = write_json(
        bench_forward.run(quick=args.fast, progress=lambda m: None), out / "bench_forward.json"
    )
    note(f"forward benchmark results written to {bench_json}")
    forward_results = forward_report.read(bench_json)
    index = write_report(
        out,
        runs,
        ds,
        comparison,
        forward_results,
        truth=default_truth(),
        predictions=predictions,
        progress=lambda m: note(m),
        designs=designs,
        cv=cv,
    )
    best = comparison["ranking"][0]
    if cv is not None and (cv.get("differing") or cv["total"])["better"] is not None:
        best = (cv.get("differing") or cv["total"])["better"]
    rank = "preferred" if clear else "higher-ranked, not clearly better"
    print(f"\nposterior under the {rank} ({best}) law:")
    print_summary(
        fit.summary(runs[best]),
        fit.diagnostics(runs[best]),
        json.loads(runs[best].attrs["excluded_rows"]),
    )
    print(f"\nreport written to {index.resolve()}")
    _print_designs(designs)
    return 0


#: the demo's design: few simulated outcomes, few draws (measured: 18 s warm at load 6)
DESIGN_SIZE = {"n_sim": 40, "max_draws": 400}
#: the allowable's target: the seed's LDPE everted load sweep (m, Pa)
DESIGN_TARGET = {
    "material": "LDPE",
    "construction": "everted",
    "solve_for": "load",
    "length": 0.357,
    "pressure": 10.34e3,
    "radius": 0.0127,
    "thickness": 50.8e-6,
}


def _designs(runs: dict, note) -> dict:
    """The bundled candidates ranked for deciding the law and for the allowable load."""
    import time

    from ..calib.design import design
    from ..calib.design_candidates import default_candidates_path, load_candidates

    cands = load_candidates(default_candidates_path())
    pair = [runs["load"], runs["displacement"]]
    t0 = time.perf_counter()
    out = {
        "discriminate": design(pair, cands, goal="discriminate", **DESIGN_SIZE),
        "allowable": design(pair, cands, goal="allowable", target=DESIGN_TARGET, **DESIGN_SIZE),
    }
    note(f"{len(cands)} candidates, 2 goals in {time.perf_counter() - t0:.1f} s")
    return out


def _print_designs(designs: dict) -> None:
    from .design import _show

    heads = {
        "discriminate": "to decide the collapse law (expected log Bayes factor for the true "
        "law, nats; P that the comparison becomes decisive, >= 0.95 for the true law)",
        "allowable": "to tighten the 5 % allowable load of LDPE everted at L = 0.357 m, "
        "p = 10.34 kPa (expected shrinkage of its 90 % band)",
    }
    print("\nwhat to measure next (the bundled candidates, at the seed's tube sizes):")
    for goal, result in designs.items():
        print(f"  {heads[goal]}:")
        for i, r in enumerate(result["candidates"][:3], 1):
            dec = f", P decisive {r['p_decisive']:.2f}" if "p_decisive" in r else ""
            coll = ", ".join(
                f"{law} law {v['moment_fraction']:.2f} Q_max" for law, v in r["collapse"].items()
            )
            flag = "; refit advised (Pareto k)" if r["refit_advised"] else ""
            print(
                f"    {i}. {r['material']} {r['construction']} {r['scene'].replace('_', ' ')}, "
                f"{_show(r)}: {r['utility']:.3g} +- {r['mc_error']:.2g}{dec}; simulated "
                f"collapse {coll}{flag}"
            )


def _print_predictions(rows: list[dict]) -> None:
    c = rows[0]["conditions"]
    at = f"Q = {c['load']:.3g} N, L = {c['length']:.3g} m, p = {c['pressure'] / 1e3:.4g} kPa"
    print(f"      at {at}:", file=sys.stderr)
    print(
        f"      {'law':13}{'group':17}{'P(collapse)':>12}{'allowable load':>16}"
        f"{'allowable length':>18}",
        file=sys.stderr,
    )
    for r in rows:
        p = float(r["probability"][0])
        ptxt = f"{p:.3g}" if p >= 1e-4 else "< 1e-4"
        group = f"{r['material']}, {r['construction']}"
        q_a, l_a = float(r["allowable_load"][0]), float(r["allowable_length"][0]) * 1e3
        print(
            f"      {r['run']:13}{group:17}{ptxt:>12}{q_a:14.4g} N{l_a:15.4g} mm", file=sys.stderr
        )
