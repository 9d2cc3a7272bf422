"""Seeded synthetic measurements of the seed's five scenes, with their ground truth.

:func:`generate` simulates the seed's experiments (see :mod:`.seed` for the
conditions) on LDPE and silicone-coated nylon tubes, everted and straight,
several specimens each, and returns a table in the CSV schema of
:mod:`.schema` together with the truth that generated it. The bundled
``data/default.csv``, ``data/default_truth.json`` and ``data/materials.csv``
are ``generate(seed=0)``; ``python -m evertcal.datasets.synthetic`` rewrites
them, byte for byte.

Conditions and steps
--------------------
R = 1.27 cm; t = 2 thou (0.0508 mm) for LDPE and 0.12 mm for nylon;
p = 10.34 kPa; the fixed load is the seed's 15.8 g (0.155 N). Each sweep runs
until the tube collapses; the collapsed step is recorded (``collapsed = 1``,
no deflection: the tube is on the floor) and ends the specimen.

- ``load_sweep``: L = 0.357 m, added weights of 4, 5, 6, ... g (1 g steps,
  about 5 % of Q_max = 19.0 g).
- ``length_sweep``: lengths of 6, 7, 8, ... in (2.54 cm steps; the seed's
  profile lengths are whole inches too).
- ``pressure_sweep``: L = 0.357 m, pressure down from 27.58 kPa in 0.25 psi
  (1.724 kPa) steps, recorded to 0.01 kPa: 27.58 kPa is 4 psi, 10.34 kPa is
  1.5 psi and the transducer's stated accuracy is 0.345 kPa = 0.05 psi.
- ``profile``: one tube for each of L = 0.254, 0.305, 0.330, 0.356 m (the
  seed's "everted beams of variable length"), markers every 2.54 cm from the
  tip (x = 0) to the root. Each tube is a single step, so whether it held or
  collapsed is a binary observation.
- ``obstacle``: L = 0.305 m, imposed tip displacements 17, 21, 34 mm (the
  seed's) and 70 mm (beyond the seed's theoretical maximum, as in its two
  buckled cases); markers every 2.54 cm; no load is recorded.

Truth
-----
Effective modulus: LDPE 227 MPa (its tensile value); nylon 0.25 x 495 MPa =
123.75 MPa, the seed's "E_model = .25 E_longitudinal". Each specimen's modulus
is that times a log-normal factor (log-sd 0.10: tubes differ), which gives
relative tip errors of the seed's 12–18 % in the profile scene.

Deflections are eq. 1 of the seed (Comer and Levy), evaluated with
:func:`evertcal.forward.tip_deflection` and
:func:`~evertcal.forward.deflection_profile`, with one change for straight
tubes (below). Measurement noise is Gaussian: sd 2.0 mm on a tip deflection
(measured against a background scale), 0.5 mm on a marker deflection (image
centroids). With the per-specimen modulus factor this gives LDPE
tip-deflection errors of a few mm, as the seed reports (2.2–9.3 mm, 6 mm on
average); nylon's errors against its *tensile* modulus come out near the
seed's 8–29 mm because its effective modulus is a quarter of it.

Collapse mechanisms (one per material and construction)
--------------------------------------------------------
*Straight tubes, both materials: load law with a collapse factor above 1.*
Each specimen draws a collapse factor f (truncated normal, LDPE mean 1.05,
nylon 1.07, sd 0.015, within [1.02, 1.09]: the seed's 102–107 %). The tube
collapses at the first step with root moment Q L >= f pi p R^3. Eq. 1 has
no finite deflection at or beyond xi_L = pi, yet such steps held in the seed
(up to 107 % of Q_max). So the factor is taken to scale the whole
wrinkling law, not just its end: the deflection is eq. 1 with
xi_eff = xi_L / f, which is eq. 1 at the pressure f p (wrinkling starts at
f pi p R^3 / 2, collapse comes at f pi p R^3). Every held step then has a
finite deflection and the collapse is where that law's own hinge forms. The
price: the hinge of eq. 1 remains, so a step that lands just below a tube's
collapse deflects far more than the seed's 0.054–0.056 m. In the default
data 9 of 246 held straight-tube steps exceed 0.15 m, and the two largest
(length sweeps, 0.61 and 0.64 m) exceed the tube length, where no
small-deflection theory holds. They are kept: they are what the stated law
gives, and a calibration of that law must reproduce them.

*Everted nylon: load law with a collapse factor below 1.* f is drawn with
mean 0.87, sd 0.015, within [0.80, 0.88] (the seed's 86–88 %). Eversion
creases start the collapse early; the deflection before it is plain eq. 1,
as the seed finds everted and straight tubes deflect alike.

*Everted LDPE: displacement threshold.* The seed finds that LDPE tubes
"collapsed at a consistent displacement rather than load". Each specimen
draws a threshold d_c (truncated normal, mean 41 mm, sd 1.5 mm, within
[37, 45] mm) and collapses at the first step whose true (noise-free) tip
deflection, plain eq. 1, reaches d_c. At the nominal modulus and with the
steps above, the last held step is then 15 g (79 % of Q_max, 38 mm), 13 in
(77 % of L_max, 30 mm) and 1.75 psi (35 mm), and the collapse comes one step
later (84 %, 83 %, and 10.34 kPa = 120 % of p_min): the seed's 80 %, 77 %
and 120 % at 0.039 m, 0.029 m (SD 4 mm) and 0.038 m (SD 1 mm). With the
per-specimen scatter the default data's last held deflections average 35, 33
and 35 mm. The implied collapse factor differs a little by scene and is
stored per specimen. In the seed the 0.356 m profile tube held although the
pressure sweep collapsed at nearly the same condition; the generator follows
the sweeps, so an everted LDPE profile tube of 0.356 m may collapse (one of
the two does in the default data): a binary observation of the threshold.

In the obstacle scene a tube that reaches its collapse condition buckles at
the root and stays propped on the obstacle: the markers then lie on the
straight line from root to tip (the seed's straight-line model), and the step
is marked collapsed.

Each sweep is run by :func:`.sweep_sim.simulate_sweep` (shared with the SBC of
:mod:`evertcal.calib.sbc`) on the specimen's :class:`.sweep_sim.Tube`, whose
deflection law and collapse criterion the profile and obstacle steps use too;
what is the generator's own is the truth it draws, the step plans, and the
recorded units and rounding.

The truth dictionary (``default_truth.json``) holds the settings, the
conditions, the population values and every specimen's draws: its modulus
factor, collapse law and parameter, wrinkle scale (f for straight tubes, 1
for everted), implied collapse factor, and for obstacle steps the hidden load.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import optimize, stats

from ..forward import deflection_factor, load_from_tip_deflection
from . import seed as _seed
from .schema import to_si
from .sweep_sim import Tube, simulate_sweep

__all__ = [
    "COLUMNS",
    "MATERIALS",
    "generate",
    "main",
    "materials_frame",
    "to_csv",
    "write_default",
]

COLUMNS = (
    "material",
    "construction",
    "specimen",
    "scene",
    "step",
    "load_g",
    "length_m",
    "pressure_kPa",
    "radius_mm",
    "thickness_mm",
    "tip_deflection_mm",
    "position_cm",
    "deflection_mm",
    "collapsed",
)
"""Columns of the generated table, in order."""

MATERIALS = ("LDPE", "nylon")
_CONSTRUCTIONS = ("everted", "straight")
_SCENES = ("load_sweep", "length_sweep", "pressure_sweep", "profile", "obstacle")
_SWEEPS = _SCENES[:3]
_SHORT = {
    "load_sweep": "load",
    "length_sweep": "length",
    "pressure_sweep": "pressure",
    "profile": "profile",
    "obstacle": "obstacle",
}

# --- step plans (as recorded: grams, inches, psi, mm) -------------------------------------
LOAD_STEPS_G = np.arange(4.0, 31.0)  # added weights, 1 g apart
LENGTH_STEPS_IN = np.arange(6.0, 25.0)  # 6 in to 24 in
PRESSURE_STEP_PSI = 0.25
N_PRESSURE_STEPS = 15  # 4.0 psi down to 0.5 psi
OBSTACLE_EXTRA_MM = (70.0,)  # beyond the seed's theoretical maximum (about 61 mm)

# --- truth ----------------------------------------------------------------------------------
SPECIMEN_LOG_MODULUS_SD = 0.10
TIP_NOISE_SD = 2.0e-3  # m
MARKER_NOISE_SD = 0.5e-3  # m
COLLAPSE = {
    ("LDPE", "everted"): ("displacement", 0.041, 0.0015, 0.037, 0.045),
    ("LDPE", "straight"): ("load", 1.05, 0.015, 1.02, 1.09),
    ("nylon", "everted"): ("load", 0.87, 0.015, 0.80, 0.88),
    ("nylon", "straight"): ("load", 1.07, 0.015, 1.02, 1.09),
}
"""(law, mean, sd, lower, upper) of the per-specimen collapse parameter.

``"load"``: the collapse factor (critical root moment / pi p R^3).
``"displacement"``: the tip-deflection threshold d_c in m.
"""


def _truncnorm(rng, mean, sd, lower, upper) -> float:
    a, b = (lower - mean) / sd, (upper - mean) / sd
    return float(stats.truncnorm.rvs(a, b, loc=mean, scale=sd, random_state=rng))


def _psi_to_kpa(psi):
    return to_si(psi, "pressure", "psi") / 1e3


class _Specimen:
    """One tube: its modulus, collapse law and the deflection law it follows."""

    def __init__(self, material, construction, scene, label, rng, modulus, thickness, radius):
        self.material, self.construction, self.scene = material, construction, scene
        self.name = f"{material}-{construction}-{_SHORT[scene]}-{label}"
        self.multiplier = float(np.exp(rng.normal(0.0, SPECIMEN_LOG_MODULUS_SD)))
        self.modulus = modulus * self.multiplier
        self.thickness, self.radius = thickness, radius
        law, mean, sd, lo, hi = COLLAPSE[(material, construction)]
        self.law = law
        value = _truncnorm(rng, mean, sd, lo, hi)
        self.factor = value if law == "load" else None
        self.threshold = value if law == "displacement" else None
        self.wrinkle_scale = self.factor if construction == "straight" else 1.0
        self.tube = Tube(radius, thickness, self.modulus, self.factor, self.threshold,
                         self.wrinkle_scale)  # fmt: skip
        self.tip, self.profile = self.tube.tip, self.tube.profile  # the deflection law

    def collapses(self, Q, L, p, tip=None) -> bool:
        """Whether the tube collapses at this condition (tip: the true tip deflection)."""
        return bool(self.tube.collapses(Q, L, p, tip))

    def implied_factor(self, Q, L, p, swept: str) -> float:
        """Collapse factor at which this specimen's collapse happens, sweeping ``swept``."""
        if self.law == "load":
            return self.factor
        R, Et = self.radius, self.modulus * self.thickness
        if swept == "load":  # y = xi h(xi) p L^2 / (3 pi E t)

            def y(xi):
                return xi * deflection_factor(xi) * p * L**2 / (3 * np.pi * Et)
        elif swept == "length":  # y = xi^3 h(xi) p^3 R^6 / (3 pi E t Q^2)

            def y(xi):
                return xi**3 * deflection_factor(xi) * p**3 * R**6 / (3 * np.pi * Et * Q**2)
        else:  # pressure: y = Q L^3 h(xi) / (3 pi E t R^3)

            def y(xi):
                return Q * L**3 * deflection_factor(xi) / (3 * np.pi * Et * R**3)

        xi = optimize.brentq(
            lambda z: float(y(z)) - self.threshold, 1e-9, np.pi * (1 - 1e-12), xtol=1e-14
        )
        return float(xi / np.pi)

    def record(self) -> dict:
        return {
            "specimen": self.name,
            "material": self.material,
            "construction": self.construction,
            "scene": self.scene,
            "modulus_multiplier": self.multiplier,
            "modulus": self.modulus,
            "collapse_law": self.law,
            "collapse_factor": self.factor,
            "displacement_threshold": self.threshold,
            "wrinkle_scale": self.wrinkle_scale,
        }


def _row(
    sp,
    step,
    load_g,
    length_m,
    pressure_kpa,
    collapsed,
    tip_mm=np.nan,
    pos_cm=np.nan,
    defl_mm=np.nan,
):
    return {
        "material": sp.material,
        "construction": sp.construction,
        "specimen": sp.name,
        "scene": sp.scene,
        "step": step,
        "load_g": load_g,
        "length_m": length_m,
        "pressure_kPa": pressure_kpa,
        "radius_mm": round(sp.radius * 1e3, 4),
        "thickness_mm": round(sp.thickness * 1e3, 4),
        "tip_deflection_mm": tip_mm,
        "position_cm": pos_cm,
        "deflection_mm": defl_mm,
        "collapsed": int(collapsed),
    }


def _si(load_g, length_m, pressure_kpa):
    Q = float(to_si(load_g, "load", "g")) if np.isfinite(load_g) else np.nan
    return Q, float(length_m), float(to_si(pressure_kpa, "pressure", "kPa"))


def _sweep(sp, plan, rng, rows, info):
    """A load, length or pressure sweep: one row per step, until collapse."""
    g, L, kpa = (np.array(c, dtype=float) for c in zip(*plan, strict=True))
    Q, p = to_si(g, "load", "g"), to_si(kpa, "pressure", "kPa")
    out = simulate_sweep(sp.tube, Q, L, p, noise_sd=TIP_NOISE_SD, rng=rng)
    for step in range(out.held):
        measured = round(float(out.measured[step]) * 1e3, 2)
        rows.append(_row(sp, step, *plan[step], False, tip_mm=measured))
    if not out.collapsed:  # pragma: no cover
        raise RuntimeError(f"{sp.name} never collapsed; extend the step plan")
    k = out.held
    rows.append(_row(sp, k, *plan[k], True))
    info["collapsed_at_step"] = k
    info["implied_collapse_factor"] = sp.implied_factor(Q[k], L[k], p[k], _SHORT[sp.scene])


def _markers(length_m: float, spacing_cm: float) -> np.ndarray:
    k = np.arange(int(np.floor(length_m * 100 / spacing_cm + 1e-9)) + 1)
    return np.round(k * spacing_cm, 2)


def _profile(sp, lengths, load_g, pressure_kpa, spacing_cm, rng, rows, info):
    for step, length_m in enumerate(lengths):
        Q, L, p = _si(load_g, length_m, pressure_kpa)
        if sp.collapses(Q, L, p):
            rows.append(_row(sp, step, load_g, length_m, pressure_kpa, True))
            info["collapsed_at_step"] = step
            info["implied_collapse_factor"] = sp.implied_factor(Q, L, p, "length")
            return
        pos_cm = _markers(length_m, spacing_cm)
        x = to_si(pos_cm, "position", "cm")
        y = sp.profile(x, Q, L, p) + rng.normal(0.0, MARKER_NOISE_SD, size=x.shape)
        for c, d in zip(pos_cm, np.round(y * 1e3, 2), strict=True):
            rows.append(
                _row(
                    sp,
                    step,
                    load_g,
                    length_m,
                    pressure_kpa,
                    False,
                    pos_cm=float(c),
                    defl_mm=float(d),
                )
            )
    info["collapsed_at_step"] = None


def _obstacle(sp, length_m, pressure_kpa, tips_mm, spacing_cm, rng, rows, info):
    _, L, p = _si(np.nan, length_m, pressure_kpa)
    R, t, E, s = sp.radius, sp.thickness, sp.modulus, sp.wrinkle_scale
    loads = []
    info["collapsed_at_step"] = None
    for step, tip_mm in enumerate(tips_mm):
        delta = float(to_si(tip_mm, "tip_deflection", "mm"))
        Q = float(load_from_tip_deflection(delta, L, s * p, R, t, E))
        buckled = sp.collapses(Q, L, p, tip=delta)
        if sp.law == "load":
            q_buckle = sp.factor * np.pi * p * R**3 / L
        else:
            q_buckle = float(load_from_tip_deflection(sp.threshold, L, p, R, t, E))
        pos_cm = _markers(length_m, spacing_cm)
        x = to_si(pos_cm, "position", "cm")
        if buckled:  # a hinge at the root, propped at the tip: a straight line
            y = delta * (L - x) / L
            loads.append(q_buckle)
        else:
            y = sp.profile(x, Q, L, p)
            loads.append(Q)
        y = y + rng.normal(0.0, MARKER_NOISE_SD, size=x.shape)
        for c, d in zip(pos_cm, np.round(y * 1e3, 2), strict=True):
            rows.append(
                _row(
                    sp,
                    step,
                    np.nan,
                    length_m,
                    pressure_kpa,
                    buckled,
                    tip_mm=tip_mm,
                    pos_cm=float(c),
                    defl_mm=float(d),
                )
            )
        if buckled:
            info["collapsed_at_step"] = step
            break
    info["loads"] = loads
    if sp.law == "displacement":
        Qc = float(load_from_tip_deflection(sp.threshold, L, p, R, t, E))
        info["implied_collapse_factor"] = Qc * L / (np.pi * p * R**3)
    else:
        info["implied_collapse_factor"] = sp.factor


def generate(
    seed: int = 0, *, n_specimens: int = 3, n_marker_specimens: int = 2
) -> tuple[pd.DataFrame, dict]:
    """Simulate all five scenes for both materials and constructions.

    Parameters
    ----------
    seed : int, default 0
        Seed of :func:`numpy.random.default_rng`. Each specimen draws from its
        own stream, keyed by (seed, scene, material, construction, index), so
        changing one count leaves the other specimens unchanged.
    n_specimens : int, default 3
        Specimens (tubes) per material and construction in each sweep scene.
    n_marker_specimens : int, default 2
        Obstacle specimens per material and construction, and profile tubes
        per material, construction and length (11–15 marker rows a step).

    Returns
    -------
    frame : pandas.DataFrame
        The measurements, columns :data:`COLUMNS` (the CSV schema, units in
        the names: load in grams of weight, lengths in m, pressure in kPa,
        radius and thickness in mm, deflections in mm, marker positions in cm).
    truth : dict
        JSON-serializable ground truth: settings, conditions, population
        values and per-specimen draws (see the module docstring).

    Examples
    --------
    >>> frame, truth = generate(seed=1, n_specimens=1, n_marker_specimens=1)
    >>> sorted(frame["scene"].unique()) == sorted(
    ...     ["load_sweep", "length_sweep", "pressure_sweep", "profile", "obstacle"])
    True
    >>> truth["modulus"]["nylon"] / truth["tensile_modulus"]["nylon"]
    0.25
    """
    if n_specimens < 1 or n_marker_specimens < 1:
        raise ValueError(f"specimen counts must be >= 1, got {n_specimens}, {n_marker_specimens}")
    cond = _seed.conditions()
    tensile = cond["tensile_modulus"]
    ratio = {"LDPE": 1.0, "nylon": cond["effective_modulus_ratio"]["nylon"]}
    modulus = {m: tensile[m] * ratio[m] for m in MATERIALS}
    radius_mm = round(cond["radius"] * 1e3, 4)
    radius = float(to_si(radius_mm, "radius", "mm"))
    thickness = {
        m: float(to_si(round(cond["thickness"][m] * 1e3, 4), "thickness", "mm")) for m in MATERIALS
    }
    load_g = round(cond["load_mass"] * 1e3, 4)
    length_m = cond["length"]
    p_kpa = round(cond["pressure"] / 1e3, 2)
    p0_kpa = round(cond["pressure_start"] / 1e3, 2)
    spacing_cm = round(cond["marker_spacing"] * 100, 4)
    step_kpa = float(_psi_to_kpa(PRESSURE_STEP_PSI))
    plans = {
        "load_sweep": [(float(m), length_m, p_kpa) for m in LOAD_STEPS_G],
        "length_sweep": [(load_g, round(float(n) * 0.0254, 4), p_kpa) for n in LENGTH_STEPS_IN],
        "pressure_sweep": [
            (load_g, length_m, round(p0_kpa - k * step_kpa, 2)) for k in range(N_PRESSURE_STEPS)
        ],
    }
    profiles = [round(v, 4) for v in cond["profile_lengths"]]
    tips_mm = [round(v * 1e3, 4) for v in cond["obstacle_tip_displacements"]]
    tips_mm += list(OBSTACLE_EXTRA_MM)

    rows: list[dict] = []
    specimens: list[dict] = []
    for i_scene, scene in enumerate(_SCENES):
        count = n_specimens if scene in _SWEEPS else n_marker_specimens
        for i_mat, material in enumerate(MATERIALS):
            for i_con, construction in enumerate(_CONSTRUCTIONS):
                for k in range(count):
                    # a profile tube is one length (the seed's "beams of variable length"):
                    # one step each, so its collapse is a binary observation
                    labels = (
                        [(f"{round(L * 1000)}mm-{k + 1}", [L], j) for j, L in enumerate(profiles)]
                        if scene == "profile"
                        else [(str(k + 1), None, None)]
                    )
                    for label, lengths, j in labels:
                        key = [seed, i_scene, i_mat, i_con, k] + ([] if j is None else [j])
                        rng = np.random.default_rng(key)
                        sp = _Specimen(
                            material,
                            construction,
                            scene,
                            label,
                            rng,
                            modulus[material],
                            thickness[material],
                            radius,
                        )
                        info = sp.record()
                        if scene in _SWEEPS:
                            _sweep(sp, plans[scene], rng, rows, info)
                        elif scene == "profile":
                            _profile(sp, lengths, load_g, p_kpa, spacing_cm, rng, rows, info)
                            if info["collapsed_at_step"] is None:
                                info["implied_collapse_factor"] = sp.implied_factor(
                                    *_si(load_g, lengths[-1], p_kpa), "length"
                                )
                        else:
                            _obstacle(
                                sp,
                                cond["obstacle_length"],
                                p_kpa,
                                tips_mm,
                                spacing_cm,
                                rng,
                                rows,
                                info,
                            )
                        specimens.append(info)
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    truth = _truth(
        seed,
        n_specimens,
        n_marker_specimens,
        cond,
        modulus,
        tensile,
        ratio,
        specimens,
        plans,
        profiles,
        tips_mm,
    )
    return frame, truth


def _population(specimens, material, construction) -> dict:
    law, mean, sd, lo, hi = COLLAPSE[(material, construction)]
    mine = [s for s in specimens if s["material"] == material and s["construction"] == construction]
    key = "collapse_factor" if law == "load" else "displacement_threshold"
    implied = {
        scene: float(np.mean([s["implied_collapse_factor"] for s in mine if s["scene"] == scene]))
        for scene in _SCENES
    }
    return {
        "law": law,
        key: {
            "mean": mean,
            "sd": sd,
            "lower": lo,
            "upper": hi,
            "realized_mean": float(np.mean([s[key] for s in mine])),
        },
        "wrinkle_scale": "collapse_factor" if construction == "straight" else 1.0,
        "implied_collapse_factor": implied,
    }


def _truth(
    seed,
    n_specimens,
    n_marker_specimens,
    cond,
    modulus,
    tensile,
    ratio,
    specimens,
    plans,
    profile_lengths,
    tips_mm,
) -> dict:
    return {
        "generator": "evertcal.datasets.synthetic.generate",
        "seed": seed,
        "settings": {"n_specimens": n_specimens, "n_marker_specimens": n_marker_specimens},
        "units": "SI (N, m, Pa); collapse factors are root moment / (pi p R^3)",
        "conditions": {
            **cond,
            "obstacle_tip_displacements": [t / 1e3 for t in tips_mm],
            "profile_lengths": profile_lengths,
        },
        "steps": {
            "load_sweep_g": [float(m) for m in LOAD_STEPS_G],
            "length_sweep_m": [r[1] for r in plans["length_sweep"]],
            "pressure_sweep_kPa": [r[2] for r in plans["pressure_sweep"]],
        },
        "modulus": modulus,
        "tensile_modulus": tensile,
        "modulus_ratio": ratio,
        "specimen_log_modulus_sd": SPECIMEN_LOG_MODULUS_SD,
        "noise": {"tip_deflection_sd": TIP_NOISE_SD, "marker_deflection_sd": MARKER_NOISE_SD},
        "deflection_law": (
            "eq. 1 of the seed (Comer); straight tubes with xi_eff = xi_L / "
            "collapse_factor, i.e. at the pressure collapse_factor * p"
        ),
        "collapse": {
            m: {c: _population(specimens, m, c) for c in _CONSTRUCTIONS} for m in MATERIALS
        },
        "specimens": specimens,
    }


def materials_frame() -> pd.DataFrame:
    """The materials table of the seed: tensile moduli in MPa, with their source."""
    cond = _seed.conditions()["tensile_modulus"]
    return pd.DataFrame(
        {
            "material": list(MATERIALS),
            "tensile_modulus_MPa": [cond[m] / 1e6 for m in MATERIALS],
            "source": [
                "seed, Results: Materials Testing (mean of annealed and unannealed)",
                "seed, Results: Materials Testing (longitudinal)",
            ],
        }
    )


def to_csv(frame: pd.DataFrame) -> str:
    """The CSV text of a generated (or any) table, as the bundled files are written."""
    return frame.to_csv(index=False, lineterminator="\n")


def _json(truth: dict) -> str:
    return json.dumps(truth, indent=1, allow_nan=False) + "\n"


def write_default(directory=None, seed: int = 0) -> dict[str, Path]:
    """Write ``default.csv``, ``default_truth.json`` and ``materials.csv``.

    Parameters
    ----------
    directory : str or os.PathLike, optional
        Target folder; default the package's own ``data/`` folder.
    seed : int, default 0
        Seed passed to :func:`generate`.

    Returns
    -------
    dict of str to pathlib.Path
        The three files written.
    """
    out = Path(directory) if directory is not None else Path(__file__).parent / "data"
    out.mkdir(parents=True, exist_ok=True)
    frame, truth = generate(seed)
    paths = {
        "data": out / "default.csv",
        "truth": out / "default_truth.json",
        "materials": out / "materials.csv",
    }
    paths["data"].write_text(to_csv(frame), encoding="utf-8")
    paths["truth"].write_text(_json(truth), encoding="utf-8")
    paths["materials"].write_text(to_csv(materials_frame()), encoding="utf-8")
    return paths


def main(argv=None) -> int:
    """Command line: regenerate the bundled default dataset deterministically."""
    parser = argparse.ArgumentParser(
        prog="python -m evertcal.datasets.synthetic",
        description="Regenerate the default synthetic dataset.",
    )
    parser.add_argument("--out", default=None, help="target folder (default: the package data)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for kind, path in write_default(args.out, args.seed).items():
        print(f"{kind}: {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
