"""Physics options of the model: self-weight in every term, errors in variables, the record."""

from __future__ import annotations

import json

import numpy as np
import pytensor
import pytest
import xarray as xr
from scipy import stats

from evertcal import forward
from evertcal.calib import likelihood as lk
from evertcal.calib import physics
from evertcal.calib.fit import run_settings
from evertcal.calib.model import SMOOTH, XI_CAP, Settings, build_model, prepare
from evertcal.datasets import load_default
from evertcal.datasets.intervals import collapse_intervals

SWEEPS = ["load_sweep", "length_sweep", "pressure_sweep"]
W = 0.07  # N/m: two layers of 50.8 um LDPE (issue 11, section 1)
EXACT_RTOL = 1e-12  # the same numbers by two routes: rounding only


@pytest.fixture(scope="module")
def sweeps():
    ds = load_default()
    return ds.isel(obs=np.flatnonzero(np.isin(ds["scene"].values, SWEEPS)))


@pytest.fixture(scope="module")
def weighted(sweeps):
    ds = sweeps.copy()
    # a different w per construction, so that a mixed-up row would show
    w = np.where(ds["construction"].values.astype(str) == "everted", W, W / 2)
    ds["weight_per_length"] = ("obs", w)
    return ds


def _point(model, seed=1):
    rng = np.random.default_rng(seed)
    point = model.initial_point()
    return {k: v + rng.normal(0, 0.1, v.shape) for k, v in point.items()}


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    fn = pytensor.function(model.value_vars, outs, on_unused_input="ignore")
    return fn(**point)


def test_weight_zero_is_todays_model(sweeps):
    data = prepare(sweeps)
    assert not np.any(data.tip["weight"])
    off, on = build_model(data, Settings()), build_model(data, Settings(self_weight="data"))
    point = _point(off)
    np.testing.assert_allclose(on.compile_logp()(point), off.compile_logp()(point), rtol=EXACT_RTOL)
    g_on, g_off = on.compile_dlogp()(point), off.compile_dlogp()(point)
    np.testing.assert_allclose(g_on, g_off, rtol=1e-10, atol=1e-10 * np.abs(g_off).max())


def test_self_weight_off_ignores_the_datas_weight(sweeps, weighted):
    a = build_model(prepare(sweeps), Settings())
    b = build_model(prepare(weighted), Settings())
    point = _point(a)
    assert a.compile_logp()(point) == pytest.approx(b.compile_logp()(point), rel=EXACT_RTOL)


def test_weighted_tip_term_equals_forward_with_weight(weighted):
    data = prepare(weighted)
    model = build_model(data, Settings(self_weight="data"))
    point = _point(model)
    f_s, log_e, sigma = _values(
        model, ["specimen_collapse_factor", "specimen_log_modulus", "sigma"], point
    )
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    t, sp = data.tip, data.tip["spec"]
    mu = forward.tip_deflection(
        t["load"],
        t["length"],
        t["pressure"] * scale[sp],
        t["radius"],
        t["thickness"],
        np.exp(log_e[sp]),
        weight_per_length=t["weight"],
    )
    assert np.all(t["weight"] > 0)
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    logps = model.point_logps(point, round_vals=14)
    want = stats.norm.logpdf(t["y"], mu, sd).sum()
    np.testing.assert_allclose(logps["tip"], want, rtol=1e-10)
    # and it differs from the weightless term by more than rounding
    y0 = forward.tip_deflection(
        t["load"], t["length"], t["pressure"] * scale[sp], t["radius"], t["thickness"],
        np.exp(log_e[sp]),
    )  # fmt: skip
    assert abs(stats.norm.logpdf(t["y"], y0, sd).sum() - want) > 1.0


def test_weighted_collapse_bracket_is_the_root_moment(weighted):
    data = prepare(weighted)
    model = build_model(data, Settings(self_weight="data"))
    c = data.collapse
    # independent: (Q L + w L^2 / 2) / (pi p R^3) at the last held and the collapsed step
    ci = collapse_intervals(weighted)
    for end, key in (("held", "lo_weighted"), ("collapsed", "hi_weighted")):
        obs = ci[f"{end}_obs"].values
        i = obs[obs >= 0]
        q, L = weighted["load"].values[i], weighted["length"].values[i]
        p, R = weighted["pressure"].values[i], weighted["radius"].values[i]
        w = weighted["weight_per_length"].values[i]
        want = (q * L + w * L * L / 2) / (np.pi * p * R**3)
        np.testing.assert_allclose(c[key][obs >= 0], want, rtol=1e-14)
    point = _point(model)
    cf, scatter, ll, f_s = _values(
        model,
        ["collapse_factor", "collapse_scatter", "collapse_loglik", "specimen_collapse_factor"],
        point,
    )
    sp = c["spec"]
    group = cf[data.spec_material[sp], data.spec_construction[sp]]
    np.testing.assert_allclose(
        ll, lk.interval_logp_np(c["lo_weighted"], c["hi_weighted"], group, scatter), rtol=1e-10
    )
    lo = np.zeros(len(data.specimens))
    lo[sp] = c["lo_weighted"]
    assert np.all(f_s > lo)  # every specimen's factor lies above its weighted held moment


def _gradient_matches_finite_differences(model):
    """Directional central differences of the compiled logp against its gradient."""
    point = _point(model, seed=4)
    logp, dlogp = model.compile_logp(), model.compile_dlogp()
    names = [v.name for v in model.value_vars]
    sizes = [int(np.prod(point[n].shape)) for n in names]
    flat = np.concatenate([np.ravel(point[n]) for n in names])
    grad = dlogp(point)

    def at(x):
        out, k = {}, 0
        for n, s in zip(names, sizes, strict=True):
            out[n] = x[k : k + s].reshape(point[n].shape)
            k += s
        return logp(out)

    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(4):  # directional derivatives along random directions
        u = rng.normal(size=flat.size)
        u /= np.linalg.norm(u)
        fd = (at(flat + h * u) - at(flat - h * u)) / (2 * h)
        # central difference: rounding eps |logp| / h ~ 1e-6 relative at |logp| ~ 1e4
        assert fd == pytest.approx(grad @ u, rel=1e-5, abs=1e-3)


def test_weighted_logp_gradient_equals_finite_differences(weighted):
    model = build_model(prepare(weighted), Settings(self_weight="data"))
    _gradient_matches_finite_differences(model)


def test_weighted_slope_term_equals_forward_with_weight(weighted):
    # tip slopes on the load sweeps' rows (the bundled data have none): the term's mean is
    # the forward model's weighted slope, read from the sagging tube, at pressure p s
    ds = weighted.copy()
    rows = ds["scene"].values.astype(str) == "load_sweep"
    rng = np.random.default_rng(4)
    ds["tip_slope"] = ("obs", np.where(rows, rng.uniform(0.01, 0.2, rows.size), np.nan))
    data = prepare(ds)
    model = build_model(data, Settings(self_weight="data"))
    point = _point(model)
    f_s, log_e, sigma_t = _values(
        model, ["specimen_collapse_factor", "specimen_log_modulus", "sigma_slope"], point
    )
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    d, sp = data.slope, data.slope["spec"]
    assert d["n"] == int(rows.sum() - np.sum(rows & ds["collapsed"].values)) and np.all(d["weight"])
    cond = (d["load"], d["length"], d["pressure"] * scale[sp], d["radius"], d["thickness"])
    mu = forward.tip_slope(*cond, np.exp(log_e[sp]), weight_per_length=d["weight"])
    logps = model.point_logps(point, round_vals=14)
    want = stats.norm.logpdf(d["y"], mu, sigma_t).sum()
    np.testing.assert_allclose(logps["slope"], want, rtol=1e-10)
    light = stats.norm.logpdf(d["y"], forward.tip_slope(*cond, np.exp(log_e[sp])), sigma_t)
    assert abs(light.sum() - want) > 1.0  # the weight moves the term


@pytest.fixture(scope="module")
def profile():
    ds = load_default()
    return ds.isel(obs=np.flatnonzero(ds["scene"].values == "profile"))


@pytest.fixture(scope="module")
def markers():
    ds = load_default()
    return ds.isel(obs=np.flatnonzero(np.isin(ds["scene"].values, ["profile", "obstacle"])))


def _weigh(ds):
    ds = ds.copy()
    w = np.where(ds["construction"].values.astype(str) == "everted", W, W / 2)
    ds["weight_per_length"] = ("obs", w)
    return ds


def test_weight_zero_is_todays_marker_terms(markers):
    data = prepare(markers)
    assert data.profile["n"] > 0 and data.obstacle["n"] > 0
    assert not np.any(data.profile["weight"]) and not np.any(data.obstacle["weight"])
    off, on = build_model(data, Settings()), build_model(data, Settings(self_weight="data"))
    point = _point(off)
    lp_on, lp_off = on.point_logps(point), off.point_logps(point)
    for term in ("marker", "obstacle_marker", "obstacle_tip"):
        np.testing.assert_allclose(lp_on[term], lp_off[term], rtol=EXACT_RTOL)
    np.testing.assert_allclose(on.compile_logp()(point), off.compile_logp()(point), rtol=EXACT_RTOL)
    g_on, g_off = on.compile_dlogp()(point), off.compile_dlogp()(point)
    np.testing.assert_allclose(g_on, g_off, rtol=1e-10, atol=1e-10 * np.abs(g_off).max())


@pytest.mark.parametrize("refit", [False, True])
def test_weighted_marker_term_equals_forward_with_weight(profile, refit):
    # the profile scene's markers, read from the sagging tube at pressure p s: the forward
    # model's weighted deflection_profile (x from the tip, as the data's position)
    data = prepare(_weigh(profile))
    model = build_model(data, Settings(self_weight="data"), refit=refit)
    point = _point(build_model(data, Settings(self_weight="data")))
    f_s, log_e, sigma_m = _values(
        model, ["specimen_collapse_factor", "specimen_log_modulus", "sigma_marker"], point
    )
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    d, sp = data.profile, data.profile["spec"]
    assert np.all(d["weight"] > 0)
    cond = (d["load"], d["length"], d["pressure"] * scale[sp], d["radius"], d["thickness"])
    mu = forward.deflection_profile(d["x"], *cond, np.exp(log_e[sp]), weight_per_length=d["weight"])
    assert np.all(np.isfinite(mu))  # every step below the cap, where both are the same law
    want = stats.norm.logpdf(d["y"], mu, sigma_m).sum()
    logps = model.point_logps(point, round_vals=14)
    np.testing.assert_allclose(logps["marker"], want, rtol=1e-10)
    light = stats.norm.logpdf(
        d["y"], forward.deflection_profile(d["x"], *cond, np.exp(log_e[sp])), sigma_m
    )
    assert abs(light.sum() - want) > 1.0  # the weight moves the term


def test_markers_beyond_the_hinge_are_capped_as_the_tip(profile):
    # the plain law (s = 1) with the loads raised past the hinge: at w = 0 the weighted
    # term is today's (pref times the shape at XI_CAP); with w > 0 a capped step is the
    # forward model's profile at the pressure p / k that brings its root moment back to
    # XI_CAP, k = XI_CAP / (A + B) (calib/physics.py)
    ds = profile.copy()
    ds["load"] = ds["load"] * 1.3
    light, heavy = prepare(ds), prepare(_weigh(ds))
    d = heavy.profile
    xi = (d["load"] * d["length"] + d["weight"] * d["length"] ** 2 / 2) / (
        d["pressure"] * d["radius"] ** 3
    )
    assert np.any(xi > XI_CAP) and np.any(xi < XI_CAP)
    hinge = {"straight_near_hinge": "hinge"}
    off = build_model(light, Settings(**hinge))
    on = build_model(light, Settings(self_weight="data", **hinge))
    point = _point(off)
    np.testing.assert_allclose(
        on.point_logps(point)["marker"], off.point_logps(point)["marker"], rtol=EXACT_RTOL
    )
    model = build_model(heavy, Settings(self_weight="data", **hinge))
    log_e, sigma_m = _values(model, ["specimen_log_modulus", "sigma_marker"], point)
    k = np.where(xi > XI_CAP, XI_CAP / xi, 1.0)
    cond = (d["load"], d["length"], d["pressure"] / k, d["radius"], d["thickness"])
    sp = d["spec"]
    mu = forward.deflection_profile(d["x"], *cond, np.exp(log_e[sp]), weight_per_length=d["weight"])
    want = stats.norm.logpdf(d["y"], mu, sigma_m)
    got = model.point_logps(point, round_vals=14)["marker"]
    # at the cap the deflection moves xi_L / (2 (pi - xi_L)) eps ~ 1e-7 relative per ulp of
    # xi_L (forward/weight.py), and the two routes form xi_L with a few ulps between them
    np.testing.assert_allclose(got, want.sum(), rtol=1e-6)
    # marker by marker (the term's logp is dominated by the huge capped deflections)
    e = np.exp(log_e[sp])
    one = np.ones(d["n"])
    mean = physics.weighted_profile_mean(
        d["x"], d["load"], d["length"], d["pressure"], d["radius"], d["thickness"],
        d["weight"], e, one, "comer",
    ).eval()  # fmt: skip
    capped = xi > XI_CAP
    # near the root a marker is a difference of nearby numbers: digits of the tip's size
    tip = np.abs(mu[~capped]).max()
    np.testing.assert_allclose(mean[~capped], mu[~capped], rtol=1e-12, atol=1e-13 * tip)
    np.testing.assert_allclose(mean[capped], mu[capped], rtol=1e-6)


def test_weighted_logp_gradient_with_markers_equals_finite_differences(markers):
    model = build_model(prepare(_weigh(markers)), Settings(self_weight="data"))
    _gradient_matches_finite_differences(model)


@pytest.mark.parametrize("refit", [False, True])
def test_weighted_obstacle_terms_equal_forward_with_weight(markers, refit):
    # the obstacle scene's latent load: its markers and imposed tip displacement from the
    # sagging tube at p s, the forward model's weighted profile and tip deflection
    data = prepare(_weigh(markers))
    settings = Settings(self_weight="data")
    model = build_model(data, settings, refit=refit)
    point = _point(build_model(data, settings))
    d, sp = data.obstacle, data.obstacle["step_spec"]
    # the obstacle specimens have no bracket: raise their collapse factors above 1, so
    # that their wrinkle scale s enters
    w = point["specimen_collapse_w"].copy()
    w[np.unique(sp)] = 3.5
    point["specimen_collapse_w"] = w
    q, f_s, log_e, sigma_m = _values(
        model,
        ["obstacle_load", "specimen_collapse_factor", "specimen_log_modulus", "sigma_marker"],
        point,
    )
    scale = (1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH))[sp]
    assert np.all(scale > 1.5) and np.all(d["weight"] > 0) and np.all(q > 0)
    cond = (d["length"], d["pressure"] * scale, d["radius"], d["thickness"], np.exp(log_e[sp]))
    root = (q * d["length"] + d["weight"] * d["length"] ** 2 / 2) / (
        d["pressure"] * scale * d["radius"] ** 3
    )
    assert np.all(root < np.pi)  # the latent keeps every step standing
    st = d["step"]
    tip = forward.tip_deflection(q, *cond, weight_per_length=d["weight"])
    marks = forward.deflection_profile(
        d["x"], q[st], *(v[st] for v in cond), weight_per_length=d["weight"][st]
    )
    logps = model.point_logps(point, round_vals=14)
    want_m = stats.norm.logpdf(d["y"], marks, sigma_m).sum()
    want_t = stats.norm.logpdf(d["imposed"], tip, sigma_m).sum()
    np.testing.assert_allclose(logps["obstacle_marker"], want_m, rtol=1e-10)
    np.testing.assert_allclose(logps["obstacle_tip"], want_t, rtol=1e-10)
    # read from the sagging tube, not from the root's tangent: the sag (about 2 mm) matters
    total = forward.tip_deflection(
        q, *cond, weight_per_length=d["weight"], relative_to_unloaded=False
    )
    assert abs(stats.norm.logpdf(d["imposed"], total, sigma_m).sum() - want_t) > 1.0
    # the latent is the load's share of what the sag leaves, (pi - B / s) sigmoid(u)
    (xi,) = _values(model, ["obstacle_xi"], point)
    b = d["weight"] * d["length"] ** 2 / (2 * d["pressure"] * scale * d["radius"] ** 3)
    np.testing.assert_allclose(xi, (np.pi - b) / (1 + np.exp(-point["obstacle_u"])), rtol=1e-13)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"self_weight": "on"}, "self_weight must be one of"),
        ({"pressure_accuracy": -1.0}, "pressure_accuracy must be a finite number >= 0 Pa"),
        ({"radius_accuracy": float("nan")}, "radius_accuracy must be a finite number >= 0 m"),
    ],
)
def test_physics_settings_reject_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Settings(**kwargs)


def test_a_run_saved_before_the_physics_options_still_loads():
    old = {
        "collapse_law": "load",
        "law": "comer",
        "specimen_modulus": True,
        "threshold_resolution": 0.05,
        "threshold_constructions": ["everted"],
        "noise_groups": "group",
    }
    tree = xr.DataTree(xr.Dataset(attrs={"settings": json.dumps(old)}))
    s = run_settings(tree)
    assert (s.self_weight, s.pressure_accuracy, s.radius_accuracy) == ("off", 0.0, 0.0)


def test_the_record_says_whether_self_weight_was_used(sweeps, weighted):
    on = physics.record(Settings(self_weight="data"), weighted)
    assert on["self_weight"] == "on"
    assert on["weight_per_length_min_N_m"] == pytest.approx(W / 2)
    assert on["weight_per_length_max_N_m"] == pytest.approx(W)
    assert "self-weight on (w = 0.035 to 0.07 N/m" in on["loads"]
    off = physics.record(Settings(), weighted)
    assert off["self_weight"] == "neglected"
    assert "neglected" in off["loads"] and "up to 0.07 N/m" in off["loads"]
    # asked for, but the data have no weight: neglected, and said so
    none = physics.record(Settings(self_weight="data"), sweeps)
    assert none["self_weight"] == "neglected" and "give no weight" in none["loads"]
    assert set(physics.PHYSICS_COLUMNS) <= set(on)
    assert on["geometry"].startswith("small rotation") and on["discrepancy"] == "none"
    assert "pressure and radius exact" in on["error_models"]
    eiv = physics.record(Settings(pressure_accuracy=345.0, radius_accuracy=1e-4), sweeps)
    assert "pressure per sweep, accuracy 0.345 kPa" in eiv["error_models"]
    assert "radius per specimen, accuracy 0.1 mm" in eiv["error_models"]


def test_the_record_names_the_geometry_of_each_near_hinge_option():
    geometry = {
        near: physics.record(Settings(straight_near_hinge=near))["geometry"]
        for near in ("scaled", "hinge", "elastica")
    }
    assert "xi_L / f scaled" in geometry["scaled"]
    assert "plain hinge" in geometry["hinge"]
    assert geometry["elastica"].startswith("large rotation (the elastica)")
    assert len(set(geometry.values())) == 3


def test_a_run_without_a_physics_record_gets_one_rebuilt(weighted):
    settings = Settings(self_weight="data")
    tree = xr.DataTree.from_dict(
        {"/evertcal_data": weighted[["weight_per_length"]]},
    )
    tree.attrs["settings"] = json.dumps(settings.to_dict())
    assert physics.run_record(tree) == physics.record(settings, weighted)
    tree.attrs["physics"] = json.dumps({"loads": "as saved"})
    assert physics.run_record(tree) == {"loads": "as saved"}
