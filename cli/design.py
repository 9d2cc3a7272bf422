"""``evertcal design``: which tube to test next, ranked by a goal's expected utility.

``evertcal design RUN_load.nc [RUN_displacement.nc] --candidates FILE --goal GOAL``
simulates each candidate sweep on a new tube per posterior draw, reweights the
draws by each outcome (PSIS, Pareto k checked) and prints the candidates best
first, with the utility, its Monte Carlo error and both laws' simulated collapse
for the best. ``--tubes N`` proposes a greedy batch of N; ``--json`` prints
``{"candidates": [...], ...}`` in SI units; ``--out DIR`` writes the utility plot
and the JSON there. See :mod:`evertcal.calib.design`.

``--study`` runs section 2's check instead (:mod:`evertcal.calib.design_study`):
synthetic truths per law, each refitted with one more tube.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..jsonout import dumps, write
from .args import Choices, add_choice, add_cluster_args, add_json, add_seed, positive_int

__all__ = ["register"]

_KINDS = {
    "load": "force",
    "length": "length",
    "pressure": "pressure",
    "radius": "length",
    "thickness": "length",
}
_G0 = 9.80665


def _target(items) -> dict:
    """``KEY=VALUE`` pairs: material, construction, solve_for, alpha, conditions with units."""
    from ..datasets.units import parse

    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not value:
            raise ValueError(f"--target takes KEY=VALUE pairs, got {item!r}")
        if key in _KINDS:
            out[key] = parse(value, _KINDS[key], f"--target {key}")
        elif key == "alpha":
            try:
                out[key] = float(value)
            except ValueError:
                raise ValueError(
                    f"--target alpha must be a number in (0, 1), got {value!r}"
                ) from None
        elif key in ("material", "construction", "solve_for"):
            out[key] = value
        else:
            raise ValueError(
                f"--target: unknown key {key!r}; the keys are material, construction, "
                f"solve_for, alpha, {', '.join(_KINDS)}"
            )
    return out


def _probability(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--prob-load must be a number in (0, 1), got {text!r}"
        ) from None
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"--prob-load must be a number in (0, 1), got {text!r}")
    return v


def register(sub) -> None:
    """Add the ``design`` subparser to ``sub``."""
    p = sub.add_parser("design", help="which tube to test next: candidates ranked by a goal")
    p.add_argument(
        "runs",
        nargs="*",
        help="one or two runs (.nc): a load-law and a displacement-law run for --goal discriminate",
    )
    p.add_argument(
        "--candidates",
        default=None,
        help="candidates YAML (default: the bundled one, at the seed's tube sizes)",
    )
    add_choice(
        p,
        "--goal",
        choices=Choices(".calib.design_core", "GOALS"),
        metavar="GOAL",
        default="discriminate",
        help="what the next test should settle",
    )
    p.add_argument(
        "--target",
        nargs="*",
        default=None,
        metavar="KEY=VALUE",
        help="goal target, e.g. material=LDPE construction=everted solve_for=load "
        "length=0.357m pressure=10.34kPa radius=12.7mm thickness=0.0508mm",
    )
    p.add_argument(
        "--tubes",
        type=positive_int("--tubes"),
        default=1,
        help="propose a greedy batch of N tubes (default 1)",
    )
    p.add_argument(
        "--n-sim",
        type=positive_int("--n-sim"),
        default=None,
        help="simulated outcomes per law and candidate (default 100)",
    )
    p.add_argument(
        "--max-draws",
        type=positive_int("--max-draws"),
        default=None,
        help="posterior draws used per run (default 800)",
    )
    p.add_argument(
        "--prob-load",
        type=_probability,
        default=None,
        help="current probability of the load law (default 0.5)",
    )
    p.add_argument(
        "--top",
        type=positive_int("--top"),
        default=10,
        help="rows of the printed table (default 10)",
    )
    p.add_argument(
        "--refit",
        type=positive_int("--refit"),
        default=0,
        metavar="M",
        help="where the reweighting degenerates (refit advised) among the 3 best-ranked "
        "candidates: refit M (>= 2) of its flagged outcomes per law with the tube added, "
        "and take its utility from them (2 x 300 draws each; default 0: never)",
    )
    add_seed(p)
    add_json(p, help="print JSON in SI units, best first")
    p.add_argument("--out", default=None, help="write design.json and the utility plot here")
    p.add_argument(
        "--study",
        action="store_true",
        help="instead: decision rates over synthetic truths (many refits)",
    )
    p.add_argument(
        "--replications",
        type=positive_int("--replications"),
        default=30,
        help="--study: synthetic truths per law (default 30)",
    )
    p.add_argument(
        "--check",
        type=int,
        default=0,
        metavar="N",
        help="--study: also refit the first N replications under both laws, to check the "
        "reweighted evidence against bridge sampling (default 0)",
    )
    add_cluster_args(p, "replication")
    p.set_defaults(func=_cmd_design)


def _cmd_design(args) -> int:
    if args.study:
        return _cmd_study(args)
    from ..calib import fit
    from ..calib.design import design
    from ..calib.design_candidates import default_candidates_path, load_candidates

    if not 1 <= len(args.runs) <= 2:
        raise ValueError(f"give one or two runs, got {len(args.runs)}")
    runs = [fit.load_run(r) for r in args.runs]
    if len(runs) == 2 and fit.run_settings(runs[0]).collapse_law != "load":
        runs = runs[::-1]  # the load law first, whatever the order given
    cands = load_candidates(args.candidates or default_candidates_path())
    probs = None if args.prob_load is None else (args.prob_load, 1 - args.prob_load)
    result = design(
        runs,
        cands,
        goal=args.goal,
        target=_target(args.target),
        tubes=args.tubes,
        n_sim=args.n_sim,
        max_draws=args.max_draws,
        seed=args.seed,
        probs=probs,
        refit=args.refit,
        progress=lambda m: print(f"      {m}", file=sys.stderr, flush=True),
    )
    doc = _document(result)
    if args.out:
        from ..reports import plots
        from ..reports.sections_design import design_panels, utility_label

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write(doc, out / "design.json")
        plots.utility_figure(
            design_panels(result), utility_label(args.goal), out / f"design_{args.goal}.png"
        )
    if args.json:
        print(dumps(doc))
        return 0
    _print_table(result, args.top)
    if args.out:
        print(
            f"\nwritten: {Path(args.out) / 'design.json'}, "
            f"{Path(args.out) / f'design_{args.goal}.png'}"
        )
    return 0


def _document(result: dict) -> dict:
    """The JSON document: candidates best first (SI), the batch and the set-up."""
    keep = (
        "material",
        "construction",
        "scene",
        "load",
        "length",
        "pressure",
        "radius",
        "thickness",
        "start",
        "step",
        "steps",
        "utility",
        "mc_error",
        "p_decisive",
        "p_decisive_error",
        "pareto_k_max",
        "flagged_share",
        "refit_advised",
        "refit",
        "reweighted",
        "collapse",
    )
    cands = [{k: r[k] for k in keep if k in r} for r in result["candidates"]]
    by_index = {r["index"]: i for i, r in enumerate(result["candidates"])}
    batch = [
        {
            **cands[by_index[b["index"]]],
            "batch_utility": b["utility"],
            "batch_mc_error": b["mc_error"],
        }
        for b in result["batch"]
    ]
    return {
        "goal": result["goal"],
        "target": result["target"],
        "laws": result["laws"],
        "probs": result["probs"],
        "n_sim": result["n_sim"],
        "draws": result["draws"],
        "good_k": result["good_k"],
        "units": result["units"],
        "candidates": cands,
        "batch": batch,
    }


def _show(row: dict) -> str:
    parts = []
    if "load" in row:
        parts.append(f"Q {row['load'] * 1e3 / _G0:.3g} g")
    if "length" in row:
        parts.append(f"L {row['length']:.3g} m")
    if "pressure" in row:
        parts.append(f"p {row['pressure'] / 1e3:.4g} kPa")
    return ", ".join(parts)


def _print_table(result: dict, top: int) -> None:
    goal = result["goal"]
    print(f"goal {goal}: {result['units']['utility']}")
    print(
        f"laws {', '.join(result['laws'])} (current probabilities "
        f"{', '.join(f'{p:.2g}' for p in result['probs'])}); {result['n_sim']} outcomes per "
        f"law and candidate, draws {result['draws']}"
    )
    dec = goal == "discriminate"
    head = f"{'#':>3} {'candidate':34} {'fixed':28} {'utility':>10} {'MC err':>8}"
    head += f" {'P dec':>6}" if dec else ""
    print(head + f" {'k max':>6}  collapse (median Q/Q_max per law)")
    for i, r in enumerate(result["candidates"][:top], 1):
        line = (
            f"{i:>3} {r['material'] + ' ' + r['construction'] + ' ' + r['scene']:34} "
            f"{_show(r):28} {r['utility']:10.4g} {r['mc_error']:8.2g}"
        )
        line += f" {r['p_decisive']:6.2f}" if dec else ""
        coll = ", ".join(
            f"{law} {v['moment_fraction']:.2f}"
            if math.isfinite(v["moment_fraction"])
            else f"{law} none"
            for law, v in r["collapse"].items()
        )
        flag = " refit advised" if r["refit_advised"] else ""
        if "refit" in r:
            n = sum(x["refitted"] for x in r["refit"]["sources"])
            flag = f" refitted ({n} outcomes; reweighted {r['reweighted']['utility']:.4g})"
        print(line + f" {r['pareto_k_max']:6.2f}  {coll}{flag}")
    if len(result["batch"]) > 1:
        print(f"\ngreedy batch of {len(result['batch'])}:")
        rows = {r["index"]: r for r in result["candidates"]}
        for b in result["batch"]:
            r = rows[b["index"]]
            print(
                f"    {r['material']} {r['construction']} {r['scene']}, {_show(r)}: batch "
                f"utility {b['utility']:.4g} ± {b['mc_error']:.2g}"
            )
    if any(r["refit_advised"] and "refit" not in r for r in result["candidates"][:top]):
        print(
            "\nrefit advised: Pareto k above the threshold for many simulated outcomes; the "
            "reweighted draws are unreliable there (--refit M refits M of them per law)",
            file=sys.stderr,
        )


def _cmd_study(args) -> int:
    from ..calib import fit
    from ..calib.design_study import study

    runs = None
    if args.runs:
        if len(args.runs) != 2:
            raise ValueError("--study takes the load and the displacement run, or none")
        runs = {fit.run_settings(fit.load_run(p)).collapse_law: p for p in args.runs}
    result = study(
        replications=args.replications,
        runs=runs,
        seed=args.seed,
        check=args.check,
        workers=args.workers,
        scheduler=args.scheduler,
        progress=lambda m: print(m, file=sys.stderr, flush=True),
        out_dir=args.out,
    )
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write(result, out / "design_study.json")
    if args.json:
        print(dumps(result))
        return 0
    print("decisive (the tube's Bayes factor takes the true law to >= 0.95 from 1/2 each)")
    for arm, r in result["rates"].items():
        line = (
            f"{arm:22} right {r['right']}/{r['n']} = {r['rate']:.2f} +- {r['se']:.2f} "
            f"(wrong {r['wrong']}, undecided {r['undecided']})"
        )
        pred = result["predicted"].get(arm)
        if pred and pred.get("p_decisive") is not None:
            line += f"; design predicted {pred['p_decisive']:.2f} +- {pred['p_decisive_error']:.2f}"
        print(line)
    c = result["check"]
    if c["n"]:
        print(
            f"check: reweighted - bridged evidence over {c['n']} refits with sound k: "
            f"mean {c['mean_diff']:+.3f}, max |.| {c['max_abs_diff']:.3f} nats"
        )
    if c["refits_where_k_failed"]:
        print(f"refits where Pareto k failed: {c['refits_where_k_failed']}")
    if c.get("needed_refit"):
        print(
            f"verdicts that the reweighting's error alone could have moved (the refits "
            f"decided them): {c['needed_refit']}"
        )
    return 0
