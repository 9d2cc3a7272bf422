"""``evertcal study``: what the calibration does when the world is not the model.

``evertcal study misspecification`` draws data from worlds with mechanisms the
model leaves out (:mod:`evertcal.datasets.worlds`), fits each with the settings
of its case (:data:`evertcal.calib.study.CASES`) and prints, per case and
material, the modulus bias, the coverage of its 90 % interval, the coverage of
90 % predictive intervals of held-out tubes and how often the misfit check
fired. ``evertcal study power`` fits datasets of each collapse law under both
laws and counts how often the comparison names the true law decisively, wrongly
or not at all (:mod:`evertcal.calib.power`).

Each replication is saved to ``--out`` as it finishes (one JSON file, written
atomically); running the same command again resumes, and ``summary.json``
holds the table. One line per replication goes to stderr. ``--workers N`` (a
local dask cluster) or ``--scheduler ADDRESS`` run one replication per task.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..jsonout import dumps, write
from .args import add_cluster_args, add_json, add_seed, positive_int

__all__ = ["register"]


def register(sub) -> None:
    """Add the ``study`` subparser (``misspecification``, ``power``) to ``sub``."""
    p = sub.add_parser(
        "study",
        help="misspecification and power studies on data the model did not make",
        description="Fit data drawn from worlds outside the model's family, or from each "
        "collapse law, over replications, and report how the calibration fares.",
    )
    kinds = p.add_subparsers(dest="study", required=True)
    m = kinds.add_parser(
        "misspecification",
        help="bias, coverage and misfit flags under mechanisms the model leaves out",
    )
    _common(m, "out/study/misspecification")
    m.set_defaults(func=_cmd_misspecification)
    w = kinds.add_parser("power", help="how often the collapse-law comparison names the true law")
    w.add_argument(
        "--design",
        default="seed",
        choices=("seed", "high-pressure", "long"),
        help="the sweeps: the seed's, or with an extra load sweep at 20.68 kPa or at "
        "L = 0.508 m (default seed)",
    )
    w.add_argument(
        "--cv",
        default="kfold:5",
        help="the comparison: exact grouped refits 'kfold:K' (default kfold:5) or "
        "'specimen' (K or one refit per specimen, per law), or 'loo' (PSIS-LOO of the two "
        "full fits, unreliable on most of these datasets: Pareto k above the threshold)",
    )
    _common(w, "out/study/power")
    w.set_defaults(func=_cmd_power)


def _common(p, out: str) -> None:
    p.add_argument(
        "--quick",
        action="store_true",
        help="a small run: few replications, short fits, two tubes per sweep",
    )
    p.add_argument("--reps", type=positive_int("--reps"), help="replications (per case or law)")
    p.add_argument("--draws", type=positive_int("--draws"), help="draws per chain of each fit")
    p.add_argument("--tune", type=int, help="warm-up steps per chain of each fit")
    p.add_argument("--chains", type=positive_int("--chains"), help="chains per fit")
    p.add_argument(
        "--specimens", type=positive_int("--specimens"), help="tubes per sweep and group"
    )
    add_seed(p, help="replication r draws from (seed, r) (default 0)")
    add_cluster_args(p, "replication")
    p.add_argument(
        "--out", default=out, help=f"folder of the per-replication files (default {out})"
    )
    add_json(p, help="print the summary as JSON")


def _sizes(args, quick: dict, full: dict) -> dict:
    size = dict(quick if args.quick else full)
    for key, attr in (
        ("reps", "reps"),
        ("draws", "draws"),
        ("tune", "tune"),
        ("chains", "chains"),
        ("n_specimens", "specimens"),
    ):
        if getattr(args, attr) is not None:
            size[key] = getattr(args, attr)
    size["seed"] = args.seed
    return size


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _cmd_misspecification(args) -> int:
    from dataclasses import asdict

    from ..calib import study

    size = _sizes(args, asdict(study.QUICK), asdict(study.Config()))
    config = study.Config(**size)
    print(
        f"[study] {len(study.CASES)} cases x {config.reps} replications, "
        f"{config.chains} x {config.draws} draws; results in {args.out}",
        file=sys.stderr,
        flush=True,
    )
    result = study.run(
        study.CASES,
        config,
        out=args.out,
        progress=_progress,
        workers=args.workers,
        scheduler=args.scheduler,
    )
    write(result, Path(args.out) / "summary.json")
    if args.json:
        print(dumps(result))
    else:
        print(misspecification_table(result))
    return 1 if result["failed"] else 0


def misspecification_table(result: dict) -> str:
    """The study's table as text (Markdown), one row per case and material."""
    cfg = result["config"]
    lines = [
        f"{result['n_results']} fits: {cfg['reps']} replications per case, "
        f"{cfg['chains']} x {cfg['draws']} draws ({cfg['tune']} warm-up), "
        f"{cfg['n_specimens']} tube(s) per sweep and group, {cfg['n_heldout']} held out",
        "",
        "| case | material | n | modulus bias | 90 % interval coverage | held-out 90 % "
        "predictive coverage | misfit flagged |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        lo, hi = r["coverage_ci"]
        se = r["bias_se"]
        se_text = f" ± {se:.1%}" if se == se else ""
        lines.append(
            f"| {r['case']} | {r['material']} | {r['n']} | {r['bias']:+.1%}{se_text} | "
            f"{r['coverage']:.2f} [{lo:.2f}, {hi:.2f}] | {r['predictive_coverage']:.2f} | "
            f"{r['misfit_rate']:.2f} |"
        )
    return "\n".join(lines)


def _cmd_power(args) -> int:
    from dataclasses import asdict

    from ..calib import power

    quick = {"reps": 3, "draws": 200, "tune": 300, "chains": 2, "n_specimens": 2}
    size = _sizes(args, quick, {k: v for k, v in asdict(power.PowerConfig()).items()})
    config = power.PowerConfig(**{**size, "design": args.design, "cv": args.cv})
    fits = "2 fits each" if config.cv == "loo" else f"grouped refits ({config.cv}) each"
    print(
        f"[power] {config.design} design, 2 laws x {config.reps} datasets, {fits}; "
        f"results in {args.out}",
        file=sys.stderr,
        flush=True,
    )
    result = power.run(
        config,
        out=args.out,
        progress=_progress,
        workers=args.workers,
        scheduler=args.scheduler,
    )
    write(result, Path(args.out) / config.design / "summary.json")
    if args.json:
        print(dumps(result))
    else:
        print(power_table(result))
    return 1 if result["failed"] else 0


def _fraction(x) -> str:
    return "not asked" if x is None else f"{x:.2f}"


def power_table(result: dict) -> str:
    """The power study's table as text (Markdown), one row per true law."""
    lines = [
        f"design {result['design']}: decisive = {result['decisive']}",
        "",
        "| true law | datasets | right | wrong | undecided | leaning right | PSIS-LOO "
        "unreliable | everted groups (right/wrong/undecided) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        groups = "; ".join(
            f"{g}: {v['right']:.2f}/{v['wrong']:.2f}/{v['undecided']:.2f}"
            for g, v in r["groups"].items()
        )
        rates = " | ".join(_rate(r, v) for v in ("right", "wrong", "undecided"))
        lines.append(
            f"| {r['law']} | {r['n']} | {rates} | {r['leaning_right']:.2f} | "
            f"{_fraction(r['loo_unreliable'])} | {groups} |"
        )
    if any("ci" in r for r in result["rows"]):
        lines += ["", "In brackets: Clopper-Pearson 95 % intervals of each rate."]
    return "\n".join(lines)


def _rate(row: dict, verdict: str) -> str:
    if "ci" not in row:  # a summary written before the intervals were
        return f"{row[verdict]:.2f}"
    lo, hi = row["ci"][verdict]
    return f"{row[verdict]:.2f} [{lo:.2f}, {hi:.2f}]"
