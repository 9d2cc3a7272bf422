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

A marker's deflection along the tube (``quantity="profile"``, a third input r0 =
x0 / L) is the same construction over the marker's span; its kernel and equations are
in :mod:`evertcal.calib.weight_profile`.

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

__all__ = [
    "QUANTITIES",
    "WeightedTipOp",
    "weighted_deflection",
    "weighted_profile",
    "weighted_slope",
]

QUANTITIES = ("tip", "slope", "profile")
"""What the Op gives: the tip deflection's F (default), the tip slope's G or a marker's P."""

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
def _pw(r, k):
    """R ** k for a small integer k >= 0 (0 for a negative k: its factor vanishes)."""
    if k < 0:
        return 0.0
    out = 1.0
    for _ in range(k):
        out *= r
    return out


@numba.njit(inline="always", **_OPTS)
def _phi(k, r, B, D):
    """phi_k = d(r^k / D)/dm = k r^(k-1) / D^2 - 2 B r^k / D^3."""
    return k * _pw(r, k - 1) / (D * D) - 2.0 * B * _pw(r, k) / (D * D * D)


@numba.njit(inline="always", **_OPTS)
def _dphi(k, r, B, D):
    """phi_k' = k (k-1) r^(k-2) / D^3 - 6 k B r^(k-1) / D^4 + 12 B^2 r^k / D^5."""
    d3 = D * D * D
    return (
        k * (k - 1) * _pw(r, k - 2) / d3
        - 6.0 * k * B * _pw(r, k - 1) / (d3 * D)
        + 12.0 * B * B * _pw(r, k) / (d3 * D * D)
    )


@numba.njit(inline="always", **_OPTS)
def _phis(n, xi, A, B):
    """(r^n / D, phi_(n+1), phi_(n+2)) at m = xi: the value's and the two derivatives'."""
    D = math.sqrt(A * A + 4.0 * B * xi)
    r = 2.0 * xi / (A + D)
    return _pw(r, n) / D, _phi(n + 1, r, B, D), _phi(n + 2, r, B, D)


@numba.njit(**_OPTS)
def _integrals(n, A, B, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu):
    """(N, K_1, K_2, kappa(xi_L) / (A + 2B)) for A + B > pi/2 (module docstring).

    N = integral kappa(m) r^n / D dm and K_j = integral kappa(m) phi_(n+j) dm over the
    wrinkled range m in (pi/2, xi_L): n = 1 the tip deflection's, n = 0 the slope's.
    """
    xil = A + B
    # Taylor data of the three phis at m = pi
    D = math.sqrt(A * A + 4.0 * B * math.pi)
    r = 2.0 * math.pi / (A + D)
    fp0, dp0 = _pw(r, n) / D, _phi(n, r, B, D)
    fp1, dp1 = _phi(n + 1, r, B, D), _dphi(n + 1, r, B, D)
    fp2, dp2 = _phi(n + 2, r, B, D), _dphi(n + 2, r, B, D)
    h = _eval(xil, coef_h, mode_hg, 1.0, math.inf)
    g = _eval(xil, coef_g, mode_hg, 1.0, math.inf)
    pc = _eval(xil, coef_pc, mode_pc, 1.0, math.inf)
    i1 = (g - 1.0) * xil * xil / (2.0 * math.pi)
    i2 = (h - 1.0) * xil * xil * xil / (3.0 * math.pi)
    j0 = fp0 * i1 + dp0 * (i2 - math.pi * i1)
    j1 = fp1 * i1 + dp1 * (i2 - math.pi * i1)
    j2 = fp2 * i1 + dp2 * (i2 - math.pi * i1)
    full = xil > _SPLIT
    half = 0.5 * _SPLIT_UV if full else 0.5 * math.sqrt(xil - _HALF_PI)
    a0 = a1 = a2 = 0.0
    for j in range(ux.shape[0]):
        u = half + half * ux[j]
        xi = _HALF_PI + u * u
        q0, q1, q2 = _phis(n, xi, A, B)
        pcm1 = pcu[j] if full else _table_u(u, pc_u) - 1.0
        k = uw[j] * xi * pcm1 * (2.0 * u)
        s = math.pi - xi
        a0 += k * (q0 - fp0 + dp0 * s)
        a1 += k * (q1 - fp1 + dp1 * s)
        a2 += k * (q2 - fp2 + dp2 * s)
    j0 += half * a0 / math.pi
    j1 += half * a1 / math.pi
    j2 += half * a2 / math.pi
    if full:
        vb = math.sqrt((_PI - xil) + _LO)
        half = 0.5 * (_SPLIT_UV - vb)
        a0 = a1 = a2 = 0.0
        for j in range(vx.shape[0]):
            v = vb + half + half * vx[j]
            v2 = v * v
            xi = _PI - v2
            tv = _table_v(v, pc_v)
            q0, q1, q2 = _phis(n, xi, A, B)
            fv = 2.0 * (tv - v2 * v) / v2 if mode_pc == 2 else 2.0 * (tv - v)
            k = vw[j] * xi * fv
            a0 += k * (q0 - fp0 + dp0 * v2)
            a1 += k * (q1 - fp1 + dp1 * v2)
            a2 += k * (q2 - fp2 + dp2 * v2)
        j0 += half * a0 / math.pi
        j1 += half * a1 / math.pi
        j2 += half * a2 / math.pi
    return j0, j1, j2, xil * (pc - 1.0) / math.pi / (A + 2.0 * B)


@numba.njit(**_OPTS)
def _point(n, A, B, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu):
    """(F, dF/dA, dF/dB) at one (A, B) >= 0 with A + B < pi (module docstring).

    n = 1: the tip deflection's F; n = 0: the tip slope's G.
    """
    inv = 1.0 / (3.0 * math.pi) if n == 1 else 1.0 / (2.0 * math.pi)
    xil = A + B
    f = A * inv
    fa = inv
    fb = 0.0
    if xil > _HALF_PI:
        j0, j1, j2, kl = _integrals(
            n, A, B, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
        )
        f += j0
        fa += kl - j1
        fb += kl - j2
        if B == 0.0:  # the weightless model's closed forms, from the same tables
            pc = _eval(xil, coef_pc, mode_pc, 1.0, math.inf)
            if n == 1:
                h = _eval(xil, coef_h, mode_hg, 1.0, math.inf)
                f = A * h * inv
                fa = (3.0 * pc - 2.0 * h) * inv
            else:
                g = _eval(xil, coef_g, mode_hg, 1.0, math.inf)
                f = A * g * inv
                fa = (2.0 * pc - g) * inv
    if B > _HALF_PI:  # the sag's wrinkled part N(0, B), subtracted: from the unloaded state
        if n == 1:  # N(0, B) = (g(B) - 1) B / (4 pi)
            gb = _eval(B, coef_g, mode_hg, 1.0, math.inf)
            pcb = _eval(B, coef_pc, mode_pc, 1.0, math.inf)
            f -= (gb - 1.0) * B / (4.0 * math.pi)
            fb -= (2.0 * pcb - gb - 1.0) / (4.0 * math.pi)
        else:  # no closed form for the slope's: the same integrals at A = 0
            s0, _, s2, sl = _integrals(
                0, 0.0, B, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx,
                vw, pcu,
            )  # fmt: skip
            f -= s0
            fb -= sl - s2
    if A == 0.0:
        f = 0.0
    return f, fa, fb


# The loop the C and "py" linkers call (perform) is cached on disk, as in
# evertcal.forward._numba_kernels, only under the installed module name.
@numba.njit(cache=__name__ == "evertcal.calib.weight_ops", **_OPTS)
def _loop(n, a, b, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu):
    """(F, dF/dA, dF/dB) over flat arrays ``a``, ``b`` of one length (n: :func:`_point`)."""
    size = a.shape[0]
    f = np.empty(size)
    fa = np.empty(size)
    fb = np.empty(size)
    for j in range(size):
        x, y = a[j], b[j]
        if math.isnan(x) or math.isnan(y):
            f[j] = fa[j] = fb[j] = math.nan
        elif x + y >= _PI:
            f[j] = fa[j] = fb[j] = math.inf
        else:
            f[j], fa[j], fb[j] = _point(
                n, x, y, coef_h, coef_g, coef_pc, mode_hg, mode_pc, pc_u, pc_v, ux, uw, vx, vw, pcu
            )
    return f, fa, fb


def _cache_version() -> int:
    """Salt of PyTensor's numba cache key: this file, the kernels and the tables."""
    h = hashlib.sha256(np.ascontiguousarray(_universal.HORNER).tobytes())
    here = Path(__file__)
    for path in (
        Path(_nk.__file__),
        Path(_weight.__file__),
        here,
        here.with_name("weight_profile.py"),
    ):
        h.update(path.read_bytes())
    return int.from_bytes(h.digest()[:7], "big")


_CACHE_VERSION = _cache_version()


class WeightedTipOp(Op):
    """(F, dF/dA, dF/dB) of the weighted relative tip deflection, elementwise.

    Inputs A and B: float64 tensors of one shape (see :func:`weighted_deflection`,
    which broadcasts them); with ``quantity="profile"`` a third, r0 = x0 / L, the
    markers' positions from the tip (:func:`weighted_profile`). Only F is
    differentiable, and only in A and B; its gradient uses the other two outputs,
    which have none of their own.

    Examples
    --------
    >>> import numpy as np
    >>> f, fa, fb = WeightedTipOp()(np.array([1.0]), np.array([0.0]))
    >>> round(float(f.eval()[0] * 3 * np.pi), 12)
    1.0
    """

    __props__ = ("law", "quantity")

    def __init__(self, law: str = "comer", quantity: str = "tip"):
        self.law = check_law(law)
        if quantity not in QUANTITIES:
            raise ValueError(f"quantity must be one of {QUANTITIES}, got {quantity!r}")
        self.quantity = quantity
        self.n = {"tip": 1, "slope": 0, "profile": -1}[quantity]
        self.n_inputs = 3 if quantity == "profile" else 2

    def make_node(self, *inputs):
        """Two (three for a profile) float64 inputs of one type, three outputs of that type."""
        if len(inputs) != self.n_inputs:
            raise ValueError(
                f"quantity {self.quantity!r} takes {self.n_inputs} inputs "
                f"({'A, B, r0' if self.n_inputs == 3 else 'A, B'}), got {len(inputs)}"
            )
        ins = [pt.cast(pt.as_tensor_variable(v), "float64") for v in inputs]
        if len({v.type.ndim for v in ins}) != 1:
            raise ValueError(
                f"A, B (and r0) must have the same ndim, got {[v.type.ndim for v in ins]}"
            )
        a = ins[0]
        return Apply(self, ins, [a.type(), a.type(), a.type()])

    def infer_shape(self, node, input_shapes):
        """Elementwise: every output has the first input's shape."""
        return [input_shapes[0]] * 3

    def perform(self, node, inputs, output_storage):
        """Evaluate with the compiled scalar kernel (C/"cvm" and "py" linkers)."""
        arrs = [np.asarray(v, dtype=np.float64) for v in inputs]
        a = arrs[0]
        if any(v.shape != a.shape for v in arrs):
            raise ValueError(f"A, B (and r0) must have one shape, got {[v.shape for v in arrs]}")
        flat = [v.reshape(-1) for v in arrs]
        if self.quantity == "profile":
            from .weight_profile import _profile_loop

            outs = _profile_loop(*flat, *_tables(self.law))
        else:
            outs = _loop(self.n, *flat, *_tables(self.law))
        for k in range(3):
            output_storage[k][0] = outs[k].reshape(a.shape)

    def pullback(self, inputs, outputs, cotangents):
        """``gF * dF/dA``, ``gF * dF/dB``; the derivative outputs are not differentiable."""
        g_f, g_a, g_b = cotangents
        for g in (g_a, g_b):
            if not isinstance(g.type, DisconnectedType):
                return [
                    grad_not_implemented(self, i, inputs[i], "no second derivatives")
                    for i in range(len(inputs))
                ]
        if isinstance(g_f.type, DisconnectedType):
            return [disconnected_type() for _ in inputs]
        out = [g_f * outputs[1], g_f * outputs[2]]
        if len(inputs) == 3:  # the marker's position is data
            out.append(grad_not_implemented(self, 2, inputs[2], "r0 (a marker position) is data"))
        return out

    def connection_pattern(self, node):
        """Every output depends on every input."""
        return [[True, True, True] for _ in node.inputs]

    def __str__(self):
        return f"{type(self).__name__}{{{self.law}, {self.quantity}}}"


@register_funcify_default_op_cache_key(WeightedTipOp)
def _numba_funcify_weighted(op, node=None, **kwargs):
    tables = _tables(op.law)
    ch, cg, cpc, mhg, mpc, pu, pv, ux, uw, vx, vw, pcu = tables
    n = op.n

    if op.quantity == "profile":
        from .weight_profile import _profile_loop

        @numba.njit(fastmath={"contract", "nsz"}, no_cpython_wrapper=True, no_cfunc_wrapper=True)
        def weighted_profile_op(a, b, c):
            fa = np.ascontiguousarray(a).reshape(-1)
            fb = np.ascontiguousarray(b).reshape(-1)
            fc = np.ascontiguousarray(c).reshape(-1)
            f, da, db = _profile_loop(
                fa, fb, fc, ch, cg, cpc, mhg, mpc, pu, pv, ux, uw, vx, vw, pcu
            )
            return f.reshape(a.shape), da.reshape(a.shape), db.reshape(a.shape)

        return weighted_profile_op, _CACHE_VERSION

    @numba.njit(fastmath={"contract", "nsz"}, no_cpython_wrapper=True, no_cfunc_wrapper=True)
    def weighted_tip_op(a, b):
        fa = np.ascontiguousarray(a).reshape(-1)
        fb = np.ascontiguousarray(b).reshape(-1)
        f, da, db = _loop(n, fa, fb, ch, cg, cpc, mhg, mpc, pu, pv, ux, uw, vx, vw, pcu)
        return f.reshape(a.shape), da.reshape(a.shape), db.reshape(a.shape)

    return weighted_tip_op, _CACHE_VERSION


def weighted_profile(a, b, r0, law: str = "comer"):
    """P(A, B, r0) of the module docstring as a PyTensor tensor (broadcast), differentiable once.

    A marker at x0 = r0 L from the tip is then y(x0; Q, w) - y(x0; 0, w) = p L^2 / (E t) P;
    the gradient is in A and B (r0 is data).
    """
    a, b, c = pt.broadcast_arrays(*(pt.as_tensor_variable(v) for v in (a, b, r0)))
    return WeightedTipOp(law, "profile")(a, b, c)[0]


def weighted_slope(a, b, law: str = "comer"):
    """G(A, B) of the module docstring as a PyTensor tensor (A, B broadcast), differentiable once.

    The relative tip slope is then slope(Q, w) - slope(0, w) = p L / (E t) G(A, B).
    """
    a, b = pt.broadcast_arrays(pt.as_tensor_variable(a), pt.as_tensor_variable(b))
    return WeightedTipOp(law, "slope")(a, b)[0]


def weighted_deflection(a, b, law: str = "comer"):
    """F(A, B) of the module docstring as a PyTensor tensor (A, B broadcast), differentiable once.

    The relative tip deflection is then y(Q, w) - y(0, w) = p L^2 / (E t) F(A, B).
    """
    a, b = pt.broadcast_arrays(pt.as_tensor_variable(a), pt.as_tensor_variable(b))
    return WeightedTipOp(law)(a, b)[0]
