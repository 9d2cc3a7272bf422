"""Posterior draws of a run as plain arrays, and the one definition of a new tube.

Every consumer of a calibration run (predictions, allowables, the contact
inverse, design sweeps, the report, SBC) reads its draws through this module,
so that "a new tube of a group" means the same everywhere.

A new tube of a (material, construction) group, per posterior draw, carries
every per-tube variation the run has:

- its modulus: log E_new ~ Normal(log modulus[m], specimen_modulus_scatter);
- under the load law, its collapse factor:
  log f_new ~ Normal(log collapse_factor[m, c], collapse_scatter), with the
  wrinkle scale smoothmax(1, f_new) of the deflection law;
- under the displacement law (threshold constructions), its collapse
  displacement: log d_new ~ Normal(log displacement_threshold[m, c], spread),
  spread = sqrt(threshold_scatter^2 + threshold_resolution^2). A threshold tube
  has no collapse factor and wrinkles as the plain law (scale 1).

A run fitted with self-weight (``Settings.self_weight = "data"``) gives a new tube
its group's weight per length (:func:`group_weight`): its deflections are then
y(Q, w) - y(0, w) and its load-law collapse moment fraction is
(Q L + w L^2 / 2) / (pi p R^3).

Collapse probability of a new tube, per draw:

- load law: P = Phi((log(Q L / (pi p R^3)) - log collapse_factor) / collapse_scatter);
  its modulus does not enter;
- displacement law: its deflection is y_typ E / E_new exactly (y scales as 1 / E
  at a fixed wrinkle scale), so log(y_new / d_new) is Normal around
  log(y_typ / d) with sd sqrt(spread^2 + specimen_modulus_scatter^2), the
  ``collapse_spread`` of :func:`posterior_parameters`:
  P = Phi((log y_typ - log d) / collapse_spread), 1 at the hinge.
- a run without collapse observations (``collapse_law = "none"``) has no
  collapse probability.

Model discrepancy (``Settings.discrepancy = "hsgp"``, :mod:`evertcal.calib.discrepancy`):
a new tube of a group shares its group's delta_g(xi_L), drawn with the other
parameters of the same posterior draw; it is not a per-tube variation. Its
deflection (typical or its own) is the law's times exp(delta_g(xi_L)), at xi_L =
Q L / (p R^3) clipped to the calibrated range, so under the displacement law it
enters the collapse probability through y_typ as well. :func:`discrepancy_factor`
gives that factor (None for a run without the term).

Numpy only; never imports PyMC.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from .fit import run_settings
from .model import SMOOTH

__all__ = [
    "QUANTILES",
    "STATS",
    "check_group",
    "discrepancy_factor",
    "draw_index",
    "flatten",
    "group_collapse_law",
    "group_factor",
    "group_weight",
    "has_collapse",
    "interpolate",
    "new_tube",
    "positions",
    "posterior",
    "posterior_parameters",
    "quantiles",
    "run_constructions",
    "smoothmax1",
    "specimen_factor",
]

QUANTILES = (0.05, 0.95)
"""The quantiles every summary over draws reports (``q05``, ``q95``)."""
STATS = ("mean", "q05", "q95")
"""Summary statistics over the posterior draws (the ``stat`` coordinate)."""


def posterior(run) -> xr.Dataset:
    """The posterior group of a run, as a Dataset."""
    if not isinstance(run, xr.DataTree):
        raise TypeError(f"run must be an xarray.DataTree (from fit.load_run), got {type(run)!r}")
    if "posterior" not in run.children:
        raise ValueError("run has no posterior group; is it a calibration run?")
    return run["posterior"].to_dataset()


def flatten(da: xr.DataArray, index=None) -> np.ndarray:
    """Chain x draw samples of a scalar quantity as one contiguous float64 vector."""
    v = np.ascontiguousarray(da.transpose("chain", "draw").values, dtype=np.float64).reshape(-1)
    return v if index is None else v[index]


def draw_index(n: int, max_draws, seed) -> np.ndarray | None:
    """A seeded random subset of ``max_draws`` of ``n`` draws, in sampling order (None: all)."""
    if max_draws is None:
        return None
    if not isinstance(max_draws, int | np.integer) or isinstance(max_draws, bool) or max_draws < 1:
        raise ValueError(f"max_draws must be an integer >= 1 or None, got {max_draws!r}")
    if max_draws >= n:
        return None
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=int(max_draws), replace=False))


def smoothmax1(f) -> np.ndarray:
    """Smoothmax(1, f) = 1 + SMOOTH softplus((f - 1) / SMOOTH), as in the model."""
    return 1.0 + SMOOTH * np.logaddexp(0.0, (np.asarray(f, dtype=np.float64) - 1.0) / SMOOTH)


def positions(n: int, qs=QUANTILES, *, numpy_steps: bool = False):
    """Lower order statistic k (0-based) and weight t of the linear rule at each of ``qs``.

    The virtual index is q (n - 1); with ``numpy_steps`` it is computed in numpy's own
    floating-point steps, n q + (1 - q) - 1, so that finite results equal
    ``np.quantile``'s bit for bit (the two can differ in the last bit of t).
    """
    q = np.asarray(qs, dtype=np.float64)
    if numpy_steps:
        h = n * q + (1.0 - q) - 1.0
        k = np.clip(np.floor(h), 0, n - 1).astype(np.int64)
        return k, h - k
    v = q * (n - 1)
    k = np.floor(v).astype(np.int64)
    return k, v - k


def interpolate(a, b, t):
    """Numpy's quantile interpolation, with equal or infinite ends kept (numpy gives NaN).

    Between order statistics a <= b at weight t: a where t <= 0 or a == b (two +inf
    included), +inf where b is +inf and t > 0, else numpy's two-sided lerp.
    """
    with np.errstate(invalid="ignore"):
        d = b - a
        v = np.where(t < 0.5, a + d * t, b - d * (1.0 - t))
    v = np.where(np.isposinf(b) & (t > 0), np.inf, v)
    return np.where((t <= 0) | (a == b), a, v)


def quantiles(x, axis=0, qs=QUANTILES, *, numpy_steps: bool = False) -> np.ndarray:
    """Quantiles ``qs`` over ``axis`` by numpy's linear method, with +inf kept (not NaN).

    Returns an array of shape (len(qs), *rest), rest the shape of ``x`` without ``axis``.
    One partition along ``axis`` (no full sort); ``numpy_steps`` as in :func:`positions`.
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[axis]
    ks, ts = positions(n, qs, numpy_steps=numpy_steps)
    his = np.minimum(ks + 1, n - 1)
    part = np.partition(x, np.unique(np.concatenate([ks, his])), axis=axis)
    lo = np.moveaxis(np.take(part, ks, axis=axis), axis, 0)
    hi = np.moveaxis(np.take(part, his, axis=axis), axis, 0)
    return interpolate(lo, hi, ts.reshape((-1,) + (1,) * (x.ndim - 1)))


def _dim(da: xr.DataArray, own: str) -> str:
    # a group parameter's construction axis: ``own`` where it covers some constructions
    # only (``factor_construction``, ``threshold_construction``), else ``construction``
    return own if own in da.dims else "construction"


def run_constructions(run) -> list[str]:
    """Every construction of a run: its posterior's coordinates, and its data's."""
    post = posterior(run)
    out: set[str] = set()
    for dim in ("construction", "factor_construction", "threshold_construction"):
        if dim in post.coords:
            out |= {str(v) for v in post.coords[dim].values}
    if "evertcal_data" in run.children:
        out |= {str(v) for v in run["evertcal_data"]["construction"].values}
    return sorted(out)


def check_group(run, material, construction) -> None:
    """Raise ValueError, listing the run's values, for a group the run does not have."""
    post = posterior(run)
    materials = [str(v) for v in post["modulus"]["material"].values]
    constructions = run_constructions(run)
    if str(material) not in materials:
        raise ValueError(f"material {material!r} is not in the run; its materials are {materials}")
    if str(construction) not in constructions:
        raise ValueError(
            f"construction {construction!r} is not in the run; "
            f"its constructions are {constructions}"
        )


def has_collapse(run) -> bool:
    """Whether a run has collapse parameters (its data observed collapses, or held steps)."""
    post = posterior(run)
    return "collapse_factor" in post or "displacement_threshold" in post


def group_collapse_law(run, construction) -> str:
    """The collapse law that governs a construction in a run: load, displacement or none.

    Under the displacement law only the threshold constructions
    (``Settings.threshold_constructions``, everted by default) collapse at a
    displacement; the others keep the load law, as in the fitted model. A run
    without collapse observations (a table of deflections only) has ``"none"``.
    """
    post = posterior(run)
    if run_settings(run).collapse_law == "displacement" and "displacement_threshold" in post:
        thr = post["displacement_threshold"]
        governed = [str(v) for v in thr.coords[_dim(thr, "threshold_construction")].values]
        if str(construction) in governed:
            return "displacement"
    if "collapse_factor" in post:
        return "load"
    return "none"


def posterior_parameters(run, material, construction, *, max_draws=None, seed=0) -> dict:
    """The posterior draws of one (material, construction) group as flat arrays, in SI units.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run (:func:`evertcal.calib.fit.calibrate` or ``load_run``).
    material, construction : str
        The group; both must be among the run's coordinates.
    max_draws : int, optional
        Keep at most this many of the chain x draw samples: a random subset without
        replacement, drawn with ``seed`` and kept in sampling order (deterministic).
        ``None`` keeps all of them.
    seed : int
        Seed of that subset.

    Returns
    -------
    dict
        1-D float64 arrays over the kept draws: ``"modulus"`` (population effective
        modulus E, Pa), ``"modulus_scatter"`` (log-sd of tube moduli; 0 if the run has
        none) and ``"wrinkle_scale"`` (the typical tube's smoothmax(1, collapse_factor),
        1 without a collapse factor). Under the load law ``"collapse_factor"`` and
        ``"collapse_scatter"``; under the displacement law ``"displacement_threshold"``
        (m), ``"threshold_spread"`` (sqrt(threshold_scatter^2 + threshold_resolution^2))
        and ``"collapse_spread"`` (sqrt(threshold_spread^2 + modulus_scatter^2), the
        log-sd of a new tube's deflection relative to its own threshold). Plus the
        strings ``"collapse_law"`` (``"load"``, ``"displacement"`` or ``"none"``) and
        ``"law"`` (the curvature law), and the float ``"weight_per_length"`` (N/m):
        a new tube's self-weight, :func:`group_weight` (0 unless the run was fitted
        with self-weight). ``"discrepancy"``: None for a run without the term, else
        (grid, values), the group's delta on its xi grid, values of shape
        (n_draws, n_grid) (see :func:`discrepancy_factor`).

    Raises
    ------
    ValueError
        If the material or the construction is not in the run (the message lists the
        run's values), or ``max_draws`` is not a positive integer.
    """
    post = posterior(run)
    check_group(run, material, construction)
    settings = run_settings(run)
    m, c = str(material), str(construction)
    n = post.sizes["chain"] * post.sizes["draw"]
    index = draw_index(n, max_draws, seed)
    E = flatten(post["modulus"].sel(material=m), index)
    out = {
        "modulus": E,
        "modulus_scatter": (
            flatten(post["specimen_modulus_scatter"], index)
            if "specimen_modulus_scatter" in post
            else np.zeros(E.size)
        ),
        "wrinkle_scale": np.ones(E.size),
        "collapse_law": group_collapse_law(run, c),
        "law": settings.law,
        "weight_per_length": group_weight(run, m, c),
        "discrepancy": None,
    }
    if "discrepancy" in post:
        da = post["discrepancy"].sel(material=m, construction=c)
        grid = np.asarray(da["discrepancy_xi"].values, dtype=np.float64)
        values = np.ascontiguousarray(
            da.transpose("chain", "draw", "discrepancy_xi").values, dtype=np.float64
        ).reshape(-1, grid.size)
        out["discrepancy"] = (grid, values if index is None else values[index])
    if out["collapse_law"] == "load":
        cf = post["collapse_factor"]
        cf = flatten(cf.sel({"material": m, _dim(cf, "factor_construction"): c}), index)
        out["collapse_factor"] = cf
        out["collapse_scatter"] = flatten(post["collapse_scatter"], index)
        out["wrinkle_scale"] = smoothmax1(cf)
    elif out["collapse_law"] == "displacement":
        scatter = flatten(post["threshold_scatter"], index)
        thr = post["displacement_threshold"]
        thr = thr.sel({"material": m, _dim(thr, "threshold_construction"): c})
        out["displacement_threshold"] = flatten(thr, index)
        out["threshold_spread"] = np.sqrt(scatter**2 + settings.threshold_resolution**2)
        out["collapse_spread"] = np.hypot(out["threshold_spread"], out["modulus_scatter"])
    return out


def group_weight(run, material: str, construction: str) -> float:
    """A new tube's self-weight w in N/m: its group's, if the run was fitted with self-weight.

    A new tube of a (material, construction) group is made of the group's film in the
    group's construction, so it carries the group's weight per length: the median of
    the group's rows in the run's data (their one value, when the table gives w from
    the material's areal density). 0 for a run fitted with ``self_weight="off"``, whose
    model is weightless, so that its predictions are the model's.
    """
    if run_settings(run).self_weight != "data" or "evertcal_data" not in run.children:
        return 0.0
    ds = run["evertcal_data"].to_dataset()
    if "weight_per_length" not in ds:
        return 0.0
    rows = (ds["material"].values.astype(str) == str(material)) & (
        ds["construction"].values.astype(str) == str(construction)
    )
    w = np.nan_to_num(ds["weight_per_length"].values[rows].astype(float), nan=0.0)
    return float(np.median(w)) if w.size else 0.0


def group_factor(post: xr.Dataset, material: str, construction: str, index=None):
    """Draws of a group's collapse_factor, or None where the group has none.

    Under the displacement law the threshold constructions have no collapse factor;
    a run without collapse observations has none at all.
    """
    if "collapse_factor" not in post:
        return None
    cf = post["collapse_factor"]
    dim = _dim(cf, "factor_construction")
    if str(construction) not in [str(v) for v in cf[dim].values]:
        return None
    return flatten(cf.sel({"material": str(material), dim: str(construction)}), index)


def specimen_factor(post: xr.Dataset, specimen: str, index=None) -> np.ndarray | None:
    """A calibrated specimen's own collapse-factor draws, or None if it has none."""
    if "specimen_collapse_factor" not in post:
        return None
    da = post["specimen_collapse_factor"]
    dim = _dim(da, "factor_specimen") if "specimen" not in da.dims else "specimen"
    if specimen not in [str(v) for v in da[dim].values]:
        return None
    return flatten(da.sel({dim: specimen}), index)


def new_tube(params: dict, z: np.ndarray) -> dict:
    """Per-draw properties of a new tube of the group, from standard normals ``z``.

    ``z`` has shape (3, n) or (3, n, ...) for n draws: z[0] moves the modulus, z[1]
    the collapse factor, z[2] the collapse displacement (each used only where the
    run has that variation). Returns ``"modulus"``, ``"collapse_factor"`` (None
    without one), ``"wrinkle_scale"`` and ``"threshold"`` (None unless the group
    collapses at a displacement), broadcast over the trailing axes of ``z``.
    """
    z = np.asarray(z, dtype=np.float64)
    extra = (slice(None),) + (None,) * (z.ndim - 2)

    def col(key):
        return np.asarray(params[key], dtype=np.float64)[extra]

    E = col("modulus") * np.exp(col("modulus_scatter") * z[0])
    f = thr = None
    scale = np.ones_like(E)
    if params["collapse_law"] == "load":
        f = col("collapse_factor") * np.exp(col("collapse_scatter") * z[1])
        scale = smoothmax1(f)
    elif params["collapse_law"] == "displacement":
        thr = col("displacement_threshold") * np.exp(col("threshold_spread") * z[2])
    return {"modulus": E, "collapse_factor": f, "wrinkle_scale": scale, "threshold": thr}


def discrepancy_factor(params: dict, xi) -> np.ndarray | None:
    """exp(delta_g(xi)) per draw at xi = Q L / (p R^3): shape (n_draws, *xi.shape), or None.

    None for a run without a discrepancy term (the factor is 1). delta is
    interpolated linearly on the posterior's grid and held at its edge values beyond
    the calibrated xi range (:func:`evertcal.calib.discrepancy.interpolate_delta`).
    """
    from .discrepancy import interpolate_delta

    term = params.get("discrepancy")
    if term is None:
        return None
    grid, values = term
    return np.exp(interpolate_delta(grid, values, xi))
