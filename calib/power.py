"""Power of the collapse-law comparison: how often it names the law that made the data.

For each collapse law L of the everted tubes (``"load"`` or ``"displacement"``;
straight tubes keep the load law in both, as in the model) and a design of
:mod:`evertcal.datasets.worlds` (``"seed"``, ``"high-pressure"``, ``"long"``),
every replication draws one dataset from the world with that law and no other
mechanism (the model's own family, so the question is power, not robustness),
and compares the two laws on it with the machinery of ``evertcal compare``.

The comparison
--------------
By default (``PowerConfig.cv = "kfold:5"``, ``evertcal study power --cv kfold:5``)
it is the exact grouped refits of ``evertcal compare --cv``
(:func:`evertcal.calib.crossval.compare_cv`): each fold's tubes are scored as new
tubes of their group after a refit of both laws without them, K refits per law and
dataset, and the verdict is over the tubes the two laws treat apart (the everted
ones), in total and per everted group. With ``cv="loo"`` the dataset is instead fitted
under both laws with :func:`evertcal.calib.fit.calibrate` and compared by
:func:`evertcal.calib.fit.compare` (PSIS-LOO of the collapse brackets) and
:func:`evertcal.calib.comparison.compare_by_group`; each replication then records
whether PSIS-LOO was reliable for both runs (Pareto k below ArviZ's threshold,
:func:`evertcal.calib.crossval.loo_reliability`). On these datasets it almost never
is, which is why the refits are the default.

Verdicts
--------
The comparison is *decisive* when the elpd difference between the two laws
exceeds twice its standard error, |delta elpd| > 2 se (the paired se over held-out
specimens, or over observations for PSIS-LOO; ``evertcal compare`` calls such a run
"clearly preferred"). A replication is then

``right``
    decisive, for the law that made the data;
``wrong``
    decisive, for the other law;
``undecided``
    not decisive (``leaning`` records which law the difference favoured).

One compiled model per law
--------------------------
Every dataset of a study shares one experiment (the design's specimens, sweeps and
step plans; only where each sweep ends moves), so the refits of all of them go
through one compiled model per law and process (:mod:`evertcal.calib.refit`). Its
*template* (:func:`template_frame`) holds each sweep as long as the longest of that
sweep over the study's datasets of both laws, every replication counted, and each
dataset is padded into it (its later steps at weight 0, which leaves the log-density
that of the dataset's own model). A dataset the template does not hold (none, by
construction) would be refitted the slow way, compiling its own models, and its
result would say so.

Replications are saved as in :mod:`.study` (one JSON file each, atomically;
a rerun resumes).
"""

from __future__ import annotations

import hashlib
import json
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..datasets import load
from ..datasets.worlds import DESIGNS, World, generate
from ..jsonout import dumps
from .model import COLLAPSE_LAWS, Settings

__all__ = [
    "VERDICTS",
    "PowerConfig",
    "dataset_frame",
    "pending",
    "replicate",
    "result_path",
    "run",
    "summarize",
    "template_frame",
]

VERDICTS = ("right", "wrong", "undecided")


@dataclass(frozen=True)
class PowerConfig:
    """Replications per law, the fits' sampler, the design and its tubes."""

    reps: int = 50
    seed: int = 0
    draws: int = 250
    tune: int = 500
    chains: int = 2
    n_specimens: int = 3
    design: str = "seed"
    cv: str = "kfold:5"  # PSIS-LOO ("loo") is unreliable on almost every dataset here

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


def dataset_frame(law: str, rep: int, config: PowerConfig) -> pd.DataFrame:
    """The table of replication ``rep`` under ``law`` (seeded by (seed, rep, law))."""
    world = World(everted_law=law, design=config.design, n_specimens=config.n_specimens)
    return generate(world, seed=(config.seed, rep, COLLAPSE_LAWS.index(law)))[0]


def template_frame(config: PowerConfig, progress=None) -> pd.DataFrame:
    """The refit template of a study: each sweep as long as its longest over the datasets.

    Every replication of ``config`` under both laws is drawn (the same tables the
    replications draw), and each specimen's longest sweep is kept, collapsed row
    included: the template then holds every dataset of the study (module docstring).
    """
    longest: dict[str, pd.DataFrame] = {}
    n = config.reps * len(COLLAPSE_LAWS)
    for i, (law, rep) in enumerate((a, r) for a in COLLAPSE_LAWS for r in range(config.reps)):
        if progress is not None and i % 20 == 0:
            progress(f"sizing the refit template: dataset {i + 1}/{n}")
        for name, rows in dataset_frame(law, rep, config).groupby("specimen", sort=False):
            if name not in longest or len(rows) > len(longest[name]):
                longest[name] = rows
    return pd.concat(list(longest.values()), ignore_index=True)


_REFITTERS: dict = {}


def _refitters(template: pd.DataFrame) -> dict:
    """The compiled model of ``template`` per law, built once per process and template."""
    from .refit import Refitter

    key = hashlib.sha256(pd.util.hash_pandas_object(template, index=False).values).hexdigest()
    if key not in _REFITTERS:
        _REFITTERS.clear()  # one study at a time: the last template's models are done
        ds = load(template)
        _REFITTERS[key] = {
            name: Refitter(ds, Settings(collapse_law=name)) for name in COLLAPSE_LAWS
        }
    return _REFITTERS[key]


def replicate(
    law: str, rep: int, config: PowerConfig, template: pd.DataFrame | None = None
) -> dict:
    """One dataset from the world with ``law``, fitted under both laws and compared.

    ``template`` (:func:`template_frame`) sends the grouped refits of ``config.cv``
    through one compiled model per law and process; without it each dataset's folds
    compile their own. Returns a JSON-able dict, or ``{"law", "rep", "error"}`` if
    anything failed.
    """
    from .comparison import compare_by_group
    from .crossval import cv_recommendation
    from .fit import calibrate, compare

    t0 = time.perf_counter()
    try:
        frame = dataset_frame(law, rep, config)
        ds = load(frame)
        fit_seed = int(np.random.default_rng([config.seed, rep, 13]).integers(2**31 - 1))
        if config.cv != "loo":
            return _by_refits(law, rep, config, ds, fit_seed, len(frame), t0, template)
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


def _by_refits(law, rep, config, ds, fit_seed, n_rows, t0, template=None) -> dict:
    """One replication compared by exact grouped refits (:func:`.crossval.compare_cv`)."""
    from .crossval import compare_cv

    settings = {name: Settings(collapse_law=name) for name in COLLAPSE_LAWS}
    kw = {"cv": config.cv, "draws": config.draws, "tune": config.tune, "chains": config.chains}
    refitters, note = (_refitters(template) if template is not None else None), None
    try:
        table = compare_cv(settings, ds, seed=fit_seed, refitters=refitters, **kw)
    except ValueError as err:
        if refitters is None or not str(err).startswith("pad:"):
            raise
        note = f"not in the template ({err}); compiled its own models"
        table = compare_cv(settings, ds, seed=fit_seed, **kw)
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
        "refit_path": table["refits"]["path"],
        **({"template_note": note} if note else {}),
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
    # one compiled model per law and process serves every dataset (module docstring)
    extra = (template_frame(config, progress),) if config.cv != "loo" and todo else ()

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
        [(law, rep, config, *extra) for law, rep in todo],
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


def _binomial_ci(k: int, n: int) -> list[float]:
    from .study import _binomial_ci as ci

    return ci(k, n)


def summarize(results: list[dict], config: PowerConfig | None = None, laws=COLLAPSE_LAWS) -> dict:
    """Per true law: the fraction of datasets with each verdict, in total and per group.

    Returns ``{"design", "config", "rows": [...], "decisive": ...}`` with one row per
    law: ``n``, ``right``/``wrong``/``undecided`` fractions of the total verdict,
    ``ci`` (per verdict, the Clopper-Pearson 95 % interval of its rate),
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
        verdicts = [r["verdict"] for r in mine]
        rows.append(
            {
                "law": law,
                "n": n,
                **fractions(verdicts),
                # Clopper-Pearson 95 % interval of each rate
                "ci": {v: _binomial_ci(sum(x == v for x in verdicts), n) for v in VERDICTS},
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
