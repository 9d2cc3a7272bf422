"""The physics of evertcal: the Comer–Levy inflated cantilever. numpy + scipy only.

Pure, vectorized functions of arrays in SI units. Nothing here imports the
other evertcal packages (forward <- datasets <- calib <- reports).
"""

from .collapse import collapse_length, collapse_load, collapse_margin, collapse_pressure
from .deflection import deflection_profile, max_tip_deflection, tip_deflection, tip_slope
from .elastica import Elastica, elastica_profile, elastica_tip
from .inverse import load_from_tip_deflection
from .pose import tip_pose
from .stress import longitudinal_stress, root_stress
from .universal import (
    curvature_factor,
    deflection_factor,
    deflection_factor_derivative,
    deflection_factor_limit,
    slope_factor,
    slope_factor_derivative,
    wrinkle_angle,
)
from .weight import self_weight_tip_deflection

__all__ = [
    "Elastica",
    "collapse_length",
    "collapse_load",
    "collapse_margin",
    "collapse_pressure",
    "curvature_factor",
    "deflection_factor",
    "deflection_factor_derivative",
    "deflection_factor_limit",
    "deflection_profile",
    "elastica_profile",
    "elastica_tip",
    "load_from_tip_deflection",
    "longitudinal_stress",
    "max_tip_deflection",
    "root_stress",
    "self_weight_tip_deflection",
    "slope_factor",
    "slope_factor_derivative",
    "tip_deflection",
    "tip_pose",
    "tip_slope",
    "wrinkle_angle",
]
