"""Candidate experiments of a design: one sweep on one new tube each, from a YAML grid.

A candidate is what one more test would be: a new tube of a (material,
construction) group, one scene (a load, length or pressure sweep), the
conditions held fixed and the sweep's first value and step size. A candidates
file lists blocks; each block is a grid with units, as the sweep grid
(:mod:`evertcal.calib.sweep_grid`, whose value parser this module reuses), and
every combination of its lists and ranges is one candidate::

    candidates:
      - material: LDPE
        construction: everted
        scene: load_sweep          # sweeps the load: length and pressure are fixed
        length: [0.357 m, 0.5 m]
        pressure: {start: 10.34, stop: 27.58, num: 5, unit: kPa}
        radius: 12.7 mm
        thickness: 0.0508 mm
        start: 4 g                 # the first load (default: one step)
        step: 1 g

- ``load_sweep``: the load rises from ``start`` by ``step``; ``length`` and
  ``pressure`` are given. ``length_sweep``: the length rises; ``load`` and
  ``pressure`` are given. ``pressure_sweep``: the pressure falls from ``start``
  by ``step`` (the seed's 27.58 kPa in 1.724 kPa steps); ``load`` and
  ``length`` are given. ``radius`` and ``thickness`` are always given.
- A sweep runs until the tube collapses. For the simulation it is cut at
  :data:`REACH` times the plain law's collapse value (moment fraction
  Q L / (pi p R^3) = REACH; straight tubes hold to about 1.09) and at
  :data:`MAX_STEPS` steps.

Values are converted to SI units at this boundary; the steps of each candidate
are arrays of (load, length, pressure, radius, thickness) in SI units.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .ranges import CONDITIONS
from .sweep_grid import KINDS, GridError, parse_condition, parse_value

__all__ = [
    "MAX_STEPS",
    "REACH",
    "SCENES",
    "SWEPT",
    "Candidate",
    "default_candidates_path",
    "load_candidates",
    "parse_candidates",
]

SCENES = ("load_sweep", "length_sweep", "pressure_sweep")
SWEPT = {"load_sweep": "load", "length_sweep": "length", "pressure_sweep": "pressure"}
"""The quantity each scene sweeps."""
REACH = 1.2  # a sweep is simulated up to moment fraction 1.2 (the largest factor is ~1.09)
MAX_STEPS = 200
_BLOCK_KEYS = ("material", "construction", "scene", *CONDITIONS, "start", "step")


@dataclass(frozen=True)
class Candidate:
    """One candidate experiment: a sweep on a new tube, in SI units."""

    material: str
    construction: str
    scene: str
    fixed: dict  # the four conditions that are not swept, SI
    start: float
    step: float

    @property
    def swept(self) -> str:
        """The quantity the sweep varies."""
        return SWEPT[self.scene]

    def steps(self) -> dict[str, np.ndarray]:
        """The conditions at each step (1-D arrays, SI), up to moment fraction :data:`REACH`.

        Moment fraction m = Q L / (pi p R^3) (seed eq. 7: collapse at m = 1 under the
        plain law). Load and length sweeps rise, a pressure sweep falls, by ``step``.
        """
        f = self.fixed
        R3 = f["radius"] ** 3
        # the swept value at which m = REACH
        if self.scene == "load_sweep":
            end = REACH * np.pi * f["pressure"] * R3 / f["length"]
        elif self.scene == "length_sweep":
            end = REACH * np.pi * f["pressure"] * R3 / f["load"]
        else:
            end = f["load"] * f["length"] / (REACH * np.pi * R3)
        sign = -1.0 if self.scene == "pressure_sweep" else 1.0
        n = int(np.ceil(sign * (end - self.start) / self.step)) + 1  # the last at or past REACH
        n = int(np.clip(n, 1, MAX_STEPS))
        values = self.start + sign * self.step * np.arange(n)
        if self.scene == "pressure_sweep":
            values = values[values > 0]
        out = {k: np.full(values.size, float(f[k])) for k in CONDITIONS if k != self.swept}
        out[self.swept] = values
        return {k: out[k] for k in CONDITIONS}

    def moment_fraction(self) -> np.ndarray:
        """Q L / (pi p R^3) at each step."""
        s = self.steps()
        return s["load"] * s["length"] / (np.pi * s["pressure"] * s["radius"] ** 3)

    def conditions(self) -> dict:
        """A plain, JSON-able description in SI units."""
        return {
            "material": self.material,
            "construction": self.construction,
            "scene": self.scene,
            **{k: float(v) for k, v in self.fixed.items()},
            "start": float(self.start),
            "step": float(self.step),
            "steps": int(self.steps()["load"].size),
        }

    def label(self) -> str:
        """A short text label (SI values in common display units)."""
        f = self.fixed
        parts = {
            "load": f"Q {f.get('load', 0) * 1e3 / 9.80665:.3g} g",
            "length": f"L {f.get('length', 0):.3g} m",
            "pressure": f"p {f.get('pressure', 0) / 1e3:.4g} kPa",
        }
        fixed = ", ".join(v for k, v in parts.items() if k != self.swept)
        return f"{self.material} {self.construction} {self.scene} ({fixed})"


def _sweep_value(spec, name: str, kind: str) -> float:
    value = parse_value(spec, kind, name)
    if not np.isfinite(value) or value <= 0:
        raise GridError(f"{name} must be > 0 and finite, got {spec!r}")
    return float(value)


def _block(spec, source: str) -> list[Candidate]:
    if not isinstance(spec, Mapping):
        raise GridError(f"{source}: a candidate block must be a mapping, got {spec!r}")
    unknown = [k for k in spec if k not in _BLOCK_KEYS]
    if unknown:
        raise GridError(f"{source}: unknown key {unknown[0]!r}; the keys are {list(_BLOCK_KEYS)}")
    scene = spec.get("scene")
    if scene not in SCENES:
        raise GridError(f"{source}: scene must be one of {SCENES}, got {scene!r}")
    swept = SWEPT[scene]
    if swept in spec:
        raise GridError(
            f"{source}: a {scene} sweeps the {swept}; give its 'start' and 'step', "
            f"not {swept!r} (got {spec[swept]!r})"
        )
    fixed_names = [k for k in CONDITIONS if k != swept]
    for key in ("material", "construction", "step", *fixed_names):
        if key not in spec:
            raise GridError(f"{source}: missing key {key!r} for a {scene}")
    labels = {}
    for key in ("material", "construction"):
        v = spec[key]
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
            raise GridError(f"{source}: {key} must be a string or a list of strings, got {v!r}")
        labels[key] = v
    kind = KINDS[swept]
    step = _sweep_value(spec["step"], f"{source}: step", kind)
    start = (
        _sweep_value(spec["start"], f"{source}: start", kind)
        if "start" in spec
        else (None if scene == "pressure_sweep" else step)
    )
    if start is None:
        raise GridError(f"{source}: a pressure_sweep needs 'start' (e.g. 27.58 kPa)")
    values = {k: parse_condition(k, spec[k]).values for k in fixed_names}
    if scene == "length_sweep" and float(values["load"].min()) <= 0:
        raise GridError(f"{source}: load must be > 0 N in a length_sweep, got 0")
    if scene == "pressure_sweep" and float(values["load"].min()) <= 0:
        raise GridError(f"{source}: load must be > 0 N in a pressure_sweep, got 0")
    out = []
    for m, c, *vals in itertools.product(
        labels["material"], labels["construction"], *(values[k] for k in fixed_names)
    ):
        fixed = {k: float(v) for k, v in zip(fixed_names, vals, strict=True)}
        out.append(Candidate(m, c, scene, fixed, start, step))
    return out


def parse_candidates(spec, source: str = "candidates") -> list[Candidate]:
    """The candidates of a parsed YAML mapping ``{"candidates": [block, ...]}``.

    Each block has ``material`` and ``construction`` (a string or a list), ``scene``
    (one of :data:`SCENES`), the four conditions the scene does not sweep (a quantity
    with a unit, a list of them or a range, as in :func:`evertcal.calib.sweep_grid.
    parse_grid`), ``step`` and optionally ``start`` (quantities of the swept kind).

    Raises
    ------
    GridError
        (a ValueError) naming the block, the key and the value: an unknown or missing
        key, a swept quantity given as fixed, a value without a unit or out of range.
    """
    if not isinstance(spec, Mapping) or "candidates" not in spec:
        raise GridError(f"{source}: expected a mapping with a 'candidates' list, got {spec!r}")
    blocks = spec["candidates"]
    if not isinstance(blocks, list) or not blocks:
        raise GridError(f"{source}: 'candidates' must be a non-empty list of blocks")
    out = []
    for i, block in enumerate(blocks):
        out += _block(block, f"{source}: candidates[{i}]")
    return out


def load_candidates(path) -> list[Candidate]:
    """Read a candidates YAML file (see :func:`parse_candidates`)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise GridError(f"{path}: no such candidates file")
    try:
        spec = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise GridError(f"{path}: not valid YAML ({err})") from None
    return parse_candidates(spec, source=str(path))


def default_candidates_path() -> Path:
    """The bundled default candidates file (the seed's tube sizes)."""
    from ..datasets.bundled import data_path

    return data_path("design_candidates.yaml")
