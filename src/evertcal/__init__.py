"""evertcal: Bayesian calibration of the inflated-beam model of everted tubes.

Layers, each depending only on those before it: ``evertcal.forward`` (the
physics, numpy + scipy only) <- ``evertcal.datasets`` <- ``evertcal.calib`` <-
``evertcal.reports``, with ``evertcal.bench`` (benchmarks) beside the library and
``evertcal.cli`` (the command line) on top. ``evertcal.testing`` holds hand-made
runs and analytic cases for tests.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("evertcal")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0+unknown"

__all__ = ["__version__"]
