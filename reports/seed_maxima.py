"""The seed's "theoretical maximum displacement" numbers against both printed curvature laws.

The seed reports, per sweep, the largest tip deflection its model reaches
before collapse (LDPE, Results). Under eqs. 8-9 as printed (``law="seed-eq8"``)
the deflection stays finite up to collapse and those maxima are reproduced;
under eq. 1 (``law="comer"``) it grows without bound. The conditions and the
reported numbers come from :mod:`evertcal.datasets` (``seed_reported.csv``).
"""

from __future__ import annotations

import numpy as np

from .. import forward
from ..datasets import reported_value

__all__ = ["seed_conditions", "seed_maxima"]

SCENES = ("load_sweep", "length_sweep", "pressure_sweep")


def seed_conditions() -> dict:
    """The seed's LDPE load-sweep conditions in SI units (m, Pa, N), from the seed table."""
    return {
        "radius": reported_value("radius"),
        "thickness": reported_value("thickness", material="LDPE"),
        "pressure": reported_value("pressure"),
        # figure captions; the load-sweep text says 0.368 m
        "length": reported_value("length"),
        "length_load_sweep_text": reported_value("length_methods", scene="load_sweep"),
        "load": reported_value("load"),
        "modulus": reported_value("tensile_modulus", material="LDPE"),
    }


def seed_maxima() -> list[dict]:
    """The seed's "theoretical maximum displacement" against both printed laws.

    Returns
    -------
    list of dict
        One row per case: ``scene``, ``at`` (where the maximum is taken), ``seed_m``
        (the reported value, m) and, per law of :data:`evertcal.forward.universal.LAWS`,
        the computed maximum (m) and ``<law>_rel_diff`` (computed / reported - 1).
    """
    s = seed_conditions()
    reported = {
        scene: reported_value("max_tip_deflection", scene=scene, material="LDPE")
        for scene in SCENES
    }
    qmax_l = s["pressure"] * s["radius"] ** 3 * np.pi / s["load"]
    pmin = forward.collapse_pressure(s["load"], s["length"], s["radius"])
    cases = [
        ("load_sweep", "Q_max, L = 0.357 m", s["length"], s["pressure"]),
        ("load_sweep", "Q_max, L = 0.368 m (text)", s["length_load_sweep_text"], s["pressure"]),
        ("length_sweep", "L_max", float(qmax_l), s["pressure"]),
        ("pressure_sweep", "p_min", s["length"], float(pmin)),
    ]
    rows = []
    for scene, where, length, pressure in cases:
        row = {"scene": scene, "at": where, "seed_m": reported[scene]}
        for law in forward.universal.LAWS:
            y = float(
                forward.max_tip_deflection(length, pressure, s["thickness"], s["modulus"], law=law)
            )
            row[law] = y
            row[f"{law}_rel_diff"] = y / reported[scene] - 1.0
        rows.append(row)
    return rows
