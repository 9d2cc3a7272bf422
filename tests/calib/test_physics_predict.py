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


def test_the_weightless_only_inverses_refuse_a_weighted_run(run):
    disp = _weighted(hand_run("displacement"))
    params = draws.posterior_parameters(disp, "LDPE", "everted")
    given = {"load": None, "length": np.array([0.357]), "pressure": np.array([10e3])}
    given |= {"radius": np.array([R]), "thickness": np.array([T])}
    with pytest.raises(ValueError, match="displacement law are weightless only"):
        allowables.per_draw_allowable(params, "load", -1.6, given)
    with pytest.raises(ValueError, match="contact inverse is weightless only"):
        contact.contact(
            run, 0.02, 0.3, 10e3, material="LDPE", construction="everted", radius=R, thickness=T
        )
