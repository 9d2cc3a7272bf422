r"""The seed paper's conditions and reported summary numbers, as data with their sources.

The seed is Hwee, Lewis, Raines and Hannaford, "Evaluation of an Inflated Beam
Model Applied to Everted Tubes" (arXiv:2107.05748). Its raw data were never
published; what it gives is the set-ups and the summary numbers below. They
live in ``data/seed_reported.csv``, one number a row, each with the section it
comes from and a short verbatim quote of its sentence (LaTeX ``\%`` written as
``%``), so reports can compare against them and cite them.

Quantities (``value`` as printed, in ``unit``):

- conditions: ``radius``, ``diameter``, ``thickness`` (LDPE "2mil", stored as
  2 ``thou``: pint's ``mil`` is an angle), ``length``, ``pressure``, ``load``,
  ``load_mass`` (the "15.8 g load"), ``pressure_start``, ``pressure_accuracy``,
  ``marker_spacing``, ``tip_displacement``, and ``length_methods`` (the Methods
  text gives the load-sweep beam as 0.368 m; its figure and every other scene
  use 0.357 m).
- moduli: ``tensile_modulus`` (and its annealed / unannealed parts),
  ``effective_modulus_ratio`` (nylon, 25 %).
- per scene, material and construction: ``tip_deflection_mae`` (mean
  absolute tip-deflection error of the model at the *tensile* modulus),
  ``collapse_ratio``, ``collapse_displacement`` and its ``_sd`` (the measured
  tip deflection at the last step before collapse), ``max_tip_deflection``
  (the "theoretical maximum displacement"; the LDPE panel).
- profile and obstacle: ``marker_error_mean``, ``tip_deflection_relative_error``,
  ``tip_slope_error``, ``marker_relative_error``, ``straight_line_error_mean``,
  ``straight_line_relative_error``; ``at`` says for which length or imposed
  tip displacement.

``collapse_ratio`` is the swept variable at collapse over its theoretical
value: Q / Q_max, L / L_max, or p / p_min. A *pressure* ratio above 100 % is
an early collapse, so the collapse factor (critical root moment over
pi p R^3) is the ratio for loads and lengths and its inverse for pressures;
see :func:`implied_collapse_factors`. The Discussion's and the Abstract's
averages (``scene == "all"``) are "of the theoretical buckling condition" and
already lie on the collapse-factor side. ``scene``, ``material`` and
``construction`` are ``"all"`` for averages over them and ``""`` where they do
not apply.

The Abstract gives "relative errors of 14.2% and 17.3% for LDPE and nylon
beams respectively"; the Discussion gives the same two numbers for the gravity
load (profile) and the obstacle, both on LDPE, and they are the means of those
sections' per-length and per-displacement numbers. The table follows the
Discussion.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

import numpy as np
import pandas as pd

from .schema import registry

__all__ = [
    "COLUMNS",
    "collapse_consistency",
    "conditions",
    "implied_collapse_factors",
    "reported",
    "reported_value",
    "seed_reported_path",
]

COLUMNS = ("quantity", "scene", "material", "construction", "at", "value", "unit", "source")
"""Columns of :func:`reported`."""

_SI = {"[length]": "m", "[pressure]": "Pa", "[force]": "N", "[mass]": "kg"}


def seed_reported_path():
    """Path of the bundled ``seed_reported.csv`` (an importlib.resources Traversable)."""
    return resources.files("evertcal.datasets").joinpath("data", "seed_reported.csv")


@cache
def _table() -> pd.DataFrame:
    with seed_reported_path().open("r", encoding="utf-8", newline="") as fh:
        df = pd.read_csv(fh, dtype=str, keep_default_na=False)
    df["value"] = df["value"].astype(float)
    df["source"] = df["section"] + ": \u201c" + df["quote"] + "\u201d"
    return df


def _to_si(value: float, unit: str) -> tuple[float, str]:
    q = registry().Quantity(value, registry().parse_units(unit))
    for dim, si in _SI.items():
        if q.check(dim):
            return float(q.to(si).magnitude), si
    return float(q.to("dimensionless").magnitude), "1"


def reported(si: bool = False) -> pd.DataFrame:
    """Every condition and summary number the seed reports, with its source.

    Parameters
    ----------
    si : bool, default False
        If true, convert ``value`` to SI (m, Pa, N, kg; percentages and
        radians to plain numbers, unit ``"1"``). Otherwise values are as
        printed in the seed, in the printed unit.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`: ``quantity``, ``scene``, ``material``,
        ``construction``, ``at`` (the length or imposed displacement a number
        belongs to, else ``""``), ``value`` (float), ``unit`` (a pint unit
        string) and ``source`` (section title and the quoted sentence). A fresh
        copy on every call.

    Examples
    --------
    >>> df = reported()
    >>> row = df[(df["quantity"] == "collapse_displacement") & (df["scene"] == "length_sweep")
    ...          & (df["construction"] == "everted")]
    >>> float(row["value"].iloc[0]), row["unit"].iloc[0]
    (0.029, 'm')
    """
    df = _table()[list(COLUMNS)].copy()
    if si:
        pairs = [_to_si(v, u) for v, u in zip(df["value"], df["unit"], strict=True)]
        df["value"] = [p[0] for p in pairs]
        df["unit"] = [p[1] for p in pairs]
    return df


def reported_value(
    quantity: str,
    *,
    scene: str = "",
    material: str = "",
    construction: str = "",
    at: str = "",
    si: bool = True,
) -> float:
    """One reported number, looked up by its key.

    Parameters
    ----------
    quantity, scene, material, construction, at : str
        The row's key, as in :func:`reported` (``""`` where not applicable).
    si : bool, default True
        Return the value in SI (see :func:`reported`).

    Returns
    -------
    float

    Raises
    ------
    KeyError
        If no row, or more than one, matches.

    Examples
    --------
    >>> reported_value("tensile_modulus", material="nylon")
    495000000.0
    """
    df = reported(si=si)
    hit = df[
        (df["quantity"] == quantity)
        & (df["scene"] == scene)
        & (df["material"] == material)
        & (df["construction"] == construction)
        & (df["at"] == at)
    ]
    if len(hit) != 1:
        raise KeyError(
            f"{len(hit)} seed rows match quantity={quantity!r}, scene={scene!r}, "
            f"material={material!r}, construction={construction!r}, at={at!r}"
        )
    return float(hit["value"].iloc[0])


def conditions() -> dict:
    """The seed's experimental conditions in SI, as the synthetic generator uses them.

    Returns
    -------
    dict
        ``radius`` [m]; ``thickness`` {material: m}; ``pressure`` [Pa];
        ``load`` [N] (0.155 N); ``load_mass`` [kg] (15.8 g); ``length`` [m]
        (0.357 m, load and pressure sweeps); ``pressure_start`` [Pa];
        ``profile_lengths`` [m]; ``marker_spacing`` [m]; ``obstacle_length``
        [m]; ``obstacle_tip_displacements`` [m]; ``tensile_modulus``
        {material: Pa}; ``effective_modulus_ratio`` {"nylon": 0.25}.
    """
    df = reported(si=True)

    def many(q, scene):
        return [float(v) for v in df[(df["quantity"] == q) & (df["scene"] == scene)]["value"]]

    return {
        "radius": reported_value("radius"),
        "thickness": {m: reported_value("thickness", material=m) for m in ("LDPE", "nylon")},
        "pressure": reported_value("pressure"),
        "load": reported_value("load"),
        "load_mass": reported_value("load_mass", scene="length_sweep"),
        "length": reported_value("length"),
        "pressure_start": reported_value("pressure_start", scene="pressure_sweep"),
        "profile_lengths": many("length", "profile"),
        "marker_spacing": reported_value(
            "marker_spacing", scene="profile", material="LDPE", construction="everted"
        ),
        "obstacle_length": reported_value(
            "length", scene="obstacle", material="LDPE", construction="everted"
        ),
        "obstacle_tip_displacements": many("tip_displacement", "obstacle"),
        "tensile_modulus": {
            m: reported_value("tensile_modulus", material=m) for m in ("LDPE", "nylon")
        },
        "effective_modulus_ratio": {
            "nylon": reported_value("effective_modulus_ratio", material="nylon")
        },
    }


def implied_collapse_factors() -> pd.DataFrame:
    """The seed's collapse ratios as collapse factors (critical moment / pi p R^3).

    Returns
    -------
    pandas.DataFrame
        Columns ``scene``, ``material``, ``construction``, ``collapse_ratio``
        (as printed, as a fraction) and ``collapse_factor``: the ratio for
        load and length sweeps, its inverse for pressure sweeps (a collapse at
        120 % of p_min is a factor of 1 / 1.2), and the ratio for the
        ``"all"`` averages, which the seed already gives on that side.

    Examples
    --------
    >>> f = implied_collapse_factors()
    >>> row = f[(f["scene"] == "pressure_sweep") & (f["material"] == "LDPE")
    ...         & (f["construction"] == "everted")]
    >>> round(float(row["collapse_factor"].iloc[0]), 3)
    0.833
    """
    df = reported(si=True)
    df = df[df["quantity"] == "collapse_ratio"]
    ratio = df["value"].to_numpy()
    factor = np.where(df["scene"] == "pressure_sweep", 1.0 / ratio, ratio)
    return pd.DataFrame(
        {
            "scene": df["scene"].to_numpy(),
            "material": df["material"].to_numpy(),
            "construction": df["construction"].to_numpy(),
            "collapse_ratio": ratio,
            "collapse_factor": factor,
        }
    ).reset_index(drop=True)


SWEEPS = ("load_sweep", "length_sweep", "pressure_sweep")


def collapse_consistency(material: str = "LDPE", construction: str = "everted") -> dict:
    """How consistent the seed's collapses are across its three sweeps: moment or displacement.

    The seed concludes that a displacement law describes buckling better than the
    load law. Its own numbers for a group are, per sweep, the collapse factor (the
    critical moment over pi p R^3, from :func:`implied_collapse_factors`) and the
    mean tip displacement at collapse with its tube-to-tube SD. If collapse happened
    at a consistent displacement, the three displacements would agree better than
    the three moment fractions; if at a consistent moment, the other way round.

    Returns
    -------
    dict
        ``scenes``; ``moment_fraction`` and ``displacement`` (m), each a dict with
        ``values``, ``mean``, ``sd`` (n - 1) and ``cv`` (sd / mean) over the sweeps;
        ``displacement_sd_within`` (m, tube-to-tube per sweep, as reported);
        ``variance_ratio`` (cv_displacement / cv_moment)^2 and its one-sided p-value
        ``p_value`` under F(n - 1, n - 1), the chance of a ratio at least this large if
        both quantities were equally consistent (normal errors, equal relative
        scatter); ``n_sweeps``.

    Notes
    -----
    For everted LDPE the seed gives 80 %, 77 % of Q_max and L_max and 120 % of p_min
    (factors 0.80, 0.77, 0.833) at 39 (SD 7), 29 (SD 4) and 38 (SD 1) mm. The moment
    fractions vary by about 4 %, the displacements by about 15 %: on the seed's own
    numbers the moment is the more consistent of the two, and with three sweep means
    an F(2, 2) ratio needs to exceed 19 to be significant at 5 %.
    """
    factors = implied_collapse_factors()
    rows = factors[(factors["material"] == material) & (factors["construction"] == construction)]
    moment, disp, within = [], [], []
    for scene in SWEEPS:
        hit = rows[rows["scene"] == scene]
        if hit.empty:
            raise KeyError(f"the seed reports no collapse ratio for {material}/{construction}")
        moment.append(float(hit["collapse_factor"].iloc[0]))
        key = {"scene": scene, "material": material, "construction": construction}
        disp.append(reported_value("collapse_displacement", **key))
        within.append(reported_value("collapse_displacement_sd", **key))

    def spread(v):
        v = np.asarray(v, dtype=float)
        sd = float(v.std(ddof=1))
        return {"values": v.tolist(), "mean": float(v.mean()), "sd": sd, "cv": sd / v.mean()}

    from scipy import stats

    m, d = spread(moment), spread(disp)
    ratio = (d["cv"] / m["cv"]) ** 2
    n = len(SWEEPS)
    return {
        "material": material,
        "construction": construction,
        "scenes": list(SWEEPS),
        "moment_fraction": m,
        "displacement": d,
        "displacement_sd_within": within,
        "variance_ratio": ratio,
        "p_value": float(stats.f.sf(ratio, n - 1, n - 1)),
        "n_sweeps": n,
    }
