"""The grid of a design sweep: quantities with units, parsed from YAML, as an outer product.

A grid file::

    material: ldpe
    construction: everted
    load: {start: 0, stop: 0.3, num: 301, unit: N}
    length: {start: 20, stop: 50, num: 61, unit: cm}
    pressure: [6.89 kPa, 10.34 kPa, 13.79 kPa]
    radius: 12.7 mm
    thickness: 0.0508 mm

See :func:`parse_grid` for the format. Values are converted to SI units at
this boundary; a :class:`Grid` knows its dimensions, its fixed quantities and
a hash of its values (what a resumed sweep is checked against).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .ranges import CONDITIONS
from .ranges import UNITS as SI_UNITS

__all__ = [
    "CONDITIONS",
    "LONG_NAMES",
    "Condition",
    "Grid",
    "GridError",
    "load_grid",
    "parse_condition",
    "parse_grid",
    "parse_value",
]

KINDS = {
    "load": "force",
    "length": "length",
    "pressure": "pressure",
    "radius": "length",
    "thickness": "length",
}
LONG_NAMES = {
    "load": "tip load Q",
    "length": "tube length L",
    "pressure": "gauge pressure p",
    "radius": "tube radius R",
    "thickness": "wall thickness t",
}
_RANGE_KEYS = ("start", "stop", "num", "unit", "spacing")
_TOP_KEYS = ("material", "construction", *CONDITIONS)


class GridError(ValueError):
    """A grid specification is malformed; the message names the key and the value."""


@dataclass(frozen=True)
class Condition:
    """One quantity of the grid: its values in SI units, and whether it is a grid dimension."""

    name: str
    values: np.ndarray  # 1-D, SI units
    varying: bool  # a range or a list (a dimension), not a scalar

    @property
    def unit(self) -> str:
        """The SI unit of the values."""
        return SI_UNITS[self.name]


@dataclass(frozen=True)
class Grid:
    """A grid of conditions for one (material, construction) group: an outer product.

    The dimensions are the varying quantities, in the order the specification gives
    them; fixed quantities are scalars.
    """

    material: str
    construction: str
    conditions: dict[str, Condition]

    @property
    def dims(self) -> tuple[str, ...]:
        """Names of the varying quantities, in grid order."""
        return tuple(n for n, c in self.conditions.items() if c.varying)

    @property
    def shape(self) -> tuple[int, ...]:
        """Number of values along each dimension."""
        return tuple(self.conditions[d].values.size for d in self.dims)

    @property
    def size(self) -> int:
        """Number of conditions."""
        return math.prod(self.shape)

    def fixed(self) -> dict[str, float]:
        """The scalar (non-varying) quantities, in SI units."""
        return {n: float(c.values[0]) for n, c in self.conditions.items() if not c.varying}

    def _describe(self, values) -> dict:
        # the grid's identity and dims, with ``values(c)`` describing each condition's values
        return {
            "material": self.material,
            "construction": self.construction,
            "dims": list(self.dims),
            "conditions": {
                n: {"unit": c.unit, "varying": c.varying, **values(c)}
                for n, c in self.conditions.items()
            },
        }

    def canonical(self) -> dict:
        """A plain, JSON-able description in SI units (what the grid hash is taken of)."""
        return self._describe(lambda c: {"values": [float(v) for v in c.values]})

    def summary(self) -> dict:
        """A short description (sizes and ends, SI units), for a store's attributes."""
        return self._describe(
            lambda c: {
                "size": int(c.values.size),
                "first": float(c.values[0]),
                "last": float(c.values[-1]),
            }
        )

    def sha256(self) -> str:
        """SHA-256 of the canonical description (values to full precision)."""
        text = json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def parse_value(text, kind: str, name: str) -> float:
    """One quantity with a unit (``'10.34 kPa'``) of the given kind, in SI; GridError if not."""
    from ..datasets.units import parse

    if isinstance(text, bool) or not isinstance(text, str | int | float):
        raise GridError(
            f"{name}: expected a quantity with a unit such as '10.34 kPa', got {text!r}"
        )
    try:
        return parse(str(text), kind, name)
    except ValueError as err:
        raise GridError(str(err)) from None


def _number(spec: Mapping, key: str, name: str) -> float:
    value = spec[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GridError(
            f"{name}.{key} must be a number (in {name}.unit), got {value!r}; "
            "the unit goes in the 'unit' key"
        )
    if not math.isfinite(value):
        raise GridError(f"{name}.{key} must be finite, got {value!r}")
    return float(value)


def _range(spec: Mapping, name: str) -> np.ndarray:
    unknown = [k for k in spec if k not in _RANGE_KEYS]
    if unknown:
        raise GridError(
            f"{name}: unknown key {unknown[0]!r} in a range; the keys are "
            f"start, stop, num, unit and optionally spacing"
        )
    for key in ("start", "stop", "num", "unit"):
        if key not in spec:
            raise GridError(f"{name}: a range needs {key!r} (keys: start, stop, num, unit)")
    start, stop = _number(spec, "start", name), _number(spec, "stop", name)
    num = spec["num"]
    if isinstance(num, bool) or not isinstance(num, int) or num < 2:
        raise GridError(
            f"{name}.num must be an integer >= 2, got {num!r} (a scalar gives a single value)"
        )
    unit = spec["unit"]
    if not isinstance(unit, str) or not unit.strip():
        raise GridError(f"{name}.unit must be a unit string such as 'kPa', got {unit!r}")
    spacing = spec.get("spacing", "linear")
    if spacing not in ("linear", "log"):
        raise GridError(f"{name}.spacing must be 'linear' or 'log', got {spacing!r}")
    if spacing == "log" and not (start > 0 and stop > 0):
        raise GridError(
            f"{name}: log spacing needs start > 0 and stop > 0, got start={start!r}, stop={stop!r}"
        )
    kind = KINDS[name]
    a = parse_value(f"{start!r} {unit}", kind, f"{name}.start")
    b = parse_value(f"{stop!r} {unit}", kind, f"{name}.stop")
    return np.geomspace(a, b, num) if spacing == "log" else np.linspace(a, b, num)


def parse_condition(name: str, spec) -> Condition:
    """One condition of a grid file: a quantity, a list of them, or a range mapping."""
    kind = KINDS[name]
    if isinstance(spec, Mapping):
        values, varying = _range(spec, name), True
    elif isinstance(spec, list):
        if not spec:
            raise GridError(f"{name}: the list of values is empty")
        values = np.array([parse_value(v, kind, f"{name}[{i}]") for i, v in enumerate(spec)])
        varying = True
    else:
        values, varying = np.array([parse_value(spec, kind, name)]), False
    if not np.all(np.isfinite(values)):
        raise GridError(f"{name} must be finite, got {float(values[~np.isfinite(values)][0])!r}")
    unit = SI_UNITS[name]
    low = float(values.min())
    if name == "load":
        if low < 0:
            raise GridError(f"load must be >= 0 N, got {low!r} N; the allowed range is [0, inf)")
    elif low <= 0:
        raise GridError(
            f"{name} must be > 0 {unit}, got {low!r} {unit}; the allowed range is (0, inf)"
        )
    return Condition(name, values.astype(np.float64), varying)


def parse_grid(spec, source: str = "grid") -> Grid:
    """Build a :class:`Grid` from a parsed YAML mapping.

    Parameters
    ----------
    spec : mapping
        Keys ``material`` and ``construction`` (strings) and, for each of ``load``,
        ``length``, ``pressure``, ``radius`` and ``thickness``, one of

        - a scalar with a unit string, e.g. ``"10.34 kPa"`` or ``"15.8 g"`` (a mass is a
          weight under standard gravity);
        - a range ``{start, stop, num, unit, spacing}``: ``num`` >= 2 values from ``start``
          to ``stop`` (numbers in ``unit``), ``spacing`` ``linear`` (default) or ``log``;
        - a list of unit strings.

        Ranges and lists are the grid's dimensions, in the order they appear; the grid
        is their outer product. Loads must be >= 0, the other quantities > 0.
    source : str
        Where the specification came from, for error messages.

    Returns
    -------
    Grid

    Raises
    ------
    GridError
        Naming the key and the offending value: a missing or unknown key, a value
        without a unit or with a unit of the wrong kind, a malformed range, a value
        out of range, or a grid with no varying quantity.
    """
    if not isinstance(spec, Mapping):
        raise GridError(f"{source}: expected a mapping of keys {list(_TOP_KEYS)}, got {spec!r}")
    unknown = [k for k in spec if k not in _TOP_KEYS]
    if unknown:
        raise GridError(f"{source}: unknown key {unknown[0]!r}; the keys are {list(_TOP_KEYS)}")
    missing = [k for k in _TOP_KEYS if k not in spec]
    if missing:
        raise GridError(f"{source}: missing key {missing[0]!r}; every grid needs {list(_TOP_KEYS)}")
    for key in ("material", "construction"):
        if not isinstance(spec[key], str) or not spec[key]:
            raise GridError(f"{key} must be a non-empty string, got {spec[key]!r}")
    order = [k for k in spec if k in CONDITIONS]
    conditions = {name: parse_condition(name, spec[name]) for name in order}
    grid = Grid(str(spec["material"]), str(spec["construction"]), conditions)
    if not grid.dims:
        raise GridError(
            f"{source}: no quantity varies; give at least one as a range or a list "
            "(a list of one value gives a single condition)"
        )
    return grid


def load_grid(path) -> tuple[Grid, str]:
    """Read a grid YAML file; returns the grid and the file's text (kept with the results)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise GridError(f"{path}: no such grid file")
    text = path.read_text()
    try:
        spec = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise GridError(f"{path}: not valid YAML ({err})") from None
    return parse_grid(spec, source=str(path)), text
