"""A held-out tube's latent conditions, integrated out: errors in variables in grouped CV.

A run fitted with errors in variables (:mod:`evertcal.calib.physics`) has true
conditions latent around the recorded ones,

    p_true = p_recorded + a_p z_sweep,    R_true = R_recorded + a_R z_specimen,
    z ~ Normal(0, 1),

one gauge offset per sweep (not per step: the model's choice, argued there) and one
radius error per specimen. A held-out specimen is a new tube, so its own offsets
z = (z_1 .. z_d) (one per sweep of the specimen with a_p > 0, and its radius error
when a_R > 0) are new draws from that prior, integrated out jointly with the tube's
modulus and collapse factor. Per posterior draw s::

    p_s = int phi_d(z) g_s(z) dz,

where g_s(z) is the plain new-tube score of :mod:`evertcal.calib.crossval` (the
modulus and collapse factor integrated by quadrature) with every term of the tube
at the shifted conditions: tip deflections, and the collapse brackets, whose moment
fractions (Q L [+ w L^2 / 2]) / (pi p_true R_true^3) move with them, exactly as
:func:`evertcal.calib.physics.latent_conditions` shifts them in the model.

Quadrature: adaptive Gauss-Hermite, centred by Laplace
------------------------------------------------------
A tube's deflections pin its offsets far inside their prior (the load-deflection
curve's bend fixes xi_L = Q L / (p R^3), hence p): Gauss-Hermite nodes placed on
the prior converge slowly, or not at all (10/20/40/80 of them gave scores 1 nat
apart on a straight LDPE tube, the hard case below). So the nodes are placed on a
Gaussian approximation of the integrand, per draw:

- theta = (u, z) with u = log E_new; Gauss-Newton steps (:func:`laplace_centre`) on
  sum_i log Normal(y_i | mu_i(u, z), sigma) + log Normal(u | m, tau) + log phi_d(z),
  the Jacobian by finite differences (steps 1e-5 in u and z), from u at the modulus
  prior's centre and z = 0, each step clipped to 0.5 in u and 1 in z. The model's
  wrinkle scale is taken at the collapse factor's median within the tube's bracket.
  The brackets are left out of the centring: their dependence on z is smooth
  (a shift of a_p / p in a bracket whose probability varies on the scale of the
  collapse scatter), and the quadrature integrates it.
- The nodes are z_k = c + L x_k, x_k the probabilists' Gauss-Hermite tensor grid of
  ``eiv_nodes`` points per dimension, (c, L L^T) the mode and the z-block of the
  inverse Gauss-Newton Hessian (the Gaussian approximation's marginal in z), with
  weights from q = Normal(c, L L^T) (:func:`hermite_nodes`):
  int phi_d(z) g(z) dz = sum_k w_k |L| exp(|x_k|^2 / 2 - |z_k|^2 / 2) g(z_k).
  Without deflections the approximation is the prior (c = 0, L = I): plain
  Gauss-Hermite on the brackets' smooth dependence.
- The deflections' Gaussian ignores how the collapse factor trades against the
  offset, so it is re-fitted (:func:`refine`): log phi_d(z) + log g(z) at 5 such nodes
  per latent, the exact plain scores, least-squares fitted by a quadratic, whose mode
  and curvature place the final nodes.
- Where the 5-node rule and the final one differ by more than 0.02 in log p, no
  Gaussian fits the integrand. The case met: a straight tube whose held loads pass
  Q_max under the scaled law has, in its pressure offset, a plateau, a spike of width
  about 0.1 where the wrinkle scale smoothmax(1, f) flattens at f = 1, and a cliff just
  beyond (80 nats over 0.4 in z). One latent is then integrated by Gauss-Legendre over
  its support (:func:`support`: out from the centre to where the log integrand is 35
  nats below its value there, within |z| <= 8; :func:`legendre_nodes`), 256 nodes
  (128 were off by 5e-3 in log p, 256 and 512 agreed to 1e-5); more than one latent
  is refused by the caller.

Each node is one plain score of all draws at once (the draws stay the vectorized
axis): about 5^d + eiv_nodes^d plain scores (and eiv_nodes^d of the brackets alone,
on the prior's nodes), about 280 for a dense one (5 + 8, 12 to find its support,
256). A true pressure would be <= 0 only at a node far in the prior's tail (the model
requires a_p < 0.2 p); it is clipped at 1 % of the recorded pressure there, where the
integrand is nil.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = [
    "hermite_nodes",
    "laplace_centre",
    "latent_dims",
    "legendre_nodes",
    "refine",
    "shift_terms",
    "support",
]

STEP = 1e-5  # finite-difference step in u = log E and in z (standard units)
P_FLOOR = 0.01  # a node's true pressure is at least this fraction of the recorded one


def latent_dims(tip, t_rows, col, c_rows, a_p, a_r, spec: int) -> list[tuple[str, int, float]]:
    """The latent conditions of specimen ``spec``: (kind, sweep or specimen index, accuracy).

    One ``("pressure", sweep, a_p[sweep])`` per sweep of its scored rows with a_p > 0,
    then ``("radius", spec, a_r[spec])`` when a_r > 0.
    """
    sweeps = set()
    if t_rows.size:
        sweeps |= {int(j) for j in tip["sweep"][t_rows]}
    if c_rows.size:
        sweeps |= {int(j) for j in col["sweep"][c_rows]}
    dims = [("pressure", j, float(a_p[j])) for j in sorted(sweeps) if a_p[j] > 0]
    if a_r[spec] > 0:
        dims.append(("radius", int(spec), float(a_r[spec])))
    return dims


def _shifts(sweep, spec, dims, z):
    """Per-draw additive shifts (S, n) of pressure and radius of rows (sweep, spec)."""
    n = len(sweep)
    dp = np.zeros((z.shape[0], n))
    dr = np.zeros((z.shape[0], n))
    for j, (kind, index, acc) in enumerate(dims):
        if kind == "pressure":
            dp = dp + np.where(np.asarray(sweep) == index, acc * z[:, j : j + 1], 0.0)
        else:
            dr = dr + np.where(np.asarray(spec) == index, acc * z[:, j : j + 1], 0.0)
    return dp, dr


def shift_terms(tip: dict, col: dict, dims, z: np.ndarray, weighted: bool):
    """The tip and collapse terms at the true conditions of latents ``z`` (S, d), per draw.

    Their ``pressure`` and ``radius`` (and the collapse term's ``pressure_held`` ...,
    ``lo``, ``hi``) become arrays (S, rows): p + a_p z[sweep], R + a_R z[specimen]; the
    bracket ends are the moment fractions (Q L [+ w L^2 / 2]) / (pi p_true R_true^3)
    (absent ends stay 0 and inf), as :func:`evertcal.calib.physics.latent_conditions`.
    """
    z = np.asarray(z, dtype=np.float64)

    def true(p, r, sweep, spec):
        dp, dr = _shifts(sweep, spec, dims, z)
        p = np.asarray(p, dtype=np.float64)
        return np.maximum(p + dp, P_FLOOR * p), np.asarray(r, dtype=np.float64) + dr

    tip2 = tip
    if tip:
        p, r = true(tip["pressure"], tip["radius"], tip["sweep"], tip["spec"])
        tip2 = {**tip, "pressure": p, "radius": r}
    col2 = col
    if col:
        col2 = dict(col)
        for end, key, present, absent in (
            ("held", "lo", col["has_lo"], 0.0),
            ("collapsed", "hi", col["has_hi"], np.inf),
        ):
            p, r = true(col[f"pressure_{end}"], col[f"radius_{end}"], col["sweep"], col["spec"])
            col2[f"pressure_{end}"], col2[f"radius_{end}"] = p, r
            moment = col[f"load_{end}"] * col[f"length_{end}"]
            if weighted:
                moment = moment + col[f"weight_{end}"] * col[f"length_{end}"] ** 2 / 2.0
            with np.errstate(invalid="ignore", divide="ignore"):
                col2[key] = np.where(present, moment / (np.pi * p * r**3), absent)
    return tip2, col2


def laplace_centre(mean, y, sigma, m, tau, d: int, iters: int = 6):
    """Mode c (S, d) and Cholesky factor L (S, d, d) of the latents' Gaussian approximation.

    ``mean(u, z)``: the tube's deflections (S, n) at u = log E (S,) and latents z (S, d);
    ``y`` (n,); ``sigma``, ``m``, ``tau`` (S,). Gauss-Newton in theta = (u, z) on the
    deflections' log-likelihood plus log Normal(u | m, tau) + log phi_d(z) (module
    docstring); tau = 0 holds u at m. Without deflections: (0, I), the prior.
    """
    S = np.shape(m)[0]
    eye = np.broadcast_to(np.eye(d), (S, d, d)).copy()
    if np.size(y) == 0:
        return np.zeros((S, d)), eye
    fixed = tau <= 0
    pp_u = np.where(fixed, 1e12, 1.0 / np.where(fixed, 1.0, tau) ** 2)
    prior = np.zeros((S, d + 1, d + 1))
    prior[:, 0, 0] = pp_u
    prior[:, 1:, 1:] = eye
    s2 = (sigma**2)[:, None]
    theta = np.zeros((S, d + 1))
    theta[:, 0] = m

    def jac(theta):
        mu = mean(theta[:, 0], theta[:, 1:])
        cols = []
        for j in range(d + 1):
            t = theta.copy()
            t[:, j] += STEP
            cols.append((mean(t[:, 0], t[:, 1:]) - mu) / STEP)
        J = np.stack(cols, axis=-1)  # (S, n, d + 1)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(mu) & np.isfinite(J).all(-1)
        mu = np.where(ok, mu, 0.0)
        J = np.where(ok[..., None], J, 0.0)
        return mu, J, ok

    for _ in range(iters):
        mu, J, ok = jac(theta)
        r = np.where(ok, y - mu, 0.0) / s2
        H = np.einsum("sni,snj->sij", J, J / s2[..., None]) + prior
        g = np.einsum("sni,sn->si", J, r)
        g[:, 0] -= (theta[:, 0] - m) * pp_u
        g[:, 1:] -= theta[:, 1:]
        step = np.linalg.solve(H, g[..., None])[..., 0]
        step[:, 0] = np.clip(step[:, 0], -0.5, 0.5)
        step[:, 1:] = np.clip(step[:, 1:], -1.0, 1.0)
        theta = theta + step
    _, J, _ = jac(theta)
    H = np.einsum("sni,snj->sij", J, J / s2[..., None]) + prior
    cov = np.linalg.inv(H)[:, 1:, 1:]
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    return theta[:, 1:], np.linalg.cholesky(cov)


def hermite_nodes(c: np.ndarray, chol: np.ndarray, k: int):
    """Nodes z (S, k^d, d) and log weights (S, k^d) for int phi_d(z) g(z) dz (module docstring).

    z = c + L x over the tensor grid x of k probabilists' Gauss-Hermite points per axis;
    log weight = log(w_x / (2 pi)^(d/2)) + log|L| + |x|^2 / 2 - |z|^2 / 2. At c = 0,
    L = I it is plain Gauss-Hermite in the prior.
    """
    d = c.shape[-1]
    x1, w1 = np.polynomial.hermite_e.hermegauss(k)
    log_w1 = np.log(w1 / np.sqrt(2.0 * np.pi))
    grid = np.array(list(itertools.product(range(k), repeat=d)))  # (K, d)
    x = x1[grid]  # (K, d)
    log_wx = log_w1[grid].sum(-1)  # (K,)
    z = c[:, None, :] + np.einsum("sij,kj->ski", chol, x)
    log_det = np.log(np.abs(np.diagonal(chol, axis1=1, axis2=2))).sum(-1)  # (S,)
    log_w = log_wx + log_det[:, None] + 0.5 * (x * x).sum(-1) - 0.5 * (z * z).sum(-1)
    return z, log_w


def refine(z: np.ndarray, log_g: np.ndarray, c: np.ndarray, chol: np.ndarray, span: float = 40.0):
    """A better Gaussian for the nodes: a quadratic fitted to the integrand at nodes ``z``.

    ``z`` (S, K, d) are nodes c + L x of :func:`hermite_nodes`, ``log_g`` (S, K) the log
    plain score there. In x, log phi_d(z) + log g(z) ~ a + b.x + x.A.x / 2 by least
    squares over the nodes within ``span`` of the largest value; the new centre is
    c + L (-A^-1 b), the new covariance L (-A^-1) L^T. Where the fit is not concave (or
    too few nodes count), (c, L) are kept.
    """
    S, K, d = z.shape
    x = np.linalg.solve(chol[:, None], (z - c[:, None, :])[..., None])[..., 0]  # (S, K, d)
    f = log_g - 0.5 * (z * z).sum(-1)
    with np.errstate(invalid="ignore"):
        use = np.isfinite(f) & (
            f > np.nanmax(np.where(np.isfinite(f), f, -np.inf), -1)[:, None] - span
        )
    iu = np.triu_indices(d)
    quad = x[..., iu[0]] * x[..., iu[1]]  # (S, K, d(d+1)/2)
    design = np.concatenate([np.ones((S, K, 1)), x, quad], axis=-1)
    P = design.shape[-1]
    dw = np.where(use[..., None], design, 0.0)
    fw = np.where(use, f, 0.0)
    gram = np.einsum("skp,skq->spq", dw, dw) + 1e-12 * np.eye(P)
    coef = np.linalg.solve(gram, np.einsum("skp,sk->sp", dw, fw)[..., None])[..., 0]
    b = coef[:, 1 : d + 1]
    A = np.zeros((S, d, d))
    A[:, iu[0], iu[1]] = coef[:, d + 1 :]
    A = A + np.swapaxes(A, 1, 2)  # x_i x_j (i < j) appears once; x_i^2 / 2 twice
    neg = -A
    ok = use.sum(-1) >= P
    eig = np.linalg.eigvalsh(np.where(ok[:, None, None], neg, np.eye(d)))
    ok &= eig.min(-1) > 1e-8
    neg = np.where(ok[:, None, None], neg, np.eye(d))
    cov_x = np.linalg.inv(neg)
    x_star = np.einsum("sij,sj->si", cov_x, b)
    c_new = c + np.einsum("sij,sj->si", chol, x_star)
    cov = np.einsum("sij,sjk,slk->sil", chol, cov_x, chol)
    cov = 0.5 * (cov + np.swapaxes(cov, 1, 2))
    chol_new = np.linalg.cholesky(cov)
    return np.where(ok[:, None], c_new, c), np.where(ok[:, None, None], chol_new, chol)


SUPPORT_STEPS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)  # outward from the centre, in z
SUPPORT_SPAN = 35.0  # nats below the centre's log integrand that end the support
Z_MAX = 8.0  # the prior's mass beyond |z| = 8 is 1e-15


def support(log_integrand, c: np.ndarray):
    """Per draw, the interval [a, b] of z outside which log phi(z) g(z) is negligible.

    ``log_integrand(z)`` (S,) -> (S,); ``c`` (S,) a point inside the mass (the refined
    centre). From c outward by :data:`SUPPORT_STEPS`, each end is the first point where
    the log integrand is more than :data:`SUPPORT_SPAN` below its value at c (or
    +-:data:`Z_MAX`): 12 evaluations, every draw at once.
    """
    c = np.clip(c, -Z_MAX, Z_MAX)
    f0 = log_integrand(c)
    ends = []
    for sign in (-1.0, 1.0):
        end = np.full(c.shape, sign * Z_MAX)
        found = np.zeros(c.shape, dtype=bool)
        for h in SUPPORT_STEPS:
            z = np.clip(c + sign * h, -Z_MAX, Z_MAX)
            with np.errstate(invalid="ignore"):
                low = ~(log_integrand(z) >= f0 - SUPPORT_SPAN)
            end = np.where(~found & low, z, end)
            found |= low
            if found.all():
                break
        ends.append(end)
    return ends[0], ends[1]


def legendre_nodes(a: np.ndarray, b: np.ndarray, n: int, panels: int = 1):
    """Nodes z (S, n panels, 1) and log weights of int_a^b phi(z) g(z) dz.

    Composite Gauss-Legendre: [a, b] cut into ``panels`` equal panels of ``n`` nodes.
    """
    x, w = np.polynomial.legendre.leggauss(n)
    edges = np.linspace(0.0, 1.0, panels + 1)
    t = (edges[:-1, None] + 0.5 * (x + 1.0) / panels).ravel()  # (panels n,) in [0, 1]
    wt = np.tile(0.5 * w / panels, panels)
    span = (b - a)[:, None]
    z = a[:, None] + span * t
    log_w = np.log(wt * span) - 0.5 * z * z - 0.5 * np.log(2.0 * np.pi)
    return z[..., None], log_w
