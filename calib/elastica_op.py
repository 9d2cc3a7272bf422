"""A PyTensor Op for the elastica's tip deflection, with its closed-form gradient.

The large-rotation cantilever (:mod:`evertcal.forward.elastica`) depends on two
dimensionless groups, the load ratio A = Q L / (p R^3) and the slenderness-stiffness
group beta = p L / (E t):

    y_tip = L * Y(A, beta).

:class:`ElasticaTipOp` returns Y and its partial derivatives dY/dA and dY/dbeta in one
pass (the forward solver's implicit differentiation of its length equation, from the
same quadrature nodes); its ``pullback`` multiplies the output gradient by them, so
nothing is differentiated through Newton's iterations. The derivative outputs have no
gradient of its own (NUTS needs first derivatives only).

Backends: ``perform`` (Python) calls :func:`evertcal.forward.elastica.
elastica_dimensionless`; the numba backend (PyTensor's default linker, and nutpie)
calls the same compiled solver, so both give the same numbers. The compiled path needs
the forward model's compiled kernels (``EVERTCAL_NO_NUMBA`` unset).

Edges: for A <= 0 or a tip angle below 1e-7 with A < pi/2 the small-rotation beam
(Y = beta A / (3 pi), exact to 1e-14) is returned, so a zero load is no special case.
NaN in gives NaN out. Under law ``"seed-eq8"`` a root that reaches collapse gives
+inf (as the small-rotation Ops do beyond collapse).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numba
import numpy as np
import pytensor.tensor as pt
from pytensor.gradient import DisconnectedType, disconnected_type, grad_not_implemented
from pytensor.graph.basic import Apply
from pytensor.graph.op import Op
from pytensor.link.numba.dispatch.basic import register_funcify_default_op_cache_key

from ..forward import elastica as _el
from ..forward import universal as _universal
from ..forward._validate import check_law

__all__ = ["ElasticaTipOp", "elastica_deflection", "elastica_values"]

SMALL_ANGLE = _el.SMALL_ANGLE
_THIRD_PI = 1.0 / (3.0 * math.pi)


def _cache_version() -> int:
    """Salt for PyTensor's numba cache key: the tables and the solver's source."""
    h = hashlib.sha256(np.ascontiguousarray(_universal.HORNER).tobytes())
    for path in (Path(_el.__file__), Path(__file__)):
        h.update(path.read_bytes())
    return int.from_bytes(h.digest()[:7], "big")


_CACHE_VERSION = _cache_version()


def _small(a: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """Where the small-rotation beam is exact to 1e-14 (unwrinkled, tip angle < 1e-7)."""
    return (a <= 0.0) | ((a < 0.5 * math.pi) & (beta * a / (2.0 * math.pi) < SMALL_ANGLE))


def _evaluate(law: str, a: np.ndarray, beta: np.ndarray):
    a, beta = np.broadcast_arrays(np.asarray(a, float), np.asarray(beta, float))
    y, da, db = (np.full(a.shape, np.nan) for _ in range(3))
    bad = np.isnan(a) | np.isnan(beta)
    small = _small(a, beta) & ~bad
    y[small] = beta[small] * np.maximum(a[small], 0.0) * _THIRD_PI
    da[small] = beta[small] * _THIRD_PI
    db[small] = np.maximum(a[small], 0.0) * _THIRD_PI
    big = ~small & ~bad
    if big.any():
        d = _el.elastica_dimensionless(a[big], beta[big], law=law)
        y[big] = d["deflection"]
        da[big] = d["deflection_d_load_ratio"]
        db[big] = d["deflection_d_beta"]
    return y, da, db


def elastica_values(load_ratio, beta, law: str = "comer"):
    """(Y, dY/dA, dY/dbeta) as numpy arrays, the Op's own numbers (its ``perform``).

    ``load_ratio`` A = Q L / (p R^3) and ``beta`` = p L / (E t) broadcast; the edges of
    the module docstring apply (A <= 0 and tiny tip angles: the small-rotation beam).
    """
    return _evaluate(check_law(law), load_ratio, beta)


class ElasticaTipOp(Op):
    """(Y, dY/dA, dY/dbeta) elementwise for y_tip = L Y(A, beta); inputs broadcast alike.

    Parameters
    ----------
    law : {"comer", "seed-eq8"}
        The curvature law.
    """

    __props__ = ("law",)

    def __init__(self, law: str = "comer"):
        self.law = check_law(law)

    def make_node(self, load_ratio, beta):
        """Two float64 inputs of one shape; three outputs of that shape."""
        a = pt.cast(pt.as_tensor_variable(load_ratio), "float64")
        b = pt.cast(pt.as_tensor_variable(beta), "float64")
        return Apply(self, [a, b], [a.type(), a.type(), a.type()])

    def infer_shape(self, node, input_shapes):
        """Every output has the first input's shape."""
        return [input_shapes[0]] * 3

    def perform(self, node, inputs, output_storage):
        """Evaluate with :mod:`evertcal.forward.elastica` (C/"cvm" and "py" linkers)."""
        for store, value in zip(output_storage, _evaluate(self.law, *inputs), strict=True):
            store[0] = np.asarray(value, dtype=np.float64).reshape(inputs[0].shape)

    def pullback(self, inputs, outputs, cotangents):
        """``g * dY/dA`` and ``g * dY/dbeta``; the derivative outputs are not differentiable."""
        g_y, g_a, g_b = cotangents
        for g in (g_a, g_b):
            if not isinstance(g.type, DisconnectedType):
                return [
                    grad_not_implemented(self, i, inputs[i], "no second derivatives")
                    for i in range(2)
                ]
        if isinstance(g_y.type, DisconnectedType):
            return [disconnected_type(), disconnected_type()]
        return [g_y * outputs[1], g_y * outputs[2]]

    def connection_pattern(self, node):
        """Every output depends on both inputs."""
        return [[True, True, True], [True, True, True]]

    def __str__(self):
        return f"ElasticaTipOp{{{self.law}}}"


_solve = _el._solve


@register_funcify_default_op_cache_key(ElasticaTipOp)
def _numba_funcify_elastica(op, node=None, **kwargs):
    if _universal._numba is None:
        raise RuntimeError(
            "the elastica Op's compiled path needs the forward model's compiled kernels "
            "(unset EVERTCAL_NO_NUMBA)"
        )
    cg, cp, gmode, pmode = (
        np.ascontiguousarray(c) if isinstance(c, np.ndarray) else c for c in _el._coefs(op.law)
    )
    half_pi, small_angle, third = 0.5 * math.pi, SMALL_ANGLE, _THIRD_PI

    @numba.njit(error_model="numpy", boundscheck=False)
    def elastica_tip_op(a_in, b_in):
        fa = np.ascontiguousarray(a_in).reshape(-1)
        fb = np.ascontiguousarray(b_in).reshape(-1)
        n = fa.shape[0]
        y = np.empty(n)
        da = np.empty(n)
        db = np.empty(n)
        row = np.empty(7)
        for j in range(n):
            a, b = fa[j], fb[j]
            if math.isnan(a) or math.isnan(b):
                y[j] = da[j] = db[j] = math.nan
            elif a <= 0.0 or (a < half_pi and b * a / (2.0 * math.pi) < small_angle):
                y[j] = b * max(a, 0.0) * third
                da[j] = b * third
                db[j] = max(a, 0.0) * third
            elif _solve(a, b, cg, cp, gmode, pmode, row):
                y[j], da[j], db[j] = row[1], row[5], row[6]
            else:
                y[j] = da[j] = db[j] = math.inf
        shape = a_in.shape
        return y.reshape(shape), da.reshape(shape), db.reshape(shape)

    return elastica_tip_op, _CACHE_VERSION


def elastica_deflection(load_ratio, beta, law: str = "comer"):
    """Y(A, beta) = y_tip / L of the elastica as a PyTensor tensor, differentiable once.

    ``load_ratio`` A = Q L / (p R^3) and ``beta`` = p L / (E t) broadcast against each
    other (a numpy array or a tensor each).
    """
    a, b = pt.broadcast_arrays(pt.as_tensor_variable(load_ratio), pt.as_tensor_variable(beta))
    return ElasticaTipOp(law)(a, b)[0]
