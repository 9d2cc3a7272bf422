"""A model-discrepancy term: a smooth function delta(xi_L) on the log deflection.

Kennedy and O'Hagan (2001, J. R. Stat. Soc. B 63, 425) add to a calibrated model a
smooth function that absorbs what the physics leaves out, so that the data's misfit
is not forced into the parameters and the noise. With ``Settings.discrepancy =
"hsgp"`` every deflection-type mean is multiplied by exp(delta_g(xi_L)):

    y = Q L^3 / (3 pi E_s t R^3) h(xi_L / s_s) exp(delta_g(xi_L)),   xi_L = Q L / (p R^3)

Choices, and why
----------------
*Where it enters.* The sweep tip deflections (``tip``), the tip slopes (``slope``),
the profile markers (``marker``: the whole curve is scaled, its shape is left to the
law) and, under the displacement law, the model deflections at each collapse
bracket's ends (a tube collapses when its *true* deflection reaches the threshold).
The obstacle scene carries none: its load is latent and is inferred from the imposed
tip displacement, so a factor on its deflection would be absorbed entirely by that
load. The load law's collapse term has no deflection in it and is unchanged.

*Its argument.* The recorded xi_L (at scale 1), not the model's wrinkle-scaled
xi_L / s_s: the basis is then a constant of the data (no parameter moves it), which
keeps the term cheap, and the discrepancy is a function of what was measured.

*Its groups.* One function per (material, construction). Everted and straight
tubes differ in exactly what the law leaves out (an everted tube carries its tail
and eversion creases, a straight one does not), so one function per material would
average two different misfits; and the tip noise is per group by default too. A new
tube of a group shares its group's delta: the discrepancy is a property of the law
on those tubes, not of one tube (:mod:`evertcal.calib.draws`).

*Form.* A Hilbert-space approximate GP (Solin and Saerkkae 2020, Stat. Comput. 30,
419; Riutort-Mayol et al. 2023, Stat. Comput. 33, 17) with a squared-exponential
kernel of fixed amplitude and lengthscale, in PyMC's linearised form
(``pm.gp.HSGP.prior_linearized``):

    delta_g(x) = sum_j (phi_j(x) - mean_g phi_j) sqrt(S(omega_j; eta, ell)) beta_gj,
    phi_j(x) = sin(omega_j (x - centre + B)) / sqrt(B),   omega_j = j pi / (2 B),
    S(omega; eta, ell) = eta^2 sqrt(2 pi) ell exp(-ell^2 omega^2 / 2),   beta_gj ~ N(0, 1)

on the box [centre - B, centre + B] around the tip data's xi range (B = c times its
half-width), with m and c from Riutort-Mayol et al.'s rules for ell (:func:`basis_size`:
m = 5, c = 4.8). The coefficients are the only variables: a ridge (Gaussian) prior on
a fixed smooth basis, so delta is a priori a GP of known covariance, and the
posterior is as Gaussian as the likelihood makes it.

*Identifiability.* The modulus shifts log y by a constant, so each basis function is
centred over its group's tip observations (mean_g phi_j above): delta_g has mean
exactly zero over the group's data, and no constant is left for it to take from the
modulus. Everything else the modulus cannot explain stays available to it. With a
modulus per specimen (``Settings.specimen_modulus``, the default) each specimen's
modulus is such a constant, so an observation is centred over its own specimen's
tip data instead (mean_s phi_j; a specimen without tip data keeps its group's
centring): delta then describes how the deflection departs from the law along a
sweep, and the specimens' levels stay their moduli's. Centred per group only, delta
took up the tube-to-tube scatter between sweeps of different xi ranges (bundled data,
under the former prior below: amplitudes 0.15-0.26 without specimen moduli, against
0.03-0.08 centred per specimen, for data that have no discrepancy). The posterior's grid function is
centred per group either way.

*Priors, and why they are fixed.* The amplitude eta = 0.2 / z_0.975 = 0.102: a misfit
of 20 % at a given xi_L (the size of the seed's 14-17 % curvature errors) has prior
probability 5 %. The lengthscale ell = 0.75 Delta, Delta the tip data's xi range
(between the mode 0.70 and the median 0.81 of the former prior below): a
discrepancy that wiggles within one sweep would fit the noise; one that varies over
the range of the data is a misfit of the law's shape. Kennedy and O'Hagan themselves
fixed the discrepancy's hyperparameters at estimates rather than integrate over
them. Here fixing them is what lets the term sample where the data need none:

- Before (eta_g ~ Exponential with P(eta_g > 0.2) = 0.05 per group, ell / Delta ~
  InverseGamma(9, 7) shared, m = 27 and c = 12.8 from that prior's 1 % and 99 %
  quantiles): on the bundled data, which the law fits, the amplitudes went to about 0
  and NUTS met the product eta beta, a funnel. nutpie, 2 chains x (1000 + 1000):
  98 divergences in 2000 draws, 30 leapfrog steps per draw (15 without the term),
  min bulk ESS 166 (the lengthscale), max R-hat 1.013. A centred beta ~ N(0, eta
  sqrt S) did not mix at all (R-hat 3.4, 2 x 500).
- The basis is not the cause: with ell fixed at 0.75 Delta (m = 5) and the
  per-group PC amplitude kept, the same run gave 52 divergences, 25 steps per draw,
  R-hat 1.019 and min bulk ESS 208, both at the amplitude.
- Fixed eta and ell (this form): 0 divergences in 2000 draws, 15 steps per draw as
  without the term, max R-hat 1.009 and min bulk ESS 358 (the collapse scatter; 1.012
  and 373 in the run without the term); the moduli's means within 0.7 % of that run's.

What is given up: the data cannot shrink delta's prior towards 0 or widen it. Where
the data are informative (every group's sweeps) delta's posterior is theirs; where
they are not, its band is the prior's +-20 %, which is the honest statement of how
far the law may be off there. On data with a planted discrepancy of +-0.17 it is
recovered within its band, and the moduli are covered
(``tests/calib/test_discrepancy_recovery.py``).

*Cost.* The funnel's doubled trajectories are gone, but sampling still took 3.7 times
the wall time of the run without the term (5.7 times its CPU time; 4.2 and 7.3 before),
at equal steps per draw: inside nutpie a step costs about 5 times as much, while the
log-density and gradient called from Python cost 1.1-1.8 times as much. Where the rest
goes is not known yet.

*Outside the data.* delta is evaluated at xi clipped to the tip data's range: beyond
it a prediction carries the edge value (the basis reflects at the box's walls, and
nothing there was observed).

The posterior keeps ``discrepancy`` (material, construction, ``discrepancy_xi``), the
function on a grid of :data:`GRID_POINTS` over the data's range, from which
predictions interpolate (numpy only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "AMPLITUDE",
    "AMPLITUDE_TAIL",
    "AMPLITUDE_UPPER",
    "DISCREPANCIES",
    "GRID_POINTS",
    "LENGTHSCALE",
    "Basis",
    "basis_size",
    "build_basis",
    "interpolate_delta",
]

DISCREPANCIES = ("none", "hsgp")
AMPLITUDE_UPPER = 0.2  # log scale: a 20 % misfit of the deflection at a given xi_L ...
AMPLITUDE_TAIL = 0.05  # ... has prior probability 5 % of being exceeded (two-sided)
AMPLITUDE = AMPLITUDE_UPPER / 1.959963984540054  # eta = 0.2 / z_0.975, the GP's sd
LENGTHSCALE = 0.75  # ell / Delta, fixed: between the former InverseGamma(9, 7)'s mode and median
BOX_FACTOR, BASIS_FACTOR = 3.2, 1.75  # Riutort-Mayol et al. (2023), squared exponential
GRID_POINTS = 41  # the posterior's delta grid; linear interpolation error < 1e-3 eta


@dataclass(frozen=True)
class Basis:
    """The fixed HSGP basis of a dataset's discrepancy, and its centring per group."""

    centre: float  # midpoint of the tip data's xi range
    half_width: float  # B, the box's half-width (c times the range's half-width)
    m: int
    c: float
    xi_min: float
    xi_max: float
    means: np.ndarray  # (n_material, n_construction, m): mean of phi_j over each group's data
    unit_means: np.ndarray | None = None  # (n_specimen, m): per specimen, where centred so

    @property
    def omega(self) -> np.ndarray:
        """Square roots of the Laplacian's eigenvalues on the box, j pi / (2 B), j = 1..m."""
        return np.pi * np.arange(1, self.m + 1) / (2.0 * self.half_width)

    @property
    def span(self) -> float:
        """Delta, the tip data's xi range (the lengthscale's unit)."""
        return self.xi_max - self.xi_min

    @property
    def lengthscale(self) -> float:
        """The fixed lengthscale, ell = LENGTHSCALE Delta."""
        return LENGTHSCALE * self.span

    def phi(self, xi) -> np.ndarray:
        """Eigenfunctions sin(omega_j (x - centre + B)) / sqrt(B), x = clip(xi); shape (..., m)."""
        x = np.clip(np.asarray(xi, dtype=np.float64), self.xi_min, self.xi_max)
        arg = (x - self.centre + self.half_width)[..., None] * self.omega
        return np.sin(arg) / math.sqrt(self.half_width)

    def centred(self, xi, material, construction) -> np.ndarray:
        """phi_j(xi) less its mean over the group's tip data; shape (n, m)."""
        return self.phi(xi) - self.means[material, construction]

    def grid(self) -> np.ndarray:
        """The xi grid on which the posterior keeps delta."""
        return np.linspace(self.xi_min, self.xi_max, GRID_POINTS)

    def sqrt_psd(self, eta, ell, module=np):
        """Square roots of S(omega_j), squared-exponential kernel; eta (..., 1) broadcasts."""
        w = self.omega
        return (
            eta * module.sqrt(math.sqrt(2.0 * math.pi) * ell) * module.exp(-0.25 * (ell * w) ** 2)
        )


def basis_size(span: float, lengthscale: float) -> tuple[int, float]:
    """(m, c) for a squared-exponential HSGP of ``lengthscale`` over a range ``span``.

    Riutort-Mayol et al. (2023), eqs. 14-15 with PyMC's ``approx_hsgp_hyperparams``
    constants: c = max(3.2 ell / S, 1.2) and m = floor(1.75 c S / ell), S = span / 2.
    For ell = 0.75 span: c = 4.8 and m = 5.
    """
    half = 0.5 * span
    c = max(BOX_FACTOR * lengthscale / half, 1.2)
    return int(BASIS_FACTOR * c * half / lengthscale), float(c)


def build_basis(
    xi, material, construction, n_material: int, n_construction: int, specimen=None, n_specimen=0
) -> Basis:
    """The basis over the tip observations' xi_L, centred per (material, construction).

    A group without tip observations is centred on all of them (its delta is then the
    prior's, a function no datum of its own informs). With ``specimen`` (each tip
    observation's specimen index, of ``n_specimen``) the observations are centred per
    specimen as well (``unit_means``; a specimen without tip observations keeps its
    group's centring): for a model with a modulus per specimen, whose constants those are.
    """
    xi = np.asarray(xi, dtype=np.float64)
    if xi.size < 2 or not np.all(np.isfinite(xi)) or np.ptp(xi) <= 0:
        raise ValueError(
            "discrepancy='hsgp' needs tip deflections at two or more distinct xi_L = "
            f"Q L / (p R^3) to be informed, got {xi.size} observations"
            + (f" spanning [{xi.min():.3g}, {xi.max():.3g}]" if xi.size else "")
        )
    lo, hi = float(xi.min()), float(xi.max())
    m, c = basis_size(hi - lo, LENGTHSCALE * (hi - lo))
    basis = Basis(
        centre=0.5 * (lo + hi),
        half_width=c * 0.5 * (hi - lo),
        m=int(m),
        c=float(c),
        xi_min=lo,
        xi_max=hi,
        means=np.zeros((n_material, n_construction, int(m))),
    )
    phi = basis.phi(xi)
    means = np.broadcast_to(phi.mean(axis=0), basis.means.shape).copy()
    for i in range(n_material):
        for k in range(n_construction):
            mine = (np.asarray(material) == i) & (np.asarray(construction) == k)
            if mine.any():
                means[i, k] = phi[mine].mean(axis=0)
    object.__setattr__(basis, "means", means)
    if specimen is not None:
        specimen = np.asarray(specimen)
        units = np.full((n_specimen, int(m)), np.nan)
        for u in np.unique(specimen):
            units[u] = phi[specimen == u].mean(axis=0)
        object.__setattr__(basis, "unit_means", units)
    return basis


def add_to_model(basis: Basis, coords_model):
    """Create the discrepancy's variables in the current PyMC model; return delta(xi, g).

    The returned callable maps constant arrays (xi, material index, construction index)
    to the tensor delta_g(xi) of the module docstring.
    """
    import pymc as pm
    import pytensor.tensor as pt

    coords_model.add_coord("discrepancy_basis", np.arange(basis.m))
    coords_model.add_coord("discrepancy_xi", basis.grid())
    beta = pm.Normal(
        "discrepancy_coef", 0.0, 1.0, dims=("material", "construction", "discrepancy_basis")
    )
    # fixed amplitude and lengthscale: the basis's prior scales are constants
    weights = beta * basis.sqrt_psd(AMPLITUDE, basis.lengthscale)  # (M, C, m)
    n_mat, n_con = basis.means.shape[:2]
    groups = n_mat * n_con
    flat = weights.reshape((groups * basis.m,))  # index g m + j, g = material n_con + con

    def delta(xi, material, construction, specimen=None):
        # delta_n = sum_j (phi_j(x_n) - centre_nj) w_{g_n j} = A_n . flat, with the constant
        # design A_n = (phi(x_n) - centre_n) in group g_n's block and 0 elsewhere: one
        # matrix-vector product (no gather of w, no scatter in the gradient)
        g = np.asarray(material) * n_con + np.asarray(construction)
        phi = basis.phi(xi)
        centre = basis.means.reshape(groups, basis.m)[g]
        if basis.unit_means is not None and specimen is not None:
            # centred on the specimen's own tip data, where it has some
            own = basis.unit_means[np.asarray(specimen)]
            centre = np.where(np.isfinite(own), own, centre)
        design = np.zeros((g.size, groups, basis.m))
        design[np.arange(g.size), g] = phi - centre
        return pt.dot(design.reshape(g.size, -1), flat)

    grid = basis.grid()
    on_grid = (basis.phi(grid)[None, None] - basis.means[:, :, None]) * weights[:, :, None]
    pm.Deterministic(
        "discrepancy",
        on_grid.sum(axis=-1),
        dims=("material", "construction", "discrepancy_xi"),
    )
    return delta


def interpolate_delta(grid, values, xi) -> np.ndarray:
    """The draws of delta at ``xi``: linear between grid points, edge values beyond them.

    ``values`` has shape (n_draws, n_grid); returns shape (n_draws, *xi.shape).
    """
    grid = np.asarray(grid, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    x = np.clip(np.asarray(xi, dtype=np.float64).reshape(-1), grid[0], grid[-1])
    k = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    t = (x - grid[k]) / (grid[k + 1] - grid[k])
    out = values[:, k] * (1.0 - t) + values[:, k + 1] * t
    return out.reshape((values.shape[0], *np.shape(xi)))
