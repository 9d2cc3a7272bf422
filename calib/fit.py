"""Run a calibration, save it atomically, load it back, summarise and compare runs.

A run is an ArviZ ``xarray.DataTree`` with the groups ``posterior``,
``posterior_predictive``, ``log_likelihood`` (the Normal terms and the
``collapse`` brackets, one value per sweep), ``observed_data``,
``sample_stats`` and ``evertcal_data`` (the calibration data itself, for
reports and predictions). Its attributes hold the evertcal version, the model
settings, the data file's name and SHA-256, the sampler settings, the rows left
out with their reasons, the physics record (``physics``: which loads, geometry,
error models and discrepancy the model had, :mod:`evertcal.calib.physics`), and a
UTC timestamp; :func:`load_run` checks them.

Besides NUTS (``sampler="nutpie"`` or ``"pymc"``), :func:`calibrate` runs the
approximate methods of :mod:`evertcal.calib.approx` (``"laplace"``, ``"advi"``,
``"fullrank_advi"``, ``"smc"``) for a quick look. Their runs have the same groups
and variables; their ``posterior`` is one pseudo-chain of independent draws, their
``sample_stats`` hold the approximation's importance ratios instead of NUTS
statistics, and the attribute ``approximation`` records the method and its Pareto
k-hat. :func:`diagnostics` reports that R-hat does not apply to them.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import sys
import threading
import time
import warnings
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import xarray as xr

from ..atomic import atomic_path
from ..sampling import TUNE
from . import approx
from .model import ModelData, Settings, build_model, prepare
from .physics import record as physics_record

__all__ = [
    "KEY_PARAMETERS",
    "TERMS_MODE",
    "RunError",
    "approximation",
    "calibrate",
    "check_finite",
    "compare",
    "diagnostics",
    "load_run",
    "observed_terms",
    "save_run",
    "summary",
]

SCHEMA = "evertcal.run/1"
NUTS_SAMPLERS = ("nutpie", "pymc")
SAMPLERS = (*NUTS_SAMPLERS, *approx.METHODS)
KEY_PARAMETERS = (
    "modulus",
    "modulus_ratio",
    "collapse_factor",
    "displacement_threshold",
    "collapse_scatter",
    "threshold_scatter",
    "specimen_modulus_scatter",
    "sigma",
    "sigma_marker",
    "sigma_slope",
)
# the discrepancy's basis weights are nuisance coefficients: the report shows delta itself
UNITS = {
    "modulus": "Pa",
    "displacement_threshold": "m",
    "sigma": "m",
    "sigma_marker": "m",
    "sigma_slope": "rad",
}
THRESHOLDS = {"r_hat": 1.01, "ess_bulk": 400}
NUTPIE_OPTIONS = {"adaptation": "low_rank"}


class RunError(ValueError):
    """A saved run is unreadable, from another version, or does not match its data."""


class _InterruptGuard:
    """Notice a SIGINT (Ctrl-C) even where a sampler swallows its KeyboardInterrupt.

    PyMC's and nutpie's samplers catch the KeyboardInterrupt of a Ctrl-C and return the
    draws made so far, which look like a finished run (with fewer draws, some NaN). While
    the guard is active a SIGINT is recorded before the usual KeyboardInterrupt is
    raised; :meth:`check` then raises KeyboardInterrupt if one came, and an exception that
    escapes after one (a sampler failing on its aborted state) becomes KeyboardInterrupt.
    Outside the main thread signals cannot be caught, and the guard only checks.
    """

    def __init__(self):
        self.seen = False
        self._previous = None
        self._installed = False

    def _handler(self, signum, frame):
        self.seen = True
        if callable(self._previous):
            self._previous(signum, frame)  # Python's default raises KeyboardInterrupt
        else:
            raise KeyboardInterrupt

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.getsignal(signal.SIGINT)
            signal.signal(signal.SIGINT, self._handler)
            self._installed = True
        return self

    def __exit__(self, kind, value, tb):
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
        if kind is not None and self.seen and not issubclass(kind, KeyboardInterrupt):
            raise KeyboardInterrupt from value
        return False

    def check(self) -> None:
        """Raise KeyboardInterrupt if a SIGINT came while the guard was active."""
        if self.seen:
            raise KeyboardInterrupt


def _version() -> str:
    from .. import __version__

    return __version__


def calibrate(
    ds: xr.Dataset,
    settings: Settings | None = None,
    *,
    draws: int = 1000,
    tune: int = TUNE,
    chains: int = 4,
    seed: int = 0,
    sampler: str = "nutpie",
    progress: bool = True,
    options: dict | None = None,
) -> xr.DataTree:
    """Fit the model to a loaded dataset and return the run as a DataTree.

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`evertcal.datasets.load`.
    settings : Settings, optional
        Collapse law and curvature law; defaults to ``Settings()``.
    draws, tune, chains : int
        NUTS draws and warm-up steps per chain, and the number of chains. The
        approximate methods take ``draws`` independent draws (SMC: per run) and ignore
        ``tune`` and ``chains``.
    seed : int
        Random seed; the same seed and data give the same run.
    sampler : {"nutpie", "pymc", "laplace", "advi", "fullrank_advi", "smc"}
        nutpie (compiled, multi-threaded) or PyMC's own NUTS (one process); or an
        approximate method of :mod:`evertcal.calib.approx` for a quick look (Laplace
        at the mode, mean-field or full-rank ADVI, SMC where the model allows it).
    progress : bool
        Show the sampler's progress bar (on stderr: stdout is for results).
    options : dict, optional
        Options of an approximate method (see :data:`evertcal.calib.approx.OPTIONS`);
        NUTS takes none.

    Raises
    ------
    KeyboardInterrupt
        On a Ctrl-C (SIGINT) at any stage, also where the sampler itself would have
        stopped quietly and returned the draws made so far: nothing is returned.
    evertcal.calib.approx.ApproximationError
        An approximate method does not apply to the model (SMC with ``pm.Flat``
        variables) or failed on it.
    """
    start = time.perf_counter()
    settings = settings or Settings()
    for name, value, low in (("draws", draws, 1), ("tune", tune, 0), ("chains", chains, 1)):
        if not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    if options is not None and sampler in NUTS_SAMPLERS:
        raise ValueError(f"options are for the approximate methods, not sampler {sampler!r}")
    with _InterruptGuard() as guard:
        tree, record, data, inference_s = _fit(
            ds, settings, draws, tune, chains, seed, sampler, progress, options, guard
        )
    inference_s -= start
    _move_collapse_loglik(tree, data)
    if "constant_data" not in tree.children:  # as nutpie's runs have it, empty here
        tree["constant_data"] = xr.DataTree(xr.Dataset())
    tree["evertcal_data"] = xr.DataTree(_plain(ds))
    # wall times: data to model to draws (compilation included), and the whole call
    record |= {"inference_s": inference_s, "wall_s": time.perf_counter() - start}
    tree.attrs.update(
        {
            "schema": SCHEMA,
            "evertcal_version": _version(),
            "settings": json.dumps(settings.to_dict()),
            "data_source": str(ds.attrs.get("source", "")),
            "data_sha256": str(ds.attrs.get("sha256", "")),
            "sampler": json.dumps(record),
            "excluded_rows": json.dumps(data.excluded),
            "physics": json.dumps(physics_record(settings, ds)),
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        }
    )
    return tree


def _fit(ds, settings, draws, tune, chains, seed, sampler, progress, options, guard):
    """Build the model, sample it and add the log-likelihood and posterior predictive.

    Returns the tree, the sampler record, the model data and the time the draws were
    done (``time.perf_counter()``). Progress bars go to stderr, never into stdout.
    """
    import pymc as pm

    t0 = time.perf_counter()
    data = prepare(ds)
    model = build_model(data, settings)
    guard.check()
    record = {"sampler": sampler, "draws": draws, "tune": tune, "chains": chains, "seed": seed}
    stages = {"build_s": time.perf_counter() - t0}
    t0 = time.perf_counter()
    kwargs = {}
    if sampler == "pymc":
        kwargs = {"cores": 1}  # forked processes deadlock-warn; one process is fastest here
    elif sampler == "nutpie":
        # nutpie's low-rank mass matrix follows the posterior's correlated directions
        # (specimen effects against their population): on the bundled data it cut the
        # leapfrog steps per draw from about 90 to 15 at equal ESS, with 0 divergences
        kwargs = {"nuts": NUTPIE_OPTIONS, "cores": os.cpu_count() or 1}  # PyMC halves it
    # PyMC's rich progress bar writes to stdout, which is for results (--json)
    with warnings.catch_warnings(), contextlib.redirect_stdout(sys.stderr):
        # PyMC's first warm-up trajectories can overflow numpy in its kinetic energy
        # (a divergent step, counted as such); that is not an error of the run
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        # the posterior draws already carry the Potentials; replicating the observed
        # terms from them is what a posterior predictive check is
        warnings.filterwarnings("ignore", "The effect of Potentials", UserWarning)
        if sampler in approx.METHODS:
            tree = approx.sample(
                model, sampler, draws=draws, seed=seed, progress=progress, options=options
            )
            record |= {
                "tune": 0,
                "chains": tree["posterior"].sizes["chain"],
                "approximate": True,
                "options": json.loads(tree.attrs["approximation"])["options"],
            }
        else:
            tree = pm.sample(
                model=model,
                draws=draws,
                tune=tune,
                chains=chains,
                random_seed=seed,
                nuts_sampler=sampler,
                progressbar=progress,
                **kwargs,
            )
        # on Ctrl-C the samplers return the draws made so far: that is not a run
        guard.check()
        _check_complete(tree, record)
        done = time.perf_counter()
        stages["sample_s"] = done - t0  # compilation, warm-up and draws
        own = tree["posterior"].attrs.get("sampling_time") if "posterior" in tree else None
        if own is not None:  # the sampler's own clock: warm-up and draws only
            stages["sampling_s"] = float(own)
            stages["compile_s"] = max(stages["sample_s"] - float(own), 0.0)
        observed_terms(tree, model, seed)
        stages["terms_s"] = time.perf_counter() - done
        guard.check()
    record["stages"] = stages
    return tree, record, data, done


#: the compile mode of the observed terms' graph: the backend nutpie runs (never C)
TERMS_MODE = "NUMBA"


def observed_terms(tree: xr.DataTree, model, seed: int) -> None:
    """Add the pointwise log-likelihood and the posterior predictive of the observed terms.

    Both come from one compiled graph of the draws: each observed term's elementwise
    log density, and its Normal's mean mu and scale sigma. The replicates are then drawn
    with numpy, y_rep = mu + sigma z, z ~ N(0, 1) (seeded by ``seed``), which is what
    ``pm.sample_posterior_predictive`` draws; the log-likelihood is
    ``pm.compute_log_likelihood``'s graph. Those two calls build, rewrite and compile two
    graphs that each evaluate the model's means again. Measured on the bundled data (one
    law, 200 draws, a loaded 2-core machine): with warm compiler caches the one graph took
    4.8 s against 8.4 s for the two; with empty caches both took about 210 s, numba's
    compilation of one larger function costing what the two smaller ones did. The graph
    is compiled in :data:`TERMS_MODE` (numba), the backend that runs it: nothing is
    compiled to C. (PyTensor's Python linker compiles nothing, but evaluated the graph at
    some 20 ms a draw, minutes for a run.) A model with an observed term that is not
    Normal falls back to the two PyMC calls.
    """
    import pymc as pm

    observed = [rv.name for rv in model.observed_RVs]
    fn, names = _terms_function(model)
    if fn is None:
        pm.compute_log_likelihood(tree, model=model, var_names=observed, progressbar=False)
        pm.sample_posterior_predictive(
            tree,
            model=model,
            var_names=observed,
            extend_inferencedata=True,
            random_seed=seed,
            progressbar=False,
        )
        return
    from pymc.backends.arviz import apply_function_over_dataset, coords_and_dims_for_inferencedata

    coords, dims = coords_and_dims_for_inferencedata(model)
    free = [rv.name for rv in model.free_RVs]
    types = {rv.name: rv.type.dtype for rv in model.free_RVs}  # the untransformed values'
    inputs = tree["posterior"].to_dataset()[free].astype(types, copy=False)
    out_dims = {**dims, **{n: dims.get(n.split("/")[0], []) for n in names}}
    terms = apply_function_over_dataset(
        fn,
        inputs,
        output_var_names=names,
        coords=coords,
        dims=out_dims,
        progressbar=False,
    )
    rng = np.random.default_rng(seed)
    loglik, replicates = {}, {}
    for name in observed:
        loglik[name] = terms[f"{name}/logp"]
        mu, sigma = terms[f"{name}/mu"].values, terms[f"{name}/sigma"].values
        replicates[name] = mu + sigma * rng.standard_normal(mu.shape)
    tree["log_likelihood"] = xr.DataTree(
        xr.Dataset({k: v.rename(k) for k, v in loglik.items()}, attrs=terms.attrs)
    )
    tree.update(pm.to_inference_data(posterior_predictive=replicates, model=model))


def _terms_function(model):
    """One compiled function of the free variables: logp, mu and sigma of each observed term.

    Returns ``(fn, names)`` with outputs named ``"<term>/logp"``, ``"<term>/mu"`` and
    ``"<term>/sigma"``, or ``(None, [])`` when an observed term is not a Normal.
    """
    import pytensor.tensor as pt
    from pymc.model.transform.conditioning import remove_value_transforms
    from pytensor.tensor.random.basic import NormalRV

    umodel = remove_value_transforms(model)  # the posterior holds untransformed values
    rvs = list(umodel.observed_RVs)
    if not rvs or not all(isinstance(rv.owner.op, NormalRV) for rv in rvs):
        return None, []
    outs, names = [], []
    logps = umodel.logp(vars=rvs, sum=False)
    for rv, logp in zip(rvs, logps, strict=True):
        mu, sigma = rv.owner.op.dist_params(rv.owner)
        mu, sigma = umodel.replace_rvs_by_values([mu, sigma])
        outs += [logp, pt.broadcast_to(mu, logp.shape), pt.broadcast_to(sigma, logp.shape)]
        names += [f"{rv.name}/logp", f"{rv.name}/mu", f"{rv.name}/sigma"]
    fn = umodel.compile_fn(
        inputs=umodel.value_vars, outs=outs, on_unused_input="ignore", mode=TERMS_MODE
    )
    return fn, names


def _check_complete(tree: xr.DataTree, record: dict) -> None:
    """Refuse a NUTS result with fewer draws than asked for (a sampler that was stopped)."""
    if record.get("approximate"):
        return
    got = tree["posterior"].sizes.get("draw", 0) if "posterior" in tree.children else 0
    if got != record["draws"]:
        raise KeyboardInterrupt(f"the sampler returned {got} of {record['draws']} draws")


def _plain(ds: xr.Dataset) -> xr.Dataset:
    out = ds.copy()
    for name in list(out.coords) + list(out.data_vars):
        if out[name].dtype.kind in "OU":
            out[name] = out[name].astype(str)
    return out


def _move_collapse_loglik(tree: xr.DataTree, data: ModelData) -> None:
    """Put the per-sweep collapse log-likelihood beside the other terms."""
    post = tree["posterior"].to_dataset()
    if "collapse_loglik" not in post:
        return
    ll = tree["log_likelihood"].to_dataset() if "log_likelihood" in tree else xr.Dataset()
    ll["collapse"] = post["collapse_loglik"]
    tree["log_likelihood"] = xr.DataTree(ll)
    tree["posterior"] = xr.DataTree(post.drop_vars("collapse_loglik"))


def _netcdf_safe(tree: xr.DataTree) -> xr.DataTree:
    out = tree.copy()
    for node in out.subtree:
        ds = node.to_dataset()
        drop = [v for v in ds.data_vars if ds[v].dtype.kind == "O"]
        if drop:
            node.dataset = ds.drop_vars(drop)
    return out


def check_finite(tree: xr.DataTree, source: str = "the run") -> None:
    """Raise RunError naming the first posterior variable that holds NaN or infinity."""
    if "posterior" not in tree.children:
        raise RunError(f"{source}: has no posterior group")
    post = tree["posterior"]
    for name in post.data_vars:
        values = post[name].values
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            bad = int(np.size(values) - np.isfinite(values).sum())
            raise RunError(
                f"{source}: the posterior of {name!r} holds {bad} NaN or infinite values of "
                f"{np.size(values)} (an interrupted or failed sampler?); refit"
            )


def save_run(tree: xr.DataTree, path) -> Path:
    """Write the run to ``path`` (netCDF-4) atomically: a failure leaves any old file intact.

    A run whose posterior holds NaN is refused (RunError): :func:`load_run` would refuse
    it. The file's mode is 0666 less the umask, and temporary files of earlier writes to
    ``path`` that were killed are removed (:mod:`evertcal.atomic`).
    """
    path = Path(path)
    check_finite(tree, str(path))
    with atomic_path(path) as tmp:
        _netcdf_safe(tree).to_netcdf(tmp, engine="h5netcdf")
    return path


def load_run(path, data: xr.Dataset | None = None) -> xr.DataTree:
    """Read a saved run and check it; return it as a DataTree.

    Checks the schema and attributes, that the posterior holds no NaN or infinity, and
    the data hash if ``data`` is given. Any of these failing, or a file that cannot be
    read at all (damaged, not netCDF), raises :class:`RunError`.
    """
    path = Path(path)
    if not path.exists():
        raise RunError(f"{path}: no such run file")
    try:
        # read it all and close the file: an open handle would serve a later run saved to
        # the same path from its cache
        with xr.open_datatree(path, engine="h5netcdf") as handle:
            tree = handle.load()
    except Exception as err:
        # a damaged file fails anywhere in h5py/h5netcdf/xarray: OSError, KeyError,
        # ValueError, TypeError... each is an unreadable run
        raise RunError(f"{path}: not a readable run file ({type(err).__name__}: {err})") from None
    if tree.attrs.get("schema") != SCHEMA:
        raise RunError(
            f"{path}: schema {tree.attrs.get('schema')!r}, expected {SCHEMA!r} "
            "(written by another evertcal version?)"
        )
    for key in ("settings", "evertcal_version", "created_utc"):
        if key not in tree.attrs:
            raise RunError(f"{path}: attribute {key!r} is missing")
    check_finite(tree, str(path))
    if data is not None and data.attrs.get("sha256") != tree.attrs.get("data_sha256"):
        raise RunError(
            f"{path}: fitted to data with SHA-256 {tree.attrs.get('data_sha256')!r}, "
            f"not {data.attrs.get('sha256')!r} ({data.attrs.get('source', 'the given data')})"
        )
    return tree


def run_settings(tree: xr.DataTree) -> Settings:
    """The model settings a run was made with."""
    return Settings(**json.loads(tree.attrs["settings"]))


def approximation(tree: xr.DataTree) -> dict | None:
    """The approximate method's record of a run (method, options, Pareto k...), or None for NUTS."""
    text = tree.attrs.get("approximation")
    return json.loads(text) if text else None


def diagnostics(tree: xr.DataTree) -> dict:
    """Max R-hat and min bulk ESS over the key parameters, and the number of divergences.

    For a run of an approximate method (:func:`approximation` is not None) the draws
    are independent draws of one approximation: R-hat (``nan``) does not apply, the bulk
    ESS is only the Monte Carlo precision of those draws (not the approximation's
    error), and there are no transitions to diverge (0). The result then also has
    ``method``, ``pareto_k`` (of the approximation's importance ratios; ``nan`` for
    SMC) and a ``note`` saying so.
    """
    import arviz as az

    names = [v for v in KEY_PARAMETERS if v in tree["posterior"]]
    info = approximation(tree)
    chains = tree["posterior"].sizes["chain"]
    with warnings.catch_warnings():
        # a chain that never moved divides 0 by 0; the NaN it gives is reported below
        warnings.filterwarnings("ignore", "invalid value encountered", RuntimeWarning)
        return _diagnostics(tree, names, info, chains, az)


def _diagnostics(tree, names, info, chains, az) -> dict:
    ess = az.ess(tree, var_names=names, method="bulk")
    rh = float("nan")
    # np.max / np.min, not nanmax / nanmin: one NaN R-hat or ESS makes the whole one NaN,
    # which diagnostic_warnings reports instead of passing it by
    if info is None or chains > 1:
        rhat = az.rhat(tree, var_names=names)
        rh = max((float(np.max(rhat[v].values)) for v in names), key=_nan_first)
    es = min((float(np.min(ess[v].values)) for v in names), key=_nan_last)
    stats = tree["sample_stats"] if "sample_stats" in tree.children else xr.Dataset()
    div = int(stats["diverging"].values.sum()) if "diverging" in stats else 0
    out = {"max_r_hat": rh, "min_ess_bulk": es, "divergences": div}
    if info is not None:
        out |= {
            "method": info["method"],
            "pareto_k": float(info.get("pareto_k", float("nan"))),
            "note": (
                f"approximate posterior ({info['method']}): R-hat and divergences do not "
                "apply to independent draws of one approximation"
                if chains == 1
                else f"approximate posterior ({info['method']}, {chains} runs)"
            ),
        }
    return out


def _nan_first(x: float) -> float:
    return math.inf if math.isnan(x) else x


def _nan_last(x: float) -> float:
    return -math.inf if math.isnan(x) else x


def diagnostic_errors(diag: dict) -> list[str]:
    """The diagnostics of :func:`diagnostics` that are not finite where they apply.

    NaN compares false with every threshold, so a NaN R-hat or ESS would pass the
    warnings' checks; it means the draws are not usable (NaN draws, or a chain that
    never moved). R-hat of one approximate pseudo-chain does not apply and is not listed.
    """
    out = []
    rh_applies = "do not apply" not in diag.get("note", "")
    if rh_applies and not math.isfinite(diag["max_r_hat"]):
        out.append(f"R-hat is {diag['max_r_hat']}: the draws hold NaN or a chain never moved")
    if not math.isfinite(diag["min_ess_bulk"]):
        out.append(f"bulk ESS is {diag['min_ess_bulk']}: the draws hold NaN or a chain never moved")
    return out


def diagnostic_warnings(diag: dict) -> list[str]:
    """Plain-language warnings for failed diagnostics (empty when all pass).

    An approximate run always gets one: its numbers are for a quick look, not a paper.
    """
    out = [f"not usable: {e}" for e in diagnostic_errors(diag)]
    if "method" in diag:
        k = diag.get("pareto_k", float("nan"))
        shape = (
            f"; Pareto k {k:.2f} > {approx.PARETO_K_OK}: the Gaussian misses the posterior's shape"
            if k > approx.PARETO_K_OK
            else ""
        )
        out.append(
            f"{diag['note']}{shape}; calibrate with NUTS (sampler 'nutpie') for final numbers"
        )
    if math.isfinite(diag["max_r_hat"]) and diag["max_r_hat"] > THRESHOLDS["r_hat"]:
        out.append(
            f"R-hat {diag['max_r_hat']:.3f} > {THRESHOLDS['r_hat']}: chains disagree; "
            "run longer (--draws, --tune) before trusting the numbers"
        )
    if math.isfinite(diag["min_ess_bulk"]) and diag["min_ess_bulk"] < THRESHOLDS["ess_bulk"]:
        out.append(
            f"bulk ESS {diag['min_ess_bulk']:.0f} < {THRESHOLDS['ess_bulk']}: intervals are noisy"
        )
    if diag["divergences"]:
        out.append(
            f"{diag['divergences']} divergent transitions: the posterior may be biased there"
        )
    return out


def summary(tree: xr.DataTree) -> dict[str, dict]:
    """Mean, sd and 90 % equal-tailed interval of each key parameter, in SI units.

    Keys are ``name[label,label]`` with the run's labels exactly as they are (``modulus[LD
    PE]`` and ``modulus[LDPE]`` are two keys); the data loader refuses labels that would
    print alike.
    """
    import arviz as az

    names = [v for v in KEY_PARAMETERS if v in tree["posterior"]]
    table = az.summary(tree, var_names=names, ci_prob=0.9, ci_kind="eti", round_to="none")
    keys = parameter_names(tree, names)
    if len(keys) != len(table):
        raise AssertionError(f"{len(keys)} parameter names for {len(table)} summary rows")
    out = {}
    for (label, row), name in zip(table.iterrows(), keys, strict=True):
        # the same element in the same order as ArviZ's row (its label, spaces aside)
        if str(label).replace(" ", "") != name.replace(" ", ""):
            raise AssertionError(f"summary row {label!r} is not {name!r}")
        base = name.split("[")[0]
        if name in out:
            raise RunError(f"two parameters print as {name!r}: refit with distinct labels")
        out[name] = {
            "mean": float(row["mean"]),
            "sd": float(row["sd"]),
            "q05": float(row["eti90_lb"]),
            "q95": float(row["eti90_ub"]),
            "unit": UNITS.get(base, "1"),
            "r_hat": float(row["r_hat"]),
            "ess_bulk": float(row["ess_bulk"]),
        }
    return out


def parameter_names(tree: xr.DataTree, names) -> list[str]:
    """``name`` or ``name[label,...]`` per element of each posterior variable, in C order."""
    post = tree["posterior"]
    out = []
    for v in names:
        da = post[v]
        dims = [d for d in da.dims if d not in ("chain", "draw")]
        if not dims:
            out.append(v)
            continue
        for index in itertools.product(*(da[d].values.tolist() for d in dims)):
            out.append(f"{v}[{','.join(str(x) for x in index)}]")
    return out


def compare(runs: dict[str, xr.DataTree]) -> dict:
    """PSIS-LOO comparison of runs on their collapse observations.

    Returns ``{"ranking": [...], "elpd_diff": {...}, "dse": {...}, "weight": {...},
    "elpd_loo": {...}, "p_loo": {...}, "pareto_k_max": {...}}``, best run first.
    ``elpd_diff`` is each run's elpd minus the best run's (0 for the best, negative for
    the others), ``dse`` the standard error of that difference.
    """
    import arviz as az

    if len(runs) < 2:
        raise ValueError(f"compare needs at least two runs, got {len(runs)}")
    n = {
        k: tree["log_likelihood"]["collapse"].sizes.get("collapse_obs") for k, tree in runs.items()
    }
    if len(set(n.values())) != 1:
        raise ValueError(f"the runs have different numbers of collapse observations: {n}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pareto-k warnings are reported in the table
        table = az.compare(runs, var_name="collapse", round_to="none")
        khat = {
            k: float(np.max(az.loo(tree, var_name="collapse", pointwise=True).pareto_k))
            for k, tree in runs.items()
        }
    return {
        "ranking": [str(i) for i in table.index],
        "elpd_loo": {str(i): float(table.loc[i, "elpd"]) for i in table.index},
        "p_loo": {str(i): float(table.loc[i, "p"]) for i in table.index},
        "elpd_diff": {str(i): float(table.loc[i, "elpd_diff"]) for i in table.index},
        "dse": {str(i): float(table.loc[i, "dse"]) for i in table.index},
        "weight": {str(i): float(table.loc[i, "weight"]) for i in table.index},
        "pareto_k_max": khat,
    }
