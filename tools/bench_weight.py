"""Speed of the self-weight path against the tip-load-only fast path, in one run.

Issue 11's target: ``tip_deflection`` with ``weight_per_length > 0`` costs at most 5x
``tip_deflection`` with w = 0, over 10^6 wrinkled configurations. Both are timed in
this process, interleaved, best of ``repeat``, so machine load affects them alike.
Run ``python tools/bench_weight.py [--quick]``; ``weight_benchmark()`` returns the
numbers for a benchmark report.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from evertcal import forward
from evertcal.forward import universal

TARGET_RATIO = 5.0


def _configs(n: int, seed: int = 11):
    """Wrinkled configurations: root moment 0.5-0.999 of pi p R^3, weight share 0-60 %."""
    rng = np.random.default_rng(seed)
    L = rng.uniform(0.1, 0.6, n)
    p = rng.uniform(5e3, 3e4, n)
    R = rng.uniform(0.005, 0.02, n)
    t = rng.uniform(2e-5, 1e-4, n)
    E = rng.uniform(1e8, 1e9, n)
    moment = np.pi * p * R**3 * rng.uniform(0.5, 0.999, n)
    share = rng.uniform(0.0, 0.6, n)
    w = 2.0 * share * moment / L**2
    Q_weighted = (1.0 - share) * moment / L
    Q_weightless = moment / L  # the same root moments, all wrinkled, without weight
    return Q_weightless, Q_weighted, w, L, p, R, t, E


def weight_benchmark(quick: bool = False, repeat: int = 7, progress=print) -> dict:
    """Time weighted against weightless tip deflections; return (and print) the ratio."""
    n = 10**5 if quick else 10**6
    Q0, Q, w, L, p, R, t, E = _configs(n)
    forward.tip_deflection(Q0[:10], L[:10], p[:10], R[:10], t[:10], E[:10])  # compile, if any
    forward.tip_deflection(Q[:10], L[:10], p[:10], R[:10], t[:10], E[:10], weight_per_length=w[:10])
    calls = {
        "weightless": lambda: forward.tip_deflection(Q0, L, p, R, t, E),
        "weighted": lambda: forward.tip_deflection(Q, L, p, R, t, E, weight_per_length=w),
        "weighted_total": lambda: forward.tip_deflection(
            Q, L, p, R, t, E, weight_per_length=w, relative_to_unloaded=False
        ),
        "weighted_slope": lambda: forward.tip_slope(Q, L, p, R, t, E, weight_per_length=w),
    }
    best = dict.fromkeys(calls, np.inf)
    for _ in range(repeat):  # interleaved, so a load spike hits every call alike
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            best[name] = min(best[name], time.perf_counter() - t0)
    out = {
        "n": n,
        "numba": universal._numba is not None,
        **{f"{k}_seconds": v for k, v in best.items()},
        "weighted_vs_weightless_ratio": best["weighted"] / best["weightless"],
        "weighted_total_vs_weightless_ratio": best["weighted_total"] / best["weightless"],
        "weighted_slope_vs_weightless_ratio": best["weighted_slope"] / best["weightless"],
        "target_ratio_max": TARGET_RATIO,
    }
    progress(
        f"self-weight benchmark over {n} wrinkled configurations "
        f"({'numba' if out['numba'] else 'numpy'} path):\n"
        f"  tip_deflection, w = 0:           {best['weightless'] * 1e3:8.1f} ms\n"
        f"  tip_deflection, w > 0:           {best['weighted'] * 1e3:8.1f} ms"
        f"  ratio {out['weighted_vs_weightless_ratio']:.2f} (target <= {TARGET_RATIO})\n"
        f"  ... relative_to_unloaded=False:  {best['weighted_total'] * 1e3:8.1f} ms"
        f"  ratio {out['weighted_total_vs_weightless_ratio']:.2f}\n"
        f"  tip_slope, w > 0:                {best['weighted_slope'] * 1e3:8.1f} ms"
        f"  ratio {out['weighted_slope_vs_weightless_ratio']:.2f}"
    )
    return out


if __name__ == "__main__":
    weight_benchmark(quick="--quick" in sys.argv[1:])
