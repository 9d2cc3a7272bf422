"""Likelihood terms of the calibration, each with a numpy/scipy twin.

Every term exists twice: ``*_logp`` builds the PyTensor graph used by PyMC,
and ``*_logp_np`` computes the same log-density with numpy/scipy. A test checks
that the two agree to rounding over grids that include the edges.

Collapse observations are censored: a sweep brackets the critical value between
its last step that held and its first step that collapsed. With a critical
value X ~ LogNormal(log m, s), the interval term is log P(lo < X <= hi); a tube
that never collapsed contributes log P(X > last); a single row observed held or
collapsed contributes log P(X > x) or log P(X <= x).
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

__all__ = [
    "interval_logp",
    "interval_logp_np",
    "log_ndtr",
    "normal_logp",
    "normal_logp_np",
]


def _bounds_np(lo, hi):
    """Finite stand-ins for missing bounds, keeping lo < hi, and the masks of what is missing."""
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    no_lo, no_hi = lo <= 0, np.isinf(hi)
    hi_s = np.where(no_hi, np.where(no_lo, 2.0, 2.0 * lo), hi)
    lo_s = np.where(no_lo, 0.5 * hi_s, lo)
    return lo_s, hi_s, no_lo, no_hi


def _interval_np(za, zb):
    upper = za + zb > 0  # evaluate in the tail where the difference keeps its digits
    la = np.where(upper, special.log_ndtr(-zb), special.log_ndtr(za))
    lb = np.where(upper, special.log_ndtr(-za), special.log_ndtr(zb))
    d = la - lb  # <= 0; log(1 - e^d) in the form that keeps its digits on each side of -log 2
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        log1mexp = np.where(d < -np.log(2.0), np.log1p(-np.exp(d)), np.log(-np.expm1(d)))
    return lb + log1mexp


def interval_logp_np(lo, hi, median, scatter):
    """Log P(lo < X <= hi) for X ~ LogNormal(log median, scatter); lo may be 0, hi inf."""
    lo_s, hi_s, no_lo, no_hi = _bounds_np(lo, hi)
    za = (np.log(lo_s) - np.log(median)) / scatter
    zb = (np.log(hi_s) - np.log(median)) / scatter
    out = np.where(no_lo, special.log_ndtr(zb), _interval_np(za, zb))
    return np.where(no_hi, np.where(no_lo, 0.0, special.log_ndtr(-za)), out)


def normal_logp_np(y, mu, sigma):
    """Normal log-density of observations ``y`` around ``mu``."""
    return stats.norm.logpdf(y, loc=mu, scale=sigma)


def log_ndtr(z):
    """Log Phi(z) in PyTensor, to rounding: erfcx in the lower tail, erfc elsewhere.

    (``pm.logcdf`` of a standard normal differs from scipy's ``log_ndtr`` by up
    to 1e-6 relative in the upper tail on this stack, hence our own.)
    """
    import pytensor.tensor as pt

    r = np.sqrt(0.5)
    return pt.switch(
        pt.lt(z, -1.0),
        pt.log(0.5 * pt.erfcx(-z * r)) - 0.5 * pt.sqr(z),
        pt.log1p(-0.5 * pt.erfc(z * r)),
    )


def interval_logp(lo, hi, median, scatter):
    """PyTensor twin of :func:`interval_logp_np`."""
    import pytensor.tensor as pt

    lo, hi = pt.as_tensor(lo), pt.as_tensor(hi)
    # finite stand-ins keep every branch finite, so no inf or NaN reaches the gradient
    no_lo, no_hi = pt.le(lo, 0), pt.isinf(hi)
    hi_s = pt.switch(no_hi, pt.switch(no_lo, 2.0, 2.0 * lo), hi)
    lo_s = pt.switch(no_lo, 0.5 * hi_s, lo)
    za = (pt.log(lo_s) - pt.log(median)) / scatter
    zb = (pt.log(hi_s) - pt.log(median)) / scatter
    upper = pt.gt(za + zb, 0)
    la = pt.switch(upper, log_ndtr(-zb), log_ndtr(za))
    lb = pt.switch(upper, log_ndtr(-za), log_ndtr(zb))
    both = lb + pt.log1mexp(la - lb)
    out = pt.switch(no_lo, log_ndtr(zb), both)
    return pt.switch(no_hi, pt.switch(no_lo, 0.0, log_ndtr(-za)), out)


def normal_logp(y, mu, sigma):
    """PyTensor twin of :func:`normal_logp_np`."""
    import pymc as pm

    return pm.logp(pm.Normal.dist(mu, sigma), y)
