"""``Settings.straight_near_hinge``: the deflection beyond the small-rotation hinge, by name.

The default ``"scaled"`` is the model as it was (xi / smoothmax(1, f_s)); ``"hinge"`` is
the plain law. Each is checked against a numpy twin written here from the model's
docstring; the default is also checked to build the same log-density as naming it.
"""

import numpy as np
import pytensor
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib.model import NEAR_HINGE, SMOOTH, XI_CAP, Settings, build_model, prepare
from evertcal.datasets import load_default


@pytest.fixture(scope="module")
def data():
    ds = load_default()
    return prepare(ds.isel(obs=np.flatnonzero(ds["scene"].values == "load_sweep")))


def _point(model, seed=7):
    rng = np.random.default_rng(seed)
    point = model.initial_point()
    return {k: v + rng.normal(0, 0.1, v.shape) for k, v in point.items()}


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    fn = pytensor.function(model.value_vars, outs, on_unused_input="ignore")
    return fn(**point)


def _tip_twin(data, model, point, scaled: bool):
    """The tip term's log-likelihood in numpy, with or without the xi / s_s scaling."""
    f_s, sigma, log_e = _values(
        model, ("specimen_collapse_factor", "sigma", "specimen_log_modulus"), point
    )
    t = data.tip
    sp = t["spec"]
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH) if scaled else np.ones_like(f_s)
    # h(xi / s) is the deflection at pressure p s; the model caps xi at XI_CAP
    p = t["pressure"] * scale[sp]
    p = np.maximum(p, t["load"] * t["length"] / (t["radius"] ** 3 * XI_CAP))
    mu = forward.tip_deflection(
        t["load"], t["length"], p, t["radius"], t["thickness"], np.exp(log_e)[sp]
    )
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    return stats.norm.logpdf(t["y"], mu, sd).sum()


def test_the_default_is_the_scaled_model(data):
    assert Settings().straight_near_hinge == "scaled"
    assert Settings().to_dict()["straight_near_hinge"] == "scaled"
    default = build_model(data, Settings())
    named = build_model(data, Settings(straight_near_hinge="scaled"))
    point = _point(default)
    a, b = default.point_logps(point, round_vals=12), named.point_logps(point, round_vals=12)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key] == pytest.approx(b[key], rel=1e-14, abs=1e-12), key
    np.testing.assert_allclose(a["tip"], _tip_twin(data, default, point, scaled=True), rtol=1e-10)


def test_the_hinge_option_is_the_plain_law(data):
    model = build_model(data, Settings(straight_near_hinge="hinge"))
    point = _point(model)
    logps = model.point_logps(point, round_vals=12)
    # loose: held steps beyond the hinge are evaluated at XI_CAP, where h grows like
    # (pi - xi)^(-1/2) and one ulp of xi moves it by xi / (2 (pi - xi)) eps ~ 5e-8
    np.testing.assert_allclose(logps["tip"], _tip_twin(data, model, point, scaled=False), rtol=1e-6)
    # the two options differ on these data: some specimens have f_s > 1
    f_s = _values(model, ("specimen_collapse_factor",), point)[0]
    assert (f_s > 1).any()
    scaled = build_model(data, Settings())
    assert abs(scaled.point_logps(point, round_vals=12)["tip"] - logps["tip"]) > 1.0
    # everything but the tip term is the same model
    other = scaled.point_logps(point, round_vals=12)
    for key in logps:
        if key != "tip":
            assert logps[key] == pytest.approx(other[key], rel=1e-12, abs=1e-12), key


def test_an_unknown_option_is_refused():
    assert NEAR_HINGE == ("scaled", "hinge", "elastica")
    with pytest.raises(ValueError, match=r"straight_near_hinge must be one of .*got 'xi/f'"):
        Settings(straight_near_hinge="xi/f")


def test_the_elastica_refuses_self_weight():
    # the large-rotation solver has no distributed load (forward/elastica.py)
    with pytest.raises(ValueError, match=r"straight_near_hinge 'elastica' needs self_weight"):
        Settings(straight_near_hinge="elastica", self_weight="data")
    assert Settings(straight_near_hinge="elastica").self_weight == "off"
