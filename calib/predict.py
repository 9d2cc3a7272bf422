"""Predictions from a calibration run: collapse probability, deflection, design allowables.

For a new specimen of a (material, construction) group, each posterior draw
gives

- the tip deflection of the group's typical (median) specimen: modulus
  ``modulus[material]`` and collapse factor ``collapse_factor[m, c]``, whose
  smoothmax(1, f) scales wrinkling as in the model,
  y = forward.tip_deflection(Q, L, p s, R, t, E), +inf at and beyond the hinge,
  times exp(delta_g(xi_L)) where the run has a discrepancy term (the group's,
  shared by every tube of it; :mod:`evertcal.calib.discrepancy`);
- the probability that a new specimen collapses, with every per-tube variation of
  the run (the one definition of a new tube is in :mod:`evertcal.calib.draws`):

  * load law: P = Phi((log(Q L / (pi p R^3)) - log collapse_factor) / collapse_scatter),
    the chance that the specimen's own factor f_s lies below the root moment fraction;
  * displacement law: P = Phi((log y - log displacement_threshold) / collapse_spread),
    with collapse_spread = sqrt(threshold_scatter^2 + threshold_resolution^2 +
    specimen_modulus_scatter^2) (the new tube's threshold and its modulus both vary,
    and its deflection scales as 1 / E), and P = 1 at the hinge;
  * a run without collapse observations has no collapse probability: :func:`predict`
    leaves it out and says so, :func:`allowable` refuses.

The posterior predictive collapse probability of a new specimen is the mean of
P over the draws; the spread of P over the draws (its 5 % and 95 % quantiles)
is the epistemic uncertainty of that probability.

Layers: :func:`posterior_parameters` flattens a run's draws for one group into
plain arrays and :func:`evaluate` is the inner loop over draws x conditions
(numpy, on the compiled universal functions of :mod:`evertcal.forward`).
:func:`predict` summarises it over many conditions in chunks; :func:`allowable`
solves P(collapse) = alpha for a load, a length or a pressure.

The work is done in modules of one concern, re-exported here:
:mod:`evertcal.calib.draws` (posterior draws and a new tube),
:mod:`evertcal.calib.ranges` (conditions, calibrated ranges, extrapolation flags),
:mod:`evertcal.calib.kernels` (compiled summaries over draws),
:mod:`evertcal.calib.prediction` (:func:`evaluate`, :func:`predict`) and
:mod:`evertcal.calib.allowables` (:func:`allowable`). Never imports PyMC.
"""

from __future__ import annotations

from .allowables import SOLVE_FOR, allowable
from .draws import QUANTILES, STATS, group_collapse_law, posterior_parameters, smoothmax1
from .prediction import CHUNK_ELEMENTS, NO_COLLAPSE, evaluate, predict
from .ranges import CONDITIONS, RANGE_MARGIN, UNITS, calibrated_ranges

__all__ = [
    "CHUNK_ELEMENTS",
    "CONDITIONS",
    "NO_COLLAPSE",
    "QUANTILES",
    "RANGE_MARGIN",
    "SOLVE_FOR",
    "STATS",
    "UNITS",
    "allowable",
    "calibrated_ranges",
    "evaluate",
    "group_collapse_law",
    "posterior_parameters",
    "predict",
    "smoothmax1",
]
