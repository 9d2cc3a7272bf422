"""Speed of the self-weight path against the tip-load-only fast path, in one run.

The measurement is part of ``evertcal bench forward`` (``weight`` in its results);
this script runs that part alone: ``python tools/bench_weight.py [--quick]``.
"""

from __future__ import annotations

import sys

from evertcal.bench.forward import TARGETS, weight_ratios


def main(quick: bool = False) -> dict:
    r = weight_ratios(quick)
    target = TARGETS["weighted_vs_weightless_ratio_max"]
    print(
        f"self-weight over {r['n']} wrinkled configurations "
        f"({'numba' if r['numba'] else 'numpy'} path, load average {r['loadavg_start']} to "
        f"{r['loadavg_end']} on {r['cpus']} CPUs):\n"
        f"  tip_deflection, w = 0:           {r['weightless_seconds'] * 1e3:8.1f} ms\n"
        f"  tip_deflection, w > 0:           {r['weighted_seconds'] * 1e3:8.1f} ms"
        f"  ratio {r['weighted_vs_weightless_ratio']:.2f} (target <= {target:g})\n"
        f"  ... relative_to_unloaded=False:  {r['weighted_total_seconds'] * 1e3:8.1f} ms"
        f"  ratio {r['weighted_total_vs_weightless_ratio']:.2f}\n"
        f"  tip_slope, w > 0:                {r['weighted_slope_seconds'] * 1e3:8.1f} ms"
        f"  ratio {r['weighted_slope_vs_weightless_ratio']:.2f}"
    )
    return r


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
