"""The self-weight Op's tip slope: G(A, B) and its gradient, against the forward model.

The forward model's weighted slope (:func:`evertcal.forward.tip_slope`, tested against
mpmath in tests/forward/test_weight.py) is an independent implementation of the same
integral (numpy, per node); the Op is the numba kernel the sampler runs. Its gradient
is checked against central differences of the forward model itself.
"""

from __future__ import annotations

import numpy as np
import pytest

from evertcal import forward
from evertcal.calib.weight_ops import WeightedTipOp, weighted_slope

L, P, R, T, E = 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6
PREF = P * L / (E * T)  # slope = p L / (E t) G(A, B)


def _ab(q, w):
    return q * L / (P * R**3), np.broadcast_to(w * L * L / (2 * P * R**3), np.shape(q))


def _grid():
    # unwrinkled, wrinkled, the sag itself wrinkled (B > pi/2) and near the hinge
    out = []
    for w in (0.0, 0.07, 0.35, 0.6, 0.9):
        q_h = (np.pi * P * R**3 - w * L * L / 2) / L
        out += [(q, w) for q in q_h * np.array([1e-3, 0.2, 0.45, 0.8, 0.95, 1 - 1e-6])]
    return np.array(out).T


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
def test_the_slope_op_is_the_forward_models_relative_tip_slope(law):
    q, w = _grid()
    a, b = _ab(q, w)
    g = WeightedTipOp(law, "slope")(a, np.asarray(b))[0].eval()
    want = forward.tip_slope(q, L, P, R, T, E, law=law, weight_per_length=w)
    # 1e-12, widened near the hinge by the conditioning both inherit from the tables:
    # xi_L / (2 (pi - xi_L)) eps per ulp of xi_L (forward/weight.py), with 100 ulps of room
    xi = a + b
    tol = 1e-12 + 100 * np.finfo(float).eps * xi / (2 * (np.pi - xi))
    assert np.all(np.abs(g * PREF / want - 1) <= tol)


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
def test_the_slope_ops_gradient_is_the_forward_models_derivative(law):
    import pytensor
    import pytensor.tensor as pt

    q, w = _grid()
    keep = q < 0.9 * (np.pi * P * R**3 - w * L * L / 2) / L  # away from the hinge for FD
    q, w = q[keep], w[keep]
    a, b = _ab(q, w)
    av, bv = pt.dvector("a"), pt.dvector("b")
    total = weighted_slope(av, bv, law).sum()
    ga, gb = pytensor.function([av, bv], pytensor.grad(total, [av, bv]))(a, np.asarray(b))
    # dG/dA = dslope/dQ / (p L / (E t) * L / (p R^3)); dG/dB likewise through w
    hq, hw = 1e-7 * q, 1e-7
    dq = (
        forward.tip_slope(q + hq, L, P, R, T, E, law=law, weight_per_length=w)
        - forward.tip_slope(q - hq, L, P, R, T, E, law=law, weight_per_length=w)
    ) / (2 * hq)
    np.testing.assert_allclose(ga, dq / PREF * (P * R**3 / L), rtol=1e-5)
    up = forward.tip_slope(q, L, P, R, T, E, law=law, weight_per_length=w + hw)
    down = forward.tip_slope(q, L, P, R, T, E, law=law, weight_per_length=np.maximum(w - hw, 0))
    step = (w + hw) - np.maximum(w - hw, 0)
    np.testing.assert_allclose(
        gb, (up - down) / step / PREF * (2 * P * R**3 / (L * L)), rtol=1e-5, atol=1e-9
    )


def test_the_op_refuses_an_unknown_quantity():
    with pytest.raises(
        ValueError, match=r"quantity must be one of \('tip', 'slope', 'profile'\), got 'x'"
    ):
        WeightedTipOp("comer", "x")
