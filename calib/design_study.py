"""Does the design work? Decision rates over synthetic truths, each given one more tube.

For each collapse law T and replication r:

1. A truth: one posterior draw of the bundled data's run under law T (a seeded
   choice). The bundled data are the seed's set-up, where the two laws predict
   nearly the same collapse, so either law's draw is a truth the data allow.
2. One new tube of LDPE/everted is simulated from that draw
   (:func:`evertcal.calib.design_core.simulate`: its own modulus and collapse
   parameter, Normal noise) at the design's top candidate for ``discriminate``
   (arm ``"best"``) and, separately, at the seed's set-up (arm ``"seed"``: a load
   sweep at L = 0.357 m, p = 10.34 kPa, 1 g steps).
3. The tube's evidence under each law X is log p_X(y | D), D the bundled data:
   the outcome's likelihood (:func:`evertcal.calib.design_core.outcome_loglik`,
   the tube's own modulus and collapse parameter integrated out) averaged over
   X's posterior draws, the truth's own draw left out. Where the draws'
   importance weights degenerate (Pareto k above ArviZ's threshold for their
   number), X is refitted with the tube added (:func:`evertcal.calib.fit.
   calibrate`, small: ``draws``, ``tune``, ``chains``) and the evidence is bridge
   sampling's between the old and the refitted draws
   (:func:`evertcal.calib.design_refit.bridge_log_evidence`). The first ``check``
   replications are refitted under both laws whatever their k: the record then
   carries both estimates, so the reweighting is checked against refits.
4. The verdict is the design's own (``discriminate``'s *decisive*,
   :data:`evertcal.calib.design_core.DECISIVE`): from equal probabilities, the
   tube's Bayes factor log p_T(y | D) - log p_other(y | D) makes the true law's
   probability at least 0.95 (*right*), the other law's at least 0.95 (*wrong*),
   or neither (*undecided*). Refitted evidence is used where there is one.

Why a Bayes factor and not PSIS-LOO: the bundled runs' PSIS-LOO of the collapse
observations has Pareto k of 1.3 to 6.7 after such a tube (an earlier form of this
study recorded them), so a verdict by it rests on a broken approximation. The
tube's evidence given the data is exact up to Monte Carlo error, needs no refit
where the weights are sound, and is the quantity whose expectation the design
ranks by: each arm's rate is set beside the design's predicted ``p_decisive``
for that candidate, so the study also says whether the design's forecast holds.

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


LAWS = ("load", "displacement")


def _verdict(log_bf: float) -> str:
    """The design's rule: the true law's probability from 1/2 each, against DECISIVE."""
    from scipy import special

    from .design_core import DECISIVE

    post = float(special.expit(log_bf))
    if post >= DECISIVE:
        return "right"
    if 1.0 - post >= DECISIVE:
        return "wrong"
    return "undecided"


def _evidence(run, law, truth, draw, candidate, out, refit: bool, seed, fit_kwargs) -> dict:
    """The evidence log p_law(y | D) of ``out``: reweighted; bridged if asked or if k fails."""
    import time

    from .crossval import good_k
    from .design_core import _logmeanexp, group_draws, outcome_loglik, psis

    n = run["posterior"].sizes["chain"] * run["posterior"].sizes["draw"]
    inner = np.delete(np.arange(n), draw) if law == truth else np.arange(n)
    p = group_draws(run, candidate.material, candidate.construction, inner)
    ll = outcome_loglik(p, candidate, out)[0]
    _, k = psis(ll[None, :])
    entry = {
        "reweighted": float(_logmeanexp(ll)),
        "pareto_k": float(k[0]),
        "good_k": float(good_k(inner.size)),
    }
    # k is NaN where the weights are too degenerate to fit a tail: flagged too
    entry["flagged"] = not entry["pareto_k"] <= entry["good_k"]
    entry["log_evidence"] = entry["reweighted"]
    if refit or entry["flagged"]:
        from .design_refit import bridge_log_evidence

        start = time.perf_counter()
        tree = _tube_refitter(run, law, candidate).fit(out, 0, seed=seed, **fit_kwargs)
        p_new = group_draws(tree, candidate.material, candidate.construction)
        entry["bridge"] = bridge_log_evidence(ll, outcome_loglik(p_new, candidate, out)[0])
        entry["refit_s"] = time.perf_counter() - start
        entry["refit_path"] = str(tree.attrs.get("refit_path", ""))
        entry["log_evidence"] = entry["bridge"]
    return entry


_REFITTERS: dict = {}


def _tube_refitter(run, law: str, candidate):
    """One compiled refit model per law and candidate in this process (the compile-once path)."""
    from .design_refit import TubeRefitter

    key = (law, candidate.label(), run.attrs.get("settings"))
    if key not in _REFITTERS:
        _REFITTERS[key] = TubeRefitter(run, candidate)
    return _REFITTERS[key]


def replicate(truth, draw, arm, candidate, runs, seed, fit_kwargs, refit=False) -> dict:
    """One replication x arm: simulate a tube from ``draw`` of the truth's run; its Bayes factor.

    ``runs`` maps each law to its run's path; ``refit``: refit both laws whatever k says.
    """
    from .design_core import group_draws, simulate
    from .fit import load_run

    trees = {law: load_run(runs[law]) for law in LAWS}
    p = group_draws(trees[truth], candidate.material, candidate.construction, np.array([draw]))
    out = simulate(p, candidate, np.random.default_rng(seed))
    evidence = {
        law: _evidence(trees[law], law, truth, draw, candidate, out, refit, seed, fit_kwargs)
        for law in LAWS
    }
    other = LAWS[1 - LAWS.index(truth)]
    log_bf = evidence[truth]["log_evidence"] - evidence[other]["log_evidence"]
    return {
        "truth": truth,
        "arm": arm,
        "draw": int(draw),
        "seed": int(seed),
        "collapse_step": int(out["k"][0]),
        "steps": int(candidate.steps()["load"].size),
        "log_bf": float(log_bf),
        "verdict": _verdict(log_bf),
        "evidence": evidence,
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
    check: int = 0,
    workers=None,
    scheduler=None,
    progress=None,
    out_dir=None,
) -> dict:
    """Decision rates of the top-ranked tube and of one more seed tube (module docstring).

    ``runs``: paths of the bundled data's load and displacement runs (fitted here, at
    the study's sampler settings, when not given; saved in ``out_dir`` or a temporary
    directory). ``candidates``: default the bundled file. ``check``: the first ``check``
    replications are refitted under both laws (module docstring, step 3).

    Returns ``rates`` (per arm and truth, and per arm), ``predicted`` (the design's
    ``p_decisive`` of each arm's candidate with its Monte Carlo error), ``check`` (the
    reweighted against the bridged evidence where both exist), ``results`` (one record
    per replication x arm) and the study's settings.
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
    if isinstance(check, bool) or not isinstance(check, int) or not 0 <= check <= replications:
        raise ValueError(
            f"check must be an integer in [0, replications={replications}], got {check!r}"
        )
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
    pair = [trees["load"], trees["displacement"]]
    ranked = design(pair, cands, seed=seed)
    top = ranked["candidates"][0]
    best = cands[top["index"]]
    say(f"top candidate: {best.label()}")
    seed_row = design(pair, [SEED_CANDIDATE], seed=seed)["candidates"][0]
    predicted = {
        arm: {k: row.get(k) for k in ("p_decisive", "p_decisive_error", "utility", "mc_error")}
        for arm, row in (("best", top), ("seed", seed_row))
    }
    rng = np.random.default_rng(seed)
    items = []
    # replication-major, so that a study stopped early has both truths and both arms
    for r in range(replications):
        for truth in ("load", "displacement"):
            post = trees[truth]["posterior"]
            draw = int(rng.integers(post.sizes["chain"] * post.sizes["draw"]))
            for arm, cand in (("best", best), ("seed", SEED_CANDIDATE)):
                item = (truth, draw, arm, cand, dict(runs), seed + 1 + r, fit_kwargs, r < check)
                items.append(item)
    # each result as it comes, so a stopped study resumes: a replication's draw and seed
    # depend only on its index, so the results kept are those the same call would make
    config = {
        "seed": seed,
        "sampler": fit_kwargs,
        "runs": runs,
        "best": best.label(),
        "verdict": "bayes factor of the tube (design_core.DECISIVE)",
        "check": check,
    }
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
        "predicted": predicted,
        "check": _check_summary(results),
        "results": results,
    }


def _key(item) -> tuple:
    truth, _draw, arm, _cand, _runs, seed, _kw, _refit = item
    return (seed, truth, arm)


def _check_summary(results: list) -> dict:
    """Reweighted against bridged evidence (nats) where a refit was made and k was sound.

    ``needed_refit``: verdicts whose Bayes factor is closer to the decisive threshold
    log(DECISIVE / (1 - DECISIVE)) than the reweighted evidence of a flagged law is to its
    bridged one: the reweighting's error alone could have moved them. (The bridge's own
    error is not measured here: where k failed, the run's and the refit's draws overlap
    little.)
    """
    from .design_core import DECISIVE

    edge = float(np.log(DECISIVE / (1.0 - DECISIVE)))
    diffs, flagged, needed = [], 0, 0
    for r in results:
        gaps = []
        for e in r.get("evidence", {}).values():
            if "bridge" not in e:
                continue
            if e["flagged"]:
                flagged += 1
                gaps.append(abs(e["reweighted"] - e["bridge"]))
            else:
                diffs.append(e["reweighted"] - e["bridge"])
        if gaps and abs(abs(r["log_bf"]) - edge) < max(gaps):
            needed += 1
    d = np.asarray(diffs)
    return {
        "n": int(d.size),
        "refits_where_k_failed": flagged,
        "needed_refit": needed,
        "mean_diff": float(d.mean()) if d.size else None,
        "max_abs_diff": float(np.abs(d).max()) if d.size else None,
    }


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
