"""Recovery of a planted discrepancy: with the term on, it and the modulus are recovered;
off, the modulus's 90 % interval misses its truth.

The data: sweeps of everted tubes whose deflection is the law times exp(delta(xi_L))
(:func:`planted`). The seed's conditions (R = 12.7 mm, p = 10.34 kPa, L = 0.357 m,
Q = 0.155 N for the length and pressure sweeps; LDPE 50.8 um at 227 MPa, nylon 0.12 mm
at 0.25 x 495 MPa) and steps (1 g, 1 in, 0.25 psi). Every tube has its material's
modulus (no tube-to-tube scatter, and the fit has none: the modulus is then pinned by
the data, so a bias shows), collapses by the load law at a factor f ~ Normal(0.85, 0.02),
and its held steps read y = y_law(Q, L, p, R, t, E) exp(delta(xi_L)) + Normal(0, 2 mm).
delta is :func:`delta_raw` less its mean over the material's held steps: its constant
would be the modulus's, so only the centred part is a discrepancy, and E stays the truth.

Planted size: delta_raw = 0.5 (xi / pi)^2, centred about +-0.17 over xi_L in
[0.66, 2.64] (a deflection that grows faster with load than the law's). Measured over
seeds 0, 1 and 3 (2 chains x 400 draws) with the term's fixed amplitude and
lengthscale: off, the upper end of every modulus's 90 % interval lay 2.5-4.6 % below
the truth; on, every interval covered it (its ends within 0.970-1.023 of the truth;
seed 0's LDPE upper end 1.0003), and the planted delta's largest distance from the
posterior mean was 1.7-2.5 posterior sd, inside the 99 % simultaneous band (k =
2.9-3.2); 0 divergences in every run. SEED is the seed whose discrepancy was recovered
worst, under the former per-group amplitude prior and again under this form.
"""

import numpy as np
import pandas as pd
import pytest

from evertcal import forward
from evertcal.calib.fit import calibrate
from evertcal.calib.model import Settings
from evertcal.datasets import load

R, P, L0, Q0 = 0.0127, 10.34e3, 0.357, 0.155
TUBES = {"LDPE": (50.8e-6, 227e6), "nylon": (0.12e-3, 0.25 * 495e6)}
NOISE_SD = 2.0e-3  # m
G0 = 9.80665
PSI = 6894.757293168
AMPLITUDE = 0.5  # delta_raw(xi) = AMPLITUDE (xi / pi)^2: a deflection that grows too fast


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


SEED = 1
TRUTH = {"LDPE": 227e6, "nylon": 0.25 * 495e6}
SAMPLING = {"draws": 400, "tune": 400, "chains": 2}


@pytest.fixture(scope="module")
def planted_data():
    frame, offset = planted(SEED)
    return load(frame, materials=materials()), offset


@pytest.fixture(scope="module")
def runs(planted_data):
    ds, _ = planted_data
    return {
        kind: calibrate(
            ds,
            Settings(specimen_modulus=False, discrepancy=kind),
            seed=SEED,
            progress=False,
            **SAMPLING,
        )
        for kind in ("none", "hsgp")
    }


def _modulus_interval(run, material):
    e = run["posterior"]["modulus"].sel(material=material).values.ravel()
    return np.quantile(e, [0.05, 0.95])


@pytest.mark.slow
def test_off_the_modulus_interval_misses_the_truth(runs):
    for material, truth in TRUTH.items():
        lo, hi = _modulus_interval(runs["none"], material)
        # the misfit grows with xi_L, where the deflections are large and weigh most:
        # the modulus comes out low
        assert hi < truth, (material, lo / truth, hi / truth)


@pytest.mark.slow
def test_on_the_modulus_interval_covers_the_truth(runs):
    for material, truth in TRUTH.items():
        lo, hi = _modulus_interval(runs["hsgp"], material)
        assert lo <= truth <= hi, (material, lo / truth, hi / truth)


@pytest.mark.slow
def test_on_the_planted_discrepancy_is_recovered(runs, planted_data):
    _, offset = planted_data
    post = runs["hsgp"]["posterior"]
    assert '"discrepancy": "hsgp"' in runs["hsgp"].attrs["settings"]
    d = post["discrepancy"].sel(construction="everted")
    grid = d["discrepancy_xi"].values
    for material in TRUTH:
        v = d.sel(material=material).transpose("chain", "draw", ...).values
        v = v.reshape(-1, grid.size)
        truth = delta_raw(grid) - offset[material]
        lo90 = np.quantile(v, 0.05, axis=0)
        # within its 99 % simultaneous credible band over the data's range: the band
        # mean +- k sd whose k covers 99 % of the posterior draws entirely (a pointwise
        # band is not a confidence band for a function: where the data say little, at
        # the small deflections of low xi_L, the prior shrinks delta towards 0)
        mean, sd = v.mean(axis=0), v.std(axis=0)
        k = np.quantile(np.abs((v - mean) / sd).max(axis=1), 0.99)
        z = np.abs(truth - mean) / sd
        assert z.max() <= k, (material, z.max(), k)
        # its shape is the planted one
        assert np.corrcoef(v.mean(axis=0), truth)[0, 1] > 0.95, material
        # and found, not merely allowed: at the top of the range, where the deflections
        # are large and pin it, the 90 % band excludes 0
        assert lo90[-1] > 0, (material, lo90[-1])


@pytest.mark.slow
def test_the_pointwise_log_likelihood_carries_the_term(runs):
    """PSIS-LOO of the tip deflections prefers the model with the term, by far."""
    import warnings

    import arviz as az

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Pareto-k warnings: not what is tested
        on, off = (az.loo(runs[k], var_name="tip") for k in ("hsgp", "none"))
    assert on.elpd - off.elpd > 4 * np.hypot(on.se, off.se)
    # and the replicated data are drawn around the discrepant mean
    obs = runs["hsgp"]["observed_data"]["tip"].values
    rms = {}
    for kind, run in runs.items():
        rep = run["posterior_predictive"]["tip"].mean(("chain", "draw")).values
        rms[kind] = float(np.sqrt(np.mean((obs - rep) ** 2)))
    assert rms["hsgp"] < 1.5 * NOISE_SD, rms
    assert rms["none"] > 1.3 * rms["hsgp"], rms
