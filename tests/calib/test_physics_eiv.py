"""Errors in variables: latent true pressure per sweep and radius per specimen."""

from __future__ import annotations

import numpy as np
import pytensor
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib import likelihood as lk
from evertcal.calib import physics
from evertcal.calib.model import SMOOTH, Settings, build_model, prepare
from evertcal.datasets import load_default

A_P, A_R = 345.0, 1e-4  # the seed's gauge accuracy (0.345 kPa) and 0.1 mm


@pytest.fixture(scope="module")
def data():
    ds = load_default()
    keep = np.isin(ds["scene"].values, ["load_sweep", "pressure_sweep", "profile"])
    return prepare(ds.isel(obs=np.flatnonzero(keep)))


@pytest.fixture(scope="module")
def eiv_model(data):
    return build_model(data, Settings(pressure_accuracy=A_P, radius_accuracy=A_R))


def _point(model, seed=2, scale=0.3):
    rng = np.random.default_rng(seed)
    return {k: v + rng.normal(0, scale, v.shape) for k, v in model.initial_point().items()}


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    return pytensor.function(model.value_vars, outs, on_unused_input="ignore")(**point)


def test_accuracy_zero_creates_no_latent_and_is_todays_model(data):
    base = build_model(data, Settings())
    zero = build_model(data, Settings(pressure_accuracy=0.0, radius_accuracy=0.0))
    names = {v.name for v in zero.free_RVs}
    assert names == {v.name for v in base.free_RVs}
    assert not {"pressure_error_z", "radius_error_z"} & names and "sweep" not in zero.coords
    point = _point(base)
    assert zero.compile_logp()(point) == base.compile_logp()(point)


def test_one_latent_per_sweep_and_per_specimen(data, eiv_model):
    assert eiv_model.named_vars_to_dims["pressure_error_z"] == ("sweep",)
    assert eiv_model.named_vars_to_dims["radius_error_z"] == ("specimen",)
    assert len(eiv_model.coords["sweep"]) == len(data.sweeps)
    # every sweep (specimen, scene) is one entry: its steps share the gauge's offset
    assert len(set(data.sweeps)) == len(data.sweeps)
    assert len(data.sweeps) < data.tip["n"]


def test_eiv_terms_equal_their_numpy_twins(data, eiv_model):
    point = _point(eiv_model)
    zp, zr = point["pressure_error_z"], point["radius_error_z"]
    f_s, log_e, sigma, sigma_m, cf, scatter, ll = _values(
        eiv_model,
        [
            "specimen_collapse_factor",
            "specimen_log_modulus",
            "sigma",
            "sigma_marker",
            "collapse_factor",
            "collapse_scatter",
            "collapse_loglik",
        ],
        point,
    )
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    logps = eiv_model.point_logps(point, round_vals=14)
    # the prior of the non-centred latents is standard normal
    np.testing.assert_allclose(logps["pressure_error_z"], stats.norm.logpdf(zp).sum(), rtol=1e-12)
    t, sp = data.tip, data.tip["spec"]
    p = t["pressure"] + A_P * zp[t["sweep"]]
    r = t["radius"] + A_R * zr[sp]
    mu = forward.tip_deflection(
        t["load"], t["length"], p * scale[sp], r, t["thickness"], np.exp(log_e[sp])
    )
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    np.testing.assert_allclose(logps["tip"], stats.norm.logpdf(t["y"], mu, sd).sum(), rtol=1e-10)
    m = data.profile
    mu = forward.deflection_profile(
        m["x"],
        m["load"],
        m["length"],
        (m["pressure"] + A_P * zp[m["sweep"]]) * scale[m["spec"]],
        m["radius"] + A_R * zr[m["spec"]],
        m["thickness"],
        np.exp(log_e[m["spec"]]),
    )
    want = stats.norm.logpdf(m["y"], mu, sigma_m).sum()
    np.testing.assert_allclose(logps["marker"], want, rtol=1e-10)
    # the brackets are moment fractions of the latent conditions
    c = data.collapse
    frac = {}
    for end in ("held", "collapsed"):
        p = c[f"pressure_{end}"] + A_P * zp[c["sweep"]]
        r = c[f"radius_{end}"] + A_R * zr[c["spec"]]
        frac[end] = c[f"load_{end}"] * c[f"length_{end}"] / (np.pi * p * r**3)
    lo = np.where(c["has_lo"], frac["held"], 0.0)
    hi = np.where(c["has_hi"], frac["collapsed"], np.inf)
    group = cf[data.spec_material[c["spec"]], data.spec_construction[c["spec"]]]
    np.testing.assert_allclose(ll, lk.interval_logp_np(lo, hi, group, scatter), rtol=1e-10)
    lo_s = np.zeros(len(data.specimens))
    lo_s[c["spec"]] = lo
    assert np.all(f_s > lo_s)  # each factor stays inside its latent bracket
    assert not np.allclose(lo, c["lo"])  # and the brackets did move


def test_eiv_gradient_equals_finite_differences(eiv_model):
    point = _point(eiv_model, seed=5, scale=0.1)
    logp, dlogp = eiv_model.compile_logp(), eiv_model.compile_dlogp()
    names = [v.name for v in eiv_model.value_vars]
    shapes = [point[n].shape for n in names]
    sizes = [int(np.prod(s)) for s in shapes]
    flat = np.concatenate([np.ravel(point[n]) for n in names])
    grad = dlogp(point)
    assert np.isfinite(grad).all()

    def at(x):
        out, k = {}, 0
        for n, s, size in zip(names, shapes, sizes, strict=True):
            out[n] = x[k : k + size].reshape(s)
            k += size
        return logp(out)

    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(4):
        u = rng.normal(size=flat.size)
        u /= np.linalg.norm(u)
        fd = (at(flat + h * u) - at(flat - h * u)) / (2 * h)
        # central difference: rounding eps |logp| / h ~ 1e-6 relative at |logp| ~ 1e4
        assert fd == pytest.approx(grad @ u, rel=1e-5, abs=1e-3)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"pressure_accuracy": 1e4}, "pressure_accuracy must be < 0.2 x the lowest"),
        ({"radius_accuracy": 0.01}, "radius_accuracy must be < 0.2 x the smallest"),
    ],
)
def test_an_accuracy_as_large_as_the_values_is_refused(data, kwargs, match):
    with pytest.raises(ValueError, match=match):
        build_model(data, Settings(**kwargs))


def test_a_data_column_gives_the_accuracy_of_its_sweeps():
    ds = load_default()
    ds = ds.isel(obs=np.flatnonzero(ds["scene"].values == "load_sweep")).copy()
    assert np.isnan(ds["pressure_accuracy"].values).all()  # the bundled table gives none
    first = ds["specimen"].values == ds["specimen"].values[0]
    acc = np.where(first, A_P, np.nan)
    acc[np.flatnonzero(first)[0]] = A_P / 2  # the largest value of a sweep's rows counts
    ds["pressure_accuracy"] = ("obs", acc)
    data = prepare(ds)
    model = build_model(data, Settings())
    a = physics.accuracies(data, Settings(), "pressure")
    assert a[0] == A_P and np.all(a[1:] == 0.0)
    point = _point(model)
    zp = point["pressure_error_z"]
    f_s, log_e, sigma = _values(
        model, ["specimen_collapse_factor", "specimen_log_modulus", "sigma"], point
    )
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    t, sp = data.tip, data.tip["spec"]
    mu = forward.tip_deflection(
        t["load"],
        t["length"],
        (t["pressure"] + a[t["sweep"]] * zp[t["sweep"]]) * scale[sp],
        t["radius"],
        t["thickness"],
        np.exp(log_e[sp]),
    )
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    want = stats.norm.logpdf(t["y"], mu, sd).sum()
    np.testing.assert_allclose(model.point_logps(point, round_vals=14)["tip"], want, rtol=1e-10)
    # the Settings value is the accuracy of the sweeps the column leaves empty
    b = physics.accuracies(data, Settings(pressure_accuracy=100.0), "pressure")
    assert b[0] == A_P and np.all(b[1:] == 100.0)
    rec = physics.record(Settings(), ds)["error_models"]
    assert "pressure per sweep, accuracy 0 to 0.345 kPa" in rec  # the other rows: exact
