"""The measurement-table schema: scenes, columns, units and their conversion to SI.

A measurement table is tidy: one row per measurement. Identity columns say
which tube and which experiment a row belongs to; every physical column carries
its unit in its name, ``<quantity>_<unit>``, for example ``load_N``,
``length_cm`` or ``pressure_psi``. Units are parsed by pint
(https://pint.readthedocs.io), so any unit pint knows is accepted as long as
its kind (dimensionality) matches the quantity. There is no unit table here:
the schema only says which *kind* each quantity is.

========================  ==============  ===========================================
column                    kind            meaning
========================  ==============  ===========================================
``material``              text            tube material, e.g. ``LDPE``, ``nylon``
``construction``          text            ``everted`` or ``straight``
``specimen``              text            one physical tube; its rows are its steps
``scene``                 text            one of :data:`SCENES`
``step`` (optional)       integer >= 0    step index within specimen and scene
``load_<unit>``           force or mass   tip load Q; empty only on ``obstacle`` rows
``length_<unit>``         length          beam length L, root to tip (> 0)
``pressure_<unit>``       pressure        gauge pressure p (> 0)
``radius_<unit>``         length          tube radius R (> 0)
``thickness_<unit>``      length          wall thickness t (> 0)
``tip_deflection_<unit>`` length          measured tip deflection, positive down;
                                          on ``obstacle`` rows the imposed one
``position_<unit>``       length          marker distance from the tip (0 <= x <= L)
``deflection_<unit>``     length          marker deflection, positive down
``tip_slope_<unit>``      angle           tip slope -dy/dx at the tip (rad, deg), optional
``collapsed`` (optional)  0/1, true/false the tube collapsed (buckled) at this step;
                                          without it the table records deflections
                                          only: every row held, no collapse observed
``weight_per_length_<u>`` force or mass   self-weight w of the tube and all it carries,
(optional)                per length      e.g. ``weight_per_length_N/m`` (>= 0)
``pressure_accuracy_<u>`` pressure        accuracy of the recorded pressure (>= 0), e.g.
(optional)                                ``pressure_accuracy_kPa``: errors in variables
``radius_accuracy_<u>``   length          accuracy of the recorded radius (>= 0), e.g.
(optional)                                ``radius_accuracy_mm`` (see ``calib.physics``)
========================  ==============  ===========================================

A *mass* unit in a load column (``load_g``, ``load_kg``, ``load_lb``) gives
the weight of that mass: the value is multiplied by standard gravity
g0 = 9.80665 m/s^2 (exact, 3rd CGPM 1901; pint's ``standard_gravity``). The
seed writes its length-sweep load as "15.8 g", which is 0.15495 N.
A force unit (``load_N``, ``load_gf``, ``load_lbf``) is taken as it is.

A unit suffix is any unit pint reads (``tensile_modulus_MPa``,
``areal_density_g/m^2``). Where a header should avoid ``/`` and ``^``, a suffix pint
cannot read as it stands may be written with ``_`` for "per" and a trailing integer
for a power: ``areal_density_g_m2`` is g/m^2 and ``weight_per_length_N_m`` is N/m.
A suffix pint reads as it stands keeps pint's meaning (``pressure_mm_Hg``).

The optional materials table has ``material`` and ``tensile_modulus_<unit>``
(a pressure, for example ``tensile_modulus_MPa``), and optionally
``areal_density_<unit>``, the mass per area of the wall (for example
``areal_density_g/m^2``; > 0, an empty cell where it is not known).

Self-weight
-----------
The loaded dataset's ``weight_per_length`` w (N/m) is, per row, the row's own
``weight_per_length_<unit>`` if given (a mass per length is its weight under
g0, as for the load); else, from the material's areal density rho_A,

    w = rho_A g0 (2 pi R) n,   n = :data:`LAYERS` = 2 for an everted tube, 1 for a straight one;

else 0, the self-weight neglected. The layers are an assumption about the
construction: an everted tube's wall is carried by the pressure, and it also
carries its tail, the not-yet-everted film that runs inside it from the root
to the tip, flattened but of the same circumference 2 pi R and the same film,
so twice the wall's weight; a straight tube carries its wall only. The
dataset's ``attrs["self_weight"]`` says which: ``"given per row"``,
``"from areal density"``, both joined by ``" and "``, or ``"neglected"``; rows
left at 0 beside rows with weight add ``"; neglected on N row(s)"`` and a
:class:`DataWarning`. The seed's LDPE (about 920 kg/m^3 x 50.8 um = 46.7 g/m^2)
at R = 12.7 mm gives w = 0.073 N/m everted.

Beware pint's reading of ``mil``: it is the angular milliradian. Wall
thickness in thousandths of an inch is ``thickness_thou``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache

import numpy as np
import pint

__all__ = [
    "CONSTRUCTIONS",
    "IDENTITY_COLUMNS",
    "LAYERS",
    "MATERIAL_QUANTITIES",
    "PASSTHROUGH_COLUMNS",
    "PLAUSIBLE_PRESSURE",
    "QUANTITIES",
    "SCENES",
    "STANDARD_GRAVITY",
    "SWEPT",
    "Quantity",
    "registry",
    "si_factor",
    "split_column",
    "to_si",
]

SCENES = ("load_sweep", "length_sweep", "pressure_sweep", "profile", "obstacle")
"""The five kinds of experiment in the seed (the seed's set-ups, Methods)."""

CONSTRUCTIONS = ("everted", "straight")
"""Everted tubes (with an inner tail back to the reel) and plain straight inflated beams."""

IDENTITY_COLUMNS = ("material", "construction", "specimen", "scene")
"""Text columns that identify a row; they become coordinates of the dataset."""

PASSTHROUGH_COLUMNS = frozenset({"note", "notes", "comment", "comments", "source"})
"""Free-text columns that are accepted and ignored without a warning."""

SWEPT = {
    "load_sweep": ("load", 1),
    "length_sweep": ("length", 1),
    "pressure_sweep": ("pressure", -1),
    "profile": ("length", 1),
    "obstacle": ("tip_deflection", 1),
}
"""Per scene, the swept variable and its direction towards collapse (+1 increasing)."""

PLAUSIBLE_PRESSURE = (100.0, 1.0e6)
"""Gauge pressures outside this range in Pa raise a :class:`DataWarning` (wrong unit?).

The seed's tubes run at 6 to 28 kPa; 100 Pa is 1 cm of water and 1 MPa bursts
any thin-film tube, so values outside are almost surely a unit slip.
"""


@dataclass(frozen=True)
class Quantity:
    """One unit-suffixed physical column.

    Attributes
    ----------
    name : str
        Column prefix, e.g. ``"load"``; the column is ``<name>_<unit>``.
    dimension : str
        pint dimensionality the unit must have, e.g. ``"[length]"``.
    si_unit : str
        The SI unit of the converted values, e.g. ``"m"``.
    lower : float or None
        Lower bound in SI; ``None`` allows any finite value.
    strict : bool
        ``True`` for ``value > lower``, ``False`` for ``value >= lower``.
    description : str
        Human description used as the dataset variable's ``long_name``.
    """

    name: str
    dimension: str
    si_unit: str
    lower: float | None
    strict: bool
    description: str


QUANTITIES = {
    q.name: q
    for q in (
        Quantity("load", "[force]", "N", 0.0, False, "tip load Q"),
        Quantity("length", "[length]", "m", 0.0, True, "beam length L"),
        Quantity("pressure", "[pressure]", "Pa", 0.0, True, "gauge pressure p"),
        Quantity("radius", "[length]", "m", 0.0, True, "tube radius R"),
        Quantity("thickness", "[length]", "m", 0.0, True, "wall thickness t"),
        Quantity("tip_deflection", "[length]", "m", None, False, "tip deflection (down +)"),
        Quantity("position", "[length]", "m", 0.0, False, "marker distance from the tip x"),
        Quantity("deflection", "[length]", "m", None, False, "marker deflection y(x) (down +)"),
        Quantity("tip_slope", "[]", "rad", None, False, "tip slope -dy/dx at x = 0 (down +)"),
        Quantity(
            "weight_per_length",
            "[force] / [length]",
            "N/m",
            0.0,
            False,
            "self-weight per length w (wall and tail)",
        ),
        Quantity(
            "pressure_accuracy",
            "[pressure]",
            "Pa",
            0.0,
            False,
            "accuracy (one sd) of the recorded pressure",
        ),
        Quantity(
            "radius_accuracy",
            "[length]",
            "m",
            0.0,
            False,
            "accuracy (one sd) of the recorded radius",
        ),
    )
}
"""The physical columns of a measurement table, by prefix."""

MATERIAL_QUANTITIES = {
    "tensile_modulus": Quantity(
        "tensile_modulus", "[pressure]", "Pa", 0.0, True, "tensile Young's modulus"
    ),
    "areal_density": Quantity(
        "areal_density", "[mass] / [length] ** 2", "kg/m^2", 0.0, True, "areal density of the wall"
    ),
}
"""The physical columns of a materials table, by prefix."""


@cache
def registry() -> pint.UnitRegistry:
    """The pint unit registry used for every conversion (created once)."""
    return pint.UnitRegistry()


STANDARD_GRAVITY = 9.80665
"""Standard gravity g0 in m/s^2 (exact by definition); a test checks pint agrees."""

LAYERS = {"everted": 2, "straight": 1}
"""Layers of wall film whose weight a tube carries, by construction (module docstring)."""

_WEIGHT_OF = {"load": "[mass]", "weight_per_length": "[mass] / [length]"}
"""Quantities given as a weight, with the mass-based kind read as a weight under g0."""

_WEIGHT_KIND = {
    "load": "a mass or a force",
    "weight_per_length": "a force per length (N/m) or a mass per length (g/m)",
}
_SAFE_TOKEN = re.compile(r"([A-Za-z]+)(\d*)")


def _parse_units(ureg: pint.UnitRegistry, unit: str):
    """Pint's reading of ``unit``, else of its header-safe spelling (``g_m2`` is g/m^2)."""
    try:
        return ureg.parse_units(unit)
    except Exception:
        tokens = unit.split("_")
        matches = [_SAFE_TOKEN.fullmatch(t) for t in tokens]
        if len(tokens) < 2 or not all(matches):
            raise
        parts = [m.group(1) + (f"**{m.group(2)}" if m.group(2) else "") for m in matches]
        try:
            return ureg.parse_units(" / ".join(parts))
        except Exception:
            pass
        raise


def split_column(name: str, quantities: dict[str, Quantity] = QUANTITIES):
    """Split a column name into its quantity and unit.

    Parameters
    ----------
    name : str
        Column name, e.g. ``"tip_deflection_mm"``.
    quantities : dict of str to Quantity
        Known prefixes (the longest match wins, so ``tip_deflection_mm`` is
        not read as ``tip`` + ``deflection_mm``).

    Returns
    -------
    tuple of (Quantity, str) or None
        The quantity and the unit string, or ``None`` if no prefix matches.

    Raises
    ------
    ValueError
        If the name is a bare quantity without a unit suffix (``"length"``).
    """
    for prefix in sorted(quantities, key=len, reverse=True):
        if name == prefix or name == prefix + "_":
            q = quantities[prefix]
            raise ValueError(f"column '{name}' needs a unit suffix, e.g. '{prefix}_{q.si_unit}'")
        if name.startswith(prefix + "_"):
            return quantities[prefix], name[len(prefix) + 1 :]
    return None


@cache
def si_factor(quantity: Quantity, unit: str) -> float:
    """Factor that converts ``quantity`` given in ``unit`` to its SI unit.

    Parameters
    ----------
    quantity : Quantity
        The quantity (fixes the kind the unit must have and the SI target).
    unit : str
        A pint unit expression, e.g. ``"mm"``, ``"kPa"``, ``"psi"``, ``"g"``.
        For ``load`` a mass unit is accepted and means the weight of that
        mass: the factor includes standard gravity g0 = 9.80665 m/s^2; likewise
        a mass per length for ``weight_per_length``. A suffix pint cannot read
        as it stands is tried in its header-safe spelling, ``_`` for "per" and
        a trailing integer for a power (``g_m2`` is g/m^2).

    Returns
    -------
    float
        ``value_in_SI = value_in_unit * factor``.

    Raises
    ------
    ValueError
        If pint does not know ``unit`` ("unknown unit"), or if it is of the
        wrong kind ("wrong kind"), e.g. ``kPa`` for a length.
    """
    ureg = registry()
    try:
        one = ureg.Quantity(1.0, _parse_units(ureg, unit))
    except Exception as exc:  # pint raises several types for unparsable input
        raise ValueError(f"unknown unit '{unit}' ({exc})") from None
    weight_of = _WEIGHT_OF.get(quantity.name)
    if weight_of and one.check(weight_of):
        one = one * ureg.standard_gravity
    if not one.check(quantity.dimension):
        kind = _WEIGHT_KIND.get(quantity.name, quantity.dimension)
        hint = " (pint reads 'mil' as a milliradian; use 'thou')" if unit == "mil" else ""
        raise ValueError(
            f"unit '{unit}' is of the wrong kind for {quantity.name}: it is "
            f"{one.dimensionality}, expected {kind}{hint}"
        )
    return float(one.to(quantity.si_unit).magnitude)


def to_si(values, quantity: str | Quantity, unit: str) -> np.ndarray:
    """Convert ``values`` of a quantity given in ``unit`` to SI.

    Parameters
    ----------
    values : array_like of float
        Values in ``unit``.
    quantity : str or Quantity
        A measurement or materials quantity, e.g. ``"pressure"``.
    unit : str
        pint unit expression, e.g. ``"kPa"``.

    Returns
    -------
    numpy.ndarray of float64
        Values in the quantity's SI unit (N, m or Pa).

    Examples
    --------
    >>> round(float(to_si(15.8, "load", "g")), 12)  # the seed's "15.8 g load", in N
    0.15494507
    >>> float(to_si(4.0, "pressure", "psi"))
    27579.02917267...
    """
    if isinstance(quantity, str):
        quantity = {**QUANTITIES, **MATERIAL_QUANTITIES}[quantity]
    return np.asarray(values, dtype=np.float64) * si_factor(quantity, unit)
