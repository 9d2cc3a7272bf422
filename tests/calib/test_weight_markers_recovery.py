"""Recovery from profile markers made with self-weight, fitted with and without it.

The data are written here from :mod:`evertcal.forward` (not from the model): profile
scenes of one everted LDPE tube type at the seed's conditions (L = 0.357 m,
p = 10.34 kPa, R = 12.7 mm, t = 50.8 um, E = 227 MPa) carrying w = 0.07 N/m (issue 11,
section 1). Each tube holds four known loads, 10 to 16 g, whose root moments
Q L + w L^2 / 2 reach 0.6 to 0.9 of pi p R^3 (wrinkled, where the weight acts), and
collapses at 18 g. Its markers at 11 positions from the tip to the root read
y(x; Q, w) - y(x; 0, w) (the deflection from the unloaded, sagging tube) with Normal
noise of 1 mm. All tubes share one modulus (``specimen_modulus=False``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from evertcal import forward
from evertcal.calib import fit
from evertcal.calib.model import Settings
from evertcal.datasets import load

L, P, R, T, E, W = 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6, 0.07
NOISE = 1e-3  # m
G0 = 9.80665
LOADS_G = (10.0, 12.0, 14.0, 16.0)
COLLAPSE_G = 18.0


def weighted_profiles(seed: int = 0, n_specimens: int = 4) -> pd.DataFrame:
    """The table (schema columns, SI-suffixed); see the module docstring."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, L, 11)
    rows = []
    base = {
        "material": "LDPE",
        "construction": "everted",
        "scene": "profile",
        "length_m": L,
        "pressure_kPa": P / 1e3,
        "radius_mm": R * 1e3,
        "thickness_mm": T * 1e3,
        "tip_deflection_mm": np.nan,
        "weight_per_length_N/m": W,
    }
    for k in range(n_specimens):
        for step, grams in enumerate(LOADS_G):
            q = grams * 1e-3 * G0
            y = forward.deflection_profile(x, q, L, P, R, T, E, weight_per_length=W)
            y = y + rng.normal(0.0, NOISE, x.size)
            for xj, yj in zip(x, y, strict=True):
                rows.append(
                    {
                        **base,
                        "specimen": f"p{k}",
                        "step": step,
                        "load_g": grams,
                        "position_cm": xj * 100,
                        "deflection_mm": yj * 1e3,
                        "collapsed": 0,
                    }
                )
        rows.append(
            {
                **base,
                "specimen": f"p{k}",
                "step": len(LOADS_G),
                "load_g": COLLAPSE_G,
                "position_cm": np.nan,
                "deflection_mm": np.nan,
                "collapsed": 1,
            }
        )
    return pd.DataFrame(rows)


def test_the_generator_is_wrinkled_where_the_weight_acts():
    ds = load(weighted_profiles())
    assert np.allclose(ds["weight_per_length"].values, W)
    q = np.array(LOADS_G) * 1e-3 * G0
    frac = (q * L + W * L * L / 2) / (np.pi * P * R**3)
    assert frac.min() > 0.55 and frac.max() < 0.95  # wrinkled, held
    assert (COLLAPSE_G * 1e-3 * G0 * L + W * L * L / 2) / (np.pi * P * R**3) > 1.0
    # the weight moves the markers by more than the noise: at the tip of the heaviest step
    y_w = forward.tip_deflection(q[-1], L, P, R, T, E, weight_per_length=W)
    assert y_w - forward.tip_deflection(q[-1], L, P, R, T, E) > 2 * NOISE


@pytest.mark.slow
def test_self_weight_on_covers_the_modulus_from_markers_and_off_is_biased():
    ds = load(weighted_profiles())
    out = {}
    for option in ("data", "off"):
        run = fit.calibrate(
            ds,
            Settings(specimen_modulus=False, self_weight=option),
            draws=300,
            tune=300,
            chains=2,
            seed=3,
            sampler="nutpie",
            progress=False,
        )
        e = run["posterior"]["modulus"].values.reshape(-1)
        out[option] = {
            "modulus_q05": np.quantile(e, 0.05),
            "modulus_q95": np.quantile(e, 0.95),
            "modulus_median": np.median(e),
        }
    print(out)  # the numbers behind the assertions (pytest -s shows them)
    on, off = out["data"], out["off"]
    assert on["modulus_q05"] < E < on["modulus_q95"]
    assert not off["modulus_q05"] < E < off["modulus_q95"]
    # without the weight's extra wrinkling the tube looks softer
    assert off["modulus_median"] < on["modulus_median"]
