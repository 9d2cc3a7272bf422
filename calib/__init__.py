"""Bayesian calibration of the inflated-beam model: PyMC models, inference, runs on disk.

Depends on :mod:`evertcal.forward` and :mod:`evertcal.datasets` (never the
reverse). PyMC and PyTensor are imported only when a model is built.
"""

from .fit import calibrate, compare, diagnostics, load_run, save_run, summary
from .model import COLLAPSE_LAWS, Settings, build_model, prepare

__all__ = [
    "COLLAPSE_LAWS",
    "Settings",
    "build_model",
    "calibrate",
    "compare",
    "diagnostics",
    "load_run",
    "prepare",
    "save_run",
    "summary",
]
