"""Compiled summaries over posterior draws: mean and quantiles per condition.

The numba kernel selects the order statistics each quantile needs (Floyd-Rivest
selection, no full sort) and interpolates them by numpy's linear method, with
+inf kept; without numba the same numbers come from ``numpy.partition`` and
:func:`evertcal.calib.draws.interpolate`. :func:`map_tasks` runs chunks of
work in threads, each with single-threaded kernels.

Depends on :mod:`evertcal.forward` (its numba switch) and numpy only.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..forward import universal as _fw_universal
from .draws import QUANTILES, interpolate, positions

__all__ = ["map_tasks", "summarise"]

# --------------------------------------------------------------------------- compiled kernels

_numba = None
if _fw_universal._numba is not None:  # forward's switch (EVERTCAL_NO_NUMBA) applies here too
    try:
        import numba as _numba
    except ImportError:  # forward found numba, so this does not happen
        _numba = None

if _numba is not None:
    import types

    # as in evertcal.forward._numba_kernels: inf and nan kept, disk cache only under the
    # installed module name
    _OPTS = {
        "cache": __name__ == "evertcal.calib.kernels",
        "fastmath": {"contract", "nsz"},
        "error_model": "numpy",
        "nogil": True,
    }
    _PARALLEL_MIN = 20_000  # below this, waking the thread pool costs more than the work

    def _twins(fn):
        """A threaded and a serial compiled version of a loop, with distinct cache names."""
        name = fn.__name__.removesuffix("_py") + "_serial"
        twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__)
        twin.__qualname__ = name
        return _numba.njit(parallel=True, **_OPTS)(fn), _numba.njit(**_OPTS)(twin)

    @_numba.njit(**_OPTS)
    def _select(a, left, right, k):
        """Floyd-Rivest selection: a[k] becomes the k-th smallest of a[left:right + 1].

        Afterwards a[left:k] <= a[k] <= a[k + 1:right + 1]. About n + min(k, n - k)
        comparisons, against some 3 n for a median-of-three quickselect. The algorithm's
        recursion (a selection in a sample range first, for a good pivot) runs on an
        explicit stack: numba cannot cache recursive functions.
        """
        lefts = np.empty(64, dtype=np.int64)
        rights = np.empty(64, dtype=np.int64)
        sampled = np.zeros(64, dtype=np.bool_)
        depth = 0
        lefts[0], rights[0] = left, right
        while depth >= 0:
            left, right = lefts[depth], rights[depth]
            if right <= left:
                depth -= 1
                continue
            if right - left > 600 and not sampled[depth]:
                sampled[depth] = True
                n = right - left + 1
                i = k - left + 1
                z = math.log(n)
                s = 0.5 * math.exp(2.0 * z / 3.0)
                sd = 0.5 * math.sqrt(z * s * (n - s) / n) * (1.0 if 2 * i >= n else -1.0)
                depth += 1
                lefts[depth] = max(left, int(k - i * s / n + sd))
                rights[depth] = min(right, int(k + (n - i) * s / n + sd))
                sampled[depth] = False
                continue
            sampled[depth] = False
            t = a[k]
            i, j = left, right
            a[left], a[k] = a[k], a[left]
            if a[right] > t:
                a[right], a[left] = a[left], a[right]
            while i < j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
                while a[i] < t:
                    i += 1
                while a[j] > t:
                    j -= 1
            if a[left] == t:
                a[left], a[j] = a[j], a[left]
            else:
                j += 1
                a[j], a[right] = a[right], a[j]
            if j <= k:
                left = j + 1
            if k <= j:
                right = j - 1
            lefts[depth], rights[depth] = left, right

    @_numba.njit(**{**_OPTS, "fastmath": False})  # no FMA: the same rounding as numpy
    def _lerp_kernel(a, b, t):
        if t == 0.0 or a == b:
            return a
        if b == math.inf:
            return math.inf
        d = b - a
        return a + d * t if t < 0.5 else b - d * (1.0 - t)

    def _summarise_py(x, ks, ts, mean, quant):
        # per column j of x (draws x conditions): the mean and the quantiles by numpy's
        # "linear" method, with ks = floor(q (n - 1)) ascending and ts the fractions. Each
        # quantile needs the k-th and (k + 1)-th smallest: one selection, and a scan of the
        # short side (below k in the lower half, above k + 1 in the upper half).
        n, c = x.shape
        for j in _numba.prange(c):
            col = np.empty(n)
            acc = 0.0
            for i in range(n):
                v = x[i, j]
                col[i] = v
                acc += v
            mean[j] = acc / n
            left = 0  # col[:left] holds no value above col[left:]
            for m in range(ks.size):
                k = ks[m]
                if ts[m] > 0.0 and 2 * k < n:
                    _select(col, left, n - 1, k + 1)
                    top = left
                    for i in range(left + 1, k + 1):
                        if col[i] > col[top]:
                            top = i
                    col[k], col[top] = col[top], col[k]
                    lo, hi = col[k], col[k + 1]
                else:
                    _select(col, left, n - 1, k)
                    lo = col[k]
                    hi = lo
                    if ts[m] > 0.0:
                        hi = col[k + 1]
                        for i in range(k + 2, n):
                            hi = min(hi, col[i])
                quant[m, j] = _lerp_kernel(lo, hi, ts[m])
                left = k

    _summarise_kernel, _summarise_kernel_serial = _twins(_summarise_py)


def summarise(x: np.ndarray):
    """Mean and QUANTILES over axis 0 of (n, c): arrays (c,) and (len(QUANTILES), c)."""
    n, c = x.shape
    ks, ts = positions(n, QUANTILES)
    if _numba is not None:
        mean = np.empty(c)
        quant = np.empty((ks.size, c))
        kernel = _summarise_kernel if x.size >= _PARALLEL_MIN else _summarise_kernel_serial
        kernel(x, ks, ts, mean, quant)
        return mean, quant
    kth = np.unique(np.concatenate([ks, np.minimum(ks + 1, n - 1)]))
    part = np.partition(x, kth, axis=0)
    lo = part[ks]
    hi = part[np.minimum(ks + 1, n - 1)]
    return x.mean(axis=0), interpolate(lo, hi, ts[:, None])


def _single_threaded_kernels() -> None:
    if _numba is not None:
        _numba.set_num_threads(1)  # thread-local: compiled loops of this thread run serially


def map_tasks(work, tasks, workers) -> None:
    """Run ``work`` on every task, in ``workers`` threads (numpy and the kernels drop the GIL)."""
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1 or None, got {workers!r}")
    workers = min(int(workers), len(tasks))
    if workers <= 1:
        before = _numba.get_num_threads() if _numba is not None else None
        _single_threaded_kernels()
        try:
            for task in tasks:
                work(task)
        finally:
            if before is not None:
                _numba.set_num_threads(before)
        return
    with ThreadPoolExecutor(workers, initializer=_single_threaded_kernels) as pool:
        for _ in pool.map(work, tasks):
            pass
