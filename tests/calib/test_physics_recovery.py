"""Recovery under the physics options: data made with self-weight, fitted with and without it.

The data are written here from :mod:`evertcal.forward` (not from the model): load sweeps
of one everted LDPE tube type at the seed's conditions (L = 0.357 m, p = 10.34 kPa,
R = 12.7 mm, t = 50.8 um, E = 227 MPa) carrying w = 0.07 N/m, the seed's two layers
of film (issue 11, section 1; its root moment w L^2 / 2 is 6.7 % of pi p R^3). Each
tube collapses when its root moment Q L + w L^2 / 2 reaches f pi p R^3 with its own
f around 0.95, and each held step's deflection y(Q, w) - y(0, w) carries Normal noise
of 2 mm (the synthetic generator's). All tubes share one modulus, and the model is
fitted with ``specimen_modulus=False``, so the modulus's interval is the data's and not
the population scatter's.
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
NOISE = 2e-3  # m
G0 = 9.80665


def weighted_load_sweeps(seed: int = 0, n_specimens: int = 6) -> tuple[pd.DataFrame, dict]:
    """The table (schema columns, SI-suffixed) and the truth; see the module docstring."""
    rng = np.random.default_rng(seed)
    rows, factors = [], []
    for k in range(n_specimens):
        f = float(np.clip(rng.normal(0.95, 0.015), 0.91, 0.99))
        factors.append(f)
        for step, grams in enumerate(np.arange(4.0, 40.0, 1.0)):
            q = grams * 1e-3 * G0
            collapsed = q * L + W * L * L / 2 >= f * np.pi * P * R**3
            y = np.nan
            if not collapsed:
                y = float(forward.tip_deflection(q, L, P, R, T, E, weight_per_length=W))
                y += rng.normal(0.0, NOISE)
            rows.append(
                {
                    "material": "LDPE",
                    "construction": "everted",
                    "specimen": f"w{k}",
                    "scene": "load_sweep",
                    "step": step,
                    "load_g": grams,
                    "length_m": L,
                    "pressure_kPa": P / 1e3,
                    "radius_mm": R * 1e3,
                    "thickness_mm": T * 1e3,
                    "tip_deflection_mm": y * 1e3,
                    "position_cm": np.nan,
                    "deflection_mm": np.nan,
                    "collapsed": int(collapsed),
                    "weight_per_length_N/m": W,
                }
            )
            if collapsed:
                break
    return pd.DataFrame(rows), {"modulus": E, "collapse_factors": factors}


def test_the_generator_collapses_every_tube_and_holds_near_collapse():
    frame, _ = weighted_load_sweeps()
    ds = load(frame)
    assert ds.attrs["self_weight"] == "given per row"
    assert np.allclose(ds["weight_per_length"].values, W)
    assert frame.groupby("specimen")["collapsed"].max().all()
    held = frame[frame["collapsed"] == 0]
    # the last held steps are wrinkled well beyond the onset (where the weight acts)
    q = held["load_g"].to_numpy() * 1e-3 * G0
    assert ((q * L + W * L * L / 2) / (P * R**3)).max() > 0.85 * np.pi


@pytest.mark.slow
def test_self_weight_on_covers_the_modulus_and_off_is_biased():
    frame, truth = weighted_load_sweeps()
    ds = load(frame)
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
        post = run["posterior"]
        e = post["modulus"].values.reshape(-1)
        cf = post["collapse_factor"].values.reshape(-1)
        out[option] = {
            "modulus_q05": np.quantile(e, 0.05),
            "modulus_q95": np.quantile(e, 0.95),
            "modulus_median": np.median(e),
            "collapse_factor_median": np.median(cf),
        }
    print(out)  # the numbers behind the assertions (pytest -s shows them)
    on, off = out["data"], out["off"]
    assert on["modulus_q05"] < truth["modulus"] < on["modulus_q95"]
    assert not off["modulus_q05"] < truth["modulus"] < off["modulus_q95"]
    # without the weight's moment every bracket is low by w L^2 / (2 pi p R^3) = 0.067
    f_true = float(np.mean(truth["collapse_factors"]))
    assert abs(on["collapse_factor_median"] - f_true) < 0.02
    assert off["collapse_factor_median"] < f_true - 0.04


A_P = 345.0  # Pa: the seed's transducer accuracy (0.345 kPa)


def gauge_error_sweeps(seed: int = 1, n_specimens: int = 8) -> tuple[pd.DataFrame, dict]:
    """Weightless load sweeps whose recorded pressure is off by a planted error per sweep.

    Each sweep's true pressure is 10.34 kPa + e, e ~ Normal(0, 345 Pa), and the table
    records 10.34 kPa: the tube deflects and collapses at its true pressure.
    """
    rng = np.random.default_rng(seed)
    rows, errors, factors = [], [], []
    for k in range(n_specimens):
        f = float(np.clip(rng.normal(0.95, 0.01), 0.92, 0.98))
        e = float(rng.normal(0.0, A_P))
        errors.append(e)
        factors.append(f)
        p = P + e
        for step, grams in enumerate(np.arange(4.0, 40.0, 1.0)):
            q = grams * 1e-3 * G0
            collapsed = q * L >= f * np.pi * p * R**3
            y = np.nan
            if not collapsed:
                y = float(forward.tip_deflection(q, L, p, R, T, E)) + rng.normal(0.0, NOISE)
            rows.append(
                {
                    "material": "LDPE",
                    "construction": "everted",
                    "specimen": f"g{k}",
                    "scene": "load_sweep",
                    "step": step,
                    "load_g": grams,
                    "length_m": L,
                    "pressure_kPa": P / 1e3,
                    "radius_mm": R * 1e3,
                    "thickness_mm": T * 1e3,
                    "tip_deflection_mm": y * 1e3,
                    "position_cm": np.nan,
                    "deflection_mm": np.nan,
                    "collapsed": int(collapsed),
                }
            )
            if collapsed:
                break
    return pd.DataFrame(rows), {"modulus": E, "errors": errors, "factors": factors}


@pytest.mark.slow
def test_a_planted_gauge_error_per_sweep_is_covered_with_the_option_on():
    frame, truth = gauge_error_sweeps()
    ds = load(frame)
    out = {}
    for accuracy in (A_P, 0.0):
        run = fit.calibrate(
            ds,
            Settings(specimen_modulus=False, pressure_accuracy=accuracy),
            draws=300,
            tune=300,
            chains=2,
            seed=5,
            sampler="nutpie",
            progress=False,
        )
        post = run["posterior"]
        e = post["modulus"].values.reshape(-1)
        res = {"modulus": np.quantile(e, [0.05, 0.5, 0.95])}
        if accuracy:
            z = post["pressure_error_z"].values.reshape(-1, len(truth["errors"]))
            res["errors"] = np.quantile(accuracy * z, [0.05, 0.95], axis=0)
        cf = post["specimen_collapse_factor"].values.reshape(-1, len(truth["factors"]))
        res["factors"] = np.quantile(cf, [0.05, 0.95], axis=0)
        out[accuracy] = res
    print(truth, out)  # the numbers behind the assertions (pytest -s shows them)
    on, off = out[A_P], out[0.0]
    lo, hi = on["errors"]
    covered = (lo < truth["errors"]) & (truth["errors"] < hi)
    # 8 sweeps at a nominal 90 %: fewer than 5 covered has binomial probability 0.005
    assert covered.sum() >= 5
    assert on["modulus"][0] < truth["modulus"] < on["modulus"][2]
    # the exact-conditions model reads the gauge errors as stiffness (8 % high when written)
    assert not off["modulus"][0] < truth["modulus"] < off["modulus"][2]
    # each tube's own collapse factor: covered with the option on, far less often without
    lo, hi = on["factors"]
    f = np.asarray(truth["factors"])
    assert ((lo < f) & (f < hi)).sum() >= 5
    lo, hi = off["factors"]
    assert ((lo < f) & (f < hi)).sum() <= 4
