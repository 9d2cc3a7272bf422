"""Every likelihood term against its numpy/scipy twin, over grids that include the edges."""

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest
from scipy import special, stats

from evertcal.calib import likelihood as lk
from evertcal.calib.priors import PRIORS

# Twins agree to rounding: a few ulp of the log-density, relative to its size.
RTOL = 1e-12
ATOL = 1e-13


@pytest.fixture(scope="module")
def interval_fn():
    lo, hi = pt.dvectors("lo", "hi")
    m, s = pt.dscalars("m", "s")
    out = lk.interval_logp(lo, hi, m, s)
    return pytensor.function([lo, hi, m, s], [out, *pytensor.grad(out.sum(), [m, s])])


EDGES_LO = [0.0, 1e-300, 0.3, 0.9, 1.0, 1.5, 40.0]
EDGES_HI = [1e-200, 0.5, 0.95, 1.1, 2.0, 1e3, np.inf]


@pytest.mark.parametrize("scatter", [0.005, 0.05, 0.3, 2.0])
@pytest.mark.parametrize("median", [0.02, 1.0, 1.05, 50.0])
def test_interval_twin_agrees_over_edges(interval_fn, median, scatter):
    lo, hi = np.meshgrid(EDGES_LO, EDGES_HI)
    keep = lo < hi
    lo, hi = lo[keep], hi[keep]
    ref = lk.interval_logp_np(lo, hi, median, scatter)
    got, *grads = interval_fn(lo, hi, median, scatter)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, rtol=RTOL, atol=ATOL)
    assert all(np.isfinite(g) for g in grads)


def test_interval_twin_on_a_narrow_bracket(interval_fn):
    # P(a < X <= b) for b - a = 2e-6 cancels: both sides lose about log10(1 / width) = 6
    # digits to the difference of two Phi values, so they agree to about 1e-16 / 2e-6.
    lo, hi = np.array([0.999999]), np.array([1.000001])
    for scatter in (0.005, 0.05, 0.3):
        got = interval_fn(lo, hi, 1.05, scatter)[0]
        np.testing.assert_allclose(got, lk.interval_logp_np(lo, hi, 1.05, scatter), rtol=1e-9)


def test_interval_twin_is_a_probability_against_scipy_lognormal():
    # independent reference: the lognormal cdf difference straight from scipy.stats
    lo = np.array([0.5, 0.8, 1.0, 1.2])
    hi = np.array([0.7, 1.0, 1.3, 5.0])
    d = stats.lognorm(s=0.2, scale=1.1)
    np.testing.assert_allclose(
        lk.interval_logp_np(lo, hi, 1.1, 0.2), np.log(d.cdf(hi) - d.cdf(lo)), rtol=1e-12
    )


def test_interval_limits():
    # no lower bound: P(X <= hi); no upper bound: P(X > lo)
    d = stats.lognorm(s=0.1, scale=1.0)
    np.testing.assert_allclose(lk.interval_logp_np(0.0, 1.1, 1.0, 0.1), d.logcdf(1.1), rtol=1e-13)
    np.testing.assert_allclose(lk.interval_logp_np(0.9, np.inf, 1.0, 0.1), d.logsf(0.9), rtol=1e-13)
    np.testing.assert_allclose(lk.interval_logp_np(0.0, np.inf, 1.0, 0.1), 0.0, atol=1e-190)


def test_log_ndtr_matches_scipy_to_rounding():
    z = pt.dvector("z")
    f = pytensor.function([z], lk.log_ndtr(z))
    grid = np.concatenate([np.linspace(-40, 40, 801), [-1.0, -1.0 - 1e-15, 0.0]])
    np.testing.assert_allclose(f(grid), special.log_ndtr(grid), rtol=1e-13, atol=1e-300)


def test_normal_twin():
    y, mu = pt.dvectors("y", "mu")
    s = pt.dscalar("s")
    f = pytensor.function([y, mu, s], lk.normal_logp(y, mu, s))
    yy = np.array([0.0, 0.01, -0.02, 1.0])
    mm = np.array([0.0, 0.011, 0.0, 1e3])
    np.testing.assert_allclose(f(yy, mm, 0.002), lk.normal_logp_np(yy, mm, 0.002), rtol=RTOL)


@pytest.mark.parametrize("name", sorted(PRIORS))
def test_prior_twins_agree(name):
    import pymc as pm

    prior = PRIORS[name]
    with pm.Model():
        rv = prior.pymc("x")
    d = prior.scipy()
    xs = d.ppf([1e-6, 0.05, 0.5, 0.95, 1 - 1e-6])
    got = pm.logp(rv, xs).eval()
    # PyMC's LogNormal log-density at mu = log(2e8) sits 1.2e-8 above scipy's at every x
    # (a constant, measured; it cancels in every posterior), hence the absolute tolerance.
    np.testing.assert_allclose(got, d.logpdf(xs), rtol=1e-10, atol=2e-8)
