"""The ``evertcal`` command line.

Subcommands: ``forward`` (one configuration through the model), ``bench``
(benchmarks, ratios against baselines measured in the same run) and ``demo``
(the main job on the bundled defaults). Values on the command line carry their
units (``--load 0.155N``); JSON output is in SI units.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import __version__
from .units import parse

__all__ = ["main"]


def _quantity(kind: str, name: str):
    def convert(text: str) -> float:
        try:
            return parse(text, kind, name)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return convert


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
        "tip_slope": {"value": slope, "unit": "rad"},
        "root_stress": {"value": stress, "unit": "Pa"},
        "collapse_load": {"value": qmax, "unit": "N"},
        "collapse_margin": {"value": margin, "unit": "1"},
        "law": args.law,
        "collapsed": bool(margin <= 0),
    }
    if args.json:
        print(json.dumps(out, indent=1, allow_nan=True).replace("Infinity", '"inf"'))
        return 0
    print(f"law              {args.law}")
    if margin <= 0:
        print(f"COLLAPSED: the load exceeds Q_max = {qmax:.4g} N by {-100 * margin:.1f} %")
    print(f"tip deflection   {y * 1e3:.4g} mm")
    print(f"tip slope        {slope:.4g} rad ({slope * 57.29577951308232:.3g} deg)")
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
            print(json.dumps(results["accuracy"], indent=1))
            return 0
        _print_forward_bench(results)
        print(f"\nreport: {index}")
        return 0
    raise AssertionError(args.what)  # argparse restricts the choices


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


def _cmd_demo(args) -> int:
    from evertcal.reports import bench_forward, forward_report

    print("[1/1] forward model benchmark and stability checks", file=sys.stderr)
    results = bench_forward.run(
        quick=args.fast, progress=lambda m: print("  " + m, file=sys.stderr)
    )
    index = forward_report.write(results, Path(args.out))
    _print_forward_bench(results)
    print(f"\nreport written to {index.resolve()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``evertcal`` command."""
    parser = argparse.ArgumentParser(prog="evertcal", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"evertcal {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("forward", help="tip deflection, slope, root stress and collapse margin")
    _add_beam_args(p)
    p.add_argument("--law", choices=("comer", "seed-eq8"), default="comer")
    p.add_argument("--json", action="store_true", help="print JSON in SI units")
    p.set_defaults(func=_cmd_forward)

    p = sub.add_parser("bench", help="benchmarks with ratios against same-run baselines")
    p.add_argument("what", choices=("forward",))
    p.add_argument(
        "--out", default="out/bench", help="directory for the report (default out/bench)"
    )
    p.add_argument("--quick", action="store_true", help="smaller sizes, for a quick look")
    p.add_argument("--json", action="store_true", help="print the accuracy rows as JSON")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("demo", help="the main job on the bundled defaults, with its report")
    p.add_argument("--out", default="out/report", help="report directory (default out/report)")
    p.add_argument("--fast", action="store_true", help="approximate methods, for a quick look")
    p.set_defaults(func=_cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        parser.exit(2, f"evertcal {args.command}: error: {err}\n")
