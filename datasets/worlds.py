"""Seeded sweeps from worlds that are not the calibration model: a misspecification generator.

:mod:`.synthetic` draws data with the model's own forward function, so fitting
them only shows that the sampler works. :func:`generate` draws the seed's three
sweeps (load, length, pressure) from a *world*: a beam integrated from its
moment-curvature law by :mod:`.world_beam` (its own quadrature and root finding,
no evertcal module imported), with physical mechanisms the calibration model
leaves out switched on one at a time or all together. The table is in the CSV
schema of :mod:`.schema`, in SI columns (``load_N``, ``pressure_Pa``, ...), so
:func:`evertcal.datasets.load` reads it as it reads measurements.

The base world (no mechanism) is the model's family
---------------------------------------------------
Everything below is what the calibration model (``calib.Settings()``) assumes,
and with every mechanism off the world *is* that model (a test checks the
deflections against :func:`evertcal.forward.tip_deflection`, both ways):

- tube moduli log E_s ~ Normal(log E_m, 0.10), E_LDPE = 227 MPa, E_nylon =
  0.25 x 495 MPa (the seed's tensile moduli and its 25 % for nylon);
- collapse factors log f_s ~ Normal(log f_mc, 0.02) (the load law, eq. 7 of the
  seed with the factor f): everted LDPE 0.80, everted nylon 0.87, straight LDPE
  1.05, straight nylon 1.07 (the seed's 77-83 %, 86 %, 102-110 %, 107 %); a
  sweep collapses at the first step whose root moment reaches f_s pi p R^3;
- wrinkling scale smoothmax(1, f_s) ~ max(1, f_s): a straight tube stronger
  than the theory wrinkles later and its hinge forms where it collapses (the
  model's deflection law beyond the theoretical collapse);
- deflection by eq. 1 of the seed, weightless, at the recorded conditions;
- measurement noise iid Normal(0, 2 mm) on each held step's tip deflection.

``everted_law="displacement"`` replaces the everted tubes' collapse by a
threshold: log d_s ~ Normal(log d_m, 0.04) (LDPE 41 mm, nylon 38 mm) and a sweep
collapses at the first step whose noise-free deflection reaches d_s, with
wrinkling scale 1, as the model's displacement law assumes.

Mechanisms (:data:`MECHANISMS`), each a departure from the model
----------------------------------------------------------------
``self_weight``
    The moment is M(x) = Q x + w x^2 / 2 with w = rho_A g0 2 pi R n, n = 2 layers
    for an everted tube (its wall and its tail), 1 for a straight one; rho_A =
    46.7 g/m^2 for LDPE (920 kg/m^3 x 50.8 um) and 138 g/m^2 for the coated
    nylon (an assumed 1150 kg/m^3 x 0.12 mm). The deflection is read from the
    unloaded sag (y(Q, w) - y(0, w)) and the collapse criterion takes the root
    moment Q L + w L^2 / 2. The model has no weight.
``gauge_error``
    Each sweep's true pressure is the recorded one plus an offset drawn
    uniformly within +-0.345 kPa (the seed's transducers "read within
    0.345 kPa"). The model takes the recorded pressure as exact.
``eq8_curvature``
    The wrinkled curvature uses sin theta0 (the seed's eqs. 8-9 as printed)
    instead of eq. 1's sin 2 theta0; the default fit uses eq. 1
    (``Settings(law="seed-eq8")`` is the matching model).
``modulus_pressure``
    The effective modulus rises with pressure: E(p) = E_s (p / p_ref)^beta,
    beta = 0.2, p_ref = 10.34 kPa (the seed's operating pressure; the true
    modulus of a group is its value there). An inflated film's wrinkles pull
    out as its tension p R / t rises, so its bending stiffness grows with p
    (a power law is the simplest monotone form with one parameter). The model
    has one modulus per tube at every pressure.
``correlated_noise``
    The noise along a sweep is AR(1): e_k = rho e_(k-1) + sqrt(1 - rho^2) sigma
    z_k, rho = 0.7, stationary sd sigma = 2 mm (a drifting background reading).
    The model's noise is iid.
``straight_hinge``
    Straight tubes follow eq. 1 unscaled (wrinkling scale 1) and collapse at
    its hinge, root moment pi p R^3 (f = 1): they deflect far more near
    collapse than the model's scaled law, which fits a factor above 1.

The design
----------
``"seed"``: per material x construction, ``n_specimens`` tubes in each of the
seed's sweeps: a load sweep (L = 0.357 m, p = 10.34 kPa, loads 4, 5, 6, ... g),
a length sweep (Q = 15.8 g, p = 10.34 kPa, 6, 7, 8, ... in) and a pressure
sweep (Q = 15.8 g, L = 0.357 m, 27.58 kPa down in 0.25 psi steps); R = 12.7 mm,
t = 0.0508 mm (LDPE) or 0.12 mm (nylon). ``"high-pressure"`` adds a load sweep
at 20.68 kPa (3 psi) and ``"long"`` one at L = 0.508 m (20 in), each in steps of
5 % of its Q_max from 20 % (to 0.1 g): there the two collapse laws predict
different moment fractions, so the designs have power to tell them apart.

Randomness
----------
Each tube draws from its own stream, keyed by (seed, design sweep, material,
construction, index, ``stream``), and always draws the same numbers in the same
order whatever the mechanisms: two worlds of one seed differ by their mechanisms
only (common random numbers). ``stream`` separates a training set (0) from
held-out tubes (1, ...).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from . import world_beam as beam

__all__ = [
    "DESIGNS",
    "EVERTED_LAWS",
    "MECHANISMS",
    "World",
    "generate",
    "self_weight",
]

MECHANISMS = (
    "self_weight",
    "gauge_error",
    "eq8_curvature",
    "modulus_pressure",
    "correlated_noise",
    "straight_hinge",
)
DESIGNS = ("seed", "high-pressure", "long")
EVERTED_LAWS = ("load", "displacement")
MATERIALS = ("LDPE", "nylon")
CONSTRUCTIONS = ("everted", "straight")

G0 = 9.80665  # standard gravity, m/s^2
RADIUS = 0.0127
THICKNESS = {"LDPE": 0.0508e-3, "nylon": 0.12e-3}
MODULUS = {"LDPE": 227e6, "nylon": 0.25 * 495e6}
AREAL_DENSITY = {"LDPE": 920.0 * 50.8e-6, "nylon": 1150.0 * 0.12e-3}  # kg/m^2
LAYERS = {"everted": 2, "straight": 1}
FACTOR = {
    ("LDPE", "everted"): 0.80,
    ("nylon", "everted"): 0.87,
    ("LDPE", "straight"): 1.05,
    ("nylon", "straight"): 1.07,
}
THRESHOLD = {"LDPE": 0.041, "nylon": 0.038}  # m, everted tubes under the displacement law
MODULUS_SCATTER, FACTOR_SCATTER, THRESHOLD_SCATTER = 0.10, 0.02, 0.04
NOISE_SD = 2.0e-3
GAUGE_HALF_WIDTH = 345.0  # Pa
MODULUS_EXPONENT, REFERENCE_PRESSURE = 0.2, 10.34e3
NOISE_CORRELATION = 0.7
LOAD_G, LENGTH, PRESSURE, PRESSURE_START = 15.8, 0.357, 10.34e3, 27.58e3
PSI = 6894.757293168361  # Pa
MAX_STEPS = 60  # noise numbers drawn per tube; no sweep of the designs runs longer


def _grams(g):
    return np.asarray(g, dtype=float) * 1e-3 * G0


@dataclass(frozen=True)
class World:
    """A data-generating world: mechanisms on, the everted tubes' collapse law, the design.

    Attributes
    ----------
    mechanisms : tuple of str
        Any of :data:`MECHANISMS` (empty: the model's own family).
    everted_law : {"load", "displacement"}
        How everted tubes collapse (straight tubes follow the load law).
    design : {"seed", "high-pressure", "long"}
        The sweeps (module docstring).
    n_specimens : int
        Tubes per material x construction in each sweep of the design (>= 1).
    record_weight : bool
        Write each row's ``weight_per_length_N/m`` (the self-weight, 0 when
        ``self_weight`` is off), for a model that can use it.
    """

    mechanisms: tuple[str, ...] = ()
    everted_law: str = "load"
    design: str = "seed"
    n_specimens: int = 3
    record_weight: bool = False

    def __post_init__(self):
        mech = (self.mechanisms,) if isinstance(self.mechanisms, str) else tuple(self.mechanisms)
        if mech == ("all",):
            mech = MECHANISMS
        bad = [m for m in mech if m not in MECHANISMS]
        if bad:
            raise ValueError(f"mechanisms must be among {MECHANISMS} (or 'all'), got {bad}")
        object.__setattr__(self, "mechanisms", tuple(m for m in MECHANISMS if m in mech))
        if self.everted_law not in EVERTED_LAWS:
            raise ValueError(f"everted_law must be one of {EVERTED_LAWS}, got {self.everted_law!r}")
        if self.design not in DESIGNS:
            raise ValueError(f"design must be one of {DESIGNS}, got {self.design!r}")
        n = self.n_specimens
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n_specimens must be an integer >= 1, got {n!r}")

    def on(self, mechanism: str) -> bool:
        """Whether ``mechanism`` is switched on."""
        return mechanism in self.mechanisms

    def to_dict(self) -> dict:
        """The world as a plain dict."""
        return asdict(self)


def self_weight(material: str, construction: str) -> float:
    """The self-weight w = rho_A g0 2 pi R n in N/m (module docstring, ``self_weight``)."""
    return AREAL_DENSITY[material] * G0 * 2 * math.pi * RADIUS * LAYERS[construction]


def _qmax_g(length, pressure):
    return math.pi * pressure * RADIUS**3 / length / G0 * 1e3


def _plans(design: str) -> list[tuple[str, str, list[tuple[float, float, float]]]]:
    """(scene, label, steps of (Q in N, L in m, p in Pa)) of every sweep of a design."""
    q = float(_grams(LOAD_G))
    plans = [
        ("load_sweep", "load", [(float(_grams(g)), LENGTH, PRESSURE) for g in range(4, 4 + 50)]),
        (
            "length_sweep",
            "length",
            [(q, round(n * 0.0254, 4), PRESSURE) for n in range(6, 6 + 40)],
        ),
        (
            "pressure_sweep",
            "pressure",
            [(q, LENGTH, PRESSURE_START - k * 0.25 * PSI) for k in range(15)],
        ),
    ]
    extra = {"high-pressure": (LENGTH, 3 * PSI, "load-hp"), "long": (0.508, PRESSURE, "load-long")}
    if design in extra:
        length, p, label = extra[design]
        qmax = _qmax_g(length, p)
        grams = [round(qmax * (0.20 + 0.05 * k), 1) for k in range(50)]
        plans.append(("load_sweep", label, [(float(_grams(g)), length, p) for g in grams]))
    return plans


class _Tube:
    """One specimen: its draws (always the same numbers) and the world's physics for it."""

    def __init__(self, world: World, material, construction, rng: np.random.Generator):
        z = rng.standard_normal(3)
        self.gauge_u = float(rng.uniform(-1.0, 1.0))
        self.z_noise = rng.standard_normal(MAX_STEPS)
        self.material, self.construction = material, construction
        self.modulus = MODULUS[material] * math.exp(MODULUS_SCATTER * z[0])
        self.law = (
            "displacement"
            if (construction == "everted" and world.everted_law == "displacement")
            else "load"
        )
        self.factor = FACTOR[(material, construction)] * math.exp(FACTOR_SCATTER * z[1])
        self.threshold = THRESHOLD[material] * math.exp(THRESHOLD_SCATTER * z[2])
        if self.law == "displacement":
            self.factor = None
        hinge = world.on("straight_hinge") and construction == "straight"
        if hinge:
            self.factor = 1.0
        self.scale = max(1.0, self.factor) if self.law == "load" and not hinge else 1.0
        self.weight = self_weight(material, construction) if world.on("self_weight") else 0.0
        self.offset = GAUGE_HALF_WIDTH * self.gauge_u if world.on("gauge_error") else 0.0
        self.curvature = "seed-eq8" if world.on("eq8_curvature") else "comer"
        self.beta = MODULUS_EXPONENT if world.on("modulus_pressure") else 0.0
        self.rho = NOISE_CORRELATION if world.on("correlated_noise") else 0.0

    def modulus_at(self, p_true: float) -> float:
        """E(p) = E_s (p / p_ref)^beta (beta = 0 without ``modulus_pressure``)."""
        return self.modulus * (p_true / REFERENCE_PRESSURE) ** self.beta

    def deflection(self, q, length, p_true) -> np.ndarray:
        """Noise-free tip deflection in m at the true pressure (+inf at the hinge)."""
        p_true = np.asarray(p_true, dtype=float)
        return beam.tip_deflection(
            q,
            length,
            p_true,
            RADIUS,
            THICKNESS[self.material],
            self.modulus_at(p_true),
            weight=self.weight,
            scale=self.scale,
            law=self.curvature,
        )

    def collapses(self, q, length, p_true, y) -> np.ndarray:
        """The collapse criterion: root moment against f pi p R^3, or y against d_s."""
        y = np.asarray(y, dtype=float)
        if self.law == "displacement":
            return ~np.isfinite(y) | (y >= self.threshold)
        moment = beam.root_moment(q, length, self.weight)
        return ~np.isfinite(y) | (moment >= self.factor * math.pi * np.asarray(p_true) * RADIUS**3)

    def noise(self, n: int) -> np.ndarray:
        """The first n noise values along the sweep: iid, or AR(1) with stationary sd."""
        z = self.z_noise[:n]
        if self.rho == 0.0:
            return NOISE_SD * z
        e = np.empty(n)
        e[0] = z[0]
        c = math.sqrt(1.0 - self.rho**2)
        for k in range(1, n):
            e[k] = self.rho * e[k - 1] + c * z[k]
        return NOISE_SD * e

    def record(self) -> dict:
        return {
            "material": self.material,
            "construction": self.construction,
            "modulus": self.modulus,
            "collapse_law": self.law,
            "collapse_factor": self.factor,
            "displacement_threshold": self.threshold if self.law == "displacement" else None,
            "wrinkle_scale": self.scale,
            "weight_per_length": self.weight,
            "pressure_offset": self.offset,
            "modulus_exponent": self.beta,
            "curvature_law": self.curvature,
            "noise_correlation": self.rho,
        }


def _sweep(tube: _Tube, steps, name: str, scene: str, noise: bool, record_weight: bool):
    q, length, p_rec = (np.array(v, dtype=float) for v in zip(*steps, strict=True))
    p_true = p_rec + tube.offset
    y = tube.deflection(q, length, p_true)
    hits = np.flatnonzero(tube.collapses(q, length, p_true, y))
    if not hits.size:  # pragma: no cover - the plans run to 2.5 Q_max
        raise RuntimeError(f"{name} never collapsed; extend the step plan")
    held = int(hits[0])
    e = tube.noise(held) if noise else np.zeros(held)
    rows = []
    for k in range(held + 1):
        rows.append(
            {
                "material": tube.material,
                "construction": tube.construction,
                "specimen": name,
                "scene": scene,
                "step": k,
                "load_N": q[k],
                "length_m": length[k],
                "pressure_Pa": p_rec[k],
                "radius_m": RADIUS,
                "thickness_m": THICKNESS[tube.material],
                "tip_deflection_m": y[k] + e[k] if k < held else np.nan,
                "collapsed": int(k == held),
                **({"weight_per_length_N/m": tube.weight} if record_weight else {}),
            }
        )
    return rows, [*y[:held].tolist(), np.nan]


def generate(
    world: World | None = None, seed: int | tuple = 0, *, stream: int = 0, noise: bool = True
):
    """Simulate the design's sweeps in ``world``; return the table and its truth.

    Parameters
    ----------
    world : World, optional
        Default ``World()``: the model's own family.
    seed : int or tuple of int
        Seed of :func:`numpy.random.default_rng` (module docstring, "Randomness"); a
        tuple such as (seed, replication) keys a study's replications.
    stream : int
        0 for a training set; another value draws other tubes of the same world
        (held-out specimens), named with ``-h<stream>``.
    noise : bool
        Add the measurement noise (default); without it the recorded deflections
        are the world's noise-free ones.

    Returns
    -------
    frame : pandas.DataFrame
        One row per step in the CSV schema, SI columns; the collapsed step ends each
        sweep (``collapsed = 1``, no deflection).
    truth : dict
        ``world``, ``seed``, ``stream``, ``modulus`` (population E per material at
        the reference pressure, Pa), ``specimens`` (per tube its draws and the
        world's values for it, :meth:`_Tube.record`) and ``true_tip_deflection`` (per
        row, m, NaN on collapsed rows).
    """
    world = world or World()
    if isinstance(stream, bool) or not isinstance(stream, int) or stream < 0:
        raise ValueError(f"stream must be an integer >= 0, got {stream!r}")
    key = [int(v) for v in np.atleast_1d(seed)]
    if any(v < 0 for v in key):
        raise ValueError(f"seed must be a non-negative integer or a tuple of them, got {seed!r}")
    rows, true, specimens = [], [], {}
    suffix = f"-h{stream}" if stream else ""
    for i_plan, (scene, label, steps) in enumerate(_plans(world.design)):
        for i_mat, material in enumerate(MATERIALS):
            for i_con, construction in enumerate(CONSTRUCTIONS):
                for k in range(world.n_specimens):
                    rng = np.random.default_rng([*key, i_plan, i_mat, i_con, k, stream])
                    tube = _Tube(world, material, construction, rng)
                    name = f"{material}-{construction}-{label}-{k + 1}{suffix}"
                    r, y = _sweep(tube, steps, name, scene, noise, world.record_weight)
                    rows += r
                    true += y
                    specimens[name] = {"scene": scene, **tube.record()}
    frame = pd.DataFrame(rows)
    truth = {
        "world": world.to_dict(),
        "seed": key if len(key) > 1 else key[0],
        "stream": stream,
        "modulus": dict(MODULUS),
        "reference_pressure": REFERENCE_PRESSURE,
        "specimens": specimens,
        "true_tip_deflection": true,
    }
    return frame, truth
