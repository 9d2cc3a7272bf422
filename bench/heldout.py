"""The cost of grouped CV's held-out score with the physics options, against the plain score.

:func:`evertcal.calib.crossval.heldout_score` of one specimen under a hand-made run
(:func:`evertcal.testing.hand_run`, ``draws`` posterior draws), timed for each
option against the same specimen's plain score (no latent conditions, small
rotation) in the same round; rounds alternate plain and option, and the ratio is of
the medians over rounds, so a burst of load on the machine moves both. The cost is
reported per specimen x draw (the score's vectorized axis is the draws).

Options: ``pressure`` (``pressure_accuracy`` 345 Pa, the seed's transducers: one
latent gauge offset), ``pressure+radius`` (and ``radius_accuracy`` 0.1 mm: two
latents), ``elastica`` (``straight_near_hinge="elastica"``) and ``elastica+pressure``.
Specimens of the bundled data: an everted load sweep, an everted pressure sweep, and
a straight load sweep whose held loads pass Q_max (its latent offset takes the dense
Gauss-Legendre path of :mod:`evertcal.calib.heldout_eiv`; two latents there are
refused, and that row records the refusal).
"""

from __future__ import annotations

import os
import time
from datetime import UTC, datetime

import numpy as np

__all__ = ["format_table", "run"]

SPECIMENS = ("LDPE-everted-load-1", "LDPE-everted-pressure-2", "LDPE-straight-load-1")
OPTIONS = {
    "pressure": {"pressure_accuracy": 345.0},
    "pressure+radius": {"pressure_accuracy": 345.0, "radius_accuracy": 1e-4},
    "elastica": {"straight_near_hinge": "elastica"},
    "elastica+pressure": {"straight_near_hinge": "elastica", "pressure_accuracy": 345.0},
}


def _with(run, options: dict):
    from ..calib.fit import run_settings
    from ..jsonout import dumps

    out = run.copy()
    out.attrs["settings"] = dumps(run_settings(run).to_dict() | options, indent=None)
    return out


def _noise(run, sigma: float = 0.002, seed: int = 2):
    """``run`` with a tip noise ``sigma`` (m, about the seed's) per material x construction."""
    import xarray as xr

    post = run["posterior"].to_dataset()
    shape = (post.sizes["chain"], post.sizes["draw"], post.sizes["material"], 2)
    rng = np.random.default_rng(seed)
    post["sigma"] = (
        ("chain", "draw", "material", "construction"),
        sigma * np.exp(0.1 * rng.normal(size=shape)),
    )
    post = post.assign_coords(construction=["everted", "straight"])
    out = run.copy()
    out["posterior"] = xr.DataTree(post)
    return out


def _time(fn, *args) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def run(quick: bool = False, progress=print) -> dict:
    """Time every option on every specimen; returns JSON-ready rows (module docstring).

    ``quick``: 10 draws and 2 rounds (a smoke test of the benchmark), else 100 draws
    and 3 rounds.
    """
    from ..calib import crossval as cv
    from ..datasets import load_default
    from ..testing import hand_run

    draws, rounds = (10, 2) if quick else (100, 3)
    base = _noise(hand_run("load", chains=1, draws=draws, data=False))
    ds = load_default()
    rows = []
    for name in SPECIMENS:
        held = ds.isel(obs=np.flatnonzero(ds["specimen"].values.astype(str) == name))
        cv.heldout_score(base, held)  # warm: the plain path's first call
        for label, options in OPTIONS.items():
            variant = _with(base, options)
            try:
                cv.heldout_score(variant, held)  # warm (the elastica's compiled solver)
            except ValueError as err:
                rows.append({"specimen": name, "option": label, "refused": str(err)})
                progress(f"{name} {label}: refused")
                continue
            plain, other = [], []
            for _ in range(rounds):
                plain.append(_time(cv.heldout_score, base, held))
                other.append(_time(cv.heldout_score, variant, held))
            p, o = float(np.median(plain)), float(np.median(other))
            rows.append(
                {
                    "specimen": name,
                    "option": label,
                    "plain_s_per_specimen_draw": p / draws,
                    "option_s_per_specimen_draw": o / draws,
                    "ratio": o / p,
                }
            )
            progress(f"{name} {label}: {o / p:.1f} x the plain score")
    return {
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
        "draws": draws,
        "rounds": rounds,
        "rows": rows,
    }


def format_table(results: dict) -> str:
    """The rows as a text table: cost per specimen x draw and the ratio to the plain score."""
    lines = [
        f"held-out score per specimen x draw ({results['draws']} draws, median of "
        f"{results['rounds']} rounds)",
        f"{'specimen':<26} {'option':<18} {'plain ms':>9} {'option ms':>10} {'ratio':>7}",
    ]
    for r in results["rows"]:
        if "refused" in r:
            lines.append(f"{r['specimen']:<26} {r['option']:<18} refused")
            continue
        lines.append(
            f"{r['specimen']:<26} {r['option']:<18} "
            f"{1e3 * r['plain_s_per_specimen_draw']:>9.3f} "
            f"{1e3 * r['option_s_per_specimen_draw']:>10.3f} {r['ratio']:>7.1f}"
        )
    return "\n".join(lines)
