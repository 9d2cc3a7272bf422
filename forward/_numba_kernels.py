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

__all__ = ["tip", "universal"]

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
    r = f if near else acc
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
