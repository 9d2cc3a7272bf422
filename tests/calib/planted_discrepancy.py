"""Sweeps of everted tubes whose deflection is the law times exp(delta(xi_L)): a known misfit.

The seed's conditions (R = 12.7 mm, p = 10.34 kPa, L = 0.357 m, Q = 0.155 N for the
length and pressure sweeps; LDPE 50.8 um at 227 MPa, nylon 0.12 mm at 0.25 x 495 MPa)
and steps (1 g, 1 in, 0.25 psi). Every tube has its material's modulus (no tube-to-tube
scatter, so that the modulus is pinned by the data and a bias shows), collapses by the
load law at a factor f ~ Normal(0.85, 0.02), and its held steps read
y = y_law(Q, L, p, R, t, E) exp(delta(xi_L)) + Normal(0, 2 mm). delta is
:func:`delta_raw` less its mean over the material's held steps: its constant would be
the modulus's, so only the centred part is a discrepancy (and the truth of E stays E).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from evertcal import forward

R, P, L0, Q0 = 0.0127, 10.34e3, 0.357, 0.155
TUBES = {"LDPE": (50.8e-6, 227e6), "nylon": (0.12e-3, 0.25 * 495e6)}
NOISE_SD = 2.0e-3  # m
G0 = 9.80665
PSI = 6894.757293168
AMPLITUDE = 0.8  # delta_raw(xi) = AMPLITUDE (xi / pi)^2: a deflection that grows too fast


def delta_raw(xi):
    """The planted misfit before centring (log scale)."""
    return AMPLITUDE * (np.asarray(xi, dtype=float) / np.pi) ** 2


def _plans():
    return {
        "load_sweep": [(m * 1e-3 * G0, L0, P) for m in np.arange(4.0, 31.0)],
        "length_sweep": [(Q0, n * 0.0254, P) for n in np.arange(6.0, 25.0)],
        "pressure_sweep": [(Q0, L0, 4.0 * PSI - k * 0.25 * PSI) for k in range(15)],
    }


def planted(seed: int, n_specimens: int = 3):
    """The table (for :func:`evertcal.datasets.load`) and the centring offset per material."""
    rng = np.random.default_rng(seed)
    rows = []
    for material, (t, E) in TUBES.items():
        for scene, plan in _plans().items():
            for k in range(n_specimens):
                f = rng.normal(0.85, 0.02)
                for step, (q, length, p) in enumerate(plan):
                    collapsed = q * length >= f * np.pi * p * R**3
                    rows.append(
                        {
                            "material": material,
                            "construction": "everted",
                            "specimen": f"{material}-{scene}-{k + 1}",
                            "scene": scene,
                            "step": step,
                            "load_N": q,
                            "length_m": length,
                            "pressure_kPa": p / 1e3,
                            "radius_mm": R * 1e3,
                            "thickness_mm": t * 1e3,
                            "xi": q * length / (p * R**3),
                            "y": forward.tip_deflection(q, length, p, R, t, E),
                            "collapsed": int(collapsed),
                        }
                    )
                    if collapsed:
                        break
    frame = pd.DataFrame(rows)
    held = frame["collapsed"] == 0
    delta = delta_raw(frame["xi"].to_numpy())
    offset = {}
    for material in TUBES:
        mine = (frame["material"] == material).to_numpy() & held.to_numpy()
        offset[material] = float(delta[mine].mean())
        delta[mine] -= offset[material]
    noise = rng.normal(0.0, NOISE_SD, len(frame))
    y = frame["y"].to_numpy() * np.exp(delta) + noise
    frame["tip_deflection_mm"] = np.where(held, y * 1e3, np.nan)
    return frame.drop(columns=["xi", "y"]), offset


def materials() -> pd.DataFrame:
    """Tensile moduli such that the effective ones are those above (nylon's ratio 0.25)."""
    return pd.DataFrame({"material": ["LDPE", "nylon"], "tensile_modulus_MPa": [227.0, 495.0]})
