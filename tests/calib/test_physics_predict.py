"""A run fitted with self-weight predicts for a new tube that carries its group's weight."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib import allowables, contact, draws, prediction
from evertcal.calib.fit import run_settings
from evertcal.testing import hand_run

R, T = 0.0127, 50.8e-6
W = {"everted": 0.07, "straight": 0.035}  # two layers and one, N/m


def _weighted(run, option="data"):
    ds = run["evertcal_data"].to_dataset()
    cons = ds["construction"].values.astype(str)
    ds["weight_per_length"] = ("obs", np.array([W[c] for c in cons]))
    run["evertcal_data"] = ds
    settings = run_settings(run).to_dict() | {"self_weight": option}
    run.attrs["settings"] = json.dumps(settings)
    return run


@pytest.fixture(scope="module")
def run():
    return _weighted(hand_run("load"))


def _smoothmax1(f):  # the model's smoothmax(1, f), written out
    return 1.0 + 0.005 * np.log1p(np.exp((f - 1.0) / 0.005))


def test_a_new_tube_carries_its_groups_weight_only_when_fitted_with_it(run):
    for c, w in W.items():
        assert draws.posterior_parameters(run, "LDPE", c)["weight_per_length"] == w
    off = _weighted(hand_run("load"), option="off")
    assert draws.posterior_parameters(off, "LDPE", "everted")["weight_per_length"] == 0.0


def test_evaluate_with_weight_equals_forward_and_the_root_moment(run):
    params = draws.posterior_parameters(run, "LDPE", "everted")
    q = np.array([0.0, 0.05, 0.12, 0.2])
    L, p = 0.357, 10.34e3
    prob, y = prediction.evaluate(params, q, L, p, R, T)
    s = _smoothmax1(params["collapse_factor"])
    w = W["everted"]
    want_y = forward.tip_deflection(
        q[None, :], L, p * s[:, None], R, T, params["modulus"][:, None], weight_per_length=w
    )
    np.testing.assert_allclose(y, want_y, rtol=1e-13)
    frac = (q * L + w * L * L / 2) / (np.pi * p * R**3)
    want_p = stats.norm.cdf(
        (np.log(frac)[None, :] - np.log(params["collapse_factor"])[:, None])
        / params["collapse_scatter"][:, None]
    )
    np.testing.assert_allclose(prob, want_p, rtol=1e-12)


@pytest.mark.parametrize("solve_for", ["load", "length", "pressure"])
def test_allowables_put_the_root_moment_with_weight_at_alpha(run, solve_for):
    params = draws.posterior_parameters(run, "LDPE", "straight")
    alpha, w = 0.05, W["straight"]
    z = stats.norm.ppf(alpha)
    given = {"load": np.array([0.1]), "length": np.array([0.357]), "pressure": np.array([10e3])}
    given[solve_for] = None
    given |= {"radius": np.array([R]), "thickness": np.array([T])}
    x = allowables.per_draw_allowable(params, solve_for, z, given)[:, 0]
    cond = {
        k: (x if v is None else v[0])
        for k, v in given.items()
        if k in ("load", "length", "pressure")
    }
    frac = (cond["load"] * cond["length"] + w * cond["length"] ** 2 / 2) / (
        np.pi * cond["pressure"] * R**3
    )
    pr = stats.norm.cdf(
        (np.log(frac) - np.log(params["collapse_factor"])) / params["collapse_scatter"]
    )
    np.testing.assert_allclose(pr, alpha, rtol=1e-9)


@pytest.fixture(scope="module")
def disp_params():
    return draws.posterior_parameters(_weighted(hand_run("displacement")), "LDPE", "everted")


def _given(solve_for, load=0.1, length=0.357, pressure=10e3):
    given = {"load": np.array([load]), "length": np.array([length])}
    given |= {"pressure": np.array([pressure]), "radius": np.array([R]), "thickness": np.array([T])}
    given[solve_for] = None
    return given


@pytest.mark.parametrize(
    ("solve_for", "given"),
    [("load", {}), ("length", {"load": 0.15}), ("pressure", {"load": 0.05})],
)
def test_displacement_allowables_with_weight_put_the_measured_deflection_at_the_threshold(
    disp_params, solve_for, given
):
    # y(Q, w) - y(0, w) at pressure p s equals y* = d exp(spread z) at each draw's solution
    params, z, w = disp_params, stats.norm.ppf(0.05), W["everted"]
    x = allowables.per_draw_allowable(params, solve_for, z, _given(solve_for, **given))[:, 0]
    cond = {"load": 0.1, "length": 0.357, "pressure": 10e3} | given | {solve_for: x}
    assert np.isfinite(x).all() and (x > 0).all()
    s = params["wrinkle_scale"]
    y = forward.tip_deflection(
        cond["load"], cond["length"], cond["pressure"] * s, R, T, params["modulus"],
        weight_per_length=w,
    )  # fmt: skip
    ystar = params["displacement_threshold"] * np.exp(params["collapse_spread"] * z)
    np.testing.assert_allclose(y, ystar, rtol=1e-9)


@pytest.mark.parametrize("solve_for", ["load", "length", "pressure"])
def test_displacement_allowables_with_a_vanishing_weight_are_the_weightless_ones(
    disp_params, solve_for
):
    # the analytic limit w -> 0: the weightless inverses (closed form in h, or a bisection in xi)
    z = stats.norm.ppf(0.05)
    pressure = solve_for == "pressure"  # where the classical deflection is below y*
    given = _given(solve_for, load=0.05 if pressure else 0.15, length=0.357 if pressure else 0.5)
    tiny = disp_params | {"weight_per_length": 1e-12}
    want = allowables.per_draw_allowable(
        disp_params | {"weight_per_length": 0.0}, solve_for, z, given
    )
    got = allowables.per_draw_allowable(tiny, solve_for, z, given)
    assert np.isfinite(want).all()
    np.testing.assert_allclose(got, want, rtol=1e-7)


def test_displacement_allowables_with_weight_at_the_limits(disp_params):
    z = stats.norm.ppf(0.05)
    # a threshold below the classical (unwrinkled) deflection is reached at any pressure
    p = disp_params | {"displacement_threshold": disp_params["displacement_threshold"] * 1e-3}
    assert np.isinf(allowables.per_draw_allowable(p, "pressure", z, _given("pressure"))).all()
    # a tube that its own weight brings to the hinge: allowable load 0
    heavy = disp_params | {"weight_per_length": 50.0}
    assert (allowables.per_draw_allowable(heavy, "load", z, _given("load")) == 0.0).all()


def _typical_contact(run, d, length=0.357, pressure=10e3):
    return contact.contact(
        run, d, length, pressure, material="LDPE", construction="everted", radius=R,
        thickness=T, specimen="typical", noise=0.0, positions=[0.0, 0.1, 0.2],
    )  # fmt: skip


def test_contact_with_weight_inverts_the_deflection_from_the_sagging_tube(run):
    # a held tube: the force on the obstacle is the load whose deflection, measured from the
    # tube's unloaded sagging state, is the imposed displacement (the forward model's own)
    d = np.array([0.005, 0.015, 0.025])
    out = _typical_contact(run, d)
    params = draws.posterior_parameters(run, "LDPE", "everted")
    s = _smoothmax1(params["collapse_factor"])
    assert (out["buckled_probability"].sel(stat="mean").values == 0.0).all()
    q = forward.load_from_tip_deflection(
        d[:, None], 0.357, 10e3 * s, R, T, params["modulus"], weight_per_length=W["everted"]
    )
    np.testing.assert_allclose(out["load"].sel(stat="mean").values, q.mean(axis=1), rtol=1e-10)
    y = forward.tip_deflection(
        q, 0.357, 10e3 * s, R, T, params["modulus"], weight_per_length=W["everted"]
    )
    np.testing.assert_allclose(y, np.broadcast_to(d[:, None], y.shape), rtol=1e-10)
    # below wrinkling the weight only adds a sag (superposition): the weightless load; once the
    # root wrinkles (the largest d) the sag's moment softens the tube and less load is needed
    light = _typical_contact(_weighted(hand_run("load"), option="off"), d)
    ratio = light["load"].values[:, 0] / out["load"].values[:, 0]
    np.testing.assert_allclose(ratio[:2], 1.0, rtol=1e-10)
    assert ratio[2] > 1.01
    # the profile at the tip is the imposed displacement, from the sagging tube
    tip = out["profile"].sel(stat="mean").values[:, 0]
    np.testing.assert_allclose(tip, d, rtol=1e-9)


def test_contact_with_weight_buckles_where_the_root_moment_reaches_the_collapse_moment(run):
    # load law: buckled once Q L + w L^2 / 2 >= f pi p R^3; it then carries the collapse load
    params = draws.posterior_parameters(run, "LDPE", "everted")
    f, w, L, p = params["collapse_factor"], W["everted"], 0.357, 10e3
    q_c = (f * np.pi * p * R**3 - w * L * L / 2) / L
    s = _smoothmax1(f)
    d_c = forward.tip_deflection(q_c, L, p * s, R, T, params["modulus"], weight_per_length=w)
    out = _typical_contact(run, np.array([0.98 * d_c.min(), 1.02 * d_c.max()]))
    assert out["buckled_probability"].sel(stat="mean").values.tolist() == [0.0, 1.0]
    assert float(out["load"].sel(stat="mean")[1]) == pytest.approx(q_c.mean(), rel=1e-12)


@pytest.mark.parametrize(
    ("solve_for", "given"),
    [
        ("load", {"length": 0.357, "pressure": 10e3}),
        ("length", {"load": 0.1, "pressure": 10e3}),
        ("pressure", {"load": 0.05, "length": 0.357}),
    ],
)
def test_a_weighted_displacement_runs_allowable_has_predictive_probability_alpha(solve_for, given):
    # the posterior predictive allowable: the draw-averaged P(collapse) of a new weighted tube,
    # evaluated by the forward prediction (not by the inverse), is alpha there
    run = _weighted(hand_run("displacement"))
    a = allowables.allowable(run, "LDPE", "everted", solve_for, radius=R, thickness=T, **given)
    x = float(a[solve_for].values[0, 0])
    cond = given | {solve_for: x}
    params = draws.posterior_parameters(run, "LDPE", "everted")
    prob, _ = prediction.evaluate(params, cond["load"], cond["length"], cond["pressure"], R, T)
    assert prob.mean() == pytest.approx(0.05, rel=1e-6)
