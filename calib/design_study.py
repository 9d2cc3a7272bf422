"""Does the design work? Decision rates over synthetic truths, each refitted with one more tube.

For each collapse law T and replication r:

1. A truth: one posterior draw of the bundled data's run under law T (a seeded
   choice). The bundled data are the seed's set-up, where the two laws predict
   nearly the same collapse, so either law's draw is a truth the data allow.
2. One new tube of LDPE/everted is simulated from that draw
   (:func:`evertcal.calib.design_core.simulate`: its own modulus and collapse
   parameter, Normal noise) at the design's top candidate for ``discriminate``
   (arm ``"best"``) and, separately, at the seed's set-up (arm ``"seed"``: a load
   sweep at L = 0.357 m, p = 10.34 kPa, 1 g steps).
3. The tube's rows (in the CSV schema of :mod:`evertcal.datasets.schema`) are added
   to the bundled table and both laws are refitted (:func:`evertcal.calib.fit.
   calibrate`, nutpie, small: ``draws``, ``tune``, ``chains``).
4. The comparison (:func:`evertcal.calib.fit.compare`, PSIS-LOO of the collapse
   observations, the project's comparison) is *decisive and right* when it ranks T
   first with an elpd difference above two standard errors, *wrong* when it ranks
   the other law first by as much, and *undecided* otherwise.

Each replication x arm is one task (:mod:`evertcal.calib.cluster`: ``workers`` or
``scheduler``; in this process otherwise). The rates are counts over replications,
reported with their size; the binomial standard error is sqrt(r (1 - r) / n).
"""

from __future__ import annotations

import numpy as np

from .design_candidates import Candidate

__all__ = ["SEED_CANDIDATE", "outcome_rows", "replicate", "study"]

_G0 = 9.80665
SEED_CANDIDATE = Candidate(
    "LDPE",
    "everted",
    "load_sweep",
    {"length": 0.357, "pressure": 10.34e3, "radius": 0.0127, "thickness": 50.8e-6},
    4e-3 * _G0,
    1e-3 * _G0,
)
"""The seed's set-up: a load sweep from 4 g in 1 g steps at L = 0.357 m, p = 10.34 kPa."""


def outcome_rows(candidate: Candidate, outcome: dict, i: int, specimen: str):
    """Outcome ``i`` of :func:`simulate` as rows of the CSV schema (units in the names)."""
    import pandas as pd

    steps = candidate.steps()
    k = int(outcome["k"][i])
    n = min(k + 1, steps["load"].size)  # the held steps and the collapsed one
    rows = []
    for s in range(n):
        held = s < k
        rows.append(
            {
                "material": candidate.material,
                "construction": candidate.construction,
                "specimen": specimen,
                "scene": candidate.scene,
                "step": s,
                "load_g": steps["load"][s] / _G0 * 1e3,
                "length_m": steps["length"][s],
                "pressure_kPa": steps["pressure"][s] / 1e3,
                "radius_mm": steps["radius"][s] * 1e3,
                "thickness_mm": steps["thickness"][s] * 1e3,
                "tip_deflection_mm": outcome["y"][i, s] * 1e3 if held else np.nan,
                "position_cm": np.nan,
                "deflection_mm": np.nan,
                "collapsed": 0 if held else 1,
            }
        )
    return pd.DataFrame(rows)


def _verdict(comparison: dict, truth: str) -> str:
    first, second = comparison["ranking"][:2]
    diff, se = -comparison["elpd_diff"][second], comparison["dse"][second]
    if diff <= 2 * se:
        return "undecided"
    return "right" if first == truth else "wrong"


def replicate(truth, draw, arm, candidate, run_path, seed, fit_kwargs) -> dict:
    """One replication x arm: simulate a tube from ``draw`` of the truth's run, refit, compare."""
    import pandas as pd

    from ..datasets import default_materials_path, default_path, load
    from .design_core import group_draws, simulate
    from .fit import calibrate, compare, load_run
    from .model import Settings

    run = load_run(run_path)
    p = group_draws(run, candidate.material, candidate.construction, np.array([draw]))
    out = simulate(p, candidate, np.random.default_rng(seed))
    frame = pd.read_csv(default_path())
    new = outcome_rows(candidate, out, 0, f"{candidate.material}-{candidate.construction}-design")
    ds = load(pd.concat([frame, new], ignore_index=True), materials=default_materials_path())
    runs = {
        law: calibrate(ds, Settings(collapse_law=law), seed=seed, progress=False, **fit_kwargs)
        for law in ("load", "displacement")
    }
    comparison = compare(runs)
    return {
        "truth": truth,
        "arm": arm,
        "draw": int(draw),
        "seed": int(seed),
        "collapse_step": int(out["k"][0]),
        "steps": int(candidate.steps()["load"].size),
        "verdict": _verdict(comparison, truth),
        "elpd_diff": {k: float(v) for k, v in comparison["elpd_diff"].items()},
        "dse": {k: float(v) for k, v in comparison["dse"].items()},
        "pareto_k_max": {k: float(v) for k, v in comparison["pareto_k_max"].items()},
    }


def study(
    replications: int = 30,
    *,
    runs=None,
    candidates=None,
    seed: int = 0,
    draws: int = 300,
    tune: int = 300,
    chains: int = 2,
    workers=None,
    scheduler=None,
    progress=None,
    out_dir=None,
) -> dict:
    """Decision rates of the top-ranked tube and of one more seed tube (module docstring).

    ``runs``: paths of the bundled data's load and displacement runs (fitted here, at
    the study's sampler settings, when not given; saved in ``out_dir`` or a temporary
    directory). ``candidates``: default the bundled file.
    """
    import tempfile
    from pathlib import Path

    from ..jsonout import dumps
    from .cluster import run_tasks
    from .design import design
    from .design_candidates import default_candidates_path, load_candidates
    from .fit import calibrate, load_run, save_run
    from .model import Settings

    if isinstance(replications, bool) or not isinstance(replications, int) or replications < 1:
        raise ValueError(f"replications must be an integer >= 1, got {replications!r}")
    say = progress or (lambda m: None)
    fit_kwargs = {"draws": draws, "tune": tune, "chains": chains}
    folder = Path(out_dir or tempfile.mkdtemp(prefix="evertcal-design-study-"))
    folder.mkdir(parents=True, exist_ok=True)
    if runs is None:
        from ..datasets import load_default

        ds = load_default()
        runs = {}
        for law in ("load", "displacement"):
            saved = folder / f"run_{law}.nc"
            if saved.exists() and _same_config(folder, seed, fit_kwargs):
                say(f"reusing {saved}")  # a study resumed in its folder
                runs[law] = str(saved)
                continue
            say(f"fitting the bundled data under the {law} law")
            tree = calibrate(
                ds, Settings(collapse_law=law), seed=seed, progress=False, **fit_kwargs
            )
            runs[law] = str(save_run(tree, folder / f"run_{law}.nc"))
    trees = {law: load_run(path) for law, path in runs.items()}
    cands = candidates or load_candidates(default_candidates_path())
    ranked = design([trees["load"], trees["displacement"]], cands, seed=seed)
    best = cands[ranked["candidates"][0]["index"]]
    say(f"top candidate: {best.label()}")
    rng = np.random.default_rng(seed)
    items = []
    # replication-major, so that a study stopped early has both truths and both arms
    for r in range(replications):
        for truth in ("load", "displacement"):
            post = trees[truth]["posterior"]
            draw = int(rng.integers(post.sizes["chain"] * post.sizes["draw"]))
            for arm, cand in (("best", best), ("seed", SEED_CANDIDATE)):
                items.append((truth, draw, arm, cand, runs[truth], seed + 1 + r, fit_kwargs))
    # each result as it comes, so a stopped study resumes: a replication's draw and seed
    # depend only on its index, so the results kept are those the same call would make
    config = {"seed": seed, "sampler": fit_kwargs, "runs": runs, "best": best.label()}
    log = folder / "design_study_results.jsonl"
    kept = _kept_results(folder, config, log, say)
    todo = [it for it in items if _key(it) not in kept]
    if kept:
        say(f"resuming: {len(items) - len(todo)} of {len(items)} replications already done")

    def done(i, result, n_done, total):
        with log.open("a") as fh:
            fh.write(dumps(result, indent=None) + "\n")
        kept[(result["seed"], result["truth"], result["arm"])] = result
        say(
            f"replication {n_done}/{total} ({result['truth']}, {result['arm']}): "
            f"{result['verdict']}"
        )

    run_tasks(
        replicate, todo, scheduler=scheduler, workers=workers, name="design-study", progress=done
    )
    results = [kept[_key(it)] for it in items]
    rates = {}
    for arm in ("best", "seed"):
        for truth in ("load", "displacement"):
            rs = [r for r in results if r["arm"] == arm and r["truth"] == truth]
            rates[f"{arm}/{truth}"] = _rate(rs)
        rates[arm] = _rate([r for r in results if r["arm"] == arm])
    return {
        "replications": replications,
        "best": best.conditions(),
        "seed": SEED_CANDIDATE.conditions(),
        "sampler": fit_kwargs,
        "rates": rates,
        "results": results,
    }


def _key(item) -> tuple:
    truth, _draw, arm, _cand, _run, seed, _kw = item
    return (seed, truth, arm)


def _same_config(folder, seed, fit_kwargs) -> bool:
    import json

    path = folder / "design_study_config.json"
    if not path.exists():
        return False
    saved = json.loads(path.read_text())
    return saved.get("seed") == seed and saved.get("sampler") == fit_kwargs


def _kept_results(folder, config: dict, log, say) -> dict:
    """The results of an earlier call with the same configuration in ``folder``; else none.

    A folder holding another configuration's results is refused (nothing is deleted).
    """
    import json
    from pathlib import Path

    from ..atomic import atomic_path
    from ..jsonout import dumps

    path = folder / "design_study_config.json"
    if path.exists() and log.exists() and log.stat().st_size:
        saved = json.loads(path.read_text())
        if saved != json.loads(dumps(config)):
            raise ValueError(
                f"{folder} holds a design study of another configuration ({saved}); "
                "give another output folder"
            )
        kept = {}
        for line in log.read_text().splitlines():
            try:
                r = json.loads(line)
                kept[(r["seed"], r["truth"], r["arm"])] = r
            except (json.JSONDecodeError, KeyError):  # a line cut off by a stop
                say(f"ignoring a partial line of {log}")
        return kept
    with atomic_path(path) as tmp:
        Path(tmp).write_text(dumps(config))
    log.write_text("")
    return {}


def _rate(rs: list) -> dict:
    n = len(rs)
    right = sum(r["verdict"] == "right" for r in rs)
    rate = right / n if n else float("nan")
    return {
        "n": n,
        "right": right,
        "wrong": sum(r["verdict"] == "wrong" for r in rs),
        "undecided": sum(r["verdict"] == "undecided" for r in rs),
        "rate": rate,
        "se": float(np.sqrt(rate * (1 - rate) / n)) if n else float("nan"),
    }
