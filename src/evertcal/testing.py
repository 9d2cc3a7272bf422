"""Hand-made calibration runs and small analytic cases with known answers, for tests.

Public, so that the test suite and users testing code built on evertcal share one
copy (as iminuit ships ``iminuit.testing``). Nothing here samples.

Runs (:class:`xarray.DataTree` in the layout :func:`evertcal.calib.fit.calibrate`
writes, with the attributes :func:`evertcal.calib.fit.load_run` checks):

- :func:`hand_run`: seeded random draws near the seed's numbers for every
  (material, construction) group, under either collapse law, with calibration
  rows spanning a known range. Under the displacement law it has the model's
  layout (:mod:`evertcal.calib.model`): ``displacement_threshold`` over
  ``threshold_construction = ["everted"]`` and ``collapse_factor`` over
  ``factor_construction = ["straight"]``.
- :func:`known_run`: one chain whose draws the caller gives (scalars or one value
  per draw) for the LDPE/everted group, so expected values are closed forms.

Analytic cases (:data:`CASES`, :func:`check_case`): the forward model's limits with
their answers to rounding error, and :func:`synthetic_tip_data` /
:func:`tip_model`, a 3-parameter tip-deflection model with a known truth.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CASES",
    "CONSTRUCTIONS",
    "MATERIALS",
    "SEED_CONDITIONS",
    "Case",
    "check_case",
    "hand_run",
    "known_run",
    "synthetic_tip_data",
    "tip_model",
]

MATERIALS = ("LDPE", "nylon")
CONSTRUCTIONS = ("everted", "straight")
#: the seed's tube radius and LDPE wall thickness, m
R, T = 0.0127, 50.8e-6
#: the stamp every hand-made run carries (fixed, so two builds are equal)
CREATED = "2026-01-01T00:00:00+00:00"


def _attrs(collapse_law: str, law: str, seed) -> dict:
    from .calib.fit import SCHEMA
    from .calib.model import Settings

    return {
        "schema": SCHEMA,
        "evertcal_version": "test",
        "created_utc": CREATED,
        "settings": json.dumps(Settings(collapse_law=collapse_law, law=law).to_dict()),
        "data_source": "hand-made test posterior",
        "data_sha256": f"hand-made-{collapse_law}-{seed}",
        "excluded_rows": "{}",
    }


def hand_run(
    collapse_law: str = "load",
    *,
    chains: int = 2,
    draws: int = 100,
    seed: int = 1,
    law: str = "comer",
    materials=MATERIALS,
    threshold=(0.04, 0.08, 0.05, 0.09),
    pairs=None,
    data: bool = True,
    specimen_scatter: bool = True,
    nan_in: str | None = None,
):
    """A run with known draws, the coordinates of a real one, and saveable attributes.

    Parameters
    ----------
    collapse_law : {"load", "displacement"}
        The run's collapse law; under ``"displacement"`` the everted tubes have a
        ``displacement_threshold`` and the straight ones a ``collapse_factor``.
    chains, draws : int
        Posterior shape (``draws`` may be 0).
    seed : int
        Seed of :func:`numpy.random.default_rng` for the draws.
    law : {"comer", "seed-eq8"}
        The curvature law recorded in the settings.
    materials : sequence of str
        Material labels. Medians of the modulus (Pa) cycle through 204e6, 124e6 and
        of the collapse factor through (0.8, 1.05), (0.85, 1.07) per construction.
    threshold : 4 floats
        Median displacement thresholds (m) of (LDPE, nylon) x (everted, straight);
        only the everted ones are kept, as the model does.
    pairs : list of (material, construction), optional
        The groups with calibration rows (default: every group).
    data : bool
        Add the calibration data (``evertcal_data``): per group, rows at
        (Q, L, p) = (0.04 N, 0.25 m, 7 kPa), (0.2 N, 0.36 m, 28 kPa) and an obstacle
        row with no load at (0.3 m, 10 kPa).
    specimen_scatter : bool
        Include ``specimen_modulus_scatter``.
    nan_in : str, optional
        A posterior variable whose last draw of the first chain is set to NaN.

    Returns
    -------
    xarray.DataTree
    """
    import xarray as xr

    from .calib.predict import CONDITIONS

    materials = list(materials)
    n_m = len(materials)
    rng = np.random.default_rng(seed)
    shape = (chains, draws)
    modulus = np.resize([204e6, 124e6], n_m)
    factor = np.resize(np.array([[0.8, 1.05], [0.85, 1.07]]), (n_m, 2))
    post = xr.Dataset(
        {
            "modulus": (
                ("chain", "draw", "material"),
                modulus * np.exp(0.05 * rng.normal(size=(*shape, n_m))),
            ),
            "collapse_factor": (
                ("chain", "draw", "material", "construction"),
                factor * np.exp(0.03 * rng.normal(size=(*shape, n_m, 2))),
            ),
            "collapse_scatter": (("chain", "draw"), 0.05 + 0.02 * rng.random(shape)),
        },
        coords={
            "chain": np.arange(chains),
            "draw": np.arange(draws),
            "material": materials,
            "construction": list(CONSTRUCTIONS),
        },
    )
    if specimen_scatter:
        post["specimen_modulus_scatter"] = (("chain", "draw"), 0.05 + 0.01 * rng.random(shape))
    if collapse_law == "displacement":
        # as the model writes it: the everted tubes collapse at a threshold and have no
        # collapse factor; the straight ones keep the load law
        median = np.resize(np.reshape(threshold, (2, 2)), (n_m, 2))
        thr = median * np.exp(0.05 * rng.normal(size=(*shape, n_m, 2)))
        post["displacement_threshold"] = (
            ("chain", "draw", "material", "threshold_construction"),
            thr[..., :1],
        )
        post["threshold_scatter"] = (("chain", "draw"), 0.1 + 0.02 * rng.random(shape))
        cf = post["collapse_factor"].sel(construction=["straight"]).values
        post = post.drop_vars(["collapse_factor", "construction"])
        post["collapse_factor"] = (("chain", "draw", "material", "factor_construction"), cf)
        post = post.assign_coords(
            threshold_construction=["everted"], factor_construction=["straight"]
        )
    if nan_in is not None and draws:
        post[nan_in].values[0, -1, ...] = np.nan
    children = {"posterior": post}
    if data:
        pairs = pairs or [(m, c) for m in materials for c in CONSTRUCTIONS]
        rows: dict[str, list] = {k: [] for k in ("material", "construction", *CONDITIONS)}
        for m, c in pairs:
            # two rows per group span the calibrated range; an obstacle row has no load
            for load, length, pressure in (
                (0.04, 0.25, 7e3),
                (0.2, 0.36, 28e3),
                (np.nan, 0.3, 1e4),
            ):
                t = T if m == "LDPE" else 120e-6
                for k, v in zip(rows, (m, c, load, length, pressure, R, t), strict=True):
                    rows[k].append(v)
        children["evertcal_data"] = xr.Dataset(
            {k: ("obs", np.asarray(rows[k], dtype=float)) for k in CONDITIONS},
            coords={
                k: ("obs", np.asarray(rows[k], dtype=str)) for k in ("material", "construction")
            },
        )
    tree = xr.DataTree.from_dict(children)
    tree.attrs.update(_attrs(collapse_law, law, seed))
    return tree


KNOWN_SPECIMEN = "LDPE-everted-obstacle-1"


def known_run(
    modulus=227e6,
    collapse_factor=0.87,
    *,
    n: int = 50,
    collapse_scatter=0.0,
    modulus_scatter=0.0,
    sigma_marker=5e-4,
    sigma=(2e-3, 7e-3),
    threshold=None,
    threshold_scatter=0.0,
    law: str = "comer",
    specimen_modulus=None,
    data: bool = True,
):
    """A run with ``n`` draws in one chain; the LDPE/everted group gets the given values.

    Each value is a scalar or one value per draw. The other groups get values that
    differ (nylon: half the modulus; straight: collapse factors 0.2 and 0.25 higher,
    nylon 0.1 lower), so reading the wrong group shows. ``threshold`` (m) switches to
    the displacement collapse law, with thresholds over every construction. Two
    specimens, :data:`KNOWN_SPECIMEN` and ``"nylon-everted-obstacle-1"``, carry their
    own modulus and collapse factor. With ``data``, LDPE/everted calibration rows
    span L = 0.254-0.357 m and tip deflections 5-45 mm at p = 10.34 kPa.
    """
    import xarray as xr

    def per_draw(v):
        return np.broadcast_to(np.asarray(v, dtype=float), (n,)).reshape(1, n)

    p = 10.34e3
    e = per_draw(modulus)
    cf = per_draw(collapse_factor)
    modulus_arr = np.stack([e, 0.5 * e], axis=-1)  # (1, n, material)
    cf_arr = np.stack([np.stack([cf, cf + 0.2], -1), np.stack([cf - 0.1, cf + 0.25], -1)], -2)
    post = {
        "modulus": (("chain", "draw", "material"), modulus_arr),
        "collapse_factor": (("chain", "draw", "material", "construction"), cf_arr),
        "collapse_scatter": (("chain", "draw"), per_draw(collapse_scatter)),
        "specimen_modulus_scatter": (("chain", "draw"), per_draw(modulus_scatter)),
        "sigma": (("chain", "draw", "material"), np.stack([per_draw(s) for s in sigma], -1)),
        "specimen_log_modulus": (
            ("chain", "draw", "specimen"),
            np.log(np.stack([per_draw(specimen_modulus or modulus), 0.5 * e], -1)),
        ),
        "specimen_collapse_factor": (
            ("chain", "draw", "specimen"),
            np.stack([cf, cf - 0.1], -1),
        ),
    }
    if sigma_marker is not None:
        post["sigma_marker"] = (("chain", "draw"), per_draw(sigma_marker))
    collapse_law = "load"
    if threshold is not None:
        collapse_law = "displacement"
        thr = per_draw(threshold)
        post["displacement_threshold"] = (
            ("chain", "draw", "material", "construction"),
            np.stack([np.stack([thr, 2 * thr], -1), np.stack([1.5 * thr, 3 * thr], -1)], -2),
        )
        post["threshold_scatter"] = (("chain", "draw"), per_draw(threshold_scatter))
    coords = {
        "chain": [0],
        "draw": np.arange(n),
        "material": list(MATERIALS),
        "construction": list(CONSTRUCTIONS),
        "specimen": [KNOWN_SPECIMEN, "nylon-everted-obstacle-1"],
    }
    tree = xr.DataTree.from_dict({"posterior": xr.Dataset(post, coords=coords)})
    if data:
        rows = {
            "material": ["LDPE"] * 3 + ["nylon"],
            "construction": ["everted"] * 4,
            "specimen": [KNOWN_SPECIMEN] * 3 + ["nylon-everted-obstacle-1"],
            "load": [0.02, 0.18, np.nan, 0.1],  # an obstacle row has no load
            "tip_deflection": [0.005, 0.045, 0.03, 0.2],
            "length": [0.254, 0.357, 0.305, 1.0],
            "pressure": [p, p, p, 2 * p],
            "radius": [R, R, R, R],
            "thickness": [T, T, T, 1e-4],
        }
        labels = ("material", "construction", "specimen")
        ds = xr.Dataset(
            {k: ("obs", np.array(v, dtype=float)) for k, v in rows.items() if k not in labels},
            coords={k: ("obs", rows[k]) for k in labels},
        )
        tree["evertcal_data"] = xr.DataTree(ds)
    tree.attrs.update(_attrs(collapse_law, law, "known"))
    return tree


# --------------------------------------------------------------------------- analytic cases


@dataclass(frozen=True)
class Case:
    """One forward-model evaluation with its known answer.

    ``function`` names a function of :mod:`evertcal.forward`, called with ``kwargs``
    (SI units); the result must equal ``expected`` to relative ``rtol``. ``source``
    says where the answer comes from.
    """

    name: str
    function: str
    kwargs: dict
    expected: float
    rtol: float
    source: str = ""
    extra: dict = field(default_factory=dict)


_Q, _L, _P, _E = 0.05, 0.357, 10.34e3, 227e6
_QMAX = math.pi * _P * R**3 / _L

CASES = (
    Case(
        "classical beam below wrinkling",
        "tip_deflection",
        {"load": _Q, "length": _L, "pressure": _P, "radius": R, "thickness": T, "modulus": _E},
        _Q * _L**3 / (3 * math.pi * _E * T * R**3),
        1e-12,
        "Q L^3 / (3 E I), I = pi R^3 t: below xi_L = pi / 2 the beam is unwrinkled (seed eq. 1)",
    ),
    Case(
        "collapse load",
        "collapse_load",
        {"length": _L, "pressure": _P, "radius": R},
        _QMAX,
        1e-15,
        "Q_max = pi p R^3 / L (seed eq. 7)",
    ),
    Case(
        "collapse margin at half the collapse load",
        "collapse_margin",
        {"load": _QMAX / 2, "length": _L, "pressure": _P, "radius": R},
        0.5,
        1e-15,
        "1 - Q / Q_max",
    ),
    Case(
        "root stress of the classical beam",
        "root_stress",
        {"load": _Q, "length": _L, "pressure": _P, "radius": R, "thickness": T},
        _P * R / (2 * T) + _Q * _L / (math.pi * R**2 * T),
        1e-12,
        "p R / (2 t) + M / (pi R^2 t), M = Q L: the axial pressure stress plus the bending "
        "stress of an unwrinkled thin tube",
    ),
)


def check_case(case: Case) -> float:
    """Evaluate ``case`` with :mod:`evertcal.forward`; return the value, raise if it is off.

    Raises
    ------
    AssertionError
        If the value differs from ``case.expected`` by more than ``case.rtol`` relative.
    """
    from . import forward

    value = float(getattr(forward, case.function)(**case.kwargs))
    if not math.isclose(value, case.expected, rel_tol=case.rtol, abs_tol=0.0):
        raise AssertionError(
            f"{case.name}: {case.function} gave {value!r}, expected {case.expected!r} "
            f"(rtol {case.rtol:g}; {case.source})"
        )
    return value


# --------------------------------------------------------------------------- a tip-deflection model

# The 3-parameter tip-deflection model at the seed's load-sweep conditions (LDPE:
# R = 12.7 mm, t = 50.8 um, p = 10.34 kPa, L = 0.357 m, E = 227 MPa), loads up to
# 0.95 Q_max, 2 mm Gaussian noise:
#
#     y = Q L^3 / (3 pi E t R^3) * h(xi_L / k) + noise,    xi_L = Q L / (p R^3),
#
# with k a collapse-factor-like scale (truth 1). Every load held, so k > max(xi_L) / pi is
# known: k is given a normal prior truncated there, which keeps the sampler out of the
# region beyond collapse where h = inf.
SEED_CONDITIONS = {
    "radius": 0.0127,  # m
    "thickness": 50.8e-6,  # m
    "pressure": 10340.0,  # Pa
    "length": 0.357,  # m
    "modulus": 227e6,  # Pa (LDPE, mean tensile)
}


def synthetic_tip_data(
    n: int = 100,
    *,
    max_fraction: float = 0.95,
    noise: float = 2e-3,
    collapse_factor: float = 1.0,
    law: str = "comer",
    seed: int = 0,
) -> dict:
    """Tip deflections at the seed's conditions, loads uniform up to ``max_fraction`` Q_max.

    Returns a dict of float64 arrays / floats in SI units: ``load``,
    ``tip_deflection`` and the conditions of :data:`SEED_CONDITIONS`, plus
    the truth (``modulus``, ``collapse_factor``, ``noise``).
    """
    from . import forward

    c = SEED_CONDITIONS
    rng = np.random.default_rng(seed)
    q_max = np.pi * c["pressure"] * c["radius"] ** 3 / c["length"]
    load = np.sort(rng.uniform(0.02, max_fraction, n)) * q_max
    xi = load * c["length"] / (c["pressure"] * c["radius"] ** 3)
    base = load * c["length"] ** 3 / (3 * np.pi * c["modulus"] * c["thickness"] * c["radius"] ** 3)
    y = base * forward.deflection_factor(xi / collapse_factor, law) + rng.normal(0.0, noise, n)
    return {
        **c,
        "load": load,
        "tip_deflection": y,
        "collapse_factor": collapse_factor,
        "noise": noise,
        "law": law,
    }


def tip_model(data: dict, law: str = "comer"):
    """The 3-parameter PyMC model (modulus, sigma, collapse_factor) of ``data``."""
    import pymc as pm

    from .calib.ops import deflection_factor

    load = np.asarray(data["load"], dtype=np.float64)
    r, t, p, length = data["radius"], data["thickness"], data["pressure"], data["length"]
    xi = load * length / (p * r**3)
    base = load * length**3 / (3 * np.pi * t * r**3)  # y * E / h
    k_min = float(xi.max() / np.pi)  # every load held: k > max(xi) / pi
    with pm.Model() as model:
        modulus = pm.LogNormal("modulus", mu=np.log(200e6), sigma=0.5)
        sigma = pm.Exponential("sigma", scale=0.005)
        k = pm.TruncatedNormal("collapse_factor", mu=1.0, sigma=0.15, lower=k_min)
        mu = base / modulus * deflection_factor(xi / k, law)
        pm.Normal("tip_deflection", mu=mu, sigma=sigma, observed=data["tip_deflection"])
    return model
