"""Power of the collapse-law comparison: how often it names the law that made the data.

For each collapse law L of the everted tubes (``"load"`` or ``"displacement"``;
straight tubes keep the load law in both, as in the model) and a design of
:mod:`evertcal.datasets.worlds` (``"seed"``, ``"high-pressure"``, ``"long"``),
every replication draws one dataset from the world with that law and no other
mechanism (the model's own family, so the question is power, not robustness),
fits it under both laws with :func:`evertcal.calib.fit.calibrate` and compares
the two runs with the machinery of ``evertcal compare``:
:func:`evertcal.calib.fit.compare` (PSIS-LOO of the collapse brackets) and
:func:`evertcal.calib.comparison.compare_by_group` per material x construction.

Verdicts
--------
The comparison is *decisive* when the elpd difference between the two laws
exceeds twice its standard error, |delta elpd| > 2 se (the paired se over
observations that :func:`arviz.compare` reports; ``evertcal compare`` calls
such a run "clearly preferred"). A replication is then

``right``
    decisive, for the law that made the data;
``wrong``
    decisive, for the other law;
``undecided``
    not decisive (``leaning`` records which law the difference favoured).

The total verdict is over every collapse observation; the per-group verdicts
are for the everted groups, where the two laws differ. Each replication also
records whether PSIS-LOO was reliable for both runs (Pareto k below ArviZ's
threshold, :func:`evertcal.calib.crossval.loo_reliability`): where it is not,
the verdict rests on a broken approximation, and the fraction of such datasets
is part of the result.

With ``PowerConfig.cv`` ``"kfold:K"`` or ``"specimen"`` (``evertcal study power
--cv kfold:5``) the comparison is instead the exact grouped refits of ``evertcal
compare --cv`` (:func:`evertcal.calib.crossval.compare_cv`: each fold's tubes
scored as new tubes of their group after a refit without them), with the same
two-standard-error rule on the total and per everted group; the two full fits
and their PSIS-LOO are then not made. K refits per law and dataset.

Replications are saved as in :mod:`.study` (one JSON file each, atomically;
a rerun resumes).
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..datasets import load
from ..datasets.worlds import DESIGNS, World, generate
from ..jsonout import dumps
from .model import COLLAPSE_LAWS, Settings

__all__ = ["VERDICTS", "PowerConfig", "pending", "replicate", "result_path", "run", "summarize"]

VERDICTS = ("right", "wrong", "undecided")


@dataclass(frozen=True)
class PowerConfig:
    """Replications per law, the fits' sampler, the design and its tubes."""

    reps: int = 50
    seed: int = 0
    draws: int = 500
    tune: int = 1000
    chains: int = 2
    n_specimens: int = 3
    design: str = "seed"
    cv: str = "loo"

    def __post_init__(self):
        for name in ("reps", "draws", "chains", "n_specimens"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.tune, bool) or not isinstance(self.tune, int) or self.tune < 0:
            raise ValueError(f"tune must be an integer >= 0, got {self.tune!r}")
        if self.design not in DESIGNS:
            raise ValueError(f"design must be one of {DESIGNS}, got {self.design!r}")
        if self.cv != "loo":
            from .crossval import parse_cv

            if parse_cv(self.cv)[0] == "auto":
                raise ValueError("cv must be 'loo', 'specimen' or 'kfold:K', got 'auto'")

    def fit_key(self) -> dict:
        """What a saved replication must share with this study to be reused."""
        d = asdict(self)
        d.pop("reps")
        return d


def verdict(true_law: str, better: str | None, decisive: bool) -> str:
    """``right``, ``wrong`` or ``undecided`` (module docstring)."""
    if not decisive or better is None:
        return "undecided"
    return "right" if better == true_law else "wrong"


def replicate(law: str, rep: int, config: PowerConfig) -> dict:
    """One dataset from the world with ``law``, fitted under both laws and compared.

    Returns a JSON-able dict, or ``{"law", "rep", "error"}`` if anything failed.
    """
    from .comparison import compare_by_group
    from .crossval import cv_recommendation
    from .fit import calibrate, compare

    t0 = time.perf_counter()
    try:
        world = World(everted_law=law, design=config.design, n_specimens=config.n_specimens)
        frame, _ = generate(world, seed=(config.seed, rep, COLLAPSE_LAWS.index(law)))
        ds = load(frame)
        fit_seed = int(np.random.default_rng([config.seed, rep, 13]).integers(2**31 - 1))
        if config.cv != "loo":
            return _by_refits(law, rep, config, ds, fit_seed, len(frame), t0)
        runs = {
            name: calibrate(
                ds,
                Settings(collapse_law=name),
                draws=config.draws,
                tune=config.tune,
                chains=config.chains,
                seed=fit_seed,
                progress=False,
            )
            for name in COLLAPSE_LAWS
        }
        table = compare(runs)
        best, other = table["ranking"][0], table["ranking"][1]
        diff, se = abs(table["elpd_diff"][other]), table["dse"][other]
        decisive = bool(abs(diff) > 2 * se)
        groups = {}
        for row in compare_by_group(runs):
            if row["construction"] != "everted":
                continue
            lean = COLLAPSE_LAWS[0] if row["diff"] > 0 else COLLAPSE_LAWS[1]
            groups[f"{row['material']}/{row['construction']}"] = {
                "diff": row["diff"],
                "se": row["se"],
                "leaning": lean,
                "verdict": verdict(law, row["better"], row["better"] is not None),
            }
        reliability = cv_recommendation(runs)
        return {
            "law": law,
            "rep": rep,
            "config": config.fit_key(),
            "best": best,
            "elpd_diff": diff,
            "se": se,
            "leaning": best,
            "verdict": verdict(law, best, decisive),
            "groups": groups,
            "loo_reliable": not reliability["refit"],
            "pareto_k_max": {k: v["pareto_k_max"] for k, v in reliability["reliability"].items()},
            "divergences": {
                k: int(t["sample_stats"]["diverging"].values.sum()) for k, t in runs.items()
            },
            "n_rows": len(frame),
            "wall_s": time.perf_counter() - t0,
        }
    except Exception as err:  # one failed fit must not end the study: reported, retried
        return {
            "law": law,
            "rep": rep,
            "error": f"{type(err).__name__}: {err}",
            "traceback": traceback.format_exc(limit=4),
        }


def _by_refits(law, rep, config, ds, fit_seed, n_rows, t0) -> dict:
    """One replication compared by exact grouped refits (:func:`.crossval.compare_cv`)."""
    from .crossval import compare_cv

    settings = {name: Settings(collapse_law=name) for name in COLLAPSE_LAWS}
    table = compare_cv(
        settings,
        ds,
        cv=config.cv,
        draws=config.draws,
        tune=config.tune,
        chains=config.chains,
        seed=fit_seed,
    )
    total = table.get("differing") or table["total"]  # the tubes the laws treat apart
    lean = COLLAPSE_LAWS[0] if total["diff"] > 0 else COLLAPSE_LAWS[1]
    groups = {
        f"{row['material']}/{row['construction']}": {
            "diff": row["diff"],
            "se": row["se"],
            "leaning": COLLAPSE_LAWS[0] if row["diff"] > 0 else COLLAPSE_LAWS[1],
            "verdict": verdict(law, row["better"], row["decisive"]),
        }
        for row in table["by_group"]
        if row["construction"] == "everted"
    }
    return {
        "law": law,
        "rep": rep,
        "config": config.fit_key(),
        "best": lean,
        "elpd_diff": abs(total["diff"]),
        "se": total["se"],
        "leaning": lean,
        "verdict": verdict(law, total["better"], total["decisive"]),
        "groups": groups,
        "loo_reliable": None,  # not asked: the refits are the comparison
        "n_folds": table["n_folds"],
        "n_rows": n_rows,
        "wall_s": time.perf_counter() - t0,
    }


def result_path(out, config: PowerConfig, law: str, rep: int) -> Path:
    """Where replication ``rep`` of ``law`` at the config's design is saved."""
    return Path(out) / config.design / law / f"rep-{rep:04d}.json"


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def pending(out, config: PowerConfig, laws=COLLAPSE_LAWS) -> list[tuple[str, int]]:
    """The (law, rep) pairs without a saved result; ValueError for another study's files."""
    todo = []
    for law in laws:
        for rep in range(config.reps):
            saved = _read(result_path(out, config, law, rep)) if out is not None else None
            if saved is None:
                todo.append((law, rep))
            elif {"cv": "loo", **saved.get("config", {})} != config.fit_key():
                # a result saved before the comparison had a choice was compared by PSIS-LOO
                raise ValueError(
                    f"{result_path(out, config, law, rep)} is from another study (configuration "
                    f"{saved.get('config')}, not {config.fit_key()}); use another --out"
                )
    return todo


def run(
    config: PowerConfig = PowerConfig(),
    *,
    laws=COLLAPSE_LAWS,
    out=None,
    progress=None,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
) -> dict:
    """Run (or resume) the power study at ``config.design``; see :func:`summarize`."""
    from ..atomic import atomic_path
    from .cluster import run_tasks

    t0 = time.perf_counter()
    todo = pending(out, config, laws)
    done, failed = [], []

    def finish(res):
        (failed if "error" in res else done).append(res)
        if out is not None and "error" not in res:
            with atomic_path(result_path(out, config, res["law"], res["rep"])) as tmp:
                tmp.write_text(dumps(res) + "\n", encoding="utf-8")
        if progress is not None:
            n = len(done) + len(failed)
            head = f"[{n}/{len(todo)}] {config.design} {res['law']} rep {res['rep']}"
            if "error" in res:
                progress(f"{head}: FAILED {res['error']}")
            else:
                progress(
                    f"{head}: {res['wall_s']:.1f} s, {res['best']} by {res['elpd_diff']:.2f} "
                    f"+- {res['se']:.2f} -> {res['verdict']}"
                    f"{' (PSIS-LOO unreliable)' if res['loo_reliable'] is False else ''}"
                )

    run_tasks(
        replicate,
        [(law, rep, config) for law, rep in todo],
        scheduler=scheduler,
        workers=workers,
        client=client,
        name="power",
        progress=lambda i, res, n_done, n_total: finish(res),
    )
    if out is not None:
        results = [
            r
            for law in laws
            for rep in range(config.reps)
            if (r := _read(result_path(out, config, law, rep))) is not None
        ]
    else:
        results = done
    summary = summarize(results, config, laws)
    summary["failed"] = [{k: r[k] for k in ("law", "rep", "error")} for r in failed]
    summary["ran"] = len(done)
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def summarize(results: list[dict], config: PowerConfig | None = None, laws=COLLAPSE_LAWS) -> dict:
    """Per true law: the fraction of datasets with each verdict, in total and per group.

    Returns ``{"design", "config", "rows": [...], "decisive": ...}`` with one row per
    law: ``n``, ``right``/``wrong``/``undecided`` fractions of the total verdict,
    ``leaning_right`` (the fraction whose difference favoured the true law, decisive
    or not), ``loo_unreliable`` (fraction of datasets whose PSIS-LOO had Pareto k above
    ArviZ's threshold) and ``groups`` (the same fractions per everted group).
    """
    rows = []
    for law in laws:
        mine = [r for r in results if r["law"] == law]
        if not mine:
            continue
        n = len(mine)

        def fractions(values, n=n):
            return {v: sum(x == v for x in values) / n for v in VERDICTS}

        groups = {}
        for g in sorted({g for r in mine for g in r["groups"]}):
            vals = [r["groups"][g]["verdict"] for r in mine if g in r["groups"]]
            groups[g] = {"n": len(vals), **fractions(vals, len(vals))}
        rows.append(
            {
                "law": law,
                "n": n,
                **fractions([r["verdict"] for r in mine]),
                "leaning_right": sum(r["leaning"] == law for r in mine) / n,
                # None where the refits were the comparison and PSIS-LOO was not asked
                "loo_unreliable": (
                    None
                    if any(r["loo_reliable"] is None for r in mine)
                    else sum(not r["loo_reliable"] for r in mine) / n
                ),
                "groups": groups,
            }
        )
    return {
        "design": config.design if config is not None else None,
        "config": asdict(config) if config is not None else None,
        "decisive": (
            "|elpd difference| > 2 se ("
            + (
                "PSIS-LOO of the collapse brackets"
                if config is None or config.cv == "loo"
                else f"grouped refits, {config.cv}, of the held-out tubes' observations"
            )
            + ")"
        ),
        "rows": rows,
        "n_results": len(results),
    }
