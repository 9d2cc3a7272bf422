"""Calibration benchmark: the fast model against a naive baseline, measured in one run.

``evertcal bench calibrate`` calls :func:`run`. Everything is measured on the
bundled default dataset (:func:`evertcal.datasets.load_default`: all five
scenes, both materials, both constructions) under the ``load`` collapse law:

``fast_nutpie``
    The model of :mod:`evertcal.calib.model` with the compiled Ops of
    :mod:`evertcal.calib.ops`, sampled by
    ``pm.sample(nuts_sampler="nutpie", chains=4, draws=1000, tune=TUNE,
    cores=NUTPIE_CORES)``: the chains run on threads over every CPU (PyMC's
    own default would give nutpie one thread here, see :data:`NUTPIE_CORES`).
    Wall time runs from building the model to ``pm.sample`` returning, so it
    includes PyTensor's rewrites and numba compilation (in-process cold; the
    on-disk numba cache of PyTensor may be warm from an earlier run).
``fast_pymc``
    The same model under PyMC's own NUTS (``cores=1``, one process), for
    reference.
``naive``
    The same model with the universal functions replaced by the naive Ops of
    :mod:`evertcal.bench.naive` (scipy quadrature per element, central finite
    differences for the gradient), compiled with the C linker and sampled by
    PyMC's NUTS: one chain of ``NAIVE_DRAWS`` draws. Every gradient costs about
    0.2 s, so it cannot tune itself: tuning PyMC's NUTS takes hundreds of
    iterations of about a hundred gradients each (a first attempt with its
    own 30 + 30 iterations was still running after half an hour). It is given the
    ``fast_pymc`` run's adaptation instead, with no tuning of its own: that
    run's diagonal mass matrix (the posterior variance of each unconstrained
    coordinate), final step size, and last draw as the start. That is
    generous to the baseline (its tuning is free and its chain starts in the
    typical set), so the ratios are conservative. The ESS of so short a chain
    is a noisy estimate, which is why the gradient ratio is also reported.
``gradient``
    The robust number: ``model.compile_dlogp()`` of each model, timed over
    many calls at the same point (the last draw of the first nutpie chain).
    Their ratio does not depend on the sampler, its tuning or chain length.

ESS is the minimum bulk ESS over :data:`ESS_PARAMETERS`; ESS per second
divides it by the wall time (compilation included). Ratios:

- ``ess_per_s``: fast (nutpie) ESS/s over naive ESS/s, the issue's target;
- ``ess_per_s_same_sampler``: fast under PyMC NUTS over naive (same sampler);
- ``ess_per_s_projected``: fast ESS/s over what the naive model would reach on
  the fast run's own trajectories, ``ESS / (gradient evaluations x naive
  gradient time)``, a lower bound on the naive time, so a conservative ratio
  that does not rest on the short chain's ESS;
- ``gradient_time``: naive over fast time per ``dlogp`` call.

Tuning length
-------------
The fast run samples as ``evertcal calibrate`` does, with nutpie's low-rank
mass-matrix adaptation (:data:`evertcal.calib.fit.NUTPIE_OPTIONS`), but on
every CPU. Measured on this dataset (4 chains x 1000 draws, two seeds each,
nutpie on one thread under a load of about 2): with 200 or 300 tuning steps
the adaptation is not finished and the draws still take trees of depth about
6 (60-130 leapfrog steps), so the run is slower (40-80 s) even though R-hat
(<= 1.007) and divergences (0) pass; from 400 steps on every draw takes 15
steps (depth 4), and the wall time grows by about 1.5 s per 100 more tuning
steps (400: 26-31 s, 500: 27-33 s, 700: 33-34 s, 1000: 39 s). ``TUNE = 500``
is 100 steps clear of that edge. Four chains because R-hat needs several and
they run on threads over the two cores.

Gradient evaluations
--------------------
``gradient_evals`` counts the leapfrog steps of the kept draws
(``n_steps``); ``gradient_evals_warmup`` those of the warm-up where the sampler
reports them (PyMC; ``pm.sample`` drops nutpie's warm-up statistics, so it is
``None`` there). The projected ratio uses the draws' count only, which
undercounts the fast run's work and so only lowers that ratio.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import time
import warnings

import numpy as np

from ..calib.fit import NUTPIE_OPTIONS
from ..calib.model import Settings, build_model, prepare
from ..sampling import TUNE as CALIBRATE_TUNE

__all__ = [
    "ESS_PARAMETERS",
    "FULL",
    "NUTPIE_CORES",
    "QUICK",
    "RESULT_KEYS",
    "STAGES",
    "TARGETS",
    "TUNE",
    "run",
]

ESS_PARAMETERS = (
    "modulus",
    "collapse_factor",
    "sigma",
    "sigma_marker",
    "collapse_scatter",
    "specimen_modulus_scatter",
)
"""The key parameters over which ESS is minimised and R-hat maximised."""

SEED = 20240611
NUTPIE_CORES = os.cpu_count() or 1
"""Threads for nutpie's chains. Given explicitly: PyMC's default, ``cpu_count() // 2``
(it assumes half the CPUs are hyper-threads), is 1 on this 2-CPU machine."""
TUNE = 500
NAIVE_DRAWS = 20

FULL = {
    "stages": {"chains": 4, "draws": 1000, "tune": CALIBRATE_TUNE},  # as `evertcal calibrate`
    "fast_nutpie": {"chains": 4, "draws": 1000, "tune": TUNE},
    "fast_pymc": {"chains": 4, "draws": 1000, "tune": TUNE},
    "naive": {"chains": 1, "draws": NAIVE_DRAWS, "tune": 0},
    "gradient_calls": {"fast": 2000, "naive": 5},
    "subset": None,
}
"""Settings of the full benchmark."""

# A few specimens (every term of the model is present) and a few iterations; the
# naive sampler's trees are capped so that its trajectories stay short.
QUICK = {
    "stages": {"chains": 2, "draws": 60, "tune": 60},
    "fast_nutpie": {"chains": 2, "draws": 60, "tune": 60},
    "fast_pymc": {"chains": 2, "draws": 30, "tune": 30},
    "naive": {"chains": 1, "draws": 10, "tune": 0, "max_treedepth": 3},
    "gradient_calls": {"fast": 50, "naive": 1},
    "subset": (
        "LDPE-everted-load-1",
        "nylon-straight-load-1",
        "LDPE-straight-profile-254mm-1",
        "nylon-everted-obstacle-1",
    ),
}
"""Settings of ``run(quick=True)``: for tests, no meaningful numbers."""

TARGETS = {
    "fast_wall_s_max": 60.0,
    "divergences_max": 0,
    "r_hat_max": 1.01,
    "ess_per_s_ratio_min": 20.0,
}
"""The issue's targets (section 4), checked on ``fast_nutpie`` and ``ratios["ess_per_s"]``."""

RUN_KEYS = (
    "wall_s",
    "sampling_s",
    "setup_and_compile_s",
    "min_ess_bulk",
    "ess_per_s",
    "ess_per_s_sampling",
    "divergences",
    "max_r_hat",
    "gradient_evals",
)
RESULT_KEYS = {
    "top": (
        "quick",
        "settings",
        "machine",
        "fast_nutpie",
        "fast_pymc",
        "naive",
        "stages",
        "gradient",
        "ratios",
        "targets",
        "checks",
    ),
    "run": RUN_KEYS,
    "gradient": ("fast_s", "naive_s", "fast_compile_s", "naive_compile_s", "max_rel_diff"),
    "ratios": ("ess_per_s", "ess_per_s_same_sampler", "ess_per_s_projected", "gradient_time"),
}
"""The documented keys of :func:`run`'s result (``run``: each of the three sampling runs)."""


@contextlib.contextmanager
def _quiet():
    """Silence the known, harmless warnings of the runs (only these)."""
    from .naive import quiet_c_backend

    with warnings.catch_warnings(), quiet_c_backend():
        # PyMC's first warm-up trajectories can overflow numpy in the kinetic energy
        # (a divergent step, counted as such); as in fit.calibrate
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        yield


def _data(subset):
    from ..datasets import load_default

    ds = load_default()
    if subset:
        keep = np.isin(ds["specimen"].values.astype(str), list(subset))
        attrs = dict(ds.attrs)
        ds = ds.isel(obs=np.flatnonzero(keep))
        ds.attrs = attrs
    return ds


def _diagnostics(tree, wall: float) -> dict:
    """Min bulk ESS, max R-hat, divergences, gradient evaluations and ESS/s of a run."""
    import arviz as az

    post = tree["posterior"]
    names = [v for v in ESS_PARAMETERS if v in post]
    ess = az.ess(tree, var_names=names, method="bulk")
    ess_by = {v: float(np.nanmin(ess[v].values)) for v in names}
    if post.sizes["chain"] > 1:
        rhat = az.rhat(tree, var_names=names)
        rhat_by = {v: float(np.nanmax(rhat[v].values)) for v in names}
    else:  # R-hat compares chains: undefined for one
        rhat_by = {v: None for v in names}
    min_ess = min(ess_by.values())
    sampling = float(post.attrs["sampling_time"])
    stats = tree["sample_stats"]
    steps = int(stats["n_steps"].values.sum())
    warm = tree["warmup_sample_stats"] if "warmup_sample_stats" in tree.children else None
    steps_warmup = int(warm["n_steps"].values.sum()) if warm is not None else None
    depth = stats["depth"] if "depth" in stats else stats["tree_depth"]
    return {
        "wall_s": wall,
        "sampling_s": sampling,
        "setup_and_compile_s": wall - sampling,
        "min_ess_bulk": min_ess,
        "min_ess_parameter": min(ess_by, key=ess_by.get),
        "ess_bulk": ess_by,
        "ess_per_s": min_ess / wall,
        "ess_per_s_sampling": min_ess / sampling,
        "divergences": int(stats["diverging"].values.sum()),
        "max_r_hat": None if post.sizes["chain"] == 1 else max(rhat_by.values()),
        "r_hat": rhat_by,
        "gradient_evals": steps,
        "gradient_evals_warmup": steps_warmup,
        "mean_tree_depth": float(depth.values.mean()),
        "draws": int(post.sizes["draw"]),
        "chains": int(post.sizes["chain"]),
    }


def _sample(data, settings, functions, sampler: str, spec: dict, seed: int, mode=None, warm=None):
    """Build the model and sample it; returns (tree, diagnostics, model).

    ``warm`` (PyMC only): ``{"scaling", "step_size", "initvals"}`` from :func:`_warm_start`,
    a fixed diagonal mass matrix, step size and starting point instead of tuning.
    """
    import pymc as pm

    kwargs: dict = {}
    if sampler == "pymc":
        kwargs["cores"] = 1
        kwargs["discard_tuned_samples"] = False  # keep the warm-up stats: gradient count
        # the unconstrained draws too: a later run's mass matrix is estimated from them
        kwargs["idata_kwargs"] = {"include_transformed": True}
    elif sampler == "nutpie":
        kwargs["nuts"] = NUTPIE_OPTIONS  # as evertcal calibrate samples
        kwargs["cores"] = NUTPIE_CORES
    if mode is not None:
        kwargs["compile_kwargs"] = {"mode": mode}
    t0 = time.perf_counter()
    with _quiet():
        model = build_model(data, settings, functions=functions)
        step = {}
        if "max_treedepth" in spec:
            step.update(max_treedepth=spec["max_treedepth"])
            step.update(early_max_treedepth=spec["max_treedepth"])
        if warm is not None:
            n = warm["scaling"].size
            step.update(scaling=warm["scaling"], is_cov=True)
            step.update(step_scale=warm["step_size"] * n**0.25)  # step = scale / n^(1/4)
            kwargs["initvals"] = warm["initvals"]
        if step:
            with model:
                kwargs["step"] = pm.NUTS(
                    vars=model.value_vars, **step, **kwargs.get("compile_kwargs", {})
                )
        tree = pm.sample(
            model=model,
            draws=spec["draws"],
            tune=spec["tune"],
            chains=spec["chains"],
            random_seed=seed,
            nuts_sampler=sampler,
            progressbar=False,
            quiet=True,
            compute_convergence_checks=False,
            **kwargs,
        )
    wall = time.perf_counter() - t0
    for group in ("warmup_posterior",):  # not needed, and large
        if group in tree.children:
            del tree[group]
    return tree, _diagnostics(tree, wall), model


def _warm_start(model, tree) -> dict:
    """The adapted state of a PyMC run, for another run of the same model without tuning.

    ``scaling``: the posterior variance of each unconstrained coordinate, in the
    order of ``model.value_vars`` (a diagonal mass matrix, as PyMC adapts);
    ``step_size``: the mean over chains of the final step size; ``initvals``: the
    last draw of the first chain.
    """
    post = tree["posterior"]
    var = []
    for vv in model.value_vars:
        draws = post[vv.name] if vv.name in post else post[model.values_to_rvs[vv].name]
        var.append(np.ravel(draws.var(dim=("chain", "draw")).values))
    step = tree["sample_stats"]["step_size"].isel(draw=-1).values
    initvals = {
        rv.name: np.asarray(post[rv.name].isel(chain=0, draw=-1).values) for rv in model.free_RVs
    }
    return {
        "scaling": np.concatenate(var).astype(float),
        "step_size": float(np.mean(step)),
        "initvals": initvals,
    }


def _unconstrained_point(model, posterior) -> dict:
    """The last draw of the first chain as a point of the model's value variables."""
    import pytensor.tensor as pt

    point = {}
    for vv in model.value_vars:
        rv = model.values_to_rvs[vv]
        val = np.asarray(posterior[rv.name].isel(chain=0, draw=-1).values, dtype=float)
        tr = model.rvs_to_transforms.get(rv)
        if tr is not None:
            val = np.asarray(tr.forward(pt.as_tensor(val), *rv.owner.inputs).eval())
        point[vv.name] = val.astype(vv.dtype)
    return point


def _time_calls(fn, point, calls: int) -> float:
    """Seconds per call of ``fn(point)``, best of three rounds of ``calls`` calls."""
    fn(point)  # first call: any lazy work
    best = np.inf
    for _ in range(3 if calls > 1 else 1):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn(point)
        best = min(best, (time.perf_counter() - t0) / calls)
    return float(best)


def _gradient_times(fast_model, naive_model, point, calls: dict) -> dict:
    from .naive import NAIVE_MODE

    with _quiet():
        t0 = time.perf_counter()
        f = fast_model.compile_dlogp()
        f(point)
        fast_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        g = naive_model.compile_dlogp(mode=NAIVE_MODE)
        g(point)
        naive_compile = time.perf_counter() - t0
        fast_s = _time_calls(f, point, calls["fast"])
        naive_s = _time_calls(g, point, calls["naive"])
        a, b = np.asarray(f(point)), np.asarray(g(point))
    scale = np.maximum(np.abs(a), 1.0)
    return {
        "fast_s": fast_s,
        "naive_s": naive_s,
        "fast_compile_s": fast_compile,
        "naive_compile_s": naive_compile,
        "fast_calls": calls["fast"],
        "naive_calls": calls["naive"],
        "n_parameters": int(a.size),
        "max_rel_diff": float(np.max(np.abs(a - b) / scale)),
        "point": "last draw of the first fast_nutpie chain",
    }


def _checks(fast: dict, ratios: dict) -> list[dict]:
    t = TARGETS
    rows = [
        ("fast wall time incl. compilation (s)", fast["wall_s"], "<", t["fast_wall_s_max"]),
        ("divergences", fast["divergences"], "<=", t["divergences_max"]),
        ("max R-hat", fast["max_r_hat"], "<=", t["r_hat_max"]),
        ("ESS/s fast / naive", ratios["ess_per_s"], ">=", t["ess_per_s_ratio_min"]),
    ]
    out = []
    for name, value, op, target in rows:
        ok = {"<": value < target, "<=": value <= target, ">=": value >= target}[op]
        out.append({"name": name, "value": value, "op": op, "target": target, "passed": bool(ok)})
    return out


def _machine() -> dict:
    import nutpie
    import pymc
    import pytensor

    return {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "pymc": pymc.__version__,
        "pytensor": pytensor.__version__,
        "nutpie": nutpie.__version__,
        "pytensor_compiledir": str(pytensor.config.compiledir),
    }


def run(quick: bool = False, progress=print) -> dict:
    """Run the calibration benchmark and return a JSON-ready dict.

    Parameters
    ----------
    quick : bool
        Four specimens and a few iterations (:data:`QUICK`): checks the
        plumbing in seconds; its numbers mean nothing.
    progress : callable
        Called with a one-line message before each stage.

    Returns
    -------
    dict
        ``quick``, ``settings``, ``machine`` (including the load average at
        start and end), ``fast_nutpie``, ``fast_pymc`` and ``naive`` (each with
        the keys of :data:`RUN_KEYS` and per-parameter ESS and R-hat),
        ``gradient``, ``ratios``, ``targets`` and ``checks`` (name, value, op,
        target, passed); see :data:`RESULT_KEYS`.
    """
    from .naive import NAIVE_MODE
    from .naive import functions as naive_functions

    spec = QUICK if quick else FULL
    settings = Settings(collapse_law="load")
    load_start = os.getloadavg()
    ds = _data(spec["subset"])
    data = prepare(ds)

    progress(f"calibration benchmark: fast model, nutpie, {_describe(spec['fast_nutpie'])} ...")
    tree, fast, fast_model = _sample(data, settings, None, "nutpie", spec["fast_nutpie"], SEED)
    point = _unconstrained_point(fast_model, tree["posterior"])
    progress(
        f"  wall {fast['wall_s']:.1f} s, min ESS {fast['min_ess_bulk']:.0f}, "
        f"{fast['divergences']} divergences"
    )

    progress(f"calibration benchmark: fast model, PyMC NUTS, {_describe(spec['fast_pymc'])} ...")
    pymc_tree, fast_pymc, pymc_model = _sample(
        data, settings, None, "pymc", spec["fast_pymc"], SEED
    )
    warm = _warm_start(pymc_model, pymc_tree)
    del pymc_tree
    progress(f"  wall {fast_pymc['wall_s']:.1f} s, min ESS {fast_pymc['min_ess_bulk']:.0f}")

    progress(
        f"calibration benchmark: naive baseline, PyMC NUTS, {_describe(spec['naive'])} "
        "(quadrature + finite differences; slow) ..."
    )
    naive_fns = naive_functions(settings.law)
    _, naive, naive_model = _sample(
        data, settings, naive_fns, "pymc", spec["naive"], SEED, mode=NAIVE_MODE, warm=warm
    )
    progress(f"  wall {naive['wall_s']:.1f} s, min ESS {naive['min_ess_bulk']:.1f}")

    progress("calibration benchmark: time per gradient (compile_dlogp) ...")
    grad = _gradient_times(fast_model, naive_model, point, spec["gradient_calls"])

    progress(f"calibration benchmark: the whole calibration, {_describe(spec['stages'])} ...")
    stages = _stages(spec["subset"], settings, spec["stages"])

    projected_naive = fast["min_ess_bulk"] / (fast["gradient_evals"] * grad["naive_s"])
    ratios = {
        "ess_per_s": fast["ess_per_s"] / naive["ess_per_s"],
        "ess_per_s_same_sampler": fast_pymc["ess_per_s"] / naive["ess_per_s"],
        "ess_per_s_projected": fast["ess_per_s"] / projected_naive,
        "gradient_time": grad["naive_s"] / grad["fast_s"],
        "naive_projected_ess_per_s": projected_naive,
    }
    return {
        "quick": quick,
        "settings": {
            "data": str(ds.attrs.get("source", "bundled default")),
            "rows": int(ds.sizes["obs"]),
            "subset": list(spec["subset"] or []),
            "model": settings.to_dict(),
            "seed": SEED,
            "fast_nutpie": {
                **spec["fast_nutpie"],
                "cores": NUTPIE_CORES,
                "nutpie_options": NUTPIE_OPTIONS,
            },
            "fast_pymc": {**spec["fast_pymc"], "cores": 1},
            "naive": {
                **spec["naive"],
                "linker": "cvm (C)",
                "rel_step": _rel_step(),
                "warm_start": "mass matrix, step size and start from fast_pymc",
                "step_size": warm["step_size"],
            },
            "gradient_calls": spec["gradient_calls"],
            "excluded_rows": data.excluded,
        },
        "machine": {**_machine(), "loadavg_start": load_start, "loadavg_end": os.getloadavg()},
        "fast_nutpie": fast,
        "fast_pymc": fast_pymc,
        "naive": naive,
        "stages": stages,
        "gradient": grad,
        "ratios": ratios,
        "targets": TARGETS,
        "checks": _checks(fast, ratios),
    }


STAGES = ("load_s", "build_s", "compile_s", "sampling_s", "terms_s", "save_s")
"""The stages of a whole calibration, as `evertcal calibrate` runs them, in order."""


def _stages(subset, settings, spec: dict) -> dict:
    """Wall time of each stage of one whole calibration (:func:`evertcal.calib.fit.calibrate`).

    Loading the table, building the model, compiling (the sampler's wall time less its
    own clock), sampling (warm-up and draws, the sampler's clock), the pointwise
    log-likelihood and posterior predictive, and saving the run; ``total_s`` their sum.
    """
    import tempfile
    from pathlib import Path

    from ..calib.fit import calibrate, save_run

    t0 = time.perf_counter()
    ds = _data(subset)
    load_s = time.perf_counter() - t0
    tree = calibrate(ds, settings, seed=SEED, progress=False, **spec)
    rec = json.loads(tree.attrs["sampler"])["stages"]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        save_run(tree, Path(tmp) / "run.nc")
        save_s = time.perf_counter() - t0
    out = {"load_s": load_s, **rec, "save_s": save_s}
    out = {k: float(out[k]) for k in STAGES}
    out["total_s"] = sum(out.values())
    out |= {k: int(v) for k, v in spec.items()}
    return out


def _rel_step() -> float:
    from .naive import REL_STEP

    return REL_STEP


def _describe(spec: dict) -> str:
    return f"{spec['chains']} chain(s) x ({spec['tune']} tune + {spec['draws']} draws)"
