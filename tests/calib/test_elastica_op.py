"""The elastica's PyTensor Op, and the model under ``straight_near_hinge="elastica"``."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib.elastica_op import ElasticaTipOp, elastica_deflection
from evertcal.calib.model import Settings, build_model, prepare
from evertcal.datasets import load_default
from evertcal.forward.elastica import elastica_dimensionless

A = np.array([0.0, 1e-9, 0.5, 2.0, 3.1, 3.5, 5.0])
BETA = np.array([0.3, 0.3, 0.05, 0.3, 0.3, 1.0, 0.2])
PY = pytensor.compile.mode.Mode(linker="py")
SAME_SOLVER = 1e-12
"""The same solver compiled inside another function: its Newton stop (4e-16 in m_L) lands
on a neighbouring double, amplified by the conditioning near the hinge (seen: 3e-14)."""


def _compiled(mode=None):
    a, b = pt.dvector("a"), pt.dvector("b")
    y = elastica_deflection(a, b)
    ga, gb = pytensor.grad(y.sum(), [a, b])
    return pytensor.function([a, b], [y, ga, gb], mode=mode)


@pytest.mark.parametrize("mode", [None, PY], ids=["numba", "python"])
def test_op_values_and_gradient_are_the_forward_solvers(mode):
    y, ga, gb = _compiled(mode)(A, BETA)
    d = elastica_dimensionless(A[2:], BETA[2:])
    np.testing.assert_allclose(y[2:], d["deflection"], rtol=SAME_SOLVER)
    np.testing.assert_allclose(ga[2:], d["deflection_d_load_ratio"], rtol=SAME_SOLVER)
    np.testing.assert_allclose(gb[2:], d["deflection_d_beta"], rtol=SAME_SOLVER)
    # zero and tiny loads: the small-rotation beam, Y = beta A / (3 pi) (analytic limit)
    np.testing.assert_allclose(y[:2], BETA[:2] * A[:2] / (3 * np.pi), rtol=1e-14, atol=0)
    np.testing.assert_allclose(ga[:2], BETA[:2] / (3 * np.pi), rtol=1e-14)
    # beyond the small-rotation Q_max (A > pi) the elastica is finite
    assert np.isfinite(y).all() and (y < 1).all()


def test_the_two_backends_agree():
    np.testing.assert_allclose(_compiled()(A, BETA), _compiled(PY)(A, BETA), rtol=SAME_SOLVER)


def test_gradient_agrees_with_central_differences():
    rng = np.random.default_rng(0)
    pytensor.gradient.verify_grad(
        lambda a, b: ElasticaTipOp()(a, b)[0],
        [np.array([0.7, 2.5, 3.3]), np.array([0.1, 0.3, 0.6])],
        rng=rng,
        eps=1e-7,
        abs_tol=1e-6,
        rel_tol=1e-6,
    )


def test_nan_passes_through():
    y, _, _ = _compiled()(np.array([np.nan, 1.0]), np.array([0.3, np.nan]))
    assert np.isnan(y).all()


def test_second_derivative_is_refused():
    b = pt.dvector("b")
    _y, dy_da, _ = ElasticaTipOp()(np.array([2.0]), b)
    with pytest.raises(Exception, match="no second derivatives"):
        pytensor.function([b], pytensor.grad(dy_da.sum(), b))([0.3])


@pytest.fixture(scope="module")
def data():
    ds = load_default()
    return prepare(ds.isel(obs=np.flatnonzero(ds["scene"].values == "load_sweep")))


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    return pytensor.function(model.value_vars, outs, on_unused_input="ignore")(**point)


def test_model_tip_term_is_the_elastica(data):
    model = build_model(data, Settings(straight_near_hinge="elastica"))
    rng = np.random.default_rng(5)
    point = {k: v + rng.normal(0, 0.1, v.shape) for k, v in model.initial_point().items()}
    logps = model.point_logps(point, round_vals=12)
    sigma, log_e = _values(model, ("sigma", "specimen_log_modulus"), point)
    t = data.tip
    sp = t["spec"]
    mu = forward.elastica_tip(
        t["load"], t["length"], t["pressure"], t["radius"], t["thickness"], np.exp(log_e)[sp]
    ).tip_deflection
    # held steps beyond the small-rotation Q_max are there, and finite under the elastica
    assert (t["load"] * t["length"] / (t["pressure"] * t["radius"] ** 3) > np.pi).any()
    assert np.isfinite(mu).all()
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    np.testing.assert_allclose(logps["tip"], stats.norm.logpdf(t["y"], mu, sd).sum(), rtol=1e-10)
    # the other terms are the default model's
    default = build_model(data, Settings()).point_logps(point, round_vals=12)
    for key in logps:
        if key != "tip":
            assert logps[key] == pytest.approx(default[key], rel=1e-12, abs=1e-12), key
    # and the gradient is finite everywhere at this point
    grad = model.compile_dlogp()(point)
    assert np.isfinite(grad).all()


def test_elastica_with_errors_in_variables_has_a_finite_gradient(data):
    # latent pressure and radius make both A and beta parameters: the Op's dY/dA is used
    settings = Settings(
        straight_near_hinge="elastica", pressure_accuracy=345.0, radius_accuracy=1e-4
    )
    model = build_model(data, settings)
    point = model.initial_point()
    assert np.isfinite(model.compile_logp()(point))
    grad = model.compile_dlogp()(point)
    assert np.isfinite(grad).all() and np.abs(grad).max() > 0
