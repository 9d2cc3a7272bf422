"""Tests of the PyTensor Op layer (evertcal.calib.ops)."""

from __future__ import annotations

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from pytensor.compile.mode import Mode
from pytensor.gradient import NullTypeGradError, verify_grad
from pytensor.link.numba.dispatch.basic import numba_funcify, numba_funcify_and_cache_key

from evertcal import forward
from evertcal.calib import ops
from evertcal.testing import synthetic_tip_data, tip_model

LAWS = ("comer", "seed-eq8")
QUANTITIES = ("h", "g")
LINKERS = {
    "numba": "NUMBA",
    "cvm": Mode(linker="cvm"),  # C virtual machine; the Op itself runs its perform()
    "py": Mode(linker="py"),
}
VALUE = {"h": forward.deflection_factor, "g": forward.slope_factor}
DERIVATIVE = {"h": forward.deflection_factor_derivative, "g": forward.slope_factor_derivative}

# [0, pi): a dense grid, the wrinkling onset, and a geometric approach to collapse
GRID = np.unique(
    np.concatenate(
        [
            np.linspace(0.0, np.pi, 3001)[:-1],
            np.pi / 2 + np.array([-1e-12, 0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3]),
            np.pi - np.logspace(-1, -15, 29),
            [np.nextafter(np.pi, 0.0)],
        ]
    )
)
GRID = GRID[(GRID >= 0) & (GRID < np.pi)]
WRINKLED = np.array([1.6, 1.8, 2.0, 2.3, 2.6, 2.9, 3.05, 3.12])


def _forward(fn, x, law):
    with np.errstate(invalid="ignore"):  # forward's derivative computes inf - inf beyond pi
        return fn(x, law)


@pytest.fixture(scope="module")
def compiled():
    """(value, derivative, grad of sum) functions of a vector, per law, quantity, linker."""
    x = pt.dvector("x")
    out = {}
    for law in LAWS:
        for q in QUANTITIES:
            y = ops.UniversalOp(law, q)(x)
            d = ops.UniversalDerivativeOp(law, q)(x)
            g = pytensor.grad(y.sum(), x)
            for name, mode in LINKERS.items():
                out[law, q, name] = pytensor.function([x], [y, d, g], mode=mode)
    return out


# forward dispatches to the same numba kernel unless EVERTCAL_NO_NUMBA is set
SAME_KERNEL = forward.universal._numba is not None
EPS = np.finfo(np.float64).eps


def _assert_values_equal(actual, expected):
    """Equal to rounding (2 ulp; bitwise when forward runs the same kernel)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    if SAME_KERNEL:
        np.testing.assert_array_equal(actual, expected)
    fin = np.isfinite(expected)
    np.testing.assert_array_equal(actual[~fin], expected[~fin])
    np.testing.assert_allclose(actual[fin], expected[fin], rtol=2 * EPS, atol=0.0)


def _assert_derivatives_equal(actual, expected, xi, law, q):
    """Equal to the rounding of (power / xi) (pi c - f): a few eps of the terms' size.

    Near wrinkling onset pi c - f cancels, so the relative error of the difference
    is not small; its absolute error is bounded by the terms.
    """
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape
    if SAME_KERNEL:
        np.testing.assert_array_equal(actual, expected)
    fin = np.isfinite(expected)
    np.testing.assert_array_equal(actual[~fin], expected[~fin])
    a = np.abs(xi[fin])
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(
            a > np.pi / 2, (forward.curvature_factor(a, law) + VALUE[q](a, law)) / a, 0
        )
    assert np.all(np.abs(actual[fin] - expected[fin]) <= 8 * EPS * 3 * scale)


@pytest.mark.parametrize("linker", LINKERS)
@pytest.mark.parametrize("q", QUANTITIES)
@pytest.mark.parametrize("law", LAWS)
def test_values_and_derivatives_equal_forward(compiled, law, q, linker):
    xs = np.concatenate([GRID, -GRID])
    y, d, g = compiled[law, q, linker](xs)
    _assert_values_equal(y, _forward(VALUE[q], xs, law))
    _assert_derivatives_equal(d, _forward(DERIVATIVE[q], xs, law), xs, law, q)
    np.testing.assert_array_equal(g, d)  # pullback of sum: 1 * dh/dxi
    assert np.all(np.isfinite(y)) and np.all(np.isfinite(d))
    near = GRID > np.pi - 1e-6
    if law == "comer":  # h, g ~ 1 / sqrt(pi - xi) under eq. 1
        assert np.all(y[: GRID.size][near] > 1e3)


@pytest.mark.parametrize("q", QUANTITIES)
@pytest.mark.parametrize("law", LAWS)
def test_linkers_agree(compiled, law, q):
    xs = np.concatenate([GRID, [np.pi, 4.0, np.inf, np.nan]])
    y0, d0, _ = compiled[law, q, "numba"](xs)
    for linker in ("cvm", "py"):
        y, d, g = compiled[law, q, linker](xs)
        _assert_values_equal(y, y0)
        _assert_derivatives_equal(d, d0, xs, law, q)
        np.testing.assert_array_equal(g, d)


@pytest.mark.parametrize("linker", LINKERS)
@pytest.mark.parametrize("q", QUANTITIES)
@pytest.mark.parametrize("law", LAWS)
def test_edges(compiled, law, q, linker):
    below = np.array([0.0, 0.3, 1.0, np.pi / 2, -1.0, -np.pi / 2])
    beyond = np.array([np.pi, 3.5, 100.0, np.inf, -np.pi, -4.0, -np.inf])
    y, d, _ = compiled[law, q, linker](np.concatenate([below, beyond, [np.nan]]))
    nb, nc = below.size, beyond.size
    np.testing.assert_array_equal(y[:nb], 1.0)
    np.testing.assert_array_equal(d[:nb], 0.0)
    np.testing.assert_array_equal(y[nb : nb + nc], np.inf)
    np.testing.assert_array_equal(d[nb : nb + nc], np.copysign(np.inf, beyond))
    assert np.isnan(y[-1]) and np.isnan(d[-1])


@pytest.mark.parametrize("mode", ["NUMBA", "cvm"])
@pytest.mark.parametrize("q", QUANTITIES)
@pytest.mark.parametrize("law", LAWS)
def test_verify_grad(law, q, mode):
    m = LINKERS["cvm"] if mode == "cvm" else mode
    op = ops.UniversalOp(law, q)
    rng = np.random.default_rng(42)
    for pt_ in (WRINKLED, -WRINKLED[:3], np.array([[1.7, 2.2], [2.7, 3.0]])):
        verify_grad(op, [pt_], rng=rng, eps=1e-8, abs_tol=1e-6, rel_tol=1e-5, mode=m)


@pytest.mark.parametrize("q", QUANTITIES)
@pytest.mark.parametrize("law", LAWS)
def test_derivative_matches_central_differences(compiled, law, q):
    _, d, _ = compiled[law, q, "numba"](WRINKLED)
    step = 1e-5 * np.minimum(1.0, np.pi - WRINKLED)
    fd = (VALUE[q](WRINKLED + step, law) - VALUE[q](WRINKLED - step, law)) / (2 * step)
    np.testing.assert_allclose(d, fd, rtol=1e-7)


def test_shapes_and_layouts():
    x = pt.dmatrix("x")
    f = pytensor.function([x], ops.deflection_factor(x / 2.0), mode="NUMBA")
    a = np.linspace(0.1, 6.0, 12).reshape(3, 4)
    for arr in (a, a.T, a[:, ::2], np.asfortranarray(a)):
        _assert_values_equal(f(arr), forward.deflection_factor(arr / 2.0))
    s = pt.dscalar("s")
    for name, mode in LINKERS.items():
        fs = pytensor.function([s], ops.slope_factor(s, law="seed-eq8"), mode=mode)
        out = fs(2.5)
        assert np.shape(out) == (), name
        _assert_values_equal(out, forward.slope_factor(2.5, law="seed-eq8"))
    # static shape is kept; shape inference does not evaluate the Op
    v = pt.tensor("v", shape=(5, None), dtype="float64")
    y = ops.deflection_factor(v)
    assert y.type.shape == (5, None) and y.dtype == "float64"
    fshape = pytensor.function([v], y.shape, mode="NUMBA")
    assert not any(isinstance(n.op, ops.UniversalOp) for n in fshape.maker.fgraph.toposort())
    np.testing.assert_array_equal(fshape(np.ones((5, 3))), [5, 3])


def test_input_dtypes():
    i = pt.lvector("i")
    y = ops.deflection_factor(i)
    assert y.dtype == "float64"
    _assert_values_equal(
        pytensor.function([i], y, mode="NUMBA")(np.array([0, 1, 2, 3, 4])),
        forward.deflection_factor(np.array([0.0, 1, 2, 3, 4])),
    )
    f32 = pt.fvector("f")
    assert ops.slope_factor(f32).dtype == "float64"
    with pytest.raises(TypeError, match="real"):
        ops.deflection_factor(pt.zvector("z"))


def test_op_identity_and_validation():
    assert ops.UniversalOp("comer", "h") == ops.UniversalOp("comer", "h")
    assert hash(ops.UniversalOp("comer", "h")) == hash(ops.UniversalOp("comer", "h"))
    assert ops.UniversalOp("comer", "h") != ops.UniversalOp("seed-eq8", "h")
    assert ops.UniversalOp("comer", "h") != ops.UniversalOp("comer", "g")
    assert ops.UniversalOp("comer", "h") != ops.UniversalDerivativeOp("comer", "h")
    assert str(ops.UniversalOp("seed-eq8", "g")) == "UniversalOp{seed-eq8, g}"
    with pytest.raises(ValueError, match="law"):
        ops.UniversalOp("eq9", "h")
    with pytest.raises(ValueError, match="quantity"):
        ops.UniversalOp("comer", "pc")
    with pytest.raises(ValueError, match="law"):
        ops.deflection_factor(pt.dvector(), law="nope")


def test_second_derivative_is_not_implemented():
    x = pt.dvector("x")
    g = pytensor.grad(ops.deflection_factor(x).sum(), x)
    with pytest.raises(NullTypeGradError):
        pytensor.grad(g.sum(), x)


def test_pushforward():
    x = pt.dvector("x")
    t = pt.dvector("t")
    y = ops.deflection_factor(x, law="seed-eq8")
    jv = pytensor.gradient.pushforward(y, x, t, use_op_pushforward=True)
    xs, ts = WRINKLED, np.linspace(-1.0, 1.0, WRINKLED.size)
    got = pytensor.function([x, t], jv, mode="NUMBA")(xs, ts)
    want = ts * forward.deflection_factor_derivative(xs, "seed-eq8")
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0.0)


@pytest.mark.parametrize("op_type", [ops.UniversalOp, ops.UniversalDerivativeOp])
def test_numba_registration_is_cacheable(op_type):
    # a dedicated numba_funcify (no object-mode fallback) with a PyTensor cache key
    assert numba_funcify.dispatch(op_type) is not numba_funcify.dispatch(object)
    keys = set()
    for law in LAWS:
        for q in QUANTITIES:
            op = op_type(law, q)
            node = op.make_node(pt.dvector())
            _fn, key = numba_funcify_and_cache_key(op, node=node)
            assert key is not None
            keys.add(key)
    assert len(keys) == len(LAWS) * len(QUANTITIES)


def test_model_logp_matches_numpy():
    from scipy import stats

    data = synthetic_tip_data(100, seed=3)
    model = tip_model(data)
    obs = model["tip_deflection"]
    logp = model.compile_logp(vars=[obs], jacobian=False)
    dlogp = model.compile_dlogp(vars=[obs], jacobian=False)
    r, t, p, length = data["radius"], data["thickness"], data["pressure"], data["length"]
    xi = data["load"] * length / (p * r**3)
    base = data["load"] * length**3 / (3 * np.pi * t * r**3)
    for E, sigma, k in [(227e6, 2e-3, 1.0), (180e6, 5e-3, 0.97), (300e6, 1e-3, 1.5)]:
        point = model.initial_point()
        point["modulus_log__"] = np.log(E)
        point["sigma_log__"] = np.log(sigma)
        rv = model["collapse_factor"]
        point["collapse_factor_interval__"] = (
            model.rvs_to_transforms[rv].forward(k, *rv.owner.inputs).eval()
        )
        mu = base / E * forward.deflection_factor(xi / k)
        expected = stats.norm.logpdf(data["tip_deflection"], mu, sigma).sum()
        np.testing.assert_allclose(logp(point), expected, rtol=1e-12)
        assert np.all(np.isfinite(dlogp(point)))


def _check_recovery(idata, data):
    post = idata["posterior"]
    assert post.sizes["chain"] == 2 and post.sizes["draw"] == 300
    e = post["modulus"].values.ravel()
    lo, hi = np.quantile(e, [0.005, 0.995])
    assert lo < data["modulus"] < hi, (lo, hi)
    assert np.all(np.isfinite(post["collapse_factor"].values))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:overflow encountered in dot:RuntimeWarning")
def test_pymc_nuts_samples_and_recovers_modulus():
    # The filter: from the jittered start, PyMC's first warm-up trajectory can fly off to
    # absurd values (e.g. log sigma ~ 250); numpy then overflows inside PyMC's kinetic
    # energy, the step counts as divergent and is discarded. Not from the Op.
    import pymc as pm

    data = synthetic_tip_data(100, seed=0)
    model = tip_model(data)
    idata = pm.sample(
        nuts_sampler="pymc",
        cores=1,
        chains=2,
        draws=300,
        tune=300,
        random_seed=11,
        progressbar=False,
        model=model,
    )
    _check_recovery(idata, data)


@pytest.mark.slow
def test_nutpie_samples_and_recovers_modulus():
    import pymc as pm

    data = synthetic_tip_data(100, seed=0)
    model = tip_model(data)
    idata = pm.sample(
        nuts_sampler="nutpie",
        cores=1,
        chains=2,
        draws=300,
        tune=300,
        random_seed=11,
        progressbar=False,
        model=model,
    )
    _check_recovery(idata, data)
