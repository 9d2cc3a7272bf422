"""A PyTensor Op for the tip deflection under a tip load and self-weight, with its gradient.

The forward model (:mod:`evertcal.forward.weight`) writes the deflection of a tube
under a tip load Q and its own weight w per length, measured from the unloaded,
already sagging state, as

    y(Q, w) - y(0, w) = p L^2 / (E t) * F(A, B),
    A = Q L / (p R^3),   B = w L^2 / (2 p R^3),
    F(A, B) = A / (3 pi) + N(A, B) - N(0, B),

where N is the wrinkled-wall part, N(A, B) = integral_0^1 r kappa(A r + B r^2) dr with
kappa(m) = m (c(m) - 1/pi) (zero while m <= pi/2). :class:`WeightedTipOp` evaluates
(F, dF/dA, dF/dB) elementwise; its ``pullback`` is ``gF * dF/dA`` and ``gF * dF/dB``,
read from the outputs of the forward pass. Nothing is differentiated through a solver.

The gradient in closed form plus quadrature
-------------------------------------------
Differentiating under the integral (the range in r is fixed) and changing to the
variable m (dr = dm / D, D = sqrt(A^2 + 4 B m) = A + 2 B r):

    dN/dA = integral_0^1 r^2 kappa'(m) dr = integral (r^2 / D) kappa'(m) dm,
    dN/dB = integral_0^1 r^3 kappa'(m) dr = integral (r^3 / D) kappa'(m) dm,

and by parts (kappa = 0 at m = pi/2, r = 1 and D = A + 2B at the root m = xi_L = A + B)

    dN/dA = kappa(xi_L) / (A + 2B) - integral_{pi/2}^{xi_L} kappa(m) phi_2(m) dm,
    dN/dB = kappa(xi_L) / (A + 2B) - integral_{pi/2}^{xi_L} kappa(m) phi_3(m) dm,
    phi_n = d(r^n / D)/dm = n r^(n-1) / D^2 - 2 B r^n / D^3,
    phi_n' = n (n-1) r^(n-2) / D^3 - 6 n B r^(n-1) / D^4 + 12 B^2 r^n / D^5.

No derivative of the curvature law is needed, only c itself (the tables of pi c).
The integrals have the form of the forward model's N (phi = r / D there) and are
evaluated the same way: the first two Taylor terms of phi at m = pi are carried by
the tabulated moments I_1 = xi^2 (g - 1) / (2 pi), I_2 = xi^3 (h - 1) / (3 pi),
whose (pi - xi)^(-1/2) growth is exact, and the remainder by the forward model's
8 + 6 Gauss-Legendre nodes in u = sqrt(xi - pi/2) and v = sqrt(pi - xi). The three
integrals share the nodes and the curvature at each node, so value and gradient
cost one pass. The weightless part is exact: dN(0, B)/dB of N(0, B) = (g(B) - 1) B / (4 pi)
is (2 pi c(B) - g(B) - 1) / (4 pi) (Leibniz rule dg/dxi = (2 / xi)(pi c - g)).

Where w = 0 (B = 0) F and dF/dA are the weightless model's, A h(A) / (3 pi) and
(3 pi c(A) - 2 h(A)) / (3 pi), read from the same tables as :mod:`.ops`: a run
with self-weight on and w = 0 reproduces the weightless likelihood to rounding.

Edges: A + B >= pi (the root moment at or beyond collapse) gives +inf for all three
outputs; NaN in gives NaN out; A = 0 gives F = 0 exactly (no load, no deflection).
A and B must be >= 0 (the forward model rejects a load against gravity); a negative
A or B is not checked inside a sampler and gives a meaningless value.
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

from ..forward import _numba_kernels as _nk
from ..forward import universal as _universal
from ..forward import weight as _weight
from ..forward._validate import LAWS, check_law

__all__ = ["WeightedTipOp", "weighted_deflection"]

_PI = _universal.PI_HI
_LO = _universal.PI_LO
_HALF_PI = 0.5 * _PI
_SPLIT = _universal.XI_SPLIT
_SPLIT_UV = math.sqrt(math.pi / 4)
_OPTS = {"fastmath": {"contract", "nsz"}, "error_model": "numpy", "boundscheck": False}

_eval = _nk._eval
_table_u = _nk._table_u
_table_v = _nk._table_v


def _tables(law: str) -> tuple:
    """The coefficient tables and nodes one law's kernel reads (forward's own)."""
    il = LAWS.index(law)
    hz = _universal.HORNER
    return (
        np.ascontiguousarray(hz[il, _universal.H]),
        np.ascontiguousarray(hz[il, _universal.G]),
        np.ascontiguousarray(hz[il, _universal.PC]),
        _universal._mode(il, _universal.H),
        _universal._mode(il, _universal.PC),
        np.ascontiguousarray(_weight.PC_U[il]),
        np.ascontiguousarray(_weight.PC_V[il]),
        *(np.ascontiguousarray(a) for a in (*_weight.GL_U, *_weight.GL_V)),
        np.ascontiguousarray(_weight.PCM1_U_FULL[il]),
    )


@numba.njit(inline="always", **_OPTS)
def _phis(xi, A, B):
    """(r / D, phi_2, phi_3) at m = xi."""
    D = math.sqrt(A * A + 4.0 * B * xi)
    r = 2.0 * xi / (A + D)
    d2 = D * D
    d3 = d2 * D
    return r / D, 2.0 * r / d2 - 2.0 * B * r * r / d3, 3.0 * r * r / d2 - 2.0 * B * r * r * r / d3


@numba.njit(**_OPTS)
def _point(A, B, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu):
    """(F, dF/dA, dF/dB) at one (A, B) >= 0 with A + B < pi (module docstring)."""
    inv3 = 1.0 / (3.0 * math.pi)
    xil = A + B
    f = A * inv3
    fa = inv3
    fb = 0.0
    if xil > _HALF_PI:
        # Taylor data of the three phis at m = pi
        D = math.sqrt(A * A + 4.0 * B * math.pi)
        r = 2.0 * math.pi / (A + D)
        d2, d3 = D * D, D * D * D
        d4, d5 = d3 * D, d3 * d2
        fp0 = r / D
        dp0 = 1.0 / d2 - 2.0 * B * r / d3
        fp2 = 2.0 * r / d2 - 2.0 * B * r * r / d3
        dp2 = 2.0 / d3 - 12.0 * B * r / d4 + 12.0 * B * B * r * r / d5
        fp3 = 3.0 * r * r / d2 - 2.0 * B * r * r * r / d3
        dp3 = 6.0 * r / d3 - 18.0 * B * r * r / d4 + 12.0 * B * B * r * r * r / d5
        h = _eval(xil, coef_h, mode_hg, 1.0, math.inf)
        g = _eval(xil, coef_g, mode_hg, 1.0, math.inf)
        pc = _eval(xil, coef_pc, mode_pc, 1.0, math.inf)
        i1 = (g - 1.0) * xil * xil / (2.0 * math.pi)
        i2 = (h - 1.0) * xil * xil * xil / (3.0 * math.pi)
        j0 = fp0 * i1 + dp0 * (i2 - math.pi * i1)
        j2 = fp2 * i1 + dp2 * (i2 - math.pi * i1)
        j3 = fp3 * i1 + dp3 * (i2 - math.pi * i1)
        full = xil > _SPLIT
        half = 0.5 * _SPLIT_UV if full else 0.5 * math.sqrt(xil - _HALF_PI)
        a0 = a2 = a3 = 0.0
        for j in range(ux.shape[0]):
            u = half + half * ux[j]
            xi = _HALF_PI + u * u
            q0, q2, q3 = _phis(xi, A, B)
            pcm1 = pcu[j] if full else _table_u(u, pc_u) - 1.0
            k = uw[j] * xi * pcm1 * (2.0 * u)
            s = math.pi - xi
            a0 += k * (q0 - fp0 + dp0 * s)
            a2 += k * (q2 - fp2 + dp2 * s)
            a3 += k * (q3 - fp3 + dp3 * s)
        j0 += half * a0 / math.pi
        j2 += half * a2 / math.pi
        j3 += half * a3 / math.pi
        if full:
            vb = math.sqrt((_PI - xil) + _LO)
            half = 0.5 * (_SPLIT_UV - vb)
            a0 = a2 = a3 = 0.0
            for j in range(vx.shape[0]):
                v = vb + half + half * vx[j]
                v2 = v * v
                xi = _PI - v2
                tv = _table_v(v, pc_v)
                q0, q2, q3 = _phis(xi, A, B)
                fv = 2.0 * (tv - v2 * v) / v2 if mode_pc == 2 else 2.0 * (tv - v)
                k = vw[j] * xi * fv
                a0 += k * (q0 - fp0 + dp0 * v2)
                a2 += k * (q2 - fp2 + dp2 * v2)
                a3 += k * (q3 - fp3 + dp3 * v2)
            j0 += half * a0 / math.pi
            j2 += half * a2 / math.pi
            j3 += half * a3 / math.pi
        kl = xil * (pc - 1.0) / math.pi / (A + 2.0 * B)
        f += j0
        fa += kl - j2
        fb += kl - j3
        if B == 0.0:  # the weightless model's closed forms, from the same tables
            f = A * h * inv3
            fa = (3.0 * pc - 2.0 * h) * inv3
    if B > _HALF_PI:  # N(0, B) = (g(B) - 1) B / (4 pi), the sag's wrinkled part
        gb = _eval(B, coef_g, mode_hg, 1.0, math.inf)
        pcb = _eval(B, coef_pc, mode_pc, 1.0, math.inf)
        f -= (gb - 1.0) * B / (4.0 * math.pi)
        fb -= (2.0 * pcb - gb - 1.0) / (4.0 * math.pi)
    if A == 0.0:
        f = 0.0
    return f, fa, fb


@numba.njit(**_OPTS)
def _loop(a, b, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu):
    """(F, dF/dA, dF/dB) over flat arrays ``a``, ``b`` of one length."""
    n = a.shape[0]
    f = np.empty(n)
    fa = np.empty(n)
    fb = np.empty(n)
    for j in range(n):
        x, y = a[j], b[j]
        if math.isnan(x) or math.isnan(y):
            f[j] = fa[j] = fb[j] = math.nan
        elif x + y >= _PI:
            f[j] = fa[j] = fb[j] = math.inf
        else:
            f[j], fa[j], fb[j] = _point(
                x, y, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
            )
    return f, fa, fb


def _cache_version() -> int:
    """Salt of PyTensor's numba cache key: this file, the kernels and the tables."""
    h = hashlib.sha256(np.ascontiguousarray(_universal.HORNER).tobytes())
    for path in (Path(_nk.__file__), Path(_weight.__file__), Path(__file__)):
        h.update(path.read_bytes())
    return int.from_bytes(h.digest()[:7], "big")


_CACHE_VERSION = _cache_version()


class WeightedTipOp(Op):
    """(F, dF/dA, dF/dB) of the weighted relative tip deflection, elementwise.

    Inputs A and B: float64 tensors of one shape (see :func:`weighted_deflection`,
    which broadcasts them). Only F is differentiable; its gradient uses the other
    two outputs, which have none of their own.

    Examples
    --------
    >>> import numpy as np
    >>> f, fa, fb = WeightedTipOp()(np.array([1.0]), np.array([0.0]))
    >>> round(float(f.eval()[0] * 3 * np.pi), 12)
    1.0
    """

    __props__ = ("law",)

    def __init__(self, law: str = "comer"):
        self.law = check_law(law)

    def make_node(self, a, b):
        """Two float64 inputs of one type, three outputs of that type."""
        a = pt.cast(pt.as_tensor_variable(a), "float64")
        b = pt.cast(pt.as_tensor_variable(b), "float64")
        if a.type.ndim != b.type.ndim:
            raise ValueError(
                f"A and B must have the same ndim, got {a.type.ndim} and {b.type.ndim}"
            )
        return Apply(self, [a, b], [a.type(), a.type(), a.type()])

    def infer_shape(self, node, input_shapes):
        """Elementwise: every output has the first input's shape."""
        return [input_shapes[0]] * 3

    def perform(self, node, inputs, output_storage):
        """Evaluate with the compiled scalar kernel (C/"cvm" and "py" linkers)."""
        a, b = (np.asarray(v, dtype=np.float64) for v in inputs)
        if a.shape != b.shape:
            raise ValueError(f"A and B must have one shape, got {a.shape} and {b.shape}")
        outs = _loop(a.reshape(-1), b.reshape(-1), *_tables(self.law))
        for k in range(3):
            output_storage[k][0] = outs[k].reshape(a.shape)

    def pullback(self, inputs, outputs, cotangents):
        """``gF * dF/dA``, ``gF * dF/dB``; the derivative outputs are not differentiable."""
        g_f, g_a, g_b = cotangents
        for g in (g_a, g_b):
            if not isinstance(g.type, DisconnectedType):
                return [
                    grad_not_implemented(self, i, inputs[i], "no second derivatives")
                    for i in range(2)
                ]
        if isinstance(g_f.type, DisconnectedType):
            return [disconnected_type(), disconnected_type()]
        return [g_f * outputs[1], g_f * outputs[2]]

    def connection_pattern(self, node):
        """Every output depends on both inputs."""
        return [[True, True, True], [True, True, True]]

    def __str__(self):
        return f"{type(self).__name__}{{{self.law}}}"


@register_funcify_default_op_cache_key(WeightedTipOp)
def _numba_funcify_weighted(op, node=None, **kwargs):
    tables = _tables(op.law)
    ch, cg, cpc, mhg, mpc, pu, pv, ux, uw, vx, vw, pcu = tables

    @numba.njit(fastmath={"contract", "nsz"}, no_cpython_wrapper=True, no_cfunc_wrapper=True)
    def weighted_tip_op(a, b):
        fa = np.ascontiguousarray(a).reshape(-1)
        fb = np.ascontiguousarray(b).reshape(-1)
        f, da, db = _loop(fa, fb, ch, cg, cpc, mhg, mpc, pu, pv, ux, uw, vx, vw, pcu)
        return f.reshape(a.shape), da.reshape(a.shape), db.reshape(a.shape)

    return weighted_tip_op, _CACHE_VERSION


def weighted_deflection(a, b, law: str = "comer"):
    """F(A, B) of the module docstring as a PyTensor tensor (A, B broadcast), differentiable once.

    The relative tip deflection is then y(Q, w) - y(0, w) = p L^2 / (E t) F(A, B).
    """
    a, b = pt.broadcast_arrays(pt.as_tensor_variable(a), pt.as_tensor_variable(b))
    return WeightedTipOp(law)(a, b)[0]
