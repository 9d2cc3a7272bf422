"""The ``evertcal`` command line.

Subcommands defined here: ``forward`` (one configuration through the model),
``bench`` (benchmarks, ratios against baselines measured in the same run),
``calibrate``, ``compare`` and ``demo`` (the main job on the bundled defaults);
the others (``predict``, ``allowable``, ``contact``, ``report``, ``sbc``,
``sweep``) live in :mod:`evertcal.commands`. Values on the command line carry
their units (``--load 0.155N``); JSON output is in SI units.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from . import __version__
from .jsonout import dumps
from .jsonout import write as write_json
from .units import parse

__all__ = ["main"]

# evertcal.calib.fit.SAMPLERS, without importing PyMC to build the parser
SAMPLER_CHOICES = ("nutpie", "pymc", "laplace", "advi", "fullrank_advi", "smc")


def _quantity(kind: str, name: str):
    def convert(text: str) -> float:
        try:
            return parse(text, kind, name)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return convert


def _cv_choice(text: str) -> str:
    from evertcal.calib.crossval import parse_cv  # only when --cv is given

    try:
        parse_cv(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def _add_beam_args(p: argparse.ArgumentParser, modulus: bool = True) -> None:
    p.add_argument(
        "--load", type=_quantity("force", "--load"), required=True, help="e.g. 0.155N or 15.8g"
    )
    p.add_argument(
        "--length", type=_quantity("length", "--length"), required=True, help="e.g. 0.357m"
    )
    p.add_argument(
        "--pressure",
        type=_quantity("pressure", "--pressure"),
        required=True,
        help="gauge, e.g. 10.34kPa",
    )
    p.add_argument(
        "--radius", type=_quantity("length", "--radius"), required=True, help="e.g. 12.7mm"
    )
    p.add_argument(
        "--thickness", type=_quantity("length", "--thickness"), required=True, help="e.g. 0.0508mm"
    )
    if modulus:
        p.add_argument(
            "--modulus", type=_quantity("pressure", "--modulus"), required=True, help="e.g. 227MPa"
        )


def _cmd_forward(args) -> int:
    from evertcal import forward as fw

    beam = (args.load, args.length, args.pressure, args.radius, args.thickness)
    y = float(fw.tip_deflection(*beam, args.modulus, law=args.law))
    slope = float(fw.tip_slope(*beam, args.modulus, law=args.law))
    stress = float(fw.root_stress(*beam))
    qmax = float(fw.collapse_load(args.length, args.pressure, args.radius))
    margin = float(fw.collapse_margin(args.load, args.length, args.pressure, args.radius))
    out = {
        "tip_deflection": {"value": y, "unit": "m"},
        # dy/dx at the tip, and its angle arctan(dy/dx) (pi/2 for an infinite slope)
        "tip_slope": {"value": slope, "unit": "1"},
        "tip_angle": {"value": math.atan(slope), "unit": "rad"},
        "root_stress": {"value": stress, "unit": "Pa"},
        "collapse_load": {"value": qmax, "unit": "N"},
        "collapse_margin": {"value": margin, "unit": "1"},
        "law": args.law,
        "collapsed": bool(margin <= 0),
    }
    if args.json:
        print(dumps(out))
        return 0
    print(f"law              {args.law}")
    if margin <= 0:
        print(f"COLLAPSED: the load exceeds Q_max = {qmax:.4g} N by {-100 * margin:.1f} %")
    print(f"tip deflection   {y * 1e3:.4g} mm")
    # the slope is dy/dx; its angle is arctan of it (90 deg for an infinite slope)
    print(f"tip slope        {slope:.4g} (angle {math.degrees(math.atan(slope)):.3g} deg)")
    print(f"root stress      {stress / 1e6:.4g} MPa")
    print(f"collapse load    {qmax:.4g} N (Q_max = pi p R^3 / L)")
    print(f"margin           {100 * margin:.2f} % of the collapse moment in reserve")
    return 0


def _cmd_bench(args) -> int:
    if args.what == "forward":
        from evertcal.reports import bench_forward, forward_report

        progress = (lambda *a: None) if args.json else (lambda m: print(m, file=sys.stderr))
        results = bench_forward.run(quick=args.quick, progress=progress)
        index = forward_report.write(results, Path(args.out))
        if args.json:
            print(dumps(results["accuracy"]))
            return 0
        _print_forward_bench(results)
        print(f"\nreport: {index}")
        return 0
    if args.what in ("calibrate", "inference"):
        if args.what == "calibrate":
            from evertcal.calib import bench as module

            def show(results):
                _print_calibrate_bench(results)
        else:
            from evertcal.calib import bench_inference as module

            def show(results):
                print(module.format_table(results))

        progress = (lambda *a: None) if args.json else (lambda m: print(m, file=sys.stderr))
        results = module.run(quick=args.quick, progress=progress)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        path = out / f"bench_{args.what}.json"
        write_json(results, path)
        if args.json:
            print(dumps(results))
            return 0
        show(results)
        print(f"\nresults: {path}")
        return 0
    raise AssertionError(args.what)  # argparse restricts the choices


def _print_calibrate_bench(results: dict) -> None:
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    s = results["settings"]
    print(
        f"bundled default data: {s['rows']} rows, collapse law {s['model']['collapse_law']}"
        + (" (quick: a subset, numbers mean nothing)" if results["quick"] else "")
    )
    head = ("run", "chains", "tune", "draws", "wall s", "sample s", "min ESS", "ESS/s", "div")
    print(f"{head[0]:12} " + " ".join(f"{h:>8}" for h in head[1:]) + f" {'R-hat':>7} {'grads':>8}")
    for name in ("fast_nutpie", "fast_pymc", "naive"):
        r, cfg = results[name], s[name]
        print(
            f"{name:12} {r['chains']:8d} {cfg['tune']:8d} {r['draws']:8d} {r['wall_s']:8.1f} "
            f"{r['sampling_s']:8.1f} {r['min_ess_bulk']:8.1f} {r['ess_per_s']:8.3g} "
            f"{r['divergences']:8d} {num(r['max_r_hat'], '7.4f'):>7} {r['gradient_evals']:8d}"
        )
    g, ratios = results["gradient"], results["ratios"]
    print(
        f"\ndlogp per call: fast {g['fast_s'] * 1e6:.1f} us, naive {g['naive_s'] * 1e3:.1f} ms "
        f"(max rel. difference {g['max_rel_diff']:.1e})"
    )
    print(f"gradient time naive / fast        {ratios['gradient_time']:10.4g}")
    print(f"ESS/s fast (nutpie) / naive       {ratios['ess_per_s']:10.4g}  (short chain: noisy)")
    print(f"ESS/s fast (PyMC NUTS) / naive    {ratios['ess_per_s_same_sampler']:10.4g}")
    print(f"ESS/s fast / naive, projected     {ratios['ess_per_s_projected']:10.4g}")
    print()
    for c in results["checks"]:
        print(
            f"{c['name']:38} {c['value']:10.4g}  target {c['op']} {c['target']:g}  "
            f"{'pass' if c['passed'] else 'FAIL'}"
        )
    m = results["machine"]
    print(
        f"\nload average (1 min) {m['loadavg_start'][0]:.2f} at start, "
        f"{m['loadavg_end'][0]:.2f} at end, on {m['cpus']} CPUs"
    )


def _print_forward_bench(results: dict) -> None:
    print(f"{'method':7} {'law':9} {'max rel err':>12} {'median':>10} {'s/eval':>10} {'fail':>5}")
    for r in results["accuracy"]:
        print(
            f"{r['method']:7} {r['law']:9} {r['max_rel_error']:12.2e} "
            f"{r['median_rel_error']:10.2e} {r['seconds_per_eval']:10.2e} {r['failures']:5d}"
        )
    r, t = results["ratios"], results["targets"]
    print()
    checks = [
        ("fast vs ode speed-up", r["fast_vs_ode_speedup"], ">=", t["fast_vs_ode_speedup_min"]),
        ("fast / np.exp (1e6)", r["fast_vs_exp_ratio"], "<=", t["fast_vs_exp_ratio_max"]),
        (
            "inverse / forward",
            r["inverse_vs_forward_ratio"],
            "<=",
            t["inverse_vs_forward_ratio_max"],
        ),
    ]
    for name, val, op, target in checks:
        ok = val >= target if op == ">=" else val <= target
        print(f"{name:24} {val:10.3g}  target {op} {target:g}  {'pass' if ok else 'FAIL'}")
    print()
    for s in results["seed_maxima"]:
        print(
            f"seed max displacement {s['scene']:14} {s['at']:26} seed {s['seed_m']:.4g} m, "
            f"eqs. 8-9 {s['seed-eq8']:.4g} m ({100 * s['seed-eq8_rel_diff']:+.1f} %), "
            f"eq. 1 {s['comer']:.3g}"
        )
    failed = [s["check"] for s in results["stability"] if not s["passed"]]
    passed = len(results["stability"]) - len(failed)
    print(f"\nstability checks: {passed} passed, {len(failed)} failed")


_HUMAN = {"Pa": (1e-6, "MPa"), "m": (1e3, "mm"), "1": (1.0, "")}


def _print_summary(params: dict, diag: dict, excluded: dict) -> None:
    print(
        f"{'parameter':42} {'mean':>10} {'sd':>9} {'5%':>10} {'95%':>10} {'unit':>4} "
        f"{'R-hat':>6} {'ESS':>6}"
    )
    for name, v in params.items():
        k, unit = _HUMAN.get(v["unit"], (1.0, v["unit"]))
        print(
            f"{name:42} {v['mean'] * k:10.4g} {v['sd'] * k:9.3g} {v['q05'] * k:10.4g} "
            f"{v['q95'] * k:10.4g} {unit:>4} {v['r_hat']:6.3f} {v['ess_bulk']:6.0f}"
        )
    print(
        f"\nmax R-hat {diag['max_r_hat']:.3f}, min bulk ESS {diag['min_ess_bulk']:.0f}, "
        f"{diag['divergences']} divergences"
    )
    for reason, n in excluded.items():
        print(f"left out: {n} rows, {reason}")


def _cmd_calibrate(args) -> int:
    from evertcal.atomic import check_writable

    out = Path(args.out)
    before = _file_identity(out)
    try:
        # an unusable --out is found now, not after the sampling
        check_writable(out)
        return _calibrate(args, out)
    except KeyboardInterrupt:
        if _file_identity(out) != before:
            # the rename had happened when the Ctrl-C came: the run there is complete
            said = f"interrupted after the run was written to {out}"
        else:
            kept = f"; the existing {out} is untouched" if before else ""
            said = f"interrupted; nothing written{kept}"
        print(f"\nevertcal calibrate: {said}", file=sys.stderr, flush=True)
        return 130


def _file_identity(path: Path):
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size)


def _calibrate(args, out: Path) -> int:
    from evertcal.calib import fit
    from evertcal.calib.model import Settings
    from evertcal.datasets import load

    ds = load(args.data, materials=args.materials)
    settings = Settings(collapse_law=args.collapse_law, law=args.law)
    print(
        f"calibrating {ds.sizes['obs']} rows of {args.data} "
        f"(collapse law: {args.collapse_law}, {args.chains} chains x {args.draws} draws, "
        f"{args.sampler})",
        file=sys.stderr,
        flush=True,
    )
    tree = fit.calibrate(
        ds,
        settings,
        draws=args.draws,
        tune=args.tune,
        chains=args.chains,
        seed=args.seed,
        sampler=args.sampler,
        progress=True,  # on stderr, under --json too
    )
    diag = fit.diagnostics(tree)
    errors = fit.diagnostic_errors(diag)
    if errors:
        raise fit.RunError(f"the run is not usable, nothing written to {out}: " + "; ".join(errors))
    params = fit.summary(tree)
    out = fit.save_run(tree, out)
    excluded = json.loads(tree.attrs["excluded_rows"])
    if args.json:
        doc = {
            "parameters": {
                k: {f: v[f] for f in ("mean", "sd", "q05", "q95", "unit")}
                for k, v in params.items()
            },
            # an approximate run has no R-hat: null, with a note
            "diagnostics": diag,
            "excluded_rows": int(sum(excluded.values())),
            "output": str(out),
        }
        print(dumps(doc))
    else:
        _print_summary(params, diag, excluded)
        print(f"\nrun written to {out}")
    for w in fit.diagnostic_warnings(diag):
        print(f"WARNING: {w}", file=sys.stderr)
    from evertcal.calib import adequacy

    # a group whose tip deflections the model does not describe (calib/adequacy.py)
    for w in adequacy.misfit_warnings(tree):
        print(f"WARNING: {w}", file=sys.stderr)
    return 0


def _distinct_runs(paths) -> None:
    """Refuse the same run file given twice (under one name or two)."""
    seen: dict = {}
    for p in paths:
        path = Path(p)
        try:
            st = path.stat()
            key = (st.st_dev, st.st_ino)
        except OSError:
            key = path.resolve()
        if key in seen:
            same = "twice" if seen[key] == p else f"twice ({seen[key]} and {p})"
            raise ValueError(f"the same run was given {same}: compare needs different runs")
        seen[key] = p


def _cmd_compare(args) -> int:
    from evertcal.calib import fit

    _distinct_runs(args.runs)
    trees = [fit.load_run(p) for p in args.runs]
    laws = [fit.run_settings(t).collapse_law for t in trees]
    names = laws if len(set(laws)) == len(laws) else [str(Path(p)) for p in args.runs]
    runs = dict(zip(names, trees, strict=True))
    result = fit.compare(runs)
    if len(runs) == 2:
        from evertcal.calib.comparison import compare_by_group

        result["by_group"] = compare_by_group(runs)
    _compare_cv(args, runs, result)
    if args.json:
        print(dumps(result))
        return 0
    print("PSIS-LOO on the collapse observations (higher elpd is better)")
    head = ("elpd_loo", "p_loo", "elpd_diff", "dse", "weight", "max k")
    print(f"{'run':28} " + " ".join(f"{h:>9}" for h in head))
    for name in result["ranking"]:
        cols = ("elpd_loo", "p_loo", "elpd_diff", "dse", "weight", "pareto_k_max")
        print(f"{name:28} " + " ".join(f"{result[c][name]:9.3g}" for c in cols))
    best, other = result["ranking"][0], result["ranking"][1]
    diff, dse = result["elpd_diff"][other], result["dse"][other]
    verdict = (
        "clearly" if abs(diff) > 2 * dse else "not clearly (difference within 2 standard errors)"
    )
    print(f"\n{best} is {verdict} preferred over {other}.")
    if "by_group" in result:
        a, b = names
        print(f"\nper group ({a} minus {b}; positive favours {a}):")
        for r in result["by_group"]:
            k = max(r["pareto_k_max"].values())
            flag = "  (Pareto k > 0.7: unreliable)" if k > 0.7 else ""
            print(
                f"  {r['material']:6} {r['construction']:9} n={r['n']:3d}  "
                f"{r['diff']:+8.2f} +- {r['se']:5.2f}  -> {r['better'] or 'undecided'}{flag}"
            )
    _print_cv(result)
    return 0


def _compare_cv(args, runs, result) -> None:
    """PSIS-LOO's reliability, and with ``--cv`` the grouped refits (calib.crossval).

    Adds ``loo_reliability`` (per run) and ``cv`` (the refits' table, or None) to
    ``result``. ``--cv auto`` refits only when a run's Pareto k is above ArviZ's
    threshold. Refit progress goes to stderr.
    """
    from evertcal.calib import crossval

    rec = crossval.cv_recommendation(runs)
    result["loo_reliability"] = rec["reliability"]
    result["cv"] = None
    if args.cv is None:
        return
    kw = {k: getattr(args, k) for k in ("draws", "tune", "chains") if getattr(args, k) is not None}

    def progress(text):
        print(f"      {text}", file=sys.stderr, flush=True)

    result["cv"] = crossval.compare_cv(runs, cv=args.cv, seed=args.seed, progress=progress, **kw)


def _print_cv(result) -> None:
    for name, r in result.get("loo_reliability", {}).items():
        if not r["reliable"]:
            print(f"\nWARNING ({name}): {r['message']}")
    cvr = result.get("cv")
    if cvr is None:
        return
    a, b = cvr["names"]
    print(
        f"\ngrouped cross-validation ({cvr['cv']}, {cvr['n_folds']} folds; held-out specimens "
        f"scored as new tubes; {a} minus {b}, positive favours {a}):"
    )
    for r in [{"material": "total", "construction": "", **cvr["total"]}, *cvr["by_group"]]:
        verdict = (r["better"] or "undecided") + ("" if r["decisive"] else " (not decisive)")
        if r["same_law"]:
            verdict += " [same law in both runs]"
        print(
            f"  {r['material']:6} {r['construction']:9} n={r['n_specimens']:3d}  "
            f"elpd {r['elpd'][a]:9.2f} {r['elpd'][b]:9.2f}  "
            f"{r['diff']:+8.2f} +- {r['se']:5.2f}  -> {verdict}"
        )


def _cmd_demo(args) -> int:
    from evertcal.calib import adequacy, fit
    from evertcal.calib.model import COLLAPSE_LAWS, Settings
    from evertcal.datasets import default_truth, load_default
    from evertcal.reports import bench_forward
    from evertcal.reports.calibration_report import ALPHA, seed_predictions, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    n_stages = 5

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
    # by 0.1-0.3; two nutpie chains with full warm-up were within 0.05 sd of the reference
    # at about 60 % of the default run's time (300 warm-up steps left nutpie unadapted).
    draws, tune, chains = (1000, 1000, 2) if args.fast else (1000, 1000, 4)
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
    stage(3, "comparing the collapse laws by PSIS-LOO")
    comparison = fit.compare(runs)
    second = comparison["ranking"][1]
    diff, dse = comparison["elpd_diff"][second], comparison["dse"][second]
    clear = abs(diff) > 2 * dse
    note(
        f"ranking: {comparison['ranking']} (elpd difference {diff:.2f} +- {dse:.2f}: "
        + ("clear" if clear else "within 2 standard errors, not a clear preference")
        + f"; max Pareto k {max(comparison['pareto_k_max'].values()):.2f})"
    )
    stage(4, f"collapse probabilities and allowables (alpha = {ALPHA:g}) at the seed's conditions")
    predictions = seed_predictions(runs, ds, ALPHA)
    _print_predictions(predictions)
    stage(5, "forward benchmark and the report")
    forward_results = bench_forward.run(quick=args.fast, progress=lambda m: None)
    index = write_report(
        out,
        runs,
        ds,
        comparison,
        forward_results,
        truth=default_truth(),
        predictions=predictions,
        progress=lambda m: note(m),
    )
    best = comparison["ranking"][0]
    rank = "preferred" if clear else "higher-ranked, not clearly better"
    print(f"\nposterior under the {rank} ({best}) law:")
    _print_summary(
        fit.summary(runs[best]),
        fit.diagnostics(runs[best]),
        json.loads(runs[best].attrs["excluded_rows"]),
    )
    print(f"\nreport written to {index.resolve()}")
    return 0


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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``evertcal`` command."""
    parser = argparse.ArgumentParser(
        prog="evertcal",
        description="Bayesian calibration of the inflated-beam model of everted and straight tubes",
    )
    parser.add_argument("--version", action="version", version=f"evertcal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("forward", help="tip deflection, slope, root stress and collapse margin")
    _add_beam_args(p)
    p.add_argument("--law", choices=("comer", "seed-eq8"), default="comer")
    p.add_argument("--json", action="store_true", help="print JSON in SI units")
    p.set_defaults(func=_cmd_forward)

    p = sub.add_parser("bench", help="benchmarks with ratios against same-run baselines")
    p.add_argument("what", choices=("forward", "calibrate", "inference"))
    p.add_argument(
        "--out", default="out/bench", help="directory for the report (default out/bench)"
    )
    p.add_argument("--quick", action="store_true", help="smaller sizes, for a quick look")
    p.add_argument(
        "--json",
        action="store_true",
        help="print JSON (forward: the accuracy rows; calibrate: all results)",
    )
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("calibrate", help="Bayesian calibration of a measurement table")
    p.add_argument("data", help="measurement CSV (tidy, unit-suffixed columns)")
    p.add_argument("--materials", help="materials CSV with tensile_modulus_<unit>")
    p.add_argument("--collapse-law", choices=("load", "displacement"), default="load")
    p.add_argument("--law", choices=("comer", "seed-eq8"), default="comer")
    p.add_argument(
        "--out",
        required=True,
        help="run file to write (netCDF); checked before sampling, and an interrupted "
        "calibration (Ctrl-C) writes nothing and leaves an existing file untouched",
    )
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument("--tune", type=int, default=1000)
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--sampler",
        choices=SAMPLER_CHOICES,
        default="nutpie",
        help="NUTS (nutpie, pymc) or an approximation (laplace, advi, fullrank_advi, smc)",
    )
    p.add_argument("--json", action="store_true", help="print JSON in SI units")
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("compare", help="LOO comparison of collapse laws between runs")
    p.add_argument("runs", nargs="+", help="two or more run files")
    p.add_argument("--json", action="store_true")
    p.add_argument(
        "--cv",
        type=_cv_choice,
        help="also compare by exact grouped cross-validation, refitting without whole "
        "specimens: specimen (leave one out), kfold:K (stratified), or auto (kfold:5 when "
        "PSIS-LOO's Pareto k is above ArviZ's threshold)",
    )
    p.add_argument("--draws", type=int, help="draws per chain of each refit (default 500)")
    p.add_argument("--tune", type=int, help="warm-up steps of each refit (default 500)")
    p.add_argument("--chains", type=int, help="chains of each refit (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and refits")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("demo", help="the main job on the bundled defaults, with its report")
    p.add_argument("--out", default="out/report", help="report directory (default out/report)")
    p.add_argument(
        "--fast", action="store_true", help="two chains instead of four, for a quick look"
    )
    p.set_defaults(func=_cmd_demo)

    from .commands import register_all

    register_all(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        parser.exit(2, f"evertcal {args.command}: error: {err}\n")
    except KeyboardInterrupt:
        print(f"\nevertcal {args.command}: interrupted", file=sys.stderr, flush=True)
        return 130
