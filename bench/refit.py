"""Refit benchmark: compile once and fit many, against compiling every fit, in one run.

``evertcal bench refit`` calls :func:`run`. On the bundled default dataset under
``Settings()``, each of ``REFITS`` new datasets of the bundled structure
(synthetic responses: every tip and marker deflection times 1 + 0.01 z, z standard
normal, a fresh seed per refit) is fitted twice, alternately, so that both paths
see the same machine load:

``today``
    What every refit paid before :mod:`evertcal.calib.refit`: ``prepare``,
    ``build_model`` (the data as constants), ``nutpie.compile_pymc_model`` and
    ``nutpie.sample``.
``refit``
    One :class:`evertcal.calib.refit.Refitter`, built and compiled once before the
    first refit (its build and compile times are reported apart), then per refit
    the data swap (``with_data``) and ``nutpie.sample``.

Both sample 2 chains x (``TUNE`` + ``DRAWS``) with calibrate's low-rank mass matrix,
on every CPU. Reported per refit: wall time, CPU time of the process, sampling time
and leapfrog steps per draw; ``ratio`` is today's mean wall time per refit over the
refit path's, measured in the same run. The issue's target is a refit in at most
``TARGET_S`` wall on 2 cores: ``target_met`` says whether the mean refit did; when
sampling alone is above it, the sampling time and the steps per draw say why.

Compile cache across processes: a fresh Python process builds the same structure
and compiles it (``compile_s`` in that process) after this one has; a time well below
this process's first compile is a hit in PyTensor's on-disk numba cache.

Measured once on a 2-CPU machine shared with other work (load average 13-15, so wall
times are about 5 times an idle machine's; the CPU times of the process say more):
per refit, today's path 151-165 s wall (28-33 s CPU; a third fit, whose chain did not
adapt in 500 steps, 715 s at 519 leapfrog steps per draw) against 53-109 s wall
(11.5-15 s CPU) through the refit path at 15 steps per draw; ratio 4.6 in mean wall
time (about 2.5 without the unadapted fit), 4.0 in CPU. The refit model's one compile
took 196 s there (9 s idle, as the issue's numbers), and pays for itself from the first
refit. The 3 s target is not met: sampling itself, 2 x 1000 steps of 15 leapfrog steps,
took 11-15 s of CPU, about 6-7 s of wall on two idle cores. A second process building
the same structure compiled again (302 s against 196 s): no hit in the on-disk cache,
so a cache across processes needs more than PyTensor's numba cache.

Measured again on an idle 2-CPU machine (load average 0.9-1.1): today's path 9.1-12.4 s
per refit (a third fit 67.5 s, one chain unadapted at 519 steps per draw), the refit
path 5.3-7.1 s wall (9.5-11.0 s CPU) at 15 steps per draw; ratio 5.0 (3.4 in CPU); the
one compile 27.4 s, a second process 23.8 s. Of the refit's 96,642 leapfrog steps the
warm-up took 81,642, 50,000 of them in its first 100 iterations. One logp and gradient
costs about 100 us, so the sampling is the warm-up's length, not the model's cost.
nutpie (0.16) builds its logp as a ``numba.cfunc`` over dynamic globals, which numba does
not cache on disk: the cross-process cache is the sampler's to allow.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

__all__ = ["DRAWS", "REFITS", "TARGET_S", "TUNE", "run"]

DRAWS, TUNE, CHAINS = 500, 500, 2
REFITS = 3
TARGET_S = 3.0

_CHILD = """
import json, time
from evertcal.datasets import load_default
from evertcal.calib.refit import Refitter
start = time.perf_counter()
r = Refitter(load_default())
_ = r.compiled
print(json.dumps({"build_s": r.build_s, "compile_s": r.compile_s,
                  "total_s": time.perf_counter() - start}))
"""


def _new_data(ds, seed: int):
    rng = np.random.default_rng(seed)
    out = ds.copy()
    for v in ("tip_deflection", "deflection"):
        out[v] = out[v] * (1.0 + 0.01 * rng.standard_normal(out.sizes["obs"]))
    return out


def _stats(tree) -> dict:
    ss = tree["sample_stats"]
    return {
        "steps_per_draw": float(ss["n_steps"].mean()),
        "divergences": int(ss["diverging"].sum()),
    }


def _today(ds, seed: int) -> dict:
    import nutpie

    from ..calib.fit import NUTPIE_OPTIONS
    from ..calib.model import Settings, build_model, prepare

    t0, c0 = time.perf_counter(), time.process_time()
    model = build_model(prepare(ds), Settings())
    t1 = time.perf_counter()
    compiled = nutpie.compile_pymc_model(model)
    t2 = time.perf_counter()
    tree = nutpie.sample(
        compiled,
        draws=DRAWS,
        tune=TUNE,
        chains=CHAINS,
        seed=seed,
        cores=os.cpu_count() or 1,
        progress_bar=False,
        **NUTPIE_OPTIONS,
    )
    t3 = time.perf_counter()
    return {
        "wall_s": t3 - t0,
        "cpu_s": time.process_time() - c0,
        "build_s": t1 - t0,
        "compile_s": t2 - t1,
        "sampling_s": t3 - t2,
        **_stats(tree),
    }


def _refit(refitter, ds, seed: int) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    tree = refitter.fit(ds, draws=DRAWS, tune=TUNE, chains=CHAINS, seed=seed)
    return {
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "sampling_s": float(tree.attrs["sampling_s"]),
        **_stats(tree),
    }


def _child_compile() -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _CHILD], capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def run(quick: bool = False, progress=print) -> dict:
    """Time both paths on ``REFITS`` new datasets (2 with ``quick``); see the module docstring."""
    from ..calib.refit import Refitter
    from ..datasets import load_default

    n = 2 if quick else REFITS
    load_start = os.getloadavg()
    ds = load_default()
    progress("refit path: building and compiling the refit model once")
    t0 = time.perf_counter()
    refitter = Refitter(ds)
    _ = refitter.compiled  # compiled once, before the first refit
    setup = {
        "build_s": refitter.build_s,
        "compile_s": refitter.compile_s,
        "wall_s": time.perf_counter() - t0,
    }
    today, refit = [], []
    for i in range(n):
        new = _new_data(ds, seed=100 + i)
        progress(f"refit {i + 1}/{n}: today's path (build, compile, sample)")
        today.append(_today(new, seed=i))
        progress(f"refit {i + 1}/{n}: refit path (swap data, sample)")
        refit.append(_refit(refitter, new, seed=i))
    progress("a second process builds and compiles the same structure")
    child = _child_compile()

    def mean(rows, key):
        return float(np.mean([r[key] for r in rows]))

    per_refit = mean(refit, "wall_s")
    sampling = mean(refit, "sampling_s")
    return {
        "quick": quick,
        "draws": DRAWS,
        "tune": TUNE,
        "chains": CHAINS,
        "refits": n,
        "today": today,
        "refit": refit,
        "refit_setup": setup,
        "today_s_per_refit": mean(today, "wall_s"),
        "refit_s_per_refit": per_refit,
        "ratio": mean(today, "wall_s") / per_refit,
        "cpu_ratio": mean(today, "cpu_s") / mean(refit, "cpu_s"),
        "break_even_refits": setup["wall_s"] / max(mean(today, "wall_s") - per_refit, 1e-9),
        "target_s": TARGET_S,
        "target_met": bool(per_refit <= TARGET_S),
        "sampling_s": sampling,
        "steps_per_draw": mean(refit, "steps_per_draw"),
        "second_process": {
            **child,
            "first_compile_s": setup["compile_s"],
            "cache_hit": bool(child["compile_s"] < 0.5 * setup["compile_s"]),
        },
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": load_start,
            "loadavg_end": os.getloadavg(),
        },
    }


def format_table(r: dict) -> str:
    """The per-refit wall times of both paths, their ratio, the target and the cache."""
    lines = [
        f"{r['refits']} refits of the bundled structure, {r['chains']} chains x "
        f"({r['tune']} tune + {r['draws']} draws); load average "
        f"{r['machine']['loadavg_start'][0]:.1f} -> {r['machine']['loadavg_end'][0]:.1f} "
        f"on {r['machine']['cpus']} CPUs",
        f"{'path':<8} {'wall s':>8} {'cpu s':>8} {'compile s':>10} {'sample s':>9} "
        f"{'steps/draw':>10}",
    ]
    for name in ("today", "refit"):
        for row in r[name]:
            lines.append(
                f"{name:<8} {row['wall_s']:8.2f} {row['cpu_s']:8.2f} "
                f"{row.get('compile_s', 0.0):10.2f} {row['sampling_s']:9.2f} "
                f"{row['steps_per_draw']:10.1f}"
            )
    s = r["refit_setup"]
    lines += [
        f"refit setup once: build {s['build_s']:.2f} s, compile {s['compile_s']:.2f} s",
        f"per refit: today {r['today_s_per_refit']:.2f} s, refit {r['refit_s_per_refit']:.2f} s, "
        f"ratio {r['ratio']:.1f} (cpu ratio {r['cpu_ratio']:.1f}); the setup pays for itself "
        f"after {r['break_even_refits']:.1f} refits",
        f"target <= {r['target_s']:.0f} s per refit: {'met' if r['target_met'] else 'not met'}"
        + (
            ""
            if r["target_met"]
            else f" (sampling alone {r['sampling_s']:.2f} s at "
            f"{r['steps_per_draw']:.1f} leapfrog steps per draw)"
        ),
    ]
    c = r["second_process"]
    lines.append(
        f"second process, same structure: compile {c['compile_s']:.2f} s against "
        f"{c['first_compile_s']:.2f} s in this one: "
        + ("on-disk cache hit" if c["cache_hit"] else "no cache hit")
    )
    return "\n".join(lines)
