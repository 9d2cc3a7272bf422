"""The bundled default dataset: paths and loaders via importlib.resources.

``data/default.csv`` is ``synthetic.generate(seed=0)`` (regenerate it with
``python -m evertcal.datasets.synthetic``), ``data/default_truth.json`` its
ground truth and ``data/materials.csv`` the seed's tensile moduli.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import xarray as xr

from .loader import load

__all__ = [
    "data_path",
    "default_materials_path",
    "default_path",
    "default_truth",
    "default_truth_path",
    "load_default",
]


def data_path(name: str) -> Path:
    """Path of a bundled data file, by its name in ``evertcal/datasets/data``."""
    # The package is installed as files (editable or not), so the resource is a real path.
    return Path(str(resources.files("evertcal.datasets").joinpath("data", name)))


def default_path() -> Path:
    """Path of the bundled default measurement table, ``default.csv``."""
    return data_path("default.csv")


def default_materials_path() -> Path:
    """Path of the bundled materials table, ``materials.csv`` (tensile moduli)."""
    return data_path("materials.csv")


def default_truth_path() -> Path:
    """Path of the ground truth of the default dataset, ``default_truth.json``."""
    return data_path("default_truth.json")


def default_truth() -> dict:
    """The ground truth that generated the default dataset (SI units)."""
    return json.loads(default_truth_path().read_text(encoding="utf-8"))


def load_default() -> xr.Dataset:
    """The default dataset, loaded and validated, with the materials table joined.

    Returns
    -------
    xarray.Dataset
        As :func:`evertcal.datasets.load` returns, with ``tensile_modulus``.
    """
    return load(default_path(), materials=default_materials_path())
