"""What happens when the world is not the model: a misspecification study by replication.

Each *case* of :data:`CASES` is a world of :mod:`evertcal.datasets.worlds` (its
mechanisms switched on) and the calibration settings it is fitted with. For
every replication r the study draws a training table and held-out tubes from
that world (seeded by (seed, r), the same numbers in every case: the cases
differ by their mechanisms only), fits the training table with
:func:`evertcal.calib.fit.calibrate`, and records per material:

``bias``
    posterior mean of ``modulus[m]`` over the world's population modulus, minus 1
    (with ``modulus_pressure``: the modulus at the reference pressure 10.34 kPa);
``covered``
    whether the 90 % equal-tailed interval of ``modulus[m]`` holds the truth; over
    replications, its coverage (0.90 if the fit is calibrated);
``predictive_coverage``
    the fraction of the held-out tubes' held steps whose tip deflection falls in
    its 90 % posterior predictive interval as a *new tube* of its group
    (:func:`evertcal.calib.draws.new_tube`: its own modulus, collapse factor and
    wrinkle scale, and the group's noise), conditioned on the step having held
    (draws in which the new tube would have collapsed there are left out, as the
    data record no deflection for them). Per step, not jointly per sweep;
``misfit``
    whether the per-group posterior predictive check of
    :mod:`evertcal.calib.adequacy` flagged any of the material's groups.

Every replication is written to its own JSON file, atomically, as soon as it is
done (``<out>/<case>/rep-NNNN.json``); a study run again on the same ``out``
skips the replications it finds, so an interrupted or failed study resumes
where it stopped. A replication whose fit fails is reported and not written (a
rerun tries it again). The summary is computed from the files.

To add a physics option of the model: add a :class:`Case` with its mechanism and
``settings`` (``calib.Settings`` fields) to :data:`CASES`; ``world`` passes
options to :class:`~evertcal.datasets.worlds.World` (``record_weight`` writes
the self-weight into the table for a model that uses it).
"""

from __future__ import annotations

import json
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..datasets import load
from ..datasets.worlds import MATERIALS, MECHANISMS, World, generate
from ..forward import tip_deflection
from ..jsonout import dumps
from . import adequacy
from .draws import (
    discrepancy_factor,
    draw_index,
    flatten,
    new_tube,
    posterior,
    posterior_parameters,
)
from .model import XI_CAP, Settings

__all__ = [
    "CASES",
    "QUICK",
    "Case",
    "Config",
    "load_results",
    "pending",
    "replicate",
    "result_path",
    "run",
    "summarize",
]

LEVEL = 0.90
PREDICTIVE_DRAWS = 400  # draws per held-out step's predictive interval


@dataclass(frozen=True)
class Case:
    """One world and the settings it is fitted with."""

    name: str
    mechanisms: tuple[str, ...]
    label: str = "default"
    settings: dict = field(default_factory=dict)
    world: dict = field(default_factory=dict)

    @property
    def key(self) -> str:
        """The case's folder name: ``<name>`` or ``<name>+<label>``."""
        return self.name if self.label == "default" else f"{self.name}+{self.label}"

    def to_dict(self) -> dict:
        """The case as a plain dict."""
        return {**asdict(self), "mechanisms": list(self.mechanisms), "key": self.key}


CASES = (
    Case("none", ()),
    *(Case(m, (m,)) for m in MECHANISMS),
    # the model's own option for the printed curvature law
    Case("eq8_curvature", ("eq8_curvature",), "law=seed-eq8", {"law": "seed-eq8"}),
    # self-weight in the model, from the weight per length the world records
    Case(
        "self_weight",
        ("self_weight",),
        "self_weight=data",
        {"self_weight": "data"},
        {"record_weight": True},
    ),
    # the transducers' stated accuracy as a latent gauge offset per sweep
    Case(
        "gauge_error",
        ("gauge_error",),
        "pressure_accuracy=0.345kPa",
        {"pressure_accuracy": 345.0},
    ),
    Case("all", MECHANISMS),
)
"""Every (world, settings) pair of the study; extend it as the model gains options."""


@dataclass(frozen=True)
class Config:
    """The size of a study: replications, the fits' sampler, the design's tubes."""

    reps: int = 50
    seed: int = 0
    draws: int = 500
    tune: int = 1000
    chains: int = 2
    n_specimens: int = 3
    n_heldout: int = 1

    def __post_init__(self):
        for name in ("reps", "draws", "chains", "n_specimens", "n_heldout"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.tune, bool) or not isinstance(self.tune, int) or self.tune < 0:
            raise ValueError(f"tune must be an integer >= 0, got {self.tune!r}")

    def fit_key(self) -> dict:
        """What a saved replication must share with this study to be reused."""
        d = asdict(self)
        d.pop("reps")
        return d


QUICK = Config(reps=3, draws=200, tune=300, chains=2, n_specimens=2, n_heldout=1)
"""The ``--quick`` size: a few replications of short fits on two tubes per sweep."""


def result_path(out, case: Case, rep: int) -> Path:
    """Where replication ``rep`` of ``case`` is saved."""
    return Path(out) / case.key / f"rep-{rep:04d}.json"


def _read(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def pending(out, cases, config: Config) -> list[tuple[Case, int]]:
    """The (case, rep) pairs without a saved result of this configuration.

    Raises ValueError if ``out`` holds results of another configuration (seed,
    sampler or design size): they would not be replications of the same study.
    """
    todo = []
    for case in cases:
        for rep in range(config.reps):
            saved = _read(result_path(out, case, rep)) if out is not None else None
            if saved is None:
                todo.append((case, rep))
                continue
            if saved.get("config") != config.fit_key() or saved.get("case") != case.to_dict():
                raise ValueError(
                    f"{result_path(out, case, rep)} is from another study (its configuration "
                    f"{saved.get('config')} or case differs from {config.fit_key()}); use "
                    "another --out"
                )
    return todo


def _predictive_coverage(run, held_frame, rng) -> dict:
    """Coverage of 90 % predictive intervals of held-out held steps, as new tubes (module doc)."""
    post = posterior(run)
    out: dict[tuple[str, str], list[bool]] = {}
    held = held_frame[held_frame["collapsed"] == 0]
    lo_q, hi_q = (1 - LEVEL) / 2, (1 + LEVEL) / 2
    for (m, c), rows in held.groupby(["material", "construction"], sort=True):
        params = posterior_parameters(run, m, c, max_draws=PREDICTIVE_DRAWS, seed=0)
        n = params["modulus"].size
        sig = post["sigma"]
        sel = {"material": m, **({"construction": c} if "construction" in sig.dims else {})}
        total = post.sizes["chain"] * post.sizes["draw"]
        sigma = flatten(sig.sel(sel), draw_index(total, PREDICTIVE_DRAWS, 0))
        columns = ("load_N", "length_m", "pressure_Pa", "radius_m", "thickness_m")
        q, length, p, r, t, y = (
            rows[k].to_numpy(dtype=float)[None, :] for k in (*columns, "tip_deflection_m")
        )
        tube = new_tube(params, rng.standard_normal((3, n, 1)))
        xi = q * length / (p * r**3)
        w = params["weight_per_length"]  # 0 unless the run was fitted with self-weight
        holds = np.ones((n, q.shape[1]), dtype=bool)
        if tube["collapse_factor"] is not None:  # the root moment Q L + w L^2 / 2 (eq. 7)
            holds = xi + 0.5 * w * length**2 / (p * r**3) < tube["collapse_factor"] * np.pi
        p_eff = np.maximum(p * tube["wrinkle_scale"], q * length / (r**3 * XI_CAP))
        mean = tip_deflection(
            q, length, p_eff, r, t, tube["modulus"], law=params["law"], weight_per_length=w
        )
        factor = discrepancy_factor(params, xi[0])  # the group's exp(delta(xi_L)), or None
        if factor is not None:
            mean = mean * factor
        rep = mean + sigma[:, None] * rng.standard_normal(mean.shape)
        hits = []
        for j in range(q.shape[1]):
            ok = rep[holds[:, j], j]
            if ok.size < 20:  # the group's tubes would almost never hold here: a miss
                hits.append(False)
                continue
            lo, hi = np.quantile(ok, [lo_q, hi_q])
            hits.append(bool(lo <= y[0, j] <= hi))
        out[(m, c)] = hits
    return out


def replicate(case: Case, rep: int, config: Config) -> dict:
    """One replication of one case: simulate, fit, score (module docstring).

    Returns a JSON-able dict with ``case``, ``rep``, ``config``, per material the
    truth and the scores, the flagged groups, the fit's divergences and the wall time;
    or, if anything fails, ``{"case", "rep", "error"}`` (not saved, so tried again).
    """
    from .fit import calibrate

    t0 = time.perf_counter()
    try:
        world = World(mechanisms=case.mechanisms, n_specimens=config.n_specimens, **case.world)
        train, truth = generate(world, seed=(config.seed, rep))
        heldout_world = World(
            mechanisms=case.mechanisms, n_specimens=config.n_heldout, **case.world
        )
        held, _ = generate(heldout_world, seed=(config.seed, rep), stream=1)
        ds = load(train)
        run = calibrate(
            ds,
            Settings(**case.settings),
            draws=config.draws,
            tune=config.tune,
            chains=config.chains,
            seed=int(np.random.default_rng([config.seed, rep, 7]).integers(2**31 - 1)),
            progress=False,
        )
        post = posterior(run)
        checks = adequacy.check(run)
        pred = _predictive_coverage(run, held, np.random.default_rng([config.seed, rep, 11]))
        materials = {}
        for m in MATERIALS:
            e = flatten(post["modulus"].sel(material=m))
            true = truth["modulus"][m]
            q05, q95 = np.quantile(e, [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
            hits = [h for (mm, _), v in pred.items() if mm == m for h in v]
            flagged = [
                f"{r['material']}/{r['construction']}"
                for r in checks
                if r["material"] == m and r["flagged"]
            ]
            materials[m] = {
                "true": true,
                "mean": float(e.mean()),
                "q05": float(q05),
                "q95": float(q95),
                "bias": float(e.mean() / true - 1.0),
                "covered": bool(q05 <= true <= q95),
                "predictive_coverage": float(np.mean(hits)) if hits else float("nan"),
                "n_predicted": len(hits),
                "misfit": bool(flagged),
                "flagged_groups": flagged,
            }
        return {
            "case": case.to_dict(),
            "rep": rep,
            "config": config.fit_key(),
            "materials": materials,
            "predictive_coverage_by_group": {
                f"{m}/{c}": float(np.mean(v)) for (m, c), v in pred.items()
            },
            "divergences": int(run["sample_stats"]["diverging"].values.sum()),
            "n_rows": len(train),
            "wall_s": time.perf_counter() - t0,
        }
    except Exception as err:  # one failed fit must not end the study: reported, retried
        return {
            "case": case.to_dict(),
            "rep": rep,
            "error": f"{type(err).__name__}: {err}",
            "traceback": traceback.format_exc(limit=4),
        }


def _save(out, result: dict) -> None:
    if out is None or "error" in result:
        return
    from ..atomic import atomic_path

    path = Path(out) / result["case"]["key"] / f"rep-{result['rep']:04d}.json"
    with atomic_path(path) as tmp:
        tmp.write_text(dumps(result) + "\n", encoding="utf-8")


def run(
    cases=CASES,
    config: Config = Config(),
    *,
    out=None,
    progress=None,
    workers: int | None = None,
    scheduler: str | None = None,
    client=None,
) -> dict:
    """Run (or resume) the study and summarize it.

    Parameters
    ----------
    cases : sequence of Case
        Default :data:`CASES`.
    config : Config
        Replications and sizes.
    out : str or os.PathLike, optional
        Folder of the per-replication files (resume from them); None keeps nothing.
    progress : callable, optional
        Called with one line of text per finished (or failed) replication.
    workers, scheduler, client
        Where the replications run, one per dask task
        (:func:`evertcal.calib.cluster.connect`); by default one after the other here.

    Returns
    -------
    dict
        :func:`summarize` of every saved (or, without ``out``, finished) replication,
        with ``failed`` (the errors of this run) and ``wall_s``.
    """
    from .cluster import run_tasks

    cases = tuple(cases)
    t0 = time.perf_counter()
    todo = pending(out, cases, config)
    done: list[dict] = []
    failed: list[dict] = []
    total = len(todo)

    def finish(res):
        (failed if "error" in res else done).append(res)
        _save(out, res)
        if progress is not None:
            n = len(done) + len(failed)
            what = res["case"]["key"]
            if "error" in res:
                progress(f"[{n}/{total}] {what} rep {res['rep']}: FAILED {res['error']}")
            else:
                bits = ", ".join(
                    f"{m} bias {v['bias']:+.3f} {'in' if v['covered'] else 'out'}"
                    f"{' misfit' if v['misfit'] else ''}"
                    for m, v in res["materials"].items()
                )
                progress(f"[{n}/{total}] {what} rep {res['rep']}: {res['wall_s']:.1f} s, {bits}")

    run_tasks(
        replicate,
        [(case, rep, config) for case, rep in todo],
        scheduler=scheduler,
        workers=workers,
        client=client,
        name="study",
        progress=lambda i, res, n_done, n_total: finish(res),
    )
    results = load_results(out, cases, config) if out is not None else done
    summary = summarize(results, cases, config)
    summary["failed"] = [{k: r[k] for k in ("case", "rep", "error")} for r in failed]
    summary["ran"] = len(done)
    summary["wall_s"] = time.perf_counter() - t0
    return summary


def load_results(out, cases, config: Config) -> list[dict]:
    """The saved replications of ``cases`` under ``config`` (rep < config.reps)."""
    results = []
    for case in cases:
        for rep in range(config.reps):
            saved = _read(result_path(out, case, rep))
            if saved is not None and saved.get("config") == config.fit_key():
                results.append(saved)
    return results


def _binomial_ci(k: int, n: int) -> list[float]:
    """Clopper-Pearson 95 % interval of a proportion k / n."""
    from scipy import stats

    ci = stats.binomtest(int(k), int(n)).proportion_ci(0.95, method="exact")
    return [float(ci.low), float(ci.high)]


def summarize(results: list[dict], cases=CASES, config: Config | None = None) -> dict:
    """Per case and material: bias, coverages and the misfit rate over replications.

    ``bias`` is the mean relative bias with its standard error over replications,
    ``coverage`` the fraction of 90 % modulus intervals holding the truth (with its
    Clopper-Pearson 95 % interval ``coverage_ci``), ``predictive_coverage`` the mean
    over replications of the held-out coverage, ``misfit_rate`` the fraction of
    replications in which a group of the material was flagged; ``n`` replications,
    ``divergences`` in all.
    """
    rows = []
    for case in cases:
        mine = [r for r in results if r["case"]["key"] == case.key]
        if not mine:
            continue
        for m in MATERIALS:
            v = [r["materials"][m] for r in mine]
            n = len(v)
            bias = np.array([x["bias"] for x in v])
            covered = sum(x["covered"] for x in v)
            pred = np.array([x["predictive_coverage"] for x in v], dtype=float)
            rows.append(
                {
                    "case": case.key,
                    "mechanisms": list(case.mechanisms),
                    "settings": case.settings,
                    "material": m,
                    "n": n,
                    "bias": float(bias.mean()),
                    "bias_se": float(bias.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan"),
                    "coverage": covered / n,
                    "coverage_ci": _binomial_ci(covered, n),
                    "predictive_coverage": float(np.nanmean(pred))
                    if np.isfinite(pred).any()
                    else float("nan"),
                    "misfit_rate": sum(x["misfit"] for x in v) / n,
                    "divergences": int(sum(r["divergences"] for r in mine)),
                }
            )
    walls = [r["wall_s"] for r in results]
    return {
        "level": LEVEL,
        "config": asdict(config) if config is not None else None,
        "cases": [c.to_dict() for c in cases],
        "rows": rows,
        "n_results": len(results),
        "fit_wall_s": {
            "mean": float(np.mean(walls)) if walls else float("nan"),
            "total": float(np.sum(walls)) if walls else 0.0,
        },
    }
