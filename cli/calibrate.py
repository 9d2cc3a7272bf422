"""``evertcal calibrate`` and ``evertcal compare``: fit a measurement table, rank runs by LOO.

``calibrate`` checks ``--out`` before sampling and writes nothing when interrupted
(exit 130); a run whose diagnostics make it unusable is refused.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..jsonout import dumps
from ..sampling import TUNE
from .args import (
    COLLAPSE_LAWS,
    CURVATURE_LAWS,
    DISCREPANCIES,
    SAMPLERS,
    Choices,
    add_choice,
    add_cluster_args,
    add_json,
    add_seed,
    quantity,
)

__all__ = ["NEAR_HINGE", "print_summary", "register"]

NEAR_HINGE = Choices(".calib.model", "NEAR_HINGE")


def register(sub) -> None:
    """Add the ``calibrate`` and ``compare`` subparsers to ``sub``."""
    p = sub.add_parser("calibrate", help="Bayesian calibration of a measurement table")
    p.add_argument("data", help="measurement CSV (tidy, unit-suffixed columns)")
    p.add_argument("--materials", help="materials CSV with tensile_modulus_<unit>")
    add_choice(p, "--collapse-law", choices=COLLAPSE_LAWS, metavar="LAW", default="load")
    add_choice(
        p, "--law", choices=CURVATURE_LAWS, metavar="LAW", default="comer", help="curvature law"
    )
    add_choice(
        p,
        "--near-hinge",
        dest="straight_near_hinge",
        choices=NEAR_HINGE,
        metavar="MODE",
        default="scaled",
        help="deflection of tubes that hold beyond the small-rotation hinge (f_s > 1, the "
        "straight tubes): xi / smoothmax(1, f_s) (scaled), the plain law (hinge), or "
        "large rotation for every tip deflection (elastica)",
    )
    add_choice(
        p,
        "--discrepancy",
        choices=DISCREPANCIES,
        metavar="KIND",
        default="none",
        help="model-discrepancy term on the log deflection: none, or hsgp (a smooth "
        "function of xi_L per material and construction; see evertcal.calib.discrepancy)",
    )
    p.add_argument(
        "--out",
        required=True,
        help="run file to write (netCDF); checked before sampling, and an interrupted "
        "calibration (Ctrl-C) writes nothing and leaves an existing file untouched",
    )
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument(
        "--tune",
        type=int,
        default=TUNE,
        help=f"warm-up steps per chain (default {TUNE}, measured: evertcal.sampling.TUNE)",
    )
    p.add_argument("--chains", type=int, default=4)
    add_seed(p)
    add_choice(
        p,
        "--sampler",
        choices=SAMPLERS,
        metavar="SAMPLER",
        default="nutpie",
        help="NUTS (nutpie, pymc) or an approximation (laplace, advi, fullrank_advi, smc)",
    )
    add_physics_args(p)
    add_json(p)
    p.set_defaults(func=_cmd_calibrate)

    p = sub.add_parser("compare", help="LOO comparison of collapse laws between runs")
    p.add_argument("runs", nargs="+", help="two or more run files")
    add_json(p, help="print JSON")
    p.add_argument(
        "--cv",
        type=_cv_choice,
        metavar="CV",
        help="also compare by exact grouped cross-validation, refitting without whole "
        "specimens: specimen (leave one out), kfold:K (stratified), or auto (kfold:5 when "
        "PSIS-LOO's Pareto k is above ArviZ's threshold)",
    )
    p.add_argument("--draws", type=int, help="draws per chain of each refit (default 500)")
    p.add_argument("--tune", type=int, help="warm-up steps of each refit (default 500)")
    p.add_argument("--chains", type=int, help="chains of each refit (default 2)")
    add_seed(p, help="seed of the folds and refits (default 0)")
    add_cluster_args(p, "--cv refit")
    p.set_defaults(func=_cmd_compare)


def add_physics_args(p) -> None:
    """The physics options of the model (``calib.Settings``; see calib/physics.py)."""
    p.add_argument(
        "--self-weight",
        choices=("off", "data"),
        default="off",
        metavar="WHICH",
        help="self-weight in the model: 'off' (weightless tube; the run says it was "
        "neglected) or 'data' (each row's weight_per_length, given or from the "
        "material's areal density); one of %(choices)s (default %(default)s)",
    )
    p.add_argument(
        "--pressure-accuracy",
        type=quantity("pressure", "--pressure-accuracy"),
        default=0.0,
        metavar="P",
        help="errors in variables: the gauge's accuracy, e.g. 0.345kPa; each sweep's true "
        "pressure is latent around the recorded one with this sd (default 0: exact)",
    )
    p.add_argument(
        "--radius-accuracy",
        type=quantity("length", "--radius-accuracy"),
        default=0.0,
        metavar="R",
        help="errors in variables: the radius's accuracy, e.g. 0.1mm; each specimen's true "
        "radius is latent around the recorded one with this sd (default 0: exact)",
    )


def _cv_choice(text: str) -> str:
    import argparse

    from ..calib.crossval import parse_cv  # only when --cv is given

    try:
        parse_cv(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


_HUMAN = {"Pa": (1e-6, "MPa"), "m": (1e3, "mm"), "1": (1.0, "")}


def print_summary(params: dict, diag: dict, excluded: dict) -> None:
    """Print the parameter table of :func:`evertcal.calib.fit.summary` and the diagnostics."""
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
    from ..atomic import check_writable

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
    from ..calib import adequacy, fit, physics
    from ..calib.model import Settings
    from ..datasets import load

    ds = load(args.data, materials=args.materials)
    settings = Settings(
        collapse_law=args.collapse_law,
        law=args.law,
        self_weight=args.self_weight,
        straight_near_hinge=args.straight_near_hinge,
        discrepancy=args.discrepancy,
    )
    print(
        f"calibrating {ds.sizes['obs']} rows of {args.data} "
        f"(collapse law: {args.collapse_law}, {args.chains} chains x {args.draws} draws, "
        f"{args.sampler})",
        file=sys.stderr,
        flush=True,
    )
    print(f"physics: {physics.describe(settings, ds)}", file=sys.stderr, flush=True)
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
        print_summary(params, diag, excluded)
        print(f"\nrun written to {out}")
    for w in fit.diagnostic_warnings(diag):
        print(f"WARNING: {w}", file=sys.stderr)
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
    from ..calib import fit

    _distinct_runs(args.runs)
    trees = [fit.load_run(p) for p in args.runs]
    laws = [fit.run_settings(t).collapse_law for t in trees]
    names = laws if len(set(laws)) == len(laws) else [str(Path(p)) for p in args.runs]
    runs = dict(zip(names, trees, strict=True))
    result = fit.compare(runs)
    if len(runs) == 2:
        from ..calib.comparison import compare_by_group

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
    from ..calib import crossval

    rec = crossval.cv_recommendation(runs)
    result["loo_reliability"] = rec["reliability"]
    result["cv"] = None
    if args.cv is None:
        return
    kw = {k: getattr(args, k) for k in ("draws", "tune", "chains") if getattr(args, k) is not None}

    def progress(text):
        print(f"      {text}", file=sys.stderr, flush=True)

    result["cv"] = crossval.compare_cv(
        runs,
        cv=args.cv,
        seed=args.seed,
        progress=progress,
        scheduler=args.scheduler,
        workers=args.workers,
        **kw,
    )


def _print_cv(result) -> None:
    for name, r in result.get("loo_reliability", {}).items():
        if not r["reliable"]:
            print(f"\nWARNING ({name}): {r['message']}")
    cvr = result.get("cv")
    if cvr is None:
        return
    print("\n" + "\n".join(cv_lines(cvr)))


def cv_lines(cvr: dict) -> list[str]:
    """The grouped cross-validation table as lines of text: the total, then per group."""
    a, b = cvr["names"]
    lines = [
        f"grouped cross-validation ({cvr['cv']}, {cvr['n_folds']} folds; held-out specimens "
        f"scored as new tubes; {a} minus {b}, positive favours {a}):"
    ]
    from ..calib.crossval import table_rows

    for r in table_rows(cvr):
        verdict = r["verdict"] + (" [same law in both runs]" if r["same_law"] else "")
        lines.append(
            f"  {r['material']:6} {r['construction']:9} n={r['n_specimens']:3d}  "
            f"elpd {r['elpd'][a]:9.2f} {r['elpd'][b]:9.2f}  "
            f"{r['diff']:+8.2f} +- {r['se']:5.2f}  -> {verdict}"
        )
    return lines
