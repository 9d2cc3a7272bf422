"""evertcal.datasets: measurement data in, validated, in SI units.

Depends on numpy, scipy, pandas, xarray, pint and :mod:`evertcal.forward`
only (forward <- datasets <- calib <- reports). Units are converted to SI
here, at the boundary, and nowhere else.

- :func:`load` / :func:`load_materials`: tidy CSV (or Parquet, or a
  DataFrame) with unit-suffixed columns -> :class:`xarray.Dataset` over
  ``obs``; bad input raises :class:`DataError` naming file, row and column.
- :func:`collapse_intervals`: each sweep's interval-censored (or binary)
  collapse observation.
- :func:`reported`: the seed paper's conditions and summary numbers with
  their sources.
- :func:`.sweep_sim.simulate_sweep`: one :class:`.sweep_sim.Tube` swept until
  it collapses, the simulator behind :func:`generate` and the calibration's SBC.
- :func:`generate`: seeded synthetic scenes with ground truth;
  :func:`load_default` / :func:`default_path` give the bundled default data.
"""

from .bundled import (
    default_materials_path,
    default_path,
    default_truth,
    default_truth_path,
    load_default,
)
from .errors import DataError, DataWarning
from .intervals import collapse_intervals
from .loader import load, load_materials
from .seed import reported, reported_value

__all__ = [
    "DataError",
    "DataWarning",
    "collapse_intervals",
    "default_materials_path",
    "default_path",
    "default_truth",
    "default_truth_path",
    "generate",
    "load",
    "load_default",
    "load_materials",
    "reported",
    "reported_value",
]


def __getattr__(name: str):
    # Imported lazily, so `python -m evertcal.datasets.synthetic` runs the module only once.
    if name == "generate":
        from .synthetic import generate

        return generate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
