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
kernel, in PyMC's linearised form (``pm.gp.HSGP.prior_linearized``):

    delta_g(x) = sum_j (phi_j(x) - mean_g phi_j) sqrt(S(omega_j; eta_g, ell)) beta_gj,
    phi_j(x) = sin(omega_j (x - centre + B)) / sqrt(B),   omega_j = j pi / (2 B),
    S(omega; eta, ell) = eta^2 sqrt(2 pi) ell exp(-ell^2 omega^2 / 2),   beta_gj ~ N(0, 1)

on the box [centre - B, centre + B] around the tip data's xi range (B = c times its
half-width); m and c are PyMC's ``approx_hsgp_hyperparams`` for that range and the
lengthscale prior's 1 % and 99 % quantiles.

*Identifiability.* The modulus shifts log y by a constant, so each basis function is
centred over its group's tip observations (mean_g phi_j above): delta_g has mean
exactly zero over the group's data, and no constant is left for it to take from the
modulus. Everything else the modulus cannot explain stays available to it. With a
modulus per specimen (``Settings.specimen_modulus``, the default) each specimen's
modulus is such a constant, so an observation is centred over its own specimen's
tip data instead (mean_s phi_j; a specimen without tip data keeps its group's
centring): delta then describes how the deflection departs from the law along a
sweep, and the specimens' levels stay their moduli's. Centred per group only, delta
took up the tube-to-tube scatter between sweeps of different xi ranges (bundled
data: amplitudes 0.15-0.26 without specimen moduli, against 0.03-0.08 centred per
specimen, for data that have no discrepancy). The posterior's grid function is
centred per group either way.

*Sampling.* On data the law describes (the bundled data) the amplitudes go to
about 0 and NUTS meets the product eta beta: 2 chains x (500 + 500) gave 69
divergences in 1000 draws and 135 leapfrog steps per draw (15 without the term; R-hat
1.011, bulk ESS 159), and 5.3 times the wall time; a centred beta ~ N(0, eta sqrt S)
did not mix at all (R-hat 3.4). Each gradient costs 1.4 times the model's without
the term. On data with a discrepancy of the size planted in the tests (one modulus
per material) it samples well (1-14 divergences in 800 draws, 1.3 times the wall
time). Check the diagnostics of a run with the term.

*Priors.* The amplitude is a penalised-complexity prior (Simpson et al. 2017, Stat.
Sci. 32, 1): eta_g ~ Exponential(lambda) with P(eta_g > 0.2) = 0.05, shrinking
towards "the law is right" and allowing about 20 % misfits, the size of the seed's
14-17 % curvature errors. The lengthscale, shared by the groups, is
ell / Delta ~ InverseGamma(9, 7), Delta the tip data's xi range: P(ell < 0.4 Delta) =
P(ell > 2 Delta) = 0.01. Its left tail is what keeps delta smooth: a discrepancy
that wiggles within one sweep would fit the noise; one that varies over the range
of the data is a misfit of the law's shape.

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
    "AMPLITUDE_TAIL",
    "AMPLITUDE_UPPER",
    "DISCREPANCIES",
    "GRID_POINTS",
    "LENGTHSCALE_ALPHA",
    "LENGTHSCALE_BETA",
    "Basis",
    "build_basis",
    "interpolate_delta",
]

DISCREPANCIES = ("none", "hsgp")
AMPLITUDE_UPPER = 0.2  # log scale: a 20 % misfit of the deflection ...
AMPLITUDE_TAIL = 0.05  # ... has prior probability 5 % of being exceeded (PC prior)
LENGTHSCALE_ALPHA = 9.0  # ell / Delta ~ InverseGamma(alpha, beta): 1 % below 0.4,
LENGTHSCALE_BETA = 7.0  # 1 % above 2 (to two digits)
LENGTHSCALE_QUANTILES = (0.01, 0.99)  # the range m and c are chosen for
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


def lengthscale_range(span: float) -> tuple[float, float]:
    """The lengthscale prior's 1 % and 99 % quantiles for a data range ``span``."""
    from scipy import stats

    d = stats.invgamma(LENGTHSCALE_ALPHA, scale=LENGTHSCALE_BETA * span)
    lo, hi = d.ppf(LENGTHSCALE_QUANTILES)
    return float(lo), float(hi)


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
    from pymc.gp.hsgp_approx import approx_hsgp_hyperparams

    xi = np.asarray(xi, dtype=np.float64)
    if xi.size < 2 or not np.all(np.isfinite(xi)) or np.ptp(xi) <= 0:
        raise ValueError(
            "discrepancy='hsgp' needs tip deflections at two or more distinct xi_L = "
            f"Q L / (p R^3) to be informed, got {xi.size} observations"
            + (f" spanning [{xi.min():.3g}, {xi.max():.3g}]" if xi.size else "")
        )
    lo, hi = float(xi.min()), float(xi.max())
    m, c = approx_hsgp_hyperparams([lo, hi], list(lengthscale_range(hi - lo)), "expquad")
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
    lam = -math.log(AMPLITUDE_TAIL) / AMPLITUDE_UPPER
    eta = pm.Exponential("discrepancy_amplitude", lam, dims=("material", "construction"))
    ell = pm.InverseGamma(
        "discrepancy_lengthscale", LENGTHSCALE_ALPHA, LENGTHSCALE_BETA * basis.span
    )
    beta = pm.Normal(
        "discrepancy_coef", 0.0, 1.0, dims=("material", "construction", "discrepancy_basis")
    )
    weights = beta * basis.sqrt_psd(eta[..., None], ell, module=pt)  # (M, C, m)
    n_mat, n_con = basis.means.shape[:2]
    groups = n_mat * n_con
    w = weights.reshape((groups, basis.m))
    # delta_g(x) = phi(x) . w_g - mean_g . w_g: dense products, no per-row gather of w
    shift = (basis.means.reshape(groups, basis.m) * w).sum(axis=-1)  # (G,)

    def delta(xi, material, construction, specimen=None):
        g = np.asarray(material) * n_con + np.asarray(construction)
        u = np.zeros_like(g) if specimen is None else np.asarray(specimen)
        # each distinct (xi, group, specimen) once: a profile step's markers share xi_L
        keys, inverse = np.unique(
            np.column_stack([np.asarray(xi, dtype=np.float64), g, u]), axis=0, return_inverse=True
        )
        gk, uk = keys[:, 1].astype(int), keys[:, 2].astype(int)
        onehot = (gk[:, None] == np.arange(groups)).astype(np.float64)
        phi = basis.phi(keys[:, 0])
        if basis.unit_means is None or specimen is None:
            at = (pt.dot(phi, w.T) * onehot).sum(axis=-1) - pt.dot(onehot, shift)
        else:
            # centred on the specimen's own tip data, where it has some
            own = basis.unit_means[uk]
            centre = np.where(np.isfinite(own), own, basis.means.reshape(groups, -1)[gk])
            at = (pt.dot(phi - centre, w.T) * onehot).sum(axis=-1)
        return at[inverse.reshape(-1)]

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
