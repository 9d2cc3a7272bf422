"""Simulation-based calibration (SBC) of the calibration model.

Is the inference trustworthy? SBC (Talts et al. 2018, arXiv:1804.06788)
answers that without real data: draw the parameters from the model's own
priors, simulate a dataset from the model's own likelihood, fit it with the
real pipeline (:func:`evertcal.datasets.load`, then
:func:`evertcal.calib.fit.calibrate`), and record the rank of the true value
among (thinned) posterior draws. If the simulator is the model and the sampler
is right, every rank is uniform on 0..L. :func:`run` repeats this, and
:func:`uniformity_test` and :func:`coverage` judge the ranks.

The simulator is the fitted model
---------------------------------
Everything below mirrors :mod:`evertcal.calib.model` and
:mod:`evertcal.calib.priors` term by term; a test checks the two against each
other. One material, one scene (``load_sweep``, the seed's set-up: L = 0.357 m,
p = 10.34 kPa, R = 12.7 mm, LDPE's 0.0508 mm wall, added weights in 1 g steps
from 4 g; Q_max is 19.0 g there), one sweep per specimen:

- modulus ~ ``PRIORS["modulus"]`` (or, with a tensile modulus in the design,
  modulus = modulus_ratio x tensile with ``PRIORS["modulus_ratio"]``: the
  materials-table path of the model);
- specimen_modulus_scatter ~ HalfNormal(0.15), log E_s ~ Normal(log modulus,
  specimen_modulus_scatter);
- sigma ~ ``PRIORS["sigma"]``; each held step records
  y = tip_deflection(Q, L, p s_s, R, t, E_s) + Normal(0, sigma), which is the
  model's Q L^3 / (3 pi E_s t R^3) h(xi_L / s_s);
- the collapsed step is recorded with ``collapsed = 1`` and no deflection, and
  ends the sweep.

Each sweep is run by :func:`evertcal.datasets.sweep_sim.simulate_sweep`, the
simulator of the synthetic generator too. SBC's own are the draws from the
model's priors, the wrinkle scale (the model's smooth maximum s_s, where the
generator's stated law has max(1, f)) and the SI table.

``collapse_law="load"``
    collapse_factor[m, c] ~ ``PRIORS["collapse_factor"]``, collapse_scatter ~
    ``PRIORS["collapse_scatter"]``, log f_s ~ Normal(log collapse_factor,
    collapse_scatter), s_s = 1 + 0.005 softplus((f_s - 1) / 0.005). The sweep
    collapses at the first step whose moment fraction Q L / (pi p R^3) >= f_s,
    so f_s lies in (last held, collapsed], the bracket the model samples f_s in:
    its interval-censored likelihood is then exact. A sweep that outlasts the
    plan (f_s above 40 g / Q_max = 2.1) is right-censored (f_s > last held),
    as the model handles it. Since s_s >= f_s every held step is below its own
    hinge. Everted and straight tubes (f_s above 1: the smooth maximum
    matters) are both simulated.

``collapse_law="displacement"``
    Every simulated construction is a threshold construction
    (``Settings.threshold_constructions``; the model would give any other one
    the load law). displacement_threshold[m, c] ~ ``PRIORS["displacement_threshold"]``,
    threshold_scatter ~ ``PRIORS["collapse_scatter"]``; each sweep draws
    log d ~ Normal(log displacement_threshold, spread) with
    spread = sqrt(threshold_scatter^2 + threshold_resolution^2), exactly the
    law whose bracket probability the model's ``collapse`` term is, and
    collapses at the first step whose model deflection (noise-free, the
    specimen's own E_s) reaches d. With ``threshold_resolution = 0`` this is a
    bare threshold; with the default resolution (0.05) the simulator draws the
    wider law the model assumes, so both settings can be checked exactly.

    Every simulated specimen is a threshold specimen, so the model gives it no
    collapse factor: its bracket enters once, through the threshold, and its
    deflections follow the plain wrinkling law (scale 1), as simulated. The step
    plan still ends below the hinge, at moment fraction 18 g / Q_max = 0.947 <=
    :data:`HINGE_MARGIN`, so no held step sits at the model's capped hinge.
    modulus, the threshold, its scatter and sigma see exactly the simulator's
    likelihood, and are ranked.

    A sweep that reaches the end of the plan without collapsing leaves an open
    threshold bracket, which the model handles; such datasets are still rejected
    (below), which keeps the ranks uniform and the design as it was measured.

Rejected datasets
-----------------
:func:`accepts` redraws a displacement-law dataset with a sweep that never
collapsed. Rejection on a function of the data alone leaves p(theta | y)
unchanged for every accepted y, so the ranks stay uniform: the joint law is
conditioned on the acceptance event, the posterior is not (Modrak, "Rejection
sampling in simulations", SBC package vignette,
https://hyunjimoon.github.io/SBC/articles/rejection_sampling.html). What
changes is which parameters get checked (those that collapse within the plan:
low enough moduli or thresholds), so the acceptance rate (about 0.65) is
reported. Rejecting on the *parameters* would change the prior, and is never
done. Everything else is kept, however extreme: sweeps that collapse at their
first step (no held deflection: the model's bracket is open below), load-law
sweeps that outlast the plan (right-censored), the huge deflections of a
straight tube's step just below its hinge, and the metre-scale sags of the
softest moduli the prior allows (a filter "deflection <= L" would have dropped
half the load-law datasets, nearly all for near-hinge steps: the very
behaviour to be checked).

Ranks, uniformity and coverage
------------------------------
The posterior draws (all chains) are thinned to L = 99 evenly spaced draws, so
the ranks (the number of draws below the truth) run over 0..99; each
replication's minimum bulk ESS of the ranked quantities is reported so that a
too-correlated chain is visible. :func:`uniformity_test` is the ECDF test of
Saeilynoja, Buerkner and Vehtari (2022, Statistics and Computing 32:32,
doi:10.1007/s11222-022-10090-6): the statistic is the smallest two-sided
binomial tail probability of the rank ECDF over the evaluation points, and its
null distribution is simulated, which also gives the simultaneous band of
:func:`ecdf_band`. :func:`coverage` counts how often the truth falls inside
the central 50 % and 90 % intervals of the draws (ranks 25..74 and 5..94 of
0..99: exactly 50 % and 90 % of the ranks), against a binomial band.

Cost
----
A replication compiled its own model through :func:`~evertcal.calib.fit.calibrate`
(``Sampler(refit=False)``): about 4-7 s once warm, most of it compilation, since the
number of held steps, hence every term's shape, changes from one dataset to the
next. By default it refits one compiled model per design and process instead
(:func:`refitter`): the design's template holds every sweep through its whole plan,
and each replication's data are padded into it (:func:`evertcal.calib.refit.pad`:
later steps at weight 0, brackets copied; the log-density is the model's on the
replication's own data, tested). After the first compile a replication takes about
0.5 s (measured on the load law's default design, 6 replications each way: 0.4-0.7 s
against 3.7-6.7 s, with the same divergences and ESS). :func:`run` can also spread
replications over worker processes (each compiles once): one ``dask.distributed``
task per replication, on a local cluster (``workers``) or a running scheduler
(``scheduler``), as a design sweep runs (:mod:`evertcal.calib.cluster`).
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ..datasets.schema import STANDARD_GRAVITY
from ..datasets.sweep_sim import Tube, moment_fraction, simulate_sweep
from .draws import smoothmax1
from .model import THRESHOLD_RESOLUTION, Settings
from .priors import PRIORS

__all__ = [
    "COVERAGE_LEVELS",
    "HINGE_MARGIN",
    "N_RANKED_DRAWS",
    "SPECIMEN_MODULUS_SCATTER",
    "Design",
    "Quantity",
    "Sampler",
    "accepts",
    "coverage",
    "draw_parameters",
    "ecdf_band",
    "load_dataset",
    "null_size",
    "pool",
    "rank_statistics",
    "replicate",
    "run",
    "simulate",
    "simulate_accepted",
    "summarize",
    "truth_values",
    "uniformity_test",
]

SPECIMEN_MODULUS_SCATTER = 0.15
"""Scale of the HalfNormal prior on ``specimen_modulus_scatter`` (set in ``build_model``)."""
HINGE_MARGIN = 0.95
"""Largest moment fraction of a displacement-law step plan (see the module docstring)."""
N_RANKED_DRAWS = 99
"""Posterior draws kept per replication: ranks run over 0..99."""
COVERAGE_LEVELS = (0.5, 0.9)
"""Nominal central-interval levels of the coverage table."""
CI_REPS = 100
"""Replications per law of the CI-size run. The 90 % coverage test's power (exact
binomial, at 5 %) against a posterior whose sd is a factor r off the right one is,
at 20 / 100 replications: r = 0.5: 0.96 / 1.00; r = 0.7: 0.58 / 0.98; r = 0.8:
0.32 / 0.72; r = 1.5 (too wide): 0.00 / 0.99 (a test recomputes these). At 20 a
posterior half again too wide passed always; at 100 it fails, and so does one 30 %
too narrow. Each replication refits one compiled model (``Sampler.refit``), about
0.5 s against 4-7 s compiling its own, so 100 per law cost about what 20 did."""
N_NULL = 20000  # simulated null statistics of the ECDF test: p-values to about +-0.001 at 0.01
LOAD_PLAN_G = tuple(float(g) for g in range(4, 41))  # 4..40 g: up to 2.1 Q_max
DISPLACEMENT_PLAN_G = tuple(float(g) for g in range(4, 19))  # 4..18 g: up to 0.947 Q_max


@dataclass(frozen=True)
class Quantity:
    """One ranked scalar: a posterior variable and its coordinates, e.g. one group."""

    var: str
    sel: tuple[tuple[str, str], ...] = ()

    @property
    def label(self) -> str:
        """ArviZ-style name, e.g. ``collapse_factor[LDPE, everted]``."""
        if not self.sel:
            return self.var
        return f"{self.var}[{', '.join(v for _, v in self.sel)}]"


@dataclass(frozen=True)
class Design:
    """The simulated experiment: one material, load sweeps, one sweep per specimen.

    Attributes
    ----------
    collapse_law : {"load", "displacement"}
        Collapse law of both the simulator and the fitted model.
    material : str
        Material label.
    constructions : tuple of str
        Constructions simulated, each with ``specimens`` tubes.
    specimens : int
        Specimens (sweeps) per construction (>= 1).
    loads_g : tuple of float
        Added weights of the step plan, in grams (increasing, > 0).
    length, pressure, radius, thickness : float
        L in m, p in Pa, R in m, t in m (all > 0).
    tensile_modulus : float or None
        Tensile modulus in Pa: the model then infers ``modulus_ratio`` from a
        materials table; ``None`` infers ``modulus`` directly.
    threshold_resolution : float
        ``Settings.threshold_resolution`` (displacement law), in [0, 1].
    """

    collapse_law: str = "load"
    material: str = "LDPE"
    constructions: tuple[str, ...] = ("everted", "straight")
    specimens: int = 2
    loads_g: tuple[float, ...] = LOAD_PLAN_G
    length: float = 0.357
    pressure: float = 10.34e3
    radius: float = 0.0127
    thickness: float = 50.8e-6
    tensile_modulus: float | None = None
    threshold_resolution: float = THRESHOLD_RESOLUTION

    def __post_init__(self):
        self.settings()  # validates the law, the resolution and the constructions
        if not isinstance(self.specimens, int) or self.specimens < 1:
            raise ValueError(f"specimens must be an integer >= 1, got {self.specimens!r}")
        if not self.constructions or len(set(self.constructions)) != len(self.constructions):
            raise ValueError(f"constructions must be distinct and non-empty: {self.constructions}")
        for name in ("length", "pressure", "radius", "thickness"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and v > 0):
                raise ValueError(f"{name} must be > 0 (SI units), got {v!r}")
        if self.tensile_modulus is not None and not self.tensile_modulus > 0:
            raise ValueError(f"tensile_modulus must be > 0 Pa, got {self.tensile_modulus!r}")
        g = np.asarray(self.loads_g, dtype=float)
        if g.size < 2 or np.any(g <= 0) or np.any(np.diff(g) <= 0):
            raise ValueError(f"loads_g must be >= 2 increasing positive weights, got {g}")
        top = float(self.moment_fractions()[-1])
        if self.collapse_law == "displacement" and top > HINGE_MARGIN:
            raise ValueError(
                f"a displacement-law plan must stay below the hinge: its last step is at "
                f"moment fraction {top:.3f}, allowed <= {HINGE_MARGIN} (see evertcal.calib.sbc)"
            )

    @classmethod
    def default(cls, collapse_law: str, **overrides) -> Design:
        """The CI design of each law: 2 + 2 specimens (load), 3 everted (displacement)."""
        if collapse_law == "displacement":
            base = {"constructions": ("everted",), "specimens": 3, "loads_g": DISPLACEMENT_PLAN_G}
        else:
            base = {}
        return cls(collapse_law=collapse_law, **{**base, **overrides})

    def loads(self) -> np.ndarray:
        """Step loads in N (weights of ``loads_g``)."""
        return np.asarray(self.loads_g, dtype=float) * 1e-3 * STANDARD_GRAVITY

    def moment_fractions(self) -> np.ndarray:
        """Q L / (pi p R^3) of each step, computed as the collapse brackets are."""
        return moment_fraction(self.loads(), self.length, self.pressure, self.radius)

    def settings(self) -> Settings:
        """Model settings that fit this design.

        Under the displacement law every simulated construction is a threshold
        construction (``Settings.threshold_constructions``).
        """
        # one tip noise per material, as the simulator draws it
        extra = {"noise_groups": "material"}
        if self.collapse_law == "displacement":
            extra["threshold_constructions"] = self.constructions
        return Settings(self.collapse_law, threshold_resolution=self.threshold_resolution, **extra)

    def specimen_names(self) -> list[tuple[str, str]]:
        """(construction, specimen) of every sweep, in data order."""
        return [(c, f"{c}-{k + 1}") for c in self.constructions for k in range(self.specimens)]

    def quantities(self) -> list[Quantity]:
        """The ranked quantities of this design's law."""
        m = (("material", self.material),)
        mod = "modulus" if self.tensile_modulus is None else "modulus_ratio"
        out = [Quantity(mod, m), Quantity("specimen_modulus_scatter")]
        if self.collapse_law == "load":
            out += [
                Quantity("collapse_factor", (*m, ("construction", c))) for c in self.constructions
            ]
            out.append(Quantity("collapse_scatter"))
        else:
            out += [
                Quantity("displacement_threshold", (*m, ("threshold_construction", c)))
                for c in self.constructions
            ]
            out.append(Quantity("threshold_scatter"))
        out.append(Quantity("sigma", m))
        return out

    def to_dict(self) -> dict:
        """The design as plain JSON-able values."""
        return asdict(self)


@functools.cache
def _prior(name: str):
    """The frozen scipy twin of a prior (created once: freezing costs more than a draw)."""
    if name == "specimen_modulus_scatter":
        return stats.halfnorm(scale=SPECIMEN_MODULUS_SCATTER)
    return PRIORS[name].scipy()


def draw_parameters(design: Design, rng: np.random.Generator) -> dict:
    """One draw of every parameter the simulator needs, from the model's priors.

    Returns a dict of the population parameters (floats, or dicts by
    construction for the grouped ones) and ``"specimens"``: per sweep its
    construction, name, modulus E_s and its collapse parameter (f_s and s_s
    under the load law, the threshold d under the displacement law).
    """
    out: dict = {}
    if design.tensile_modulus is None:
        out["modulus"] = float(_prior("modulus").rvs(random_state=rng))
    else:
        out["modulus_ratio"] = float(_prior("modulus_ratio").rvs(random_state=rng))
        out["modulus"] = out["modulus_ratio"] * design.tensile_modulus
    out["specimen_modulus_scatter"] = float(
        _prior("specimen_modulus_scatter").rvs(random_state=rng)
    )
    out["sigma"] = float(_prior("sigma").rvs(random_state=rng))
    load_law = design.collapse_law == "load"
    group = "collapse_factor" if load_law else "displacement_threshold"
    scatter = "collapse_scatter" if load_law else "threshold_scatter"
    out[group] = {c: float(_prior(group).rvs(random_state=rng)) for c in design.constructions}
    out[scatter] = float(_prior("collapse_scatter").rvs(random_state=rng))
    spread = out[scatter] if load_law else math.hypot(out[scatter], design.threshold_resolution)
    specimens = []
    for construction, name in design.specimen_names():
        e_s = out["modulus"] * math.exp(rng.normal(0.0, out["specimen_modulus_scatter"]))
        value = out[group][construction] * math.exp(rng.normal(0.0, spread))
        sp = {"construction": construction, "specimen": name, "modulus": e_s}
        if load_law:
            sp.update(collapse_factor=value, scale=float(smoothmax1(value)))
        else:
            sp.update(threshold=value, scale=1.0)  # f_s stays below the hinge: see the docstring
        specimens.append(sp)
    out["specimens"] = specimens
    return out


def simulate(design: Design, params: dict, rng: np.random.Generator):
    """Simulate the dataset of ``params``: one load sweep per specimen.

    Returns
    -------
    frame : pandas.DataFrame
        The measurement table in the loader's schema (SI-suffixed columns).
    accepted : bool
        :func:`accepts` of the table (a function of the data alone).
    """
    loads = design.loads()
    L, p, R, t = design.length, design.pressure, design.radius, design.thickness
    rows = []
    for sp in params["specimens"]:
        law = sp.get("collapse_factor"), sp.get("threshold")  # one of them is None
        tube = Tube(R, t, sp["modulus"], *law, wrinkle_scale=sp["scale"])
        out = simulate_sweep(tube, loads, L, p, noise_sd=params["sigma"], rng=rng)
        for j in range(out.held + out.collapsed):
            down = j == out.held
            rows.append(
                {
                    "material": design.material,
                    "construction": sp["construction"],
                    "specimen": sp["specimen"],
                    "scene": "load_sweep",
                    "step": j,
                    "load_N": float(loads[j]),
                    "length_m": L,
                    "pressure_Pa": p,
                    "radius_m": R,
                    "thickness_m": t,
                    "tip_deflection_m": np.nan if down else float(out.measured[j]),
                    "collapsed": int(down),
                }
            )
    frame = pd.DataFrame(rows)
    return frame, accepts(design, frame)


def accepts(design: Design, frame: pd.DataFrame) -> bool:
    """Whether a simulated table is kept; it reads the table only, never the parameters.

    Under the displacement law a table with a sweep that ends without a
    collapse is redrawn (its open bracket would let the model's f_s above the
    hinge margin); every other table is kept. See the module docstring:
    rejection on the data alone leaves every kept dataset's posterior unchanged.
    """
    if design.collapse_law == "displacement":
        ends = frame.groupby("specimen", sort=False)["collapsed"].any()
        return bool(ends.all())
    return True


def simulate_accepted(design: Design, rng: np.random.Generator, max_tries: int = 1000):
    """Draw parameters and data until the dataset is accepted (see the module docstring).

    Returns ``(frame, params, tries)``.
    """
    for tries in range(1, max_tries + 1):
        params = draw_parameters(design, rng)
        frame, ok = simulate(design, params, rng)
        if ok:
            return frame, params, tries
    raise RuntimeError(f"no accepted dataset in {max_tries} tries; shorten the design")


def load_dataset(design: Design, frame: pd.DataFrame):
    """Load a simulated table through :func:`evertcal.datasets.load` (the real pipeline)."""
    from ..datasets import load

    materials = None
    if design.tensile_modulus is not None:
        materials = pd.DataFrame(
            {"material": [design.material], "tensile_modulus_Pa": [design.tensile_modulus]}
        )
    return load(frame, materials=materials)


def truth_values(design: Design, params: dict) -> dict[str, float]:
    """The true value of each ranked quantity, by label."""
    out = {}
    for q in design.quantities():
        v = params[q.var]
        if isinstance(v, dict):
            sel = dict(q.sel)
            v = v[sel.get("construction", sel.get("threshold_construction"))]
        out[q.label] = float(v)
    return out


def _select(post, q: Quantity):
    if q.var not in post:
        have = ", ".join(sorted(str(v) for v in post.data_vars))
        raise ValueError(f"the run has no parameter {q.var!r} to rank (it has: {have})")
    da = post[q.var]
    for dim, value in q.sel:
        if dim not in da.dims:
            raise ValueError(f"parameter {q.var!r} has no dimension {dim!r} (dims {da.dims})")
        have = [str(v) for v in da[dim].values]
        if value not in have:
            raise ValueError(
                f"the run has no {dim} {value!r} for {q.var!r} (it has: {', '.join(have)})"
            )
    da = da.sel(dict(q.sel))
    extra = [d for d in da.dims if d not in ("chain", "draw")]
    if extra:
        raise ValueError(f"{q.label} is not a scalar: select its {', '.join(extra)} too")
    return da


def rank_statistics(tree, truth: dict[str, float], quantities, n_draws: int = N_RANKED_DRAWS):
    """Rank of each true value among ``n_draws`` evenly thinned posterior draws.

    Parameters
    ----------
    tree : xarray.DataTree
        A run from :func:`evertcal.calib.fit.calibrate`.
    truth : dict of str to float
        True values by quantity label.
    quantities : sequence of Quantity
        What to rank.
    n_draws : int
        Draws kept (L); ranks run over 0..L.

    Returns
    -------
    dict of str to int
        The rank (number of kept draws below the truth) of each quantity.

    Raises
    ------
    ValueError
        If the run lacks a quantity's parameter or group, if ``truth`` lacks a
        quantity, or if the run has fewer than ``n_draws`` draws.
    """
    post = tree["posterior"].to_dataset()
    n_total = post.sizes["chain"] * post.sizes["draw"]
    if not isinstance(n_draws, int) or not 1 <= n_draws <= n_total:
        raise ValueError(f"n_draws must be an integer in [1, {n_total}] (the run's draws)")
    keep = np.round(np.linspace(0, n_total - 1, n_draws)).astype(int)
    out = {}
    for q in quantities:
        if q.label not in truth:
            raise ValueError(f"no true value for {q.label!r} (truth has: {', '.join(truth)})")
        draws = _select(post, q).transpose("chain", "draw").values.reshape(-1)[keep]
        out[q.label] = int(np.count_nonzero(draws < truth[q.label]))
    return out


# --- statistics of the ranks -----------------------------------------------------------------


def _check_ranks(ranks, n_ranks: int) -> np.ndarray:
    if not isinstance(n_ranks, int | np.integer) or n_ranks < 2:
        raise ValueError(f"n_ranks must be an integer >= 2, got {n_ranks!r}")
    r = np.asarray(ranks)
    if r.ndim != 1 or r.size < 1:
        raise ValueError(f"ranks must be a non-empty 1-d array, got shape {r.shape}")
    if not np.issubdtype(r.dtype, np.integer) or r.min() < 0 or r.max() >= n_ranks:
        raise ValueError(f"ranks must be integers in [0, {n_ranks - 1}], got {r.min()}..{r.max()}")
    return r


def _grid(n: int, n_ranks: int) -> np.ndarray:
    """Evaluation points: rank cut-offs c, ECDF(c) = #(rank < c) / n, c in 1..n_ranks - 1."""
    k = min(n_ranks, max(n, 2))  # no more points than ranks (Saeilynoja et al. 2022, sec. 4)
    return np.unique(np.round(np.arange(1, k) * n_ranks / k).astype(int))


def _tails(n: int, z: np.ndarray) -> np.ndarray:
    """Two-sided binomial tail 2 min(F(c), 1 - F(c - 1)) for every count c, per point."""
    c = np.arange(n + 1)[None, :]
    lo = stats.binom.cdf(c, n, z[:, None])
    hi = stats.binom.sf(c - 1, n, z[:, None])
    return np.minimum(1.0, 2.0 * np.minimum(lo, hi))  # shape (points, n + 1)


def _statistic(counts: np.ndarray, tails: np.ndarray) -> np.ndarray:
    idx = np.arange(tails.shape[0])
    return tails[idx, counts].min(axis=-1)


@functools.lru_cache(maxsize=16)
def _null(n: int, n_ranks: int, n_null: int = N_NULL, seed: int = 0):
    """Evaluation points, tail table and the sorted null statistics of ``n`` uniform ranks."""
    cuts = _grid(n, n_ranks)
    tails = _tails(n, cuts / n_ranks)
    rng = np.random.default_rng([seed, n, n_ranks, n_null])
    null = np.empty(n_null)
    block = 2000
    for start in range(0, n_null, block):
        m = min(block, n_null - start)
        sim = rng.integers(0, n_ranks, size=(m, n))
        flat = (np.arange(m)[:, None] * n_ranks + sim).ravel()
        hist = np.bincount(flat, minlength=m * n_ranks).reshape(m, n_ranks)
        counts = np.cumsum(hist, axis=1)[:, cuts - 1]  # #(rank < c) = #(rank <= c - 1)
        null[start : start + m] = _statistic(counts, tails)
    null.sort()
    for a in (cuts, tails, null):
        a.flags.writeable = False
    return cuts, tails, null


def null_size(alpha: float) -> int:
    """Simulated null statistics needed to resolve a p-value near ``alpha`` (>= N_NULL)."""
    return max(N_NULL, math.ceil(50.0 / alpha))


def uniformity_test(ranks, n_ranks: int = N_RANKED_DRAWS + 1, n_null: int = N_NULL) -> dict:
    """ECDF test of discrete uniformity of SBC ranks (Saeilynoja et al. 2022).

    Parameters
    ----------
    ranks : array_like of int
        One rank per replication, in 0..n_ranks - 1.
    n_ranks : int
        Number of possible ranks (L + 1).
    n_null : int
        Simulated uniform samples for the null distribution; the smallest
        p-value is 1 / (n_null + 1) (see :func:`null_size`).

    Returns
    -------
    dict
        ``statistic``: the smallest two-sided pointwise binomial tail
        probability of the rank ECDF over the evaluation points (small means
        far from uniform); ``p_value``: its probability under uniform ranks,
        from ``n_null`` simulated uniform samples of the same size (the
        multiplicity of the points is thereby accounted for exactly).
    """
    r = _check_ranks(ranks, n_ranks)
    cuts, tails, null = _null(r.size, n_ranks, n_null)
    counts = (r[:, None] < cuts[None, :]).sum(axis=0)
    t = float(_statistic(counts[None, :], tails)[0])
    p = (1 + np.searchsorted(null, t * (1 + 1e-12), side="right")) / (n_null + 1)
    return {"statistic": t, "p_value": float(p), "n": int(r.size), "n_points": int(cuts.size)}


def ecdf_band(n: int, n_ranks: int = N_RANKED_DRAWS + 1, alpha: float = 0.05) -> dict:
    """Simultaneous 1 - alpha band of the ECDF of ``n`` uniform ranks (Saeilynoja et al. 2022).

    Returns ``z`` (the fractional ranks c / n_ranks of the evaluation points)
    and ``lower``, ``upper`` (ECDF values): uniform ranks leave the band with
    probability at most about ``alpha``, and :func:`uniformity_test` rejects at
    level alpha exactly when the ECDF leaves it.
    """
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    n_null = null_size(alpha)
    cuts, tails, null = _null(n, n_ranks, n_null)
    # the largest gamma with P(statistic <= gamma) <= alpha under uniformity
    k = int(np.floor(alpha * (n_null + 1))) - 1
    gamma = null[k] * (1 - 1e-12) if k >= 0 else 0.0
    inside = tails > gamma
    counts = np.arange(n + 1)
    lower = np.where(inside, counts[None, :], n + 1).min(axis=1) / n
    upper = np.where(inside, counts[None, :], -1).max(axis=1) / n
    return {"z": cuts / n_ranks, "lower": lower, "upper": upper, "gamma": float(gamma)}


def coverage(ranks, n_ranks: int = N_RANKED_DRAWS + 1, levels=COVERAGE_LEVELS, alpha=0.05):
    """Empirical coverage of central posterior intervals, against a binomial band.

    The central ``level`` interval of the L = n_ranks - 1 kept draws holds the
    truth when its rank lies in the middle w = round(level n_ranks) ranks; under
    uniform ranks that happens with probability exactly ``w / n_ranks``.

    Returns
    -------
    list of dict
        Per level: ``nominal``, ``exact`` (w / n_ranks), ``count``, ``n``,
        ``empirical`` (count / n), ``band`` (the central 1 - alpha binomial
        range of the empirical coverage) and ``p_value`` (two-sided exact
        binomial test).
    """
    r = _check_ranks(ranks, n_ranks)
    out = []
    for level in levels:
        if not 0 < level < 1:
            raise ValueError(f"coverage level must be in (0, 1), got {level!r}")
        w = round(level * n_ranks)
        lo = (n_ranks - w) // 2
        inside = (r >= lo) & (r < lo + w)
        k, n, q = int(inside.sum()), int(r.size), w / n_ranks
        band = stats.binom.ppf([alpha / 2, 1 - alpha / 2], n, q) / n
        out.append(
            {
                "nominal": float(level),
                "exact": q,
                "count": k,
                "n": n,
                "empirical": k / n,
                "band": [float(band[0]), float(band[1])],
                "p_value": float(stats.binomtest(k, n, q).pvalue),
            }
        )
    return out


# --- running -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Sampler:
    """Sampler settings of every replication's fit."""

    # the fits are compile-bound (about 8 s of a 10 s fit): a long warm-up costs little and
    # lets nutpie's low-rank adaptation settle (at 300 steps one chain in 20 stalled)
    draws: int = 500
    tune: int = 1000
    chains: int = 2
    n_ranked: int = N_RANKED_DRAWS
    #: fit through one compiled model per design and process (:func:`refitter`), or
    #: compile every replication's own (:func:`evertcal.calib.fit.calibrate`)
    refit: bool = True


def template_frame(design: Design) -> pd.DataFrame:
    """Every sweep of ``design`` held through its whole plan, no collapse: the refit template.

    Its deflections (1 mm) are placeholders: a replication's own values replace them,
    and its steps beyond its collapse get weight 0 (:func:`evertcal.calib.refit.pad`).
    """
    loads = design.loads()
    rows = [
        {
            "material": design.material,
            "construction": c,
            "specimen": name,
            "scene": "load_sweep",
            "step": j,
            "load_N": float(q),
            "length_m": design.length,
            "pressure_Pa": design.pressure,
            "radius_m": design.radius,
            "thickness_m": design.thickness,
            "tip_deflection_m": 1e-3,
            "collapsed": 0,
        }
        for c, name in design.specimen_names()
        for j, q in enumerate(loads)
    ]
    return pd.DataFrame(rows)


_REFITTERS: dict = {}


def refitter(design: Design):
    """The compiled model of ``design``'s experiment, built once per process."""
    from .model import prepare
    from .refit import Refitter

    if design not in _REFITTERS:
        template = prepare(load_dataset(design, template_frame(design)))
        _REFITTERS[design] = Refitter(template, design.settings())
    return _REFITTERS[design]


def replicate(design: Design, rep: int, seed: int = 0, sampler: Sampler | None = None) -> dict:
    """One SBC replication: simulate (with rejection), load, fit, rank.

    Returns a JSON-able dict: ``rep``, ``tries`` (datasets drawn until one was
    accepted), ``n_rows``, ``ranks`` and ``truth`` (by quantity label),
    ``divergences``, ``ess_bulk`` (per quantity) and its minimum ``min_ess_bulk``, ``wall_s``
    and ``cpu_s`` (this process's CPU time, all threads).
    """
    import warnings

    import arviz as az

    from .fit import calibrate

    sampler = sampler or Sampler()
    t0, c0 = time.perf_counter(), time.process_time()
    rng = np.random.default_rng([seed, rep])
    frame, params, tries = simulate_accepted(design, rng)
    ds = load_dataset(design, frame)
    quantities = design.quantities()
    fit_kw = {"draws": sampler.draws, "tune": sampler.tune, "chains": sampler.chains}
    fit_kw["seed"] = int(rng.integers(2**31 - 1))
    if sampler.refit:
        from .model import prepare
        from .refit import pad

        model = refitter(design)
        data, weights = pad(model.data, prepare(ds))
        tree = model.fit(data, weights=weights, **fit_kw)
    else:
        tree = calibrate(ds, design.settings(), progress=False, **fit_kw)
    truth = truth_values(design, params)
    ranks = rank_statistics(tree, truth, quantities, sampler.n_ranked)
    post = tree["posterior"].to_dataset()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ArviZ warns on short chains; the value is reported
        ess = az.ess(tree, var_names=sorted({q.var for q in quantities}), method="bulk")
    ess = ess.to_dataset() if hasattr(ess, "to_dataset") else ess
    ess_q = {q.label: float(_select(ess, q).values) for q in quantities}
    return {
        "rep": rep,
        "tries": tries,
        "n_rows": len(frame),
        "collapsed": int(frame["collapsed"].sum()),
        "ranks": ranks,
        "truth": truth,
        "divergences": int(tree["sample_stats"]["diverging"].values.sum()),
        "ess_bulk": ess_q,
        "min_ess_bulk": min(ess_q.values()),
        "n_draws": int(post.sizes["chain"] * post.sizes["draw"]),
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "path": "refit" if sampler.refit else "calibrate",
    }


def _printer(stream):
    def report(done: int, total: int, res: dict) -> None:
        if stream is None:
            return
        ranks = " ".join(f"{k}={v}" for k, v in res["ranks"].items())
        print(
            f"[sbc {res['law']}] {done}/{total} rep {res['rep']}: {res['wall_s']:.1f} s, "
            f"{res['tries']} draw(s), {res['divergences']} div, "
            f"min ESS {res['min_ess_bulk']:.0f}, ranks {ranks}",
            file=stream,
            flush=True,
        )

    return report


def run(
    design: Design,
    reps: int,
    *,
    seed: int = 0,
    sampler: Sampler | None = None,
    workers: int | None = None,
    alpha: float = 0.01,
    progress=None,
    executor=None,
    scheduler: str | None = None,
    client=None,
) -> dict:
    """Run ``reps`` SBC replications of ``design`` and judge their ranks.

    Parameters
    ----------
    design : Design
        The simulated experiment (its law is also the fitted model's).
    reps : int
        Replications (>= 2).
    seed : int
        Replication ``i`` simulates and seeds its fit from
        ``numpy.random.default_rng([seed, i])``: neither its data nor its
        fit's seed depend on where it runs or on the order of completion (the
        ranks came out bitwise equal in and out of worker processes here, and a
        test checks it on a local cluster).
    sampler : Sampler, optional
        Draws, warm-up and chains of each fit; default ``Sampler()``.
    workers : int, optional
        2 or more: a local ``dask.distributed`` cluster of that many single-threaded
        worker processes fits one replication per task (each compiles its own model;
        compilation is single-threaded, so 2 workers use 2 cores). None or 1, without
        a ``scheduler``: the replications run one after the other in this process.
    alpha : float
        Family-wise false-alarm rate of the pass/fail verdict: each of the K
        uniformity tests and the K x len(COVERAGE_LEVELS) coverage tests is run
        at alpha / (K (1 + len(COVERAGE_LEVELS))) (Bonferroni), so a correct
        model and sampler fail with probability at most alpha.
    progress : file-like or callable, optional
        A stream to print one line per finished replication to (e.g.
        ``sys.stderr``), or a callable ``(done, total, result)``.
    executor : concurrent.futures.Executor, optional
        Run the replications there (e.g. :func:`pool`, shared between runs so
        that each worker pays its first compilation once); overrides ``workers``.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``): one task per
        replication on its workers (:func:`evertcal.calib.cluster.make_client`).
    client : distributed.Client, optional
        Run the replications as tasks on this client (left open: shared between runs,
        each worker pays its first compilation once).

    Returns
    -------
    dict
        JSON-able: ``design``, ``settings``, ``sampler``, ``replications``
        (per-replication records from :func:`replicate`), ``ranks`` (per
        quantity, in replication order), ``uniformity`` and ``coverage`` (per
        quantity), ``alpha``, ``alpha_each``, ``passed``, ``failures``,
        ``acceptance_rate``, ``divergences``, ``min_ess_bulk``,
        ``low_ess_replications`` (bulk ESS below the ranked draws: reported,
        not a failure) and ``wall_s``.
    """
    if not isinstance(reps, int) or reps < 2:
        raise ValueError(f"reps must be an integer >= 2, got {reps!r}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if executor is not None and (client is not None or scheduler is not None):
        raise ValueError("give an executor, or a dask client / scheduler, not both")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    sampler = sampler or Sampler()
    report = progress if callable(progress) else _printer(progress)
    t0 = time.perf_counter()
    results: list[dict] = []

    def done(res):
        res["law"] = design.collapse_law
        results.append(res)
        report(len(results), reps, res)

    if executor is not None:
        from concurrent.futures import as_completed

        futures = [executor.submit(replicate, design, i, seed, sampler) for i in range(reps)]
        for fut in as_completed(futures):
            done(fut.result())
    else:
        from .cluster import connect, map_indexed

        with connect(scheduler, workers, client) as dask_client:
            if dask_client is None:
                for i in range(reps):
                    done(replicate(design, i, seed, sampler))
            else:
                map_indexed(
                    dask_client,
                    replicate,
                    [(design, i, seed, sampler) for i in range(reps)],
                    name=f"sbc-{design.collapse_law}",
                    progress=lambda i, res, n_done, total: done(res),
                )
    results.sort(key=lambda r: r["rep"])
    return summarize(design, results, sampler, alpha, wall_s=time.perf_counter() - t0)


def pool(workers: int):
    """A process pool of ``workers`` spawned processes for :func:`run`.

    Spawned, not forked: forking a multi-threaded process (numba, nutpie) is
    unsafe. Each worker pays a first compilation (10-30 s, with warm or cold
    on-disk caches); compilation is single-threaded, so 2 workers on 2 cores
    about halve the wall time.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"))


def summarize(design: Design, results: list[dict], sampler: Sampler, alpha: float, wall_s=None):
    """Judge the ranks of finished replications (the verdict part of :func:`run`)."""
    n_ranks = sampler.n_ranked + 1
    labels = [q.label for q in design.quantities()]
    checks = len(labels) * (1 + len(COVERAGE_LEVELS))
    alpha_each = alpha / checks
    ranks = {k: [r["ranks"][k] for r in results] for k in labels}
    n_null = null_size(alpha_each)
    uniformity = {k: uniformity_test(v, n_ranks, n_null) for k, v in ranks.items()}
    cover = {k: coverage(v, n_ranks, alpha=alpha_each) for k, v in ranks.items()}
    failures = [
        f"{k}: ranks not uniform (p = {u['p_value']:.2g})"
        for k, u in uniformity.items()
        if u["p_value"] < alpha_each
    ]
    for k, rows in cover.items():
        for row in rows:
            if row["p_value"] < alpha_each:
                failures.append(
                    f"{k}: {row['nominal']:.0%} interval covers {row['empirical']:.0%} "
                    f"(p = {row['p_value']:.2g})"
                )
    tries = sum(r["tries"] for r in results)
    return {
        "design": design.to_dict(),
        "settings": design.settings().to_dict(),
        "sampler": asdict(sampler),
        "n_ranks": n_ranks,
        "quantities": labels,
        "replications": results,
        "ranks": ranks,
        "uniformity": uniformity,
        "coverage": cover,
        "alpha": alpha,
        "alpha_each": alpha_each,
        "passed": not failures,
        "failures": failures,
        "acceptance_rate": len(results) / tries if tries else float("nan"),
        "divergences": int(sum(r["divergences"] for r in results)),
        "min_ess_bulk": float(min(r["min_ess_bulk"] for r in results)),
        # replications whose chains carry fewer independent draws than are ranked: their
        # thinned draws are correlated, which bends the ranks towards the middle or edges
        "low_ess_replications": [r["rep"] for r in results if r["min_ess_bulk"] < sampler.n_ranked],
        "wall_s": wall_s,
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
    }
