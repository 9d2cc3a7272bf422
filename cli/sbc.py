"""``evertcal sbc``: simulation-based calibration of the calibration model.

Draws parameters from the model's priors, simulates load sweeps with the
model's own likelihood, fits each with the real pipeline and checks that the
true values' ranks among the posterior draws are uniform
(:mod:`evertcal.calib.sbc`). Writes, into ``--out``, per collapse law
``sbc_<law>.json`` (every rank, p-value, coverage row and timing) and
``sbc_<law>_ecdf.png`` (the rank ECDFs with their simultaneous bands), and one
``sbc.html`` with the tables and figures (:mod:`evertcal.reports.sbc_report`). One
line per replication goes to stderr as it finishes. The exit status is 1 when a
check fails. ``--workers N`` (a local dask cluster) or ``--scheduler ADDRESS`` run one
replication per task (:mod:`evertcal.calib.cluster`); by default they run in turn here.

The default size runs in CI (100 replications per law of 3-4 short sweeps,
2 chains x 500 draws: :data:`evertcal.calib.sbc.CI_REPS` says why 100); ``--full``
runs 200 replications with longer chains.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..jsonout import dumps
from ..reports.sbc_report import seconds, write_outputs
from .args import Choices, add_choice, add_cluster_args, add_json, add_seed, quantity

__all__ = ["register"]

CI = {"reps": 100, "draws": 500, "tune": 1000}  # calib.sbc.CI_REPS
FULL = {"reps": 200, "draws": 1000, "tune": 1000}


def register(sub) -> None:
    """Add the ``sbc`` subparser to the sub-parser action ``sub``."""
    p = sub.add_parser(
        "sbc",
        help="simulation-based calibration: is the inference itself calibrated?",
        description="Simulation-based calibration of the calibration model: prior draws, "
        "simulated sweeps, fits, and the ranks of the truths among the posterior draws.",
    )
    add_choice(
        p,
        "--law",
        choices=Choices(".calib.model", "COLLAPSE_LAWS", extra=("both",)),
        metavar="LAW",
        default="both",
        help="collapse law to check",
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
        type=quantity("pressure", "--tensile-modulus"),
        help="e.g. 227MPa: infer modulus_ratio through a materials table instead of modulus",
    )
    add_seed(p, help="replication i draws from (seed, i)")
    add_cluster_args(p, "replication")
    p.add_argument(
        "--alpha",
        type=float,
        default=0.01,
        help="family-wise false-alarm rate of the verdict, per law (default 0.01)",
    )
    add_json(p, help="print the results as JSON")
    p.set_defaults(func=_cmd_sbc)


def _cmd_sbc(args) -> int:
    from ..calib import cluster, sbc
    from ..calib.model import COLLAPSE_LAWS

    size = FULL if args.full else CI
    reps = args.reps if args.reps is not None else size["reps"]
    sampler = sbc.Sampler(
        draws=args.draws if args.draws is not None else size["draws"],
        tune=args.tune if args.tune is not None else size["tune"],
        chains=args.chains,
    )
    laws = COLLAPSE_LAWS if args.law == "both" else (args.law,)
    results = {}
    where = (
        f"on {args.scheduler}"
        if args.scheduler
        else f"{args.workers} worker(s)"
        if args.workers and args.workers > 1
        else "in this process"
    )
    try:
        # one client for both laws: each worker pays its first compilation once
        with cluster.connect(args.scheduler, args.workers) as client:
            for law in laws:
                extra = {} if args.specimens is None else {"specimens": args.specimens}
                design = sbc.Design.default(law, tensile_modulus=args.tensile_modulus, **extra)
                print(
                    f"[sbc {law}] {reps} replications, {sampler.chains} x {sampler.draws} "
                    f"draws, {where}",
                    file=sys.stderr,
                    flush=True,
                )
                results[law] = sbc.run(
                    design,
                    reps,
                    seed=args.seed,
                    sampler=sampler,
                    alpha=args.alpha,
                    progress=sys.stderr,
                    client=client,
                )
    except ValueError as err:
        print(f"evertcal sbc: error: {err}", file=sys.stderr)
        return 2
    index = write_outputs(results, Path(args.out))
    if args.json:
        print(dumps(results))
    else:
        for law, res in results.items():
            print(_text_summary(law, res))
        print(f"written to {index.resolve()}")
    return 0 if all(r["passed"] for r in results.values()) else 1


def _text_summary(law: str, res: dict) -> str:
    lines = [
        f"{law} law: {'PASSED' if res['passed'] else 'FAILED'} "
        f"({len(res['replications'])} replications, {seconds(res['wall_s'])}, "
        f"acceptance {res['acceptance_rate']:.2f}, {res['divergences']} divergences, "
        f"{len(res.get('low_ess_replications', []))} with ESS < {res['n_ranks'] - 1})"
    ]
    for q in res["quantities"]:
        cov = " ".join(f"{c['nominal']:.0%}->{c['empirical']:.0%}" for c in res["coverage"][q])
        lines.append(f"  {q:40s} p = {res['uniformity'][q]['p_value']:.3f}  coverage {cov}")
    lines += [f"  FAIL {f}" for f in res["failures"]]
    return "\n".join(lines)
