"""Measurements of the Op layer inside PyMC: compile time, logp+grad time, sampling time.

``measure()`` returns a dict; ``evertcal bench ops`` writes it as JSON. The model is
the 3-parameter tip-deflection model of :func:`evertcal.testing.tip_model` on
:func:`evertcal.testing.synthetic_tip_data` (the seed's LDPE load sweep).

"Cold" compile times run in a fresh process with an empty PyTensor compile
directory (``PYTENSOR_FLAGS=base_compiledir=<new dir>``), "warm" ones in a
second fresh process that reuses it (PyTensor's on-disk numba cache), so
both include no in-process caching.

``self_weight_cost()`` (also in ``measure()``'s result, key ``self_weight``) times
the calibration model's logp + gradient on the bundled sweeps with self-weight
on (``Settings(self_weight="data")``, w = 0.07 N/m on every row: the weighted Op
of :mod:`evertcal.calib.weight_ops`) against the same model weightless (the
universal Ops), in one process, alternating, and reports the ratio; and, under
``op``, the Ops alone (value and gradient per point, weighted against weightless).
Under ``profile`` the same two measurements for the profile-marker term: the model
on the bundled profile scene, and the marker means alone over the same markers.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..testing import synthetic_tip_data, tip_model

__all__ = ["measure", "self_weight_cost"]

# --------------------------------------------------------------------------- measurement


def _time_logp_dlogp(model, reps: int = 20000) -> dict:
    ip = model.initial_point()
    t0 = time.perf_counter()
    logp = model.compile_logp()
    dlogp = model.compile_dlogp()
    logp(ip)
    dlogp(ip)
    compile_s = time.perf_counter() - t0
    for f in (logp, dlogp):
        f(ip)
    t0 = time.perf_counter()
    for _ in range(reps):
        logp(ip)
        dlogp(ip)
    both_us = (time.perf_counter() - t0) / reps * 1e6
    # the function the samplers use: value and gradient from one compiled graph
    f = model.logp_dlogp_function(ravel_inputs=True)
    x = np.concatenate([np.ravel(ip[v.name]) for v in f._grad_vars])
    f(x)
    t0 = time.perf_counter()
    for _ in range(reps):
        f(x)
    fused_us = (time.perf_counter() - t0) / reps * 1e6
    return {
        "compile_logp_and_dlogp_s": compile_s,
        "logp_plus_dlogp_us": both_us,
        "logp_dlogp_function_us": fused_us,
    }


def _scene_models(scenes, weight: float) -> dict:
    """The logp + gradient functions of the bundled ``scenes``, weightless and with ``weight``."""
    from ..calib.model import Settings, build_model, prepare
    from ..datasets import load_default

    ds = load_default()
    ds = ds.isel(obs=np.flatnonzero(np.isin(ds["scene"].values, scenes)))
    heavy = ds.copy()
    heavy["weight_per_length"] = ("obs", np.full(ds.sizes["obs"], weight))
    fns = {}
    for name, data, settings in (
        ("weightless", ds, Settings()),
        ("self_weight", heavy, Settings(self_weight="data")),
    ):
        model = build_model(prepare(data), settings)
        f = model.logp_dlogp_function(ravel_inputs=True)
        x = np.concatenate([np.ravel(model.initial_point()[v.name]) for v in f._grad_vars])
        f(x)
        fns[name] = (f, x)
    return {"data": prepare(ds), "fns": fns}


def _alternate(fns: dict, reps: int, rounds: int) -> dict:
    """Median time per call in us of each ``(f, x)``, timed in alternating rounds."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for name, (f, x) in fns.items():
            t0 = time.perf_counter()
            for _ in range(reps):
                f(x)
            times[name].append((time.perf_counter() - t0) / reps * 1e6)
    return {k: float(np.median(v)) for k, v in times.items()}


def self_weight_cost(reps: int = 2000, rounds: int = 5, weight: float = 0.07) -> dict:
    """The logp + gradient time of the calibration model with and without self-weight.

    Both models are built from the bundled load, length and pressure sweeps; the
    weighted one has ``weight`` N/m on every row. ``rounds`` alternating timings of
    ``reps`` evaluations each; the ratio is of the medians, so a burst of load on the
    shared machine moves both. ``profile``: the same for the bundled profile scene
    (markers and collapse brackets), and the marker Ops alone (:func:`_profile_op_cost`).
    """
    sweeps = _scene_models(["load_sweep", "length_sweep", "pressure_sweep"], weight)
    med = _alternate(sweeps["fns"], reps, rounds)
    prof = _scene_models(["profile"], weight)
    med_p = _alternate(prof["fns"], reps, rounds)
    return {
        "op": _op_cost(rounds=rounds),
        "tip_rows": int(sweeps["data"].tip["n"]),
        "weight_per_length_N_m": weight,
        "weightless_logp_dlogp_us": med["weightless"],
        "self_weight_logp_dlogp_us": med["self_weight"],
        "ratio": med["self_weight"] / med["weightless"],
        "profile": {
            "op": _profile_op_cost(rounds=rounds),
            "marker_rows": int(prof["data"].profile["n"]),
            "weightless_logp_dlogp_us": med_p["weightless"],
            "self_weight_logp_dlogp_us": med_p["self_weight"],
            "ratio": med_p["self_weight"] / med_p["weightless"],
        },
    }


def _op_cost(n: int = 100_000, rounds: int = 5) -> dict:
    """Value + gradient of the Ops alone over n wrinkled points: weighted against weightless.

    Weightless: h(xi) and dh/dxi (:class:`evertcal.calib.ops.UniversalPairOp`) at xi in
    (pi/2, 3); weighted: F, dF/dA, dF/dB (:class:`evertcal.calib.weight_ops.WeightedTipOp`)
    at the same root moment split as A = 0.93 xi, B = 0.07 xi (the seed's weight share).
    """
    import pytensor
    import pytensor.tensor as pt

    from ..calib.ops import deflection_factor
    from ..calib.weight_ops import weighted_deflection

    xi = np.random.default_rng(0).uniform(np.pi / 2 + 1e-3, 3.0, n)
    a, b = pt.dvector("a"), pt.dvector("b")
    h = deflection_factor(a)
    f = weighted_deflection(a, b)
    fns = {
        "weightless": (pytensor.function([a], [h.sum(), pytensor.grad(h.sum(), a)]), (xi,)),
        "self_weight": (
            pytensor.function([a, b], [f.sum(), *pytensor.grad(f.sum(), [a, b])]),
            (0.93 * xi, 0.07 * xi),
        ),
    }
    med = _per_point(fns, n, rounds)
    return {
        "n": n,
        "weightless_ns_per_point": med["weightless"],
        "self_weight_ns_per_point": med["self_weight"],
        "ratio": med["self_weight"] / med["weightless"],
    }


def _per_point(fns: dict, n: int, rounds: int) -> dict:
    """Median time per point in ns of each ``(fn, args)`` over ``n`` points, alternating."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for fn, args in fns.values():
        fn(*args)
    for _ in range(rounds):
        for name, (fn, args) in fns.items():
            t0 = time.perf_counter()
            fn(*args)
            times[name].append((time.perf_counter() - t0) / n * 1e9)
    return {k: float(np.median(v)) for k, v in times.items()}


def _profile_op_cost(n: int = 100_000, per_step: int = 10, rounds: int = 5) -> dict:
    """Value + gradient of n marker means: the weighted profile Op against the weightless shape.

    Weightless, as :mod:`evertcal.calib.model` builds a marker: A / (3 pi) (h_L - r^3 h_x -
    3/2 r (g_L - r^2 g_x)) with h_L, g_L once per step and h_x, g_x once per marker (the
    universal Ops), and its gradient in the step's xi_L. Weighted: P(A, B, r0) per marker
    (:func:`evertcal.calib.weight_ops.weighted_profile`, which evaluates the root's
    integrals at every marker), gradient in the step's A and B. ``per_step`` markers per
    step (the bundled profile scene has 10), at r0 uniform in [0, 1); the steps' xi_L
    uniform in (pi/2, 3), split A = 0.93 xi, B = 0.07 xi as in :func:`_op_cost`.
    """
    import pytensor
    import pytensor.tensor as pt

    from ..calib.ops import deflection_factor, slope_factor
    from ..calib.weight_ops import weighted_profile

    rng = np.random.default_rng(1)
    steps = n // per_step
    xi = rng.uniform(np.pi / 2 + 1e-3, 3.0, steps)
    step = np.repeat(np.arange(steps), per_step)
    r = rng.uniform(0.0, 1.0, steps * per_step)
    z, a, b = pt.dvector("z"), pt.dvector("a"), pt.dvector("b")
    hl, gl = deflection_factor(z), slope_factor(z)
    zx = r * z[step]
    shape = (
        hl[step] - r**3 * deflection_factor(zx) - 1.5 * r * (gl[step] - r * r * slope_factor(zx))
    )
    light = (z[step] / (3 * np.pi) * shape).sum()
    heavy = weighted_profile(a[step], b[step], r).sum()
    fns = {
        "weightless": (pytensor.function([z], [light, pytensor.grad(light, z)]), (xi,)),
        "self_weight": (
            pytensor.function([a, b], [heavy, *pytensor.grad(heavy, [a, b])]),
            (0.93 * xi, 0.07 * xi),
        ),
    }
    med = _per_point(fns, steps * per_step, rounds)
    return {
        "n": steps * per_step,
        "markers_per_step": per_step,
        "weightless_ns_per_marker": med["weightless"],
        "self_weight_ns_per_marker": med["self_weight"],
        "ratio": med["self_weight"] / med["weightless"],
    }


def _sample_pymc(model, draws: int, tune: int, chains: int, seed: int) -> dict:
    import pymc as pm

    t0 = time.perf_counter()
    idata = pm.sample(
        draws=draws,
        tune=tune,
        chains=chains,
        cores=1,
        nuts_sampler="pymc",
        random_seed=seed,
        progressbar=False,
        compute_convergence_checks=False,
        model=model,
    )
    wall = time.perf_counter() - t0
    sampling = float(idata["posterior"].attrs["sampling_time"])
    return {
        "wall_s": wall,
        "sampling_s": sampling,
        "setup_and_compile_s": wall - sampling,
        "divergences": int(idata["sample_stats"]["diverging"].sum()),
        "modulus_mean": float(idata["posterior"]["modulus"].mean()),
    }


def _sample_nutpie(model, draws: int, tune: int, chains: int, seed: int, cores: int) -> dict:
    import nutpie

    t0 = time.perf_counter()
    compiled = nutpie.compile_pymc_model(model)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    idata = nutpie.sample(
        compiled,
        draws=draws,
        tune=tune,
        chains=chains,
        cores=cores,
        seed=seed,
        progress_bar=False,
    )
    sampling = time.perf_counter() - t0
    return {
        "compile_s": compile_s,
        "sampling_s": sampling,
        "cores": cores,
        "divergences": int(idata["sample_stats"]["diverging"].sum()),
        "modulus_mean": float(idata["posterior"]["modulus"].mean()),
    }


def _task_logp(model) -> dict:
    return _time_logp_dlogp(model)


def _task_pymc(model, draws: int, tune: int, chains: int, seed: int) -> dict:
    return _sample_pymc(model, draws, tune, chains, seed)


def _task_nutpie(model, draws: int, tune: int, chains: int, seed: int) -> dict:
    out = _sample_nutpie(model, draws, tune, chains, seed, cores=chains)
    out["sampling_s_1core"] = _sample_nutpie(model, draws, tune, chains, seed, cores=1)[
        "sampling_s"
    ]
    return out


_TASKS = {"logp": _task_logp, "pymc": _task_pymc, "nutpie": _task_nutpie}


def _child(task: str, n: int, draws: int, tune: int, chains: int, seed: int) -> dict:
    """One fresh-process measurement (run by :func:`measure` in a subprocess).

    The task runs twice on two separately built (equal) models: ``first`` pays
    the compilation (cold or warm, by the compile directory), ``again`` shows
    what an in-process rebuild costs.
    """
    t0 = time.perf_counter()
    import pymc  # noqa: F401

    from ..calib import ops  # noqa: F401

    import_s = time.perf_counter() - t0
    data = synthetic_tip_data(n, seed=seed)
    kw = {} if task == "logp" else {"draws": draws, "tune": tune, "chains": chains, "seed": seed}
    first = _TASKS[task](tip_model(data), **kw)
    again = _TASKS[task](tip_model(data), **kw)
    return {"import_s": import_s, "first": first, "again": again}


def _run_child(compiledir: str, task: str, **kw) -> dict:
    env = dict(os.environ)
    flags = [f for f in env.get("PYTENSOR_FLAGS", "").split(",") if f]
    env["PYTENSOR_FLAGS"] = ",".join([*flags, f"base_compiledir={compiledir}"])
    code = (
        "import json; from evertcal.bench.ops import _child; "
        f"print('@@' + json.dumps(_child({task!r}, **{kw!r})))"
    )
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"benchmark child {task!r} failed:\n{res.stderr[-4000:]}")
    line = next(s for s in res.stdout.splitlines() if s.startswith("@@"))
    return json.loads(line[2:])


def measure(
    n: int = 100, draws: int = 1000, tune: int = 1000, chains: int = 2, seed: int = 1
) -> dict:
    """Cold and warm compile, logp+grad and sampling times for PyMC NUTS and nutpie.

    Each task (``logp``: ``model.compile_logp`` / ``compile_dlogp`` and their
    evaluation time; ``pymc``: ``pm.sample(nuts_sampler="pymc", cores=1)``;
    ``nutpie``: ``nutpie.compile_pymc_model`` + ``nutpie.sample``) runs in a
    fresh process with an empty PyTensor compile directory (``cold``), then in
    another fresh process reusing it (``warm``). Times are in s, evaluation
    times in µs. Returns ``{"settings": ..., TASK: {"cold": ..., "warm": ...}}``.
    """
    import nutpie
    import pymc
    import pytensor

    kw = {"n": n, "draws": draws, "tune": tune, "chains": chains, "seed": seed}
    out: dict = {
        "settings": {
            **kw,
            "pymc": pymc.__version__,
            "pytensor": pytensor.__version__,
            "nutpie": nutpie.__version__,
            "cpus": os.cpu_count(),
        }
    }
    for task in _TASKS:
        with tempfile.TemporaryDirectory(prefix="evertcal-bench-") as d:
            cold = _run_child(d, task, **kw)
            warm = _run_child(d, task, **kw)
        out[task] = {"cold": cold, "warm": warm}
    out["self_weight"] = self_weight_cost()
    return out
