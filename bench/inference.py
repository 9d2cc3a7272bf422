"""Inference benchmark: error against run time of each inference method, in one process.

``evertcal bench inference`` calls :func:`run` and prints :func:`format_table`.
On the bundled default dataset (:func:`evertcal.datasets.load_default`) under the
``load`` collapse law, a long nutpie run is the reference; every method is then
run through :func:`evertcal.calib.fit.calibrate`, exactly as a user would call it:

``laplace``, ``advi``, ``fullrank_advi``, ``smc``
    The approximate methods of :mod:`evertcal.calib.approx` (1000 draws each).
    ``smc`` does not apply to this model (its per-specimen collapse variables are
    ``pm.Flat``) and is recorded as skipped with the reason.
``nutpie_2chains``
    nutpie with 2 chains x 1000 draws after 1000 tuning steps: the cheapest NUTS
    run that is still adapted, a quick look whose errors are Monte Carlo noise rather
    than the bias of an approximation. Shorter runs were measured on the bundled
    data and are not cheaper: once adapted, a draw costs 15 leapfrog steps and the
    tuning dominates, so 2 x 250 draws after 1000 steps took 85-115 % of the CPU time
    of 2 x 1000; with 500 tuning steps one chain of a seed was not adapted yet (58
    steps per draw, slower than 2 x 1000), and 2 x 300 after 300 (what
    ``evertcal demo --fast`` ran) took longer than 4 x 1000 after 1000.
``nuts_pymc``
    PyMC's own NUTS (``sampler="pymc"``, one process).
``nutpie``
    The default of ``calibrate``: nutpie, 4 chains x 1000 draws after 1000 tuning steps.

Measures
--------
Wall time
    Of the whole ``calibrate`` call (building and compiling the model, inference,
    log-likelihood and posterior predictive draws), and of its inference part
    (up to the last posterior draw). The PyTensor graphs are compiled in every call;
    the universal functions' numba kernels and nutpie's own first-call compilation
    once per process, before anything is timed (``warm_up_s``). ``time_ratio``
    divides a method's wall time by the reference's, measured in the same process:
    machines are noisy, ratios less so. On a machine shared with other work the load
    can change between runs, so the CPU time of the process (all threads;
    ``cpu_ratio``) and the 1-minute load average before each run are recorded too.
Parameter errors
    For each scalar of :data:`PARAMETERS` (``modulus`` per material, which gives the
    same numbers as ``modulus_ratio``; ``collapse_factor`` per material x
    construction; ``sigma`` per material x construction; ``collapse_scatter``): the error of the
    posterior mean in reference sds, ``|mean - ref_mean| / ref_sd``, and the sd
    ratio ``sd / ref_sd`` (:func:`moment_errors`).
Collapse probability
    At :data:`FRACTIONS` of each group's collapse load at the seed's conditions
    (L = 0.357 m, p = 10.34 kPa, R = 12.7 mm): the reference's posterior mean collapse
    factor times pi p R^3 / L. For each draw P = Phi((log(Q L / (pi p R^3)) -
    log collapse_factor[m, c]) / collapse_scatter), averaged over the draws
    (:func:`collapse_probability`); the error is ``|P - P_ref|``.

A method is acceptable for exploration (:data:`ACCEPT`) when every parameter mean
is within half a reference sd, every sd within a factor of two, and every collapse
probability within 0.1 of the reference. The recommendation line of
:func:`format_table` is derived from these numbers (:func:`recommend`): the fastest
acceptable method of :data:`EXPLORATION` for exploration, and the fastest NUTS run
whose diagnostics pass (R-hat <= 1.01, bulk ESS >= 400, no divergences) for the paper,
fastest by CPU time.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
import traceback

import numpy as np
from scipy.special import ndtr

from ..calib import approx, fit
from ..calib.model import Settings

__all__ = [
    "ACCEPT",
    "EXPLORATION",
    "FRACTIONS",
    "METHODS",
    "PARAMETERS",
    "SEED_CONDITIONS",
    "SIZES",
    "collapse_probability",
    "format_table",
    "moment_errors",
    "recommend",
    "run",
]

PARAMETERS = ("modulus", "collapse_factor", "sigma", "collapse_scatter")
"""The key parameters whose posterior mean and sd are compared with the reference."""
SEED_CONDITIONS = {"length": 0.357, "pressure": 10.34e3, "radius": 12.7e-3}
"""The seed's sweep conditions (m, Pa, m) at which collapse probabilities are compared."""
FRACTIONS = (0.9, 0.97, 1.0, 1.03)
"""Design loads as fractions of each group's collapse load. The bundled groups' collapse
factors scatter by about 1.5 % (log-sd), so 0.97 and 1.03 sit on the shoulders of
the collapse probability, 1.0 at its middle, and 0.9 (a 10 % margin) in its tail."""
ACCEPT = {"mean_error_max": 0.5, "sd_ratio_min": 0.5, "sd_ratio_max": 2.0, "prob_error_max": 0.1}
"""What an approximation must reach, against the reference, to be used for exploration."""
METHODS = ("laplace", "advi", "fullrank_advi", "smc", "nutpie_2chains", "nuts_pymc", "nutpie")
APPROXIMATE = ("laplace", "advi", "fullrank_advi", "smc")
EXPLORATION = (*APPROXIMATE, "nutpie_2chains")
"""Candidates for a quick look: the approximations, and a short NUTS run (whose errors are
Monte Carlo noise, not the bias of an approximation)."""
NUTS = ("nutpie_2chains", "nutpie", "nuts_pymc")
SEED = 20240611

SIZES = {
    "full": {
        "subset": None,
        "reference": {"sampler": "nutpie", "chains": 4, "draws": 2000, "tune": 1000},
        "laplace": {"sampler": "laplace", "draws": 1000},
        "advi": {"sampler": "advi", "draws": 1000},
        "fullrank_advi": {"sampler": "fullrank_advi", "draws": 1000},
        "smc": {"sampler": "smc", "draws": 1000},
        "nutpie_2chains": {"sampler": "nutpie", "chains": 2, "draws": 1000, "tune": 1000},
        "nuts_pymc": {"sampler": "pymc", "chains": 4, "draws": 1000, "tune": 1000},
        "nutpie": {"sampler": "nutpie", "chains": 4, "draws": 1000, "tune": 1000},
    },
    "quick": {
        "subset": None,
        "reference": {"sampler": "nutpie", "chains": 2, "draws": 1000, "tune": 1000},
        "laplace": {"sampler": "laplace", "draws": 1000},
        "advi": {"sampler": "advi", "draws": 1000},
        "fullrank_advi": {"sampler": "fullrank_advi", "draws": 1000},
        "smc": {"sampler": "smc", "draws": 1000},
        "nutpie_2chains": {"sampler": "nutpie", "chains": 2, "draws": 1000, "tune": 1000},
        "nuts_pymc": {"sampler": "pymc", "chains": 2, "draws": 500, "tune": 500},
        "nutpie": {"sampler": "nutpie", "chains": 4, "draws": 1000, "tune": 1000},
    },
    # for tests: the load-sweep scene only, and runs too short to mean anything
    "tiny": {
        "subset": ("load_sweep",),
        "reference": {"sampler": "nutpie", "chains": 2, "draws": 100, "tune": 100},
        "laplace": {"sampler": "laplace", "draws": 200},
        "advi": {"sampler": "advi", "draws": 200, "options": {"n": 200}},
        "fullrank_advi": {"sampler": "fullrank_advi", "draws": 200, "options": {"n": 200}},
        "smc": {"sampler": "smc", "draws": 200},
        "nutpie_2chains": {"sampler": "nutpie", "chains": 2, "draws": 50, "tune": 50},
        "nuts_pymc": {"sampler": "pymc", "chains": 2, "draws": 50, "tune": 50},
        "nutpie": {"sampler": "nutpie", "chains": 2, "draws": 100, "tune": 100},
    },
}
"""Run lengths per benchmark size: ``full`` (default), ``quick`` (``run(quick=True)``) and
``tiny`` (tests only: a subset of the data, numbers without meaning)."""


def moment_errors(draws, ref_draws) -> tuple[float, float]:
    """Error of a sample's mean and sd against a reference sample, in reference sds.

    Parameters
    ----------
    draws, ref_draws : array_like of float
        Draws of one scalar (any shape; flattened), at least two of each, with a
        reference sd > 0.

    Returns
    -------
    mean_error : float
        ``|mean(draws) - mean(ref_draws)| / sd(ref_draws)``.
    sd_ratio : float
        ``sd(draws) / sd(ref_draws)``. Both sds are the sample sds (ddof = 1).
    """
    x = np.asarray(draws, dtype=float).ravel()
    r = np.asarray(ref_draws, dtype=float).ravel()
    for name, v in (("draws", x), ("ref_draws", r)):
        if v.size < 2 or not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must hold at least 2 finite values, got {v.size}")
    ref_sd = float(np.std(r, ddof=1))
    if not ref_sd > 0:
        raise ValueError(f"ref_draws must have an sd > 0, got {ref_sd}")
    return abs(float(np.mean(x)) - float(np.mean(r))) / ref_sd, float(np.std(x, ddof=1)) / ref_sd


def collapse_probability(collapse_factor, collapse_scatter, moment_fraction):
    """Posterior predictive collapse probability of a new specimen under the load law.

    Parameters
    ----------
    collapse_factor : array_like of float, shape (n,)
        Draws of the group's collapse factor (> 0).
    collapse_scatter : array_like of float, shape (n,)
        Draws of the log-sd of a specimen's factor around it (> 0).
    moment_fraction : array_like of float
        Root moment fractions Q L / (pi p R^3) (> 0), any shape.

    Returns
    -------
    ndarray of float
        The mean over the draws of Phi((log x - log collapse_factor) / collapse_scatter),
        shaped like ``moment_fraction``.
    """
    cf = np.asarray(collapse_factor, dtype=float).ravel()
    sc = np.asarray(collapse_scatter, dtype=float).ravel()
    x = np.asarray(moment_fraction, dtype=float)
    if cf.shape != sc.shape or cf.size == 0:
        raise ValueError(
            f"collapse_factor and collapse_scatter must be equally many draws, got "
            f"{cf.size} and {sc.size}"
        )
    for name, v in (
        ("collapse_factor", cf),
        ("collapse_scatter", sc),
        ("moment_fraction", x),
    ):
        if not np.all(np.isfinite(v) & (v > 0)):
            raise ValueError(f"{name} must be finite and > 0, got {v[~(np.isfinite(v) & (v > 0))]}")
    z = (np.log(x)[..., None] - np.log(cf)) / sc
    return ndtr(z).mean(axis=-1)


def _flat(post, name):
    da = post[name]
    extra = [d for d in da.dims if d not in ("chain", "draw")]
    da = da.stack(sample=("chain", "draw")).transpose(*extra, "sample")
    return da


def _labels(da):
    """(label, draws) for every scalar of a stacked DataArray."""
    extra = [d for d in da.dims if d != "sample"]
    if not extra:
        return [(da.name, da.values)]
    out = []
    for idx in np.ndindex(*[da.sizes[d] for d in extra]):
        sel = {d: i for d, i in zip(extra, idx, strict=True)}
        coords = ",".join(str(da[d].values[i]) for d, i in sel.items())
        out.append((f"{da.name}[{coords}]", da.isel(sel).values))
    return out


def _conditions(ref_post) -> list[dict]:
    c = SEED_CONDITIONS
    qmax = math.pi * c["pressure"] * c["radius"] ** 3 / c["length"]
    cf = ref_post["collapse_factor"].mean(("chain", "draw"))
    out = []
    for m in cf["material"].values:
        for k in cf["construction"].values:
            mean = float(cf.sel(material=m, construction=k))
            for frac in FRACTIONS:
                out.append(
                    {
                        "material": str(m),
                        "construction": str(k),
                        "fraction": frac,
                        "load": frac * mean * qmax,
                        "moment_fraction": frac * mean,
                        **c,
                    }
                )
    return out


def _probabilities(post, conditions) -> list[float]:
    sc = post["collapse_scatter"].values.ravel()
    out = []
    for cond in conditions:
        cf = post["collapse_factor"].sel(
            material=cond["material"], construction=cond["construction"]
        )
        out.append(float(collapse_probability(cf.values.ravel(), sc, cond["moment_fraction"])))
    return out


def _errors(tree, ref_tree, conditions, p_ref) -> dict:
    post, ref = tree["posterior"], ref_tree["posterior"]
    params = {}
    for name in PARAMETERS:
        for (label, x), (_, r) in zip(
            _labels(_flat(post, name)), _labels(_flat(ref, name)), strict=True
        ):
            me, sr = moment_errors(x, r)
            params[label] = {"mean_error": me, "sd_ratio": sr}
    probs = _probabilities(post, conditions)
    perr = [abs(p - q) for p, q in zip(probs, p_ref, strict=True)]
    worst = max(params, key=lambda k: params[k]["mean_error"])
    return {
        "mean_error_max": max(v["mean_error"] for v in params.values()),
        "worst_parameter": worst,
        "sd_ratio_min": min(v["sd_ratio"] for v in params.values()),
        "sd_ratio_max": max(v["sd_ratio"] for v in params.values()),
        "prob_error_max": max(perr),
        "parameters": params,
        "probabilities": probs,
    }


def _json_float(v):
    return None if v is None or not math.isfinite(v) else float(v)


def _calibrate(ds, cfg, seed):
    """Run ``calibrate``; return the run and its times (wall, inference, CPU of all threads)."""
    kw = {k: v for k, v in cfg.items() if k != "sampler"}
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    tree = fit.calibrate(
        ds, Settings("load"), sampler=cfg["sampler"], seed=seed, progress=False, **kw
    )
    times = {
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "inference_s": json.loads(tree.attrs["sampler"])["inference_s"],
        "loadavg_before": load,
    }
    return tree, times


def _diag(tree) -> dict:
    d = fit.diagnostics(tree)
    out = {
        "max_r_hat": _json_float(d["max_r_hat"]),
        "min_ess_bulk": _json_float(d["min_ess_bulk"]),
        "divergences": d["divergences"],
    }
    if "pareto_k" in d:
        out["pareto_k"] = _json_float(d["pareto_k"])
    stats = tree["sample_stats"]
    if "n_steps" in stats:  # leapfrog steps per kept draw: the cost that load does not change
        out["steps_per_draw"] = float(stats["n_steps"].mean())
    return out


def _warm_up(ds) -> float:
    """Pay the once-per-process compilations before anything is timed; return their time.

    The universal functions' numba kernels, and nutpie's own first-call compilation:
    on the bundled data the first nutpie run of a process took about 5 s longer than
    the next one of the same size (12 s against 7 s for 2 x 10 draws), which would
    be charged to the reference alone.
    """
    import pymc as pm

    from ..calib.model import build_model, prepare

    t0 = time.perf_counter()
    model = build_model(prepare(ds), Settings("load"))
    model.compile_logp()(model.initial_point())
    model.compile_dlogp()(model.initial_point())
    pm.sample(
        model=model,
        draws=5,
        tune=5,
        chains=1,
        nuts_sampler="nutpie",
        progressbar=False,
        random_seed=0,
        compute_convergence_checks=False,
    )
    return time.perf_counter() - t0


def _subset(ds, scenes):
    keep = np.flatnonzero(np.isin(ds["scene"].values.astype(str), scenes))
    out = ds.isel(obs=keep)
    out.attrs = dict(ds.attrs)
    return out


def _acceptable(r: dict) -> bool:
    return (
        r["status"] == "ok"
        and r["mean_error_max"] <= ACCEPT["mean_error_max"]
        and ACCEPT["sd_ratio_min"] <= r["sd_ratio_min"]
        and r["sd_ratio_max"] <= ACCEPT["sd_ratio_max"]
        and r["prob_error_max"] <= ACCEPT["prob_error_max"]
    )


def _nuts_passes(r: dict) -> bool:
    d = r.get("diagnostics") or {}
    rh, es = d.get("max_r_hat"), d.get("min_ess_bulk")
    return (
        r["status"] == "ok"
        and rh is not None
        and rh <= fit.THRESHOLDS["r_hat"]
        and es is not None
        and es >= fit.THRESHOLDS["ess_bulk"]
        and d.get("divergences", 1) == 0
    )


def recommend(results: dict) -> dict:
    """The fastest acceptable quick look, and the fastest NUTS run that passes diagnostics.

    Fastest by CPU time (all threads), which the changing load of a shared machine
    moves less than the wall time.

    Parameters
    ----------
    results : dict
        From :func:`run`.

    Returns
    -------
    dict
        ``{"exploration": name or None, "paper": name or None}``, the method names of
        ``results["methods"]``.
    """
    methods = results["methods"]
    ok_approx = [n for n in EXPLORATION if n in methods and _acceptable(methods[n])]
    ok_nuts = [n for n in NUTS if n in methods and _nuts_passes(methods[n])]

    def fastest(names):  # by CPU time: the load of a shared machine changes between runs
        return min(names, key=lambda n: methods[n]["cpu_s"]) if names else None

    return {"exploration": fastest(ok_approx), "paper": fastest(ok_nuts)}


def run(quick: bool = False, progress=None, size: str | None = None) -> dict:
    """Run the benchmark and return its results (JSON-serialisable).

    Parameters
    ----------
    quick : bool
        The ``quick`` size (a shorter reference and PyMC NUTS run; a few minutes).
    progress : callable, optional
        Called with a line of text before each stage.
    size : {"full", "quick", "tiny"}, optional
        Overrides ``quick``; ``tiny`` (a subset of the data, very short runs) is for tests.

    Returns
    -------
    dict
        ``settings``, ``conditions`` (with the reference's collapse probabilities),
        ``reference`` (wall time, diagnostics), ``methods`` (per method: ``status``
        "ok", "skipped" or "failed" with its ``reason``; wall and inference times,
        ``time_ratio`` to the reference, the error summaries and their per-parameter
        values, diagnostics), ``recommendation`` and ``machine`` (load averages at the
        start and the end).
    """
    from ..datasets import load_default

    size = size or ("quick" if quick else "full")
    if size not in SIZES:
        raise ValueError(f"size must be one of {tuple(SIZES)}, got {size!r}")
    say = progress or (lambda *_: None)
    cfg = SIZES[size]
    load_start = os.getloadavg()
    ds = load_default()
    if cfg["subset"]:
        ds = _subset(ds, cfg["subset"])
    say("once-per-process compilation (not timed)")
    warm_up_s = _warm_up(ds)
    ref_cfg = cfg["reference"]
    say(
        f"reference: {ref_cfg['sampler']} {ref_cfg['chains']} x {ref_cfg['draws']} "
        f"(tune {ref_cfg['tune']})"
    )
    ref_tree, ref_times = _calibrate(ds, ref_cfg, SEED)
    ref_post = ref_tree["posterior"]
    conditions = _conditions(ref_post)
    p_ref = _probabilities(ref_post, conditions)
    for c, p in zip(conditions, p_ref, strict=True):
        c["p_ref"] = p
    methods = {}
    for i, name in enumerate(METHODS):
        mcfg = cfg[name]
        say(f"[{i + 1}/{len(METHODS)}] {name}")
        rec = {"status": "ok", "reason": None, "config": mcfg}
        try:
            tree, times = _calibrate(ds, mcfg, SEED + 1 + i)
        except approx.ApproximationError as err:
            rec |= {"status": "skipped", "reason": str(err)}
        except Exception as err:  # a method that breaks is a result, not a crash
            rec |= {
                "status": "failed",
                "reason": f"{type(err).__name__}: {err}",
                "traceback": traceback.format_exc(limit=4),
            }
        else:
            rec |= {
                **times,
                "time_ratio": times["wall_s"] / ref_times["wall_s"],
                "cpu_ratio": times["cpu_s"] / ref_times["cpu_s"],
                "inference_ratio": times["inference_s"] / ref_times["inference_s"],
                **_errors(tree, ref_tree, conditions, p_ref),
                "diagnostics": _diag(tree),
            }
            rec["acceptable"] = _acceptable(rec)
        methods[name] = rec
    import pymc

    results = {
        "quick": size != "full",
        "size": size,
        "settings": {
            "data": str(ds.attrs.get("source", "")),
            "rows": int(ds.sizes["obs"]),
            "scenes": ", ".join(cfg["subset"]) if cfg["subset"] else "all scenes",
            "collapse_law": "load",
            "reference": ref_cfg,
            "accept": ACCEPT,
            "fractions": list(FRACTIONS),
        },
        "conditions": conditions,
        "reference": {**ref_times, "diagnostics": _diag(ref_tree)},
        "warm_up_s": warm_up_s,
        "methods": methods,
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": list(load_start),
            "loadavg_end": list(os.getloadavg()),
            "python": platform.python_version(),
            "pymc": pymc.__version__,
        },
    }
    results["recommendation"] = recommend(results)
    return results


def _num(v, fmt):
    return "-" if v is None else format(v, fmt)


def format_table(results: dict) -> str:
    """A readable table of :func:`run`'s results, with a recommendation derived from them."""
    s, ref = results["settings"], results["reference"]
    rc = s["reference"]
    lines = [
        f"inference benchmark: {s['rows']} rows ({s['scenes']}), collapse law {s['collapse_law']}"
        + ("" if results["size"] == "full" else f" [{results['size']}]"),
        f"reference: {rc['sampler']} {rc['chains']} x {rc['draws']} (tune {rc['tune']}), "
        f"{ref['wall_s']:.1f} s wall ({ref['inference_s']:.1f} s to the draws, "
        f"{ref['cpu_s']:.1f} s CPU, load {ref['loadavg_before']:.1f} before); "
        f"R-hat {_num(ref['diagnostics']['max_r_hat'], '.3f')}, "
        f"ESS {_num(ref['diagnostics']['min_ess_bulk'], '.0f')}",
        "x ref, cpu x: wall and CPU time over the reference's; load: 1-min load average "
        "before the run",
        "errors against the reference: |mean - ref| / ref sd and sd / ref sd over "
        f"{', '.join(PARAMETERS)}; |P - P_ref| of collapse at "
        + ", ".join(f"{f:g}" for f in s["fractions"])
        + " x each group's collapse load",
        "",
    ]
    head = (
        f"{'method':14} {'wall s':>7} {'x ref':>6} {'cpu x':>6} {'load':>5} {'|dmean|':>8} "
        f"{'sd ratio':>11} {'|dP|':>6} {'k-hat':>6} {'R-hat':>6} {'ESS':>6}  verdict"
    )
    lines += [head, "-" * len(head)]
    for name, r in results["methods"].items():
        if r["status"] != "ok":
            lines.append(f"{name:14} {r['status']}: {r['reason']}")
            continue
        d = r["diagnostics"]
        verdicts = []
        if name in EXPLORATION:
            verdicts.append("acceptable" if r["acceptable"] else "not acceptable")
        if name in NUTS:
            verdicts.append("diagnostics pass" if _nuts_passes(r) else "diagnostics fail")
        verdict = ", ".join(verdicts)
        lines.append(
            f"{name:14} {r['wall_s']:7.1f} {r['time_ratio']:6.2f} {r['cpu_ratio']:6.2f} "
            f"{r['loadavg_before']:5.1f} {r['mean_error_max']:8.2f} "
            f"{r['sd_ratio_min']:5.2f}-{r['sd_ratio_max']:<5.2f} {r['prob_error_max']:6.3f} "
            f"{_num(d.get('pareto_k'), '6.2f'):>6} {_num(d['max_r_hat'], '6.3f'):>6} "
            f"{_num(d['min_ess_bulk'], '6.0f'):>6}  {verdict}"
        )
    lines.append("")
    for name, r in results["methods"].items():
        if r["status"] == "ok":
            w = r["parameters"][r["worst_parameter"]]
            lines.append(
                f"{name:14} worst mean: {r['worst_parameter']} "
                f"({w['mean_error']:.2f} sd off, sd ratio {w['sd_ratio']:.2f})"
            )
    a = ACCEPT
    lines += [
        "",
        f"acceptable for exploration: |dmean| <= {a['mean_error_max']} sd, sd ratio in "
        f"[{a['sd_ratio_min']}, {a['sd_ratio_max']}], |dP| <= {a['prob_error_max']}",
    ]
    rec, methods = results["recommendation"], results["methods"]
    if rec["exploration"]:
        e = methods[rec["exploration"]]
        explore = (
            f"{rec['exploration']} for exploration ({e['wall_s']:.1f} s wall, "
            f"{e['cpu_ratio']:.2f} x the reference's CPU time; means within "
            f"{e['mean_error_max']:.2f} sd, |dP| <= {e['prob_error_max']:.3f})"
        )
    else:
        explore = "no approximation is acceptable: explore with NUTS too"
    if rec["paper"]:
        p = methods[rec["paper"]]
        paper = (
            f"{rec['paper']} for the paper ({p['wall_s']:.1f} s wall, "
            f"{p['cpu_ratio']:.2f} x the reference's CPU time, "
            f"R-hat {p['diagnostics']['max_r_hat']:.3f}, "
            f"ESS {p['diagnostics']['min_ess_bulk']:.0f}, "
            f"{p['diagnostics']['divergences']} divergences)"
        )
    else:
        paper = "no NUTS run passed its diagnostics here: run longer for the paper"
    lines.append(f"recommendation: {explore}; {paper}")
    m = results["machine"]
    lines.append(
        f"load average (1 min) {m['loadavg_start'][0]:.2f} at start, "
        f"{m['loadavg_end'][0]:.2f} at end, on {m['cpus']} CPUs"
    )
    return "\n".join(lines)
