"""Calibration cost against data size: ``evertcal bench calibrate --scale``.

A lab with more tubes than the seed's brings more rows and more per-specimen latents.
:func:`run` calibrates the generator of the bundled data
(:func:`evertcal.datasets.synthetic.generate`, seed 0) at ``k`` times its tubes:
``n_specimens = 3 k`` per sweep scene, material and construction, and
``n_marker_specimens = 2 k`` (so k = 1 is the bundled table, 1,264 rows and 76
specimens; k = 20 has 25,280 rows and 1,520 specimens). Each size is fitted as
``evertcal calibrate`` fits it (:func:`evertcal.calib.fit.calibrate`, load law, the
default 4 chains x 1000 draws after :data:`evertcal.sampling.TUNE` warm-up steps), and
reported with:

- the wall time of the whole calibration and of each stage (build, compile, sampling,
  pointwise log-likelihood and posterior predictive), and its ratio to the 1x run
  measured in the same run (``wall_ratio``) beside the ratio of rows (``rows_ratio``);
- convergence over *every* posterior variable, the per-specimen latents included: the
  largest R-hat, the smallest bulk ESS (and which variable), the divergences, the mean
  leapfrog steps per draw and how many draws hit the tree-depth limit;
- ``converged``: R-hat <= 1.01, no divergences and bulk ESS >= 400 (the issue's
  bar), and ``within_budget``: wall time at most ``BUDGET`` times the 1x run's.

The 1x run is always measured first, as the baseline of the ratios.
"""

from __future__ import annotations

import json
import time
import warnings

import numpy as np

__all__ = ["BUDGET", "FACTORS", "QUICK", "dataset", "format_table", "run"]

FACTORS = (1, 5, 20)
"""Multiples of the bundled tubes measured by default."""
QUICK = {"factors": (1, 2), "draws": 200, "tune": 300, "chains": 2}
"""``--quick``: a look at the trend in minutes, not the issue's measurement."""
BUDGET = 20.0
"""The 20x table may take at most this many times the 1x calibration's wall time."""
RHAT_MAX, ESS_MIN = 1.01, 400.0
MAX_DEPTH = 10  # nutpie's default tree-depth limit (1023 leapfrog steps)


def _positive_int(value) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 1


def dataset(factor: int, seed: int = 0):
    """The generator's table at ``factor`` times the bundled tubes, loaded and validated."""
    from ..datasets import load
    from ..datasets.synthetic import generate, materials_frame

    if not _positive_int(factor):
        raise ValueError(f"factor must be an integer >= 1, got {factor!r}")
    frame, _ = generate(seed, n_specimens=3 * int(factor), n_marker_specimens=2 * int(factor))
    return load(frame, materials=materials_frame())


def _convergence(tree) -> dict:
    """R-hat and bulk ESS over every posterior variable; divergences and tree sizes."""
    import arviz as az

    names = list(tree["posterior"].data_vars)  # the sampled ones and their functions
    with warnings.catch_warnings():  # a constant variable's R-hat is 0 / 0: left out below
        warnings.simplefilter("ignore", RuntimeWarning)
        ess = az.ess(tree, var_names=names, method="bulk")
        rhat = az.rhat(tree, var_names=names)
    ess_by = {v: float(np.nanmin(ess[v].values)) for v in names if np.isfinite(ess[v]).any()}
    rhat_by = {v: float(np.nanmax(rhat[v].values)) for v in names if np.isfinite(rhat[v]).any()}
    stats = tree["sample_stats"]
    depth = stats["depth"] if "depth" in stats else stats["tree_depth"]
    worst = min(ess_by, key=ess_by.get)
    return {
        "max_r_hat": max(rhat_by.values()),
        "max_r_hat_variable": max(rhat_by, key=rhat_by.get),
        "min_ess_bulk": ess_by[worst],
        "min_ess_variable": worst,
        "divergences": int(stats["diverging"].values.sum()),
        "steps_per_draw": float(stats["n_steps"].values.mean()),
        "draws_at_depth_limit": int((depth.values >= MAX_DEPTH).sum()),
        "step_size": [float(v) for v in np.ravel(stats["step_size"].values[:, -1])],
    }


def run(
    quick: bool = False,
    factors=None,
    *,
    draws: int | None = None,
    tune: int | None = None,
    chains: int | None = None,
    seed: int = 0,
    progress=print,
) -> dict:
    """Calibrate at each factor (1x first), time it and check its convergence."""
    from ..calib.fit import calibrate
    from ..calib.model import Settings
    from ..sampling import TUNE

    spec = {"draws": 1000, "tune": TUNE, "chains": 4}
    if quick:
        spec = {k: QUICK[k] for k in spec}
    for name, value in (("draws", draws), ("tune", tune), ("chains", chains)):
        if value is not None:
            if not _positive_int(value):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
            spec[name] = int(value)
    chosen = tuple(QUICK["factors"] if quick else FACTORS) if factors is None else tuple(factors)
    if not all(_positive_int(k) for k in chosen):
        raise ValueError(f"factors must be integers >= 1, got {factors!r}")
    chosen = tuple(sorted({1, *(int(k) for k in chosen)}))
    rows = []
    for k in chosen:
        progress(f"scale {k}x: generating the table")
        t0 = time.perf_counter()
        ds = dataset(k, seed)
        load_s = time.perf_counter() - t0
        n_rows, n_spec = int(ds.sizes["obs"]), len(set(ds["specimen"].values.astype(str)))
        progress(
            f"scale {k}x: {n_rows} rows, {n_spec} specimens; calibrating "
            f"{spec['chains']} x ({spec['tune']} + {spec['draws']})"
        )
        t0 = time.perf_counter()
        tree = calibrate(ds, Settings(), seed=seed, progress=False, **spec)
        wall = time.perf_counter() - t0
        stages = json.loads(tree.attrs["sampler"])["stages"]
        row = {
            "factor": k,
            "rows": n_rows,
            "specimens": n_spec,
            "load_s": load_s,
            "wall_s": wall,
            **{s: float(v) for s, v in stages.items()},
            **_convergence(tree),
        }
        rows.append(row)
        progress(
            f"scale {k}x: {wall:.0f} s, max R-hat {row['max_r_hat']:.3f}, "
            f"min bulk ESS {row['min_ess_bulk']:.0f}, {row['divergences']} divergences, "
            f"{row['steps_per_draw']:.0f} steps per draw"
        )
    base = rows[0]
    for row in rows:
        row["rows_ratio"] = row["rows"] / base["rows"]
        row["wall_ratio"] = row["wall_s"] / base["wall_s"]
        row["converged"] = bool(
            row["max_r_hat"] <= RHAT_MAX
            and row["divergences"] == 0
            and row["min_ess_bulk"] >= ESS_MIN
        )
        row["within_budget"] = bool(row["wall_ratio"] <= BUDGET)
    return {
        "benchmark": "calibrate_scale",
        "quick": quick,
        "spec": spec,
        "seed": seed,
        "criteria": {"max_r_hat": RHAT_MAX, "min_ess_bulk": ESS_MIN, "budget": BUDGET},
        "rows": rows,
    }


def format_table(results: dict) -> str:
    """The rows as a plain-text table, with the criteria they are judged by."""
    spec, c = results["spec"], results["criteria"]
    head = (
        f"calibration cost against data size, {spec['chains']} chains x "
        f"({spec['tune']} tune + {spec['draws']} draws), load law; converged: R-hat <= "
        f"{c['max_r_hat']}, 0 divergences, bulk ESS >= {c['min_ess_bulk']:.0f} over every "
        f"posterior variable; budget {c['budget']:.0f}x the 1x wall time"
    )
    cols = (
        f"{'scale':>5} {'rows':>6} {'specs':>5} {'wall s':>8} {'ratio':>6} {'rows x':>6} "
        f"{'sample s':>8} {'R-hat':>6} {'ESS':>6} {'div':>4} {'steps':>6} {'at max':>6} "
        f"{'converged':>9} {'budget':>6}  worst"
    )
    lines = [head, cols]
    for r in results["rows"]:
        lines.append(
            f"{r['factor']:>4}x {r['rows']:>6} {r['specimens']:>5} {r['wall_s']:>8.1f} "
            f"{r['wall_ratio']:>6.2f} {r['rows_ratio']:>6.1f} {r['sampling_s']:>8.1f} "
            f"{r['max_r_hat']:>6.3f} {r['min_ess_bulk']:>6.0f} {r['divergences']:>4} "
            f"{r['steps_per_draw']:>6.0f} {r['draws_at_depth_limit']:>6} "
            f"{'yes' if r['converged'] else 'no':>9} {'yes' if r['within_budget'] else 'no':>6}  "
            f"{r['min_ess_variable']}"
        )
    return "\n".join(lines)
