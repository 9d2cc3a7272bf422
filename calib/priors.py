"""Every prior of the calibration models, in one place, in physical (SI) units.

Each prior maps to a PyMC distribution and to its scipy twin, so the model's
log-density can be checked against scipy (see tests/calib/test_likelihood.py).
The priors are weakly informative: each covers the physically plausible range
with room to spare, and the data dominate wherever they say anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy import stats

__all__ = ["PRIORS", "HalfNormal", "LogNormal"]


@dataclass(frozen=True)
class LogNormal:
    """log X ~ Normal(log median, sigma); positive, multiplicative uncertainty."""

    median: float
    sigma: float
    unit: str
    why: str

    def pymc(self, name: str, dims=None, initval=None):
        """Create the PyMC random variable (inside a model context)."""
        import pymc as pm

        return pm.LogNormal(
            name, mu=math.log(self.median), sigma=self.sigma, dims=dims, initval=initval
        )

    def scipy(self):
        """The frozen scipy.stats twin."""
        return stats.lognorm(s=self.sigma, scale=self.median)


@dataclass(frozen=True)
class HalfNormal:
    """X = |Normal(0, scale)|; a scale whose size is known only roughly."""

    scale: float
    unit: str
    why: str

    def pymc(self, name: str, dims=None):
        """Create the PyMC random variable (inside a model context)."""
        import pymc as pm

        return pm.HalfNormal(name, sigma=self.scale, dims=dims)

    def scipy(self):
        """The frozen scipy.stats twin."""
        return stats.halfnorm(scale=self.scale)


PRIORS = {
    "modulus_ratio": LogNormal(
        0.5,
        1.0,
        "1",
        "effective / tensile modulus; 95 % in [0.07, 3.6]: the seed finds 0.25 for woven nylon",
    ),
    "modulus": LogNormal(
        200e6, 1.5, "Pa", "used when no tensile modulus is given; 95 % in [10 MPa, 3.8 GPa]"
    ),
    "wrinkle_factor": LogNormal(
        1.0,
        0.15,
        "1",
        "scales the wrinkling and hinge moments of the deflection law; 95 % in [0.75, 1.34]",
    ),
    "collapse_factor": LogNormal(
        1.0, 0.3, "1", "critical root moment / (pi p R^3); 95 % in [0.56, 1.8]"
    ),
    "collapse_scatter": HalfNormal(
        0.15, "1", "trial-to-trial log-sd of the critical moment (or of the threshold)"
    ),
    "displacement_threshold": LogNormal(
        0.05, 0.7, "m", "tip displacement at collapse; 95 % in [13 mm, 0.2 m]"
    ),
    "sigma": HalfNormal(0.005, "m", "tip-deflection noise per material (plus model error)"),
    "sigma_marker": HalfNormal(0.003, "m", "marker-tracking noise of profile deflections"),
    "sigma_slope": HalfNormal(0.03, "rad", "tip-slope noise (the seed's slope errors: 0.01-0.02)"),
}
