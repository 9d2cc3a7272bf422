"""Compiled kernels for the fast evaluator (optional: numba is not required).

The loops are written branch-free with the polynomial degree fixed at compile
time, so LLVM unrolls the Horner recurrence and vectorises across elements
(SIMD), and ``prange`` spreads the elements over the cores. Kernels compile
on first use and are cached on disk. The numpy path in :mod:`.universal`
computes the same numbers; a test checks that they agree to rounding.
"""

from __future__ import annotations

import math
import types

import numba
import numpy as np

from .universal import DEGREE, NPIECES, PI_HI, PI_LO, U_SCALE, V_SCALE, XI_SPLIT

__all__ = ["inverse", "tip", "universal", "weighted_tip"]

_HALF_PI = 0.5 * PI_HI
_LO = PI_LO
_DEG = DEGREE
_NP = NPIECES
_FLAGS = {"contract", "nsz"}  # FMA contraction and signed zeros only: inf and nan are kept
# Numba keys its disk cache by source file but pickles this module's name into it. Cache only
# under the installed name: an import of this file as ``forward._numba_kernels`` (from the
# repository root, or by doctest collection) would otherwise write entries that make every
# later ``evertcal.forward`` process fail with "No module named 'forward'".
_CACHE = __name__ == "evertcal.forward._numba_kernels"
_opts = {"cache": _CACHE, "fastmath": _FLAGS, "error_model": "numpy", "nogil": True}


@numba.njit(inline="always", **_opts)
def _eval(a, coef, mode, below, beyond):
    """One universal function at |xi| = a; ``coef`` is [k, side * NPIECES + piece].

    mode: how the collapse-side table relates to the value (see universal.MODES).
    """
    near = a >= XI_SPLIT
    arg = (PI_HI - a) + _LO if near else (a - _HALF_PI) - 0.5 * _LO
    w = math.sqrt(max(arg, 0.0))
    s = w * (V_SCALE if near else U_SCALE)
    i = min(int(s), _NP - 1)
    t = 2.0 * (s - i) - 1.0
    col = i + (_NP if near else 0)
    acc = coef[_DEG, col]
    for k in range(_DEG - 1, -1, -1):
        acc = acc * t + coef[k, col]
    iw = 1.0 / w
    if mode == 0:  # value = table / v
        f = acc * iw
    elif mode == 1:  # value = table
        f = acc
    elif mode == 2:  # value = table / v^3
        f = acc * (iw * iw * iw)
    else:  # value = pi - v * table (the wrinkle angle)
        f = PI_HI - acc * w
    # h, g and pi c are >= 1 and theta0 >= 0 (their values below wrinkling): the bound
    # removes a 1-ulp dip of the table at onset and keeps every function monotone there
    r = max(f if near else acc, below)
    r = below if a <= _HALF_PI else r
    return beyond if a >= PI_HI else r


def _universal_kernel_py(xi, coef, mode, below, beyond, out):
    for j in numba.prange(xi.shape[0]):
        out[j] = _eval(abs(xi[j]), coef, mode, below, beyond)


# Each loop compiles twice: threaded for large arrays, serial below PARALLEL_MIN elements,
# where waking the thread pool costs more than the work (and stalls on a loaded machine).
PARALLEL_MIN = 20_000


def _serial(fn):
    """A serial twin of a loop, under its own name so the two disk-cache entries differ."""
    name = fn.__name__.removesuffix("_py") + "_serial"
    twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    return numba.njit(**_opts)(twin)


_universal_kernel = numba.njit(parallel=True, **_opts)(_universal_kernel_py)
_universal_kernel_serial = _serial(_universal_kernel_py)


def universal(xi: np.ndarray, coef: np.ndarray, mode: int, below: float, beyond: float):
    """Evaluate one tabulated universal function at float64 ``xi`` (any shape)."""
    flat = np.ascontiguousarray(xi).reshape(-1)
    out = np.empty_like(flat)
    kernel = _universal_kernel if flat.size >= PARALLEL_MIN else _universal_kernel_serial
    kernel(flat, coef, mode, below, beyond, out)
    return out.reshape(xi.shape)


def _tip_kernel_py(Q, L, p, R, t, E, sQ, sL, sp, sR, st, sE, coef, mode, power, out):
    # power 3: tip deflection Q L^3 / (3 pi E t R^3) h(xi_L)
    # power 2: tip slope Q L^2 / (2 pi E t R^3) g(xi_L)
    for j in numba.prange(out.shape[0]):
        q = Q[j * sQ]
        r = R[j * sR]
        lr = L[j * sL] / r
        xi = (q / p[j * sp]) * lr / (r * r)
        f = _eval(abs(xi), coef, mode, 1.0, math.inf)
        if power == 3:
            y = (q / E[j * sE]) * (lr * lr * lr) / (3.0 * math.pi * t[j * st]) * f
        else:
            y = (q / E[j * sE]) * (lr * lr) / (2.0 * math.pi * t[j * st] * r) * f
        if abs(xi) >= PI_HI:  # collapse: +-inf, also when q / E underflows (0 * inf)
            y = math.copysign(math.inf, q)
        out[j] = 0.0 if q == 0.0 else y


def _tip_kernel_contiguous_py(Q, L, p, R, t, E, coef, mode, power, out):
    # the same as _tip_kernel with unit strides, which LLVM can vectorise
    for j in numba.prange(out.shape[0]):
        q = Q[j]
        r = R[j]
        lr = L[j] / r
        xi = (q / p[j]) * lr / (r * r)
        f = _eval(abs(xi), coef, mode, 1.0, math.inf)
        if power == 3:
            y = (q / E[j]) * (lr * lr * lr) / (3.0 * math.pi * t[j]) * f
        else:
            y = (q / E[j]) * (lr * lr) / (2.0 * math.pi * t[j] * r) * f
        if abs(xi) >= PI_HI:  # collapse: +-inf, also when q / E underflows (0 * inf)
            y = math.copysign(math.inf, q)
        out[j] = 0.0 if q == 0.0 else y


_tip_kernel = numba.njit(parallel=True, **_opts)(_tip_kernel_py)
_tip_kernel_serial = _serial(_tip_kernel_py)
_tip_kernel_contiguous = numba.njit(parallel=True, **_opts)(_tip_kernel_contiguous_py)
_tip_kernel_contiguous_serial = _serial(_tip_kernel_contiguous_py)


def _inverse_kernel_py(
    y, L, p, R, t, E, sy, sL, sp, sR, st, sE, onset, collapse, r1, w0, w1, f_split, out
):
    # Q from a tip deflection: F = 3 pi E t y / (p L^2) = xi h(xi), xi from the inverse
    # tables (onset side in r = sqrt(F - pi/2), collapse side in w = 1 / F), Q = xi p R^3 / L
    for j in numba.prange(out.shape[0]):
        yv = y[j * sy]
        lv = L[j * sL]
        pv = p[j * sp]
        rv = R[j * sR]
        f = 3.0 * math.pi * (E[j * sE] / pv) * t[j * st] * (yv / lv) / lv
        a = abs(f)
        big = not a < 1e300  # infinite deflection (or overflow): the load saturates
        ae = 1e300 if big else a
        r = math.sqrt(max(ae - _HALF_PI, 0.0))
        s = min(r * (_NP / r1), float(_NP))  # clamped before int(): no overflow for huge F
        i = min(int(s), _NP - 1)
        tt = 2.0 * (s - i) - 1.0
        u = onset[_DEG, i]
        for k in range(_DEG - 1, -1, -1):
            u = u * tt + onset[k, i]
        w = min(max(1.0 / max(ae, 1e-300), w0), w1)
        s2 = min((w - w0) * (_NP / (w1 - w0)), float(_NP))
        i2 = min(int(s2), _NP - 1)
        t2 = 2.0 * (s2 - i2) - 1.0
        v = collapse[_DEG, i2]
        for k in range(_DEG - 1, -1, -1):
            v = v * t2 + collapse[k, i2]
        xi = _HALF_PI + u * u if ae < f_split else (PI_HI - v * v) + _LO
        xi = ae if ae <= _HALF_PI else xi
        xi = PI_HI if (big or ae * w0 >= 1.0) else xi
        out[j] = math.copysign(xi, f) * (pv / lv) * rv * rv * rv


_inverse_kernel = numba.njit(parallel=True, **_opts)(_inverse_kernel_py)
_inverse_kernel_serial = _serial(_inverse_kernel_py)


def inverse(y, L, p, R, t, E, onset, collapse, r1, w0, w1, f_split) -> np.ndarray:
    """Load from tip deflection over broadcast SI inputs (see :mod:`.inverse`)."""
    if onset.shape[0] != _DEG + 1 or collapse.shape[0] != _DEG + 1:
        raise ValueError("inverse tables must have the forward tables' degree")
    flats, strides, shape = flat_broadcast(y, L, p, R, t, E)
    out = np.empty(math.prod(shape))
    kernel = _inverse_kernel if out.size >= PARALLEL_MIN else _inverse_kernel_serial
    kernel(*flats, *strides, onset, collapse, r1, w0, w1, f_split, out)
    return out.reshape(shape)


def flat_broadcast(*arrays: np.ndarray):
    """1-D views of broadcast inputs with a stride of 0 (scalar) or 1 (full), and the shape."""
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    flats, strides = [], []
    for a in arrays:
        if a.size == 1:
            flats.append(a.reshape(1))
            strides.append(0)
        else:
            b = a if a.shape == shape else np.broadcast_to(a, shape)
            flats.append(np.ascontiguousarray(b).reshape(-1))
            strides.append(1)
    return flats, strides, shape


def tip(Q, L, p, R, t, E, coef: np.ndarray, mode: int, power: int) -> np.ndarray:
    """Tip deflection (``power = 3``) or tip slope (``power = 2``) over broadcast SI inputs."""
    flats, strides, shape = flat_broadcast(Q, L, p, R, t, E)
    out = np.empty(math.prod(shape))
    big = out.size >= PARALLEL_MIN
    if all(strides) or out.size == 1:
        kernel = _tip_kernel_contiguous if big else _tip_kernel_contiguous_serial
        kernel(*flats, coef, mode, power, out)
    else:
        kernel = _tip_kernel if big else _tip_kernel_serial
        kernel(*flats, *strides, coef, mode, power, out)
    return out.reshape(shape)


# --------------------------------------------------------------------------- self-weight
# The twin of forward/weight.py's numpy path for the tip deflection and the tip slope; the
# equations are in that module's docstring.

_SPLIT_UV = math.sqrt(math.pi / 4)
# the truncated curvature tables' degrees (forward/weight.py DEGREE_U, DEGREE_V), fixed at
# compile time so that the Horner loops unroll; weighted_tip checks the tables' shapes
DEGREE_U, DEGREE_V = 10, 8


@numba.njit(inline="always", **_opts)
def _table_u(z, coef):
    s = z * U_SCALE
    i = min(int(s), _NP - 1)
    t = 2.0 * (s - i) - 1.0
    acc = coef[DEGREE_U, i]
    for k in range(DEGREE_U - 1, -1, -1):
        acc = acc * t + coef[k, i]
    return acc


@numba.njit(inline="always", **_opts)
def _table_v(z, coef):
    s = z * V_SCALE
    i = min(int(s), _NP - 1)
    t = 2.0 * (s - i) - 1.0
    acc = coef[DEGREE_V, i]
    for k in range(DEGREE_V - 1, -1, -1):
        acc = acc * t + coef[k, i]
    return acc


@numba.njit(inline="always", **_opts)
def _phi_at(xi, A, B, is_tip):
    D = math.sqrt(A * A + 4.0 * B * xi)
    return 2.0 * xi / ((A + D) * D) if is_tip else 1.0 / D


@numba.njit(**_opts)
def _nonlinear(
    A, B, xil, coef_h, coef_g, pc_u, pc_v, mode_hg, mode_pc, ux, uw, vx, vw, pcu, is_tip
):
    """N of the tip deflection or tip slope, over the wrinkled range [pi/2, xil].

    ``pcu``: pi c - 1 at the onset-side nodes of the full interval u in [0, sqrt(pi/4)],
    which is the onset side's interval whenever xil > 3 pi / 4.
    """
    D = math.sqrt(A * A + 4.0 * B * math.pi)
    r = 2.0 * math.pi / (A + D)
    d3 = D * D * D
    if is_tip:
        fp = r / D
        dp = 1.0 / (D * D) - 2.0 * B * r / d3
    else:
        fp = 1.0 / D
        dp = -2.0 * B / d3
    h = _eval(xil, coef_h, mode_hg, 1.0, math.inf)
    g = _eval(xil, coef_g, mode_hg, 1.0, math.inf)
    i1 = (g - 1.0) * xil * xil / (2.0 * math.pi)
    i2 = (h - 1.0) * xil * xil * xil / (3.0 * math.pi)
    total = fp * i1 + dp * (i2 - math.pi * i1)
    full = xil > XI_SPLIT
    half = 0.5 * _SPLIT_UV if full else 0.5 * math.sqrt(xil - _HALF_PI)
    acc = 0.0
    for j in range(ux.shape[0]):
        u = half + half * ux[j]
        xi = _HALF_PI + u * u
        rho = _phi_at(xi, A, B, is_tip) - fp + dp * (math.pi - xi)
        pcm1 = pcu[j] if full else _table_u(u, pc_u) - 1.0
        acc += uw[j] * xi * pcm1 * rho * (2.0 * u)
    total += half * acc / math.pi
    if full:
        vb = math.sqrt((PI_HI - xil) + _LO)
        half = 0.5 * (_SPLIT_UV - vb)
        acc = 0.0
        for j in range(vx.shape[0]):
            v = vb + half + half * vx[j]
            v2 = v * v
            xi = PI_HI - v2
            tv = _table_v(v, pc_v)
            rho = _phi_at(xi, A, B, is_tip) - fp + dp * v2
            # (pi c - 1) 2 v with pi c = tv / v^3 (eq. 1) or tv / v (eq. 8), one division
            f = 2.0 * (tv - v2 * v) / v2 if mode_pc == 2 else 2.0 * (tv - v)
            acc += vw[j] * xi * f * rho
        total += half * acc / math.pi
    return total


def _weighted_kernel_py(
    Q, w, L, p, R, t, E, sQ, sw, sL, sp, sR, st, sE,
    coef_h, coef_g, pc_u, pc_v, mode_hg, mode_pc, ux, uw, vx, vw, pcu, is_tip, relative, out,
):  # fmt: skip
    for j in numba.prange(out.shape[0]):
        q = Q[j * sQ]
        r = R[j * sR]
        lv = L[j * sL]
        pv = p[j * sp]
        lr = lv / r
        A = (q / pv) * lr / (r * r)
        B = 0.5 * (w[j * sw] / pv) * lr * lr / r
        xil = A + B
        scale = (pv / E[j * sE]) * lv / t[j * st]
        if is_tip:
            scale *= lv
            lin = A / (3.0 * math.pi) if relative else (A / 3.0 + B / 4.0) / math.pi
        else:
            lin = A / (2.0 * math.pi) if relative else (A / 2.0 + B / 3.0) / math.pi
        nl = 0.0
        if xil > _HALF_PI and xil < PI_HI:
            nl = _nonlinear(
                A, B, xil, coef_h, coef_g, pc_u, pc_v, mode_hg, mode_pc, ux, uw, vx, vw, pcu, is_tip
            )
        if relative and B > _HALF_PI and B < PI_HI:
            if is_tip:  # under w alone phi is constant: N = dI_1 / (2 B)
                nl -= (_eval(B, coef_g, mode_hg, 1.0, math.inf) - 1.0) * B / (4.0 * math.pi)
            else:
                nl -= _nonlinear(
                    0.0,
                    B,
                    B,
                    coef_h,
                    coef_g,
                    pc_u,
                    pc_v,
                    mode_hg,
                    mode_pc,
                    ux,
                    uw,
                    vx,
                    vw,
                    pcu,
                    is_tip,
                )
        y = scale * (lin + nl)
        if xil >= PI_HI:
            y = math.inf
        out[j] = 0.0 if (relative and q == 0.0) else y


_weighted_kernel = numba.njit(parallel=True, **_opts)(_weighted_kernel_py)
_weighted_kernel_serial = _serial(_weighted_kernel_py)


def weighted_tip(
    Q,
    w,
    L,
    p,
    R,
    t,
    E,
    coef_h,
    coef_g,
    pc_u,
    pc_v,
    mode_hg,
    mode_pc,
    ux,
    uw,
    vx,
    vw,
    pcu,
    is_tip,
    relative,
) -> np.ndarray:
    """Tip deflection or tip slope under a tip load and self-weight (see forward/weight.py)."""
    if pc_u.shape[0] != DEGREE_U + 1 or pc_v.shape[0] != DEGREE_V + 1:
        raise ValueError("the truncated curvature tables must have DEGREE_U and DEGREE_V")
    flats, strides, shape = flat_broadcast(Q, w, L, p, R, t, E)
    out = np.empty(math.prod(shape))
    kernel = _weighted_kernel if out.size >= PARALLEL_MIN else _weighted_kernel_serial
    kernel(
        *flats, *strides, coef_h, coef_g, pc_u, pc_v, mode_hg, mode_pc, ux, uw, vx, vw, pcu,
        bool(is_tip), bool(relative), out,
    )  # fmt: skip
    return out.reshape(shape)
