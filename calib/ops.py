"""PyTensor Ops for the universal functions of the forward model.

Dependency direction: :mod:`evertcal.calib` depends on :mod:`evertcal.forward`
and :mod:`evertcal.datasets`, never the reverse (forward <- datasets <- calib
<- reports). Nothing in ``forward`` imports this module.

The tip deflection and tip slope of the clamped inflated cantilever are a
classical beam factor times a universal function of xi_L = Q L / (p R^3) alone
(see :mod:`evertcal.forward.universal`)::

    y_tip = Q L^3 / (3 pi E t R^3) * h(xi_L),
    slope = Q L^2 / (2 pi E t R^3) * g(xi_L).

:class:`UniversalOp` evaluates h or g elementwise on a float64 tensor of any
shape. Its gradient (``pullback``) is ``output_grad * dh/dxi`` with the closed
form of the Leibniz rule, evaluated by :class:`UniversalDerivativeOp`::

    dh/dxi = (3 / xi) (pi c(xi) - h(xi)),    dg/dxi = (2 / xi) (pi c(xi) - g(xi)),

0 for |xi| <= pi/2. Nothing is differentiated through a solver.

Backends
--------
- ``perform`` (Python; used by the C/"cvm" and "py" linkers) calls the public
  functions of :mod:`evertcal.forward.universal`.
- The numba backend (PyTensor 3's default linker, also used by nutpie) is
  registered with
  ``pytensor.link.numba.dispatch.basic.register_funcify_default_op_cache_key``,
  which registers ``numba_funcify`` and a cache key, so PyTensor caches the
  compiled graph on disk. The compiled loop calls the same scalar kernel as
  the forward model, :func:`evertcal.forward._numba_kernels._eval`, with the
  same coefficient tables and the same fastmath flags (``contract``, ``nsz``:
  inf and NaN are kept), so the two agree to rounding. No object mode.

Behaviour at the edges
----------------------
- h and g are even in xi, their derivatives odd; only |xi| matters.
- Beyond collapse (|xi| >= pi) the Ops return h = g = +inf and a derivative of
  +-inf. A Gaussian likelihood on such a prediction is -inf and its gradient
  inf or NaN (``0 * inf``); the likelihood layer must keep the sampler away
  from that region or handle it. Under law ``"seed-eq8"`` h stays finite as
  xi -> pi from below, but it is still +inf at and beyond pi.
- NaN in gives NaN out (the forward model raises instead; inside a sampler a
  NaN must not crash the run).
- :class:`UniversalDerivativeOp` has no gradient of its own: asking for a
  second derivative returns a ``NullType`` (PyTensor raises when such a graph
  is compiled). NUTS needs first derivatives only.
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

from ..forward import _numba_kernels
from ..forward import universal as _universal
from ..forward._validate import LAWS, check_law

__all__ = [
    "QUANTITIES",
    "UniversalBase",
    "UniversalDerivativeOp",
    "UniversalOp",
    "UniversalPairOp",
    "deflection_factor",
    "deflection_factor_derivative",
    "slope_factor",
    "slope_factor_derivative",
]

QUANTITIES = ("h", "g")
"""Universal functions an Op can evaluate: tip deflection h, tip slope g."""

# quantity -> (table index in universal.HORNER, Leibniz power)
_Q_INDEX = {"h": (_universal.H, 3.0), "g": (_universal.G, 2.0)}
_VALUE = {"h": _universal.deflection_factor, "g": _universal.slope_factor}
_DERIVATIVE = {
    "h": _universal.deflection_factor_derivative,
    "g": _universal.slope_factor_derivative,
}

_HALF_PI = 0.5 * _universal.PI_HI
_PI = _universal.PI_HI
# The forward kernels' flags: FMA contraction and signed zeros only, inf and NaN kept.
# PyTensor's own default adds reassoc/arcp/afn; the kernel is compiled separately with these.
_NUMBA_OPTS = {
    "fastmath": {"contract", "nsz"},
    "error_model": "numpy",
    "boundscheck": False,
    "no_cpython_wrapper": True,
    "no_cfunc_wrapper": True,
}


def _cache_version() -> int:
    """Salt for PyTensor's numba cache key: the tables and the kernel sources.

    PyTensor reuses a cached compiled graph whenever the key matches, even if
    the code behind it changed, so the key must change with the coefficient
    tables (baked into the compiled code as constants) and with the kernels.
    """
    h = hashlib.sha256(np.ascontiguousarray(_universal.HORNER).tobytes())
    for path in (Path(_numba_kernels.__file__), Path(__file__)):
        h.update(path.read_bytes())
    return int.from_bytes(h.digest()[:7], "big")


_CACHE_VERSION = _cache_version()


def _check_quantity(quantity: str) -> str:
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
    return quantity


def _as_float64_tensor(xi):
    x = pt.as_tensor_variable(xi)
    if x.dtype.startswith("complex"):
        raise TypeError(f"xi must be real, got dtype {x.dtype}")
    if x.dtype != "float64":
        x = pt.cast(x, "float64")
    return x


def _tables(law: str, quantity: str):
    """(coef, mode) of the quantity and of pi c, as the forward model uses them."""
    il = LAWS.index(law)
    iq, power = _Q_INDEX[quantity]
    pc = _universal.PC
    return (
        np.ascontiguousarray(_universal.HORNER[il, iq]),
        _universal._mode(il, iq),
        np.ascontiguousarray(_universal.HORNER[il, pc]),
        _universal._mode(il, pc),
        power,
    )


def _nan_safe(fn, x: np.ndarray, law: str) -> np.ndarray:
    """``fn(x, law)`` with NaN passed through (the forward model raises on NaN)."""
    x = np.asarray(x, dtype=np.float64)
    nan = np.isnan(x)
    # errstate: older forward versions warned on inf - inf beyond collapse (then masked it)
    with np.errstate(invalid="ignore"):
        if not nan.any():
            return np.asarray(fn(x, law), dtype=np.float64)
        out = np.asarray(fn(np.where(nan, 0.0, x), law), dtype=np.float64)
    out[nan] = np.nan
    return out


class UniversalBase(Op):
    """Elementwise float64 -> float64 Op parametrised by law and quantity.

    The base of the compiled universal-function Ops, and of the benchmark's naive
    baseline (:mod:`evertcal.bench.naive`), which shares its interface.
    """

    __props__ = ("law", "quantity")

    def __init__(self, law: str = "comer", quantity: str = "h"):
        self.law = check_law(law)
        self.quantity = _check_quantity(quantity)

    def make_node(self, xi):
        """One float64 input, one output of its type."""
        x = _as_float64_tensor(xi)
        return Apply(self, [x], [x.type()])

    def infer_shape(self, node, input_shapes):
        """Elementwise: the output has the input's shape."""
        return input_shapes

    def __str__(self):
        return f"{type(self).__name__}{{{self.law}, {self.quantity}}}"


class UniversalOp(UniversalBase):
    """h(xi) (``quantity="h"``) or g(xi) (``"g"``) elementwise; +inf for |xi| >= pi.

    Parameters
    ----------
    law : {"comer", "seed-eq8"}
        Curvature law, as in :func:`evertcal.forward.deflection_factor`.
    quantity : {"h", "g"}
        Tip-deflection factor h or tip-slope factor g.

    Examples
    --------
    >>> import numpy as np
    >>> f = UniversalOp("comer", "h")(np.array([1.0, 2.0]))
    >>> [round(float(v), 6) for v in f.eval()]
    [1.0, 1.035266]
    """

    def perform(self, node, inputs, output_storage):
        """Evaluate with :mod:`evertcal.forward` (C/"cvm" and "py" linkers)."""
        output_storage[0][0] = _nan_safe(_VALUE[self.quantity], inputs[0], self.law)

    def pullback(self, inputs, outputs, cotangents):
        """Vector-Jacobian product: ``output_grad * d(quantity)/dxi`` (elementwise)."""
        (xi,) = inputs
        (gz,) = cotangents
        return [gz * UniversalDerivativeOp(self.law, self.quantity)(xi)]

    def pushforward(self, inputs, outputs, tangents):
        """Jacobian-vector product: ``tangent * d(quantity)/dxi`` (elementwise)."""
        (xi,) = inputs
        (tx,) = tangents
        if isinstance(tx.type, DisconnectedType):
            return [disconnected_type()]
        return [tx * UniversalDerivativeOp(self.law, self.quantity)(xi)]


class UniversalDerivativeOp(UniversalBase):
    """dh/dxi or dg/dxi elementwise, in closed form; 0 below pi/2, +-inf at |xi| >= pi.

    It has no gradient of its own: ``pullback`` returns a ``NullType`` variable,
    so a second derivative raises when it is compiled.
    """

    def perform(self, node, inputs, output_storage):
        """Evaluate with :mod:`evertcal.forward` (C/"cvm" and "py" linkers)."""
        output_storage[0][0] = _nan_safe(_DERIVATIVE[self.quantity], inputs[0], self.law)

    def pullback(self, inputs, outputs, cotangents):
        """Not implemented (a ``NullType``): no second derivatives."""
        return [
            grad_not_implemented(
                self,
                0,
                inputs[0],
                "Second derivatives of the universal functions need d(pi c)/dxi, "
                "which evertcal.forward does not provide.",
            )
        ]


# --------------------------------------------------------------------------- numba backend

_eval = _numba_kernels._eval  # inline="always": compiled with the flags of the caller below


@register_funcify_default_op_cache_key(UniversalOp)
def _numba_funcify_universal(op, node=None, **kwargs):
    coef, mode, _, _, _ = _tables(op.law, op.quantity)

    @numba.njit(**_NUMBA_OPTS)
    def universal_op(xi):
        flat = np.ascontiguousarray(xi).reshape(-1)
        out = np.empty(flat.shape[0])
        for j in range(flat.shape[0]):
            x = flat[j]
            out[j] = x if math.isnan(x) else _eval(abs(x), coef, mode, 1.0, math.inf)
        return out.reshape(xi.shape)

    return universal_op, _CACHE_VERSION


@register_funcify_default_op_cache_key(UniversalDerivativeOp)
def _numba_funcify_universal_derivative(op, node=None, **kwargs):
    coef, mode, coef_pc, mode_pc, power = _tables(op.law, op.quantity)

    @numba.njit(**_NUMBA_OPTS)
    def universal_derivative_op(xi):
        flat = np.ascontiguousarray(xi).reshape(-1)
        out = np.empty(flat.shape[0])
        for j in range(flat.shape[0]):
            x = flat[j]
            a = abs(x)
            if math.isnan(x):
                d = x
            elif a <= _HALF_PI:
                d = 0.0
            elif a >= _PI:
                d = math.inf
            else:
                f = _eval(a, coef, mode, 1.0, math.inf)
                pc = _eval(a, coef_pc, mode_pc, 1.0, math.inf)
                d = power * (pc - f) / a
            out[j] = math.copysign(d, x)
        return out.reshape(xi.shape)

    return universal_derivative_op, _CACHE_VERSION


class UniversalPairOp(UniversalBase):
    """h (or g) and its closed-form derivative in one pass: outputs ``(f, df/dxi)``.

    The gradient of ``f`` is ``output_grad * df/dxi`` read from the second
    output, which the forward pass has already computed, so a logp-and-gradient
    evaluation visits each element's tables once (f and pi c) instead of three
    times. The compiled loop is branch-free, so LLVM vectorises it. The second
    output has no gradient of its own.
    """

    def make_node(self, xi):
        """One float64 input, two outputs of its type and shape."""
        x = _as_float64_tensor(xi)
        return Apply(self, [x], [x.type(), x.type()])

    def infer_shape(self, node, input_shapes):
        """Both outputs have the input's shape."""
        return [input_shapes[0], input_shapes[0]]

    def perform(self, node, inputs, output_storage):
        """Evaluate with :mod:`evertcal.forward` (C/"cvm" and "py" linkers)."""
        output_storage[0][0] = _nan_safe(_VALUE[self.quantity], inputs[0], self.law)
        output_storage[1][0] = _nan_safe(_DERIVATIVE[self.quantity], inputs[0], self.law)

    def pullback(self, inputs, outputs, cotangents):
        """``output_grad * df/dxi``; the derivative output is not differentiable."""
        g_f, g_d = cotangents
        if not isinstance(g_d.type, DisconnectedType):
            return [
                grad_not_implemented(
                    self, 0, inputs[0], "the derivative output has no gradient of its own"
                )
            ]
        if isinstance(g_f.type, DisconnectedType):
            return [disconnected_type()]
        return [g_f * outputs[1]]

    def pushforward(self, inputs, outputs, tangents):
        """Jacobian-vector product of ``f``; the derivative output has none."""
        (tx,) = tangents
        if isinstance(tx.type, DisconnectedType):
            return [disconnected_type(), disconnected_type()]
        second = grad_not_implemented(self, 0, inputs[0], "no second derivative")
        return [tx * outputs[1], second]

    def connection_pattern(self, node):
        """Both outputs depend on the input."""
        return [[True, True]]


@register_funcify_default_op_cache_key(UniversalPairOp)
def _numba_funcify_universal_pair(op, node=None, **kwargs):
    coef, mode, coef_pc, mode_pc, power = _tables(op.law, op.quantity)

    @numba.njit(**_NUMBA_OPTS)
    def universal_pair_op(xi):
        flat = np.ascontiguousarray(xi).reshape(-1)
        n = flat.shape[0]
        out = np.empty(n)
        der = np.empty(n)
        for j in range(n):
            x = flat[j]
            bad = math.isnan(x)
            a = 0.0 if bad else abs(x)  # no NaN reaches a table index
            f = _eval(a, coef, mode, 1.0, math.inf)
            pc = _eval(a, coef_pc, mode_pc, 1.0, math.inf)
            d = power * (pc - f) / max(a, _HALF_PI)
            d = 0.0 if a <= _HALF_PI else d
            d = math.inf if a >= _PI else d
            out[j] = x if bad else f
            der[j] = x if bad else math.copysign(d, x)
        return out.reshape(xi.shape), der.reshape(xi.shape)

    return universal_pair_op, _CACHE_VERSION


# --------------------------------------------------------------------------- helpers


def deflection_factor(xi, law: str = "comer"):
    """Tip-deflection factor h(xi) as a PyTensor tensor (float64, shape of ``xi``).

    The symbolic twin of :func:`evertcal.forward.deflection_factor`; differentiable
    once, with the closed-form dh/dxi (computed in the same pass). +inf for |xi| >= pi.
    """
    return UniversalPairOp(law, "h")(xi)[0]


def slope_factor(xi, law: str = "comer"):
    """Tip-slope factor g(xi) as a PyTensor tensor; see :func:`deflection_factor`."""
    return UniversalPairOp(law, "g")(xi)[0]


def deflection_factor_derivative(xi, law: str = "comer"):
    """dh/dxi as a PyTensor tensor (closed form, not differentiable further)."""
    return UniversalDerivativeOp(law, "h")(xi)


def slope_factor_derivative(xi, law: str = "comer"):
    """dg/dxi as a PyTensor tensor (closed form, not differentiable further)."""
    return UniversalDerivativeOp(law, "g")(xi)
