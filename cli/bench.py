"""``evertcal bench WHAT``: the benchmarks of :mod:`evertcal.bench`, with their tables.

Each writes ``bench_WHAT.json`` into ``--out`` (``forward`` also its HTML report,
which ``evertcal report --bench`` reads) and prints a table, or the JSON with
``--json``. Speed targets are ratios against baselines timed in the same run.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..jsonout import dumps
from ..jsonout import write as write_json
from .args import Choices, add_choice, add_json

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``bench`` subparser to ``sub``."""
    p = sub.add_parser("bench", help="benchmarks with ratios against same-run baselines")
    add_choice(p, "what", choices=Choices(".bench", "NAMES"), metavar="WHAT", help="benchmark")
    p.add_argument(
        "--out", default="out/bench", help="directory for the results (default out/bench)"
    )
    p.add_argument("--quick", action="store_true", help="smaller sizes, for a quick look")
    p.add_argument(
        "--large",
        type=float,
        default=None,
        help="sweep only: evaluations of the large sweep (default 1e9, or 0 with --quick); "
        "0 skips it",
    )
    p.add_argument(
        "--scale",
        nargs="?",
        const="default",
        default=None,
        metavar="FACTORS",
        help="calibrate only: cost and convergence against data size, at these multiples of "
        "the bundled tubes (comma-separated; default 1,5,20, or 1,2 with --quick)",
    )
    add_json(p, help="print JSON (forward: the accuracy rows; the others: all results)")
    p.set_defaults(func=_cmd_bench)


def _factors(text: str) -> tuple[int, ...] | None:
    """``--scale``'s value: None for the default factors, else the integers given."""
    if text == "default":
        return None
    try:
        out = tuple(int(v) for v in text.split(","))
    except ValueError:
        out = ()
    if not out or min(out) < 1:
        raise ValueError(f"--scale must be comma-separated integers >= 1, got {text!r}")
    return out


def _cmd_bench(args) -> int:
    if args.scale is not None and args.what != "calibrate":
        raise ValueError(f"--scale is an option of 'bench calibrate', not of {args.what!r}")
    progress = (lambda *a: None) if args.json else (lambda m: print(m, file=sys.stderr))
    if args.what == "forward":
        from ..bench import forward as module
        from ..reports import forward_report

        results = module.run(quick=args.quick, progress=progress)
        index = forward_report.write(results, Path(args.out))
        if args.json:
            print(dumps(results["accuracy"]))
            return 0
        _print_forward_bench(results)
        print(f"\nreport: {index}")
        return 0
    name = args.what
    if args.what == "calibrate" and args.scale is not None:
        from ..bench import scale as module

        factors = _factors(args.scale)
        results = module.run(quick=args.quick, factors=factors, progress=progress)
        name = "calibrate_scale"

        def show(r):
            print(module.format_table(r))
    elif args.what == "calibrate":
        from ..bench import calibrate as module

        results = module.run(quick=args.quick, progress=progress)
        show = _print_calibrate_bench
    elif args.what == "inference":
        from ..bench import inference as module

        results = module.run(quick=args.quick, progress=progress)

        def show(r):
            print(module.format_table(r))
    elif args.what == "refit":
        from ..bench import refit as module

        results = module.run(quick=args.quick, progress=progress)

        def show(r):
            print(module.format_table(r))
    elif args.what == "sweep":
        from ..bench import sweep as module

        large = args.large if args.large is not None else (0 if args.quick else 1e9)
        if large < 0 or not math.isfinite(large):
            raise ValueError(f"--large must be >= 0 evaluations, got {large!r}")
        results = module.run(quick=args.quick, large=large or None, progress=progress)
        show = _print_sweep_bench
    elif args.what == "heldout":
        from ..bench import heldout as module

        results = module.run(quick=args.quick, progress=progress)

        def show(r):
            print(module.format_table(r))
    else:
        from ..bench import ops as module

        results = module.measure()
        show = _print_ops_bench
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"bench_{name}.json"
    write_json(results, path)
    if args.json:
        print(dumps(results))
        return 0
    show(results)
    print(f"\nresults: {path}")
    return 0


def _print_sweep_bench(results: dict) -> None:
    scaling = results["scaling"]
    print(f"throughput, 1 worker   {scaling['one']['evaluations_per_second']:.3g} evaluations/s")
    print(f"throughput, 2 workers  {scaling['two']['evaluations_per_second']:.3g} evaluations/s")
    print(f"ratio                  {scaling['ratio']:.2f}x")
    for r in results["memory"]:
        rss = r["worker_peak_rss_mib"]
        print(f"peak worker RSS        {r['conditions']:>9} conditions: {rss} MiB")
    if "large" in results:
        r = results["large"]
        print(
            f"large sweep            {r['evaluations']:.3g} evaluations in {r['seconds']:.0f} s "
            f"({r['evaluations_per_second']:.3g}/s)"
        )
    print(f"load average           start {results['load_start']}, end {results['load_end']}")


def _print_ops_bench(results: dict) -> None:
    print(dumps(results))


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
    st = results["stages"]
    print(
        f"\nthe whole calibration ({st['chains']} chains x ({st['tune']} tune + {st['draws']} "
        f"draws)), stage by stage (s):"
    )
    names = {
        "load_s": "load the table",
        "build_s": "build the model",
        "compile_s": "compile (sampler wall less its own clock)",
        "sampling_s": "warm-up and draws",
        "terms_s": "log-likelihood and posterior predictive",
        "save_s": "save the run",
        "total_s": "total",
    }
    for key, label in names.items():
        share = f"{st[key] / st['total_s']:6.1%}" if key != "total_s" else ""
        print(f"  {label:44} {st[key]:8.2f} {share}")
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


def _print_weight_bench(w: dict, targets: dict) -> None:
    """The self-weight rows: each a ratio against the w = 0 path timed in the same run."""
    target = targets.get("weighted_vs_weightless_ratio_max", 5.0)
    ratio = w["weighted_vs_weightless_ratio"]
    print(
        f"\nself-weight, {w['n']:.0e} wrinkled configurations, against tip_deflection with "
        f"w = 0 ({w['weightless_seconds'] * 1e3:.1f} ms, {'numba' if w['numba'] else 'numpy'}; "
        f"load average {w['loadavg_start']:.2f} to {w['loadavg_end']:.2f} on {w['cpus']} CPUs):"
    )
    print(
        f"{'weighted tip deflection':24} {ratio:10.3g}  target <= {target:g}  "
        f"{'pass' if ratio <= target else 'FAIL'}  ({w['weighted_seconds'] * 1e3:.1f} ms)"
    )
    for label, key in (
        ("... total, not relative", "weighted_total"),
        ("weighted tip slope", "weighted_slope"),
    ):
        print(
            f"{label:24} {w[f'{key}_vs_weightless_ratio']:10.3g}  "
            f"{'':21}({w[f'{key}_seconds'] * 1e3:.1f} ms)"
        )


def _print_elastica_bench(e: dict) -> None:
    """The large-rotation row: a ratio against the small-rotation path timed in the same run."""
    print(
        f"\nelastica, {e['n']:.0e} wrinkled configurations, against the small-rotation "
        f"tip_deflection ({e['small_seconds'] * 1e3:.2f} ms, {'numba' if e['numba'] else 'numpy'}; "
        f"load average {e['loadavg_start']:.2f} to {e['loadavg_end']:.2f} on {e['cpus']} CPUs):"
    )
    print(
        f"{'elastica tip deflection':24} {e['elastica_vs_small_ratio']:10.3g}  "
        f"({e['elastica_seconds_per_eval'] * 1e6:.2f} us per evaluation; "
        f"{e['mean_iterations']:.1f} iterations on average, at most {e['max_iterations']}; "
        f"residual <= {e['max_rel_residual']:.1e})"
    )


def _print_elastica_weight_bench(e: dict) -> None:
    """The elastica with self-weight: ratios against the weightless elastica, same run."""
    print(
        f"\nelastica with self-weight, {e['n']:.0e} wrinkled configurations, against the "
        f"weightless elastica ({e['weightless_seconds'] * 1e3:.1f} ms, "
        f"{'numba' if e['numba'] else 'numpy'}; load average {e['loadavg_start']:.2f} to "
        f"{e['loadavg_end']:.2f} on {e['cpus']} CPUs):"
    )
    print(
        f"{'weighted elastica':24} {e['weighted_vs_weightless_ratio']:10.3g}  "
        f"(relative to the unloaded sag, two solves; {e['weighted_seconds'] * 1e3:.1f} ms)"
    )
    print(
        f"{'... total, not relative':24} {e['weighted_total_vs_weightless_ratio']:10.3g}  "
        f"({e['weighted_seconds_per_eval'] * 1e6:.1f} us per evaluation; "
        f"{e['mean_evaluations']:.1f} integrations on average, at most {e['max_evaluations']})"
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
    if "weight" in results:
        _print_weight_bench(results["weight"], t)
    if "elastica" in results:
        _print_elastica_bench(results["elastica"])
    if "elastica_weight" in results:
        _print_elastica_weight_bench(results["elastica_weight"])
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
