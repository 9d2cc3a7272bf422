"""Approximate posteriors: Laplace on an exactly Gaussian posterior, and the run structure.

The structural tests fit the load-sweep scene of the bundled data (a few hundred rows)
and compare the approximate runs with what a NUTS run of the same model holds.
"""

import json
import math

import arviz as az
import numpy as np
import pymc as pm
import pytest

from evertcal.calib import approx, fit
from evertcal.calib.model import Settings, build_model, prepare
from evertcal.datasets import load_default

# The Laplace Hessian comes from central differences of the gradient, which are exact
# for the linear gradient of a Gaussian log-density up to rounding: eps * |g| / step,
# about 1e-16 * 1e3 / 1e-4 = 1e-9 relative here. 1e-6 leaves room for the optimiser,
# which stops where the gradient is below 1e-6 (a mean error of 1e-6 * variance).
LAPLACE_RTOL = 1e-6
DRAWS = 100
ADVI_STEPS = {"n": 200}  # structure only: a short ADVI fit is still a run of its kind


def _regression():
    """y = a + b x + N(0, s^2) with Normal priors: a bivariate Gaussian posterior."""
    rng = np.random.default_rng(7)
    x = np.linspace(-1.0, 2.0, 25)
    y = 0.3 + 1.7 * x + rng.normal(0.0, 0.5, x.size)
    m0, s0, s = np.array([0.0, 1.0]), np.array([2.0, 3.0]), 0.5
    with pm.Model() as model:
        a = pm.Normal("a", m0[0], s0[0])
        b = pm.Normal("b", m0[1], s0[1])
        pm.Deterministic("slope_squared", b**2)
        pm.Normal("y", a + b * x, s, observed=y)
    # conjugate update, computed independently: precision = prior + X^T X / s^2
    design = np.column_stack([np.ones_like(x), x])
    precision = np.diag(1 / s0**2) + design.T @ design / s**2
    cov = np.linalg.inv(precision)
    mean = cov @ (m0 / s0**2 + design.T @ y / s**2)
    return model, mean, cov


def test_laplace_is_exact_on_a_gaussian_posterior():
    model, mean, cov = _regression()
    space = approx.FlatSpace(model)
    q = approx.laplace(space, **approx.OPTIONS["laplace"])
    order = [space.slices["a"].start, space.slices["b"].start]
    np.testing.assert_allclose(q.mean[order], mean, rtol=LAPLACE_RTOL)
    np.testing.assert_allclose(q.cov[np.ix_(order, order)], cov, rtol=LAPLACE_RTOL)
    assert q.info["clipped_eigenvalues"] == 0


def test_laplace_draws_reproduce_the_analytic_moments():
    model, mean, cov = _regression()
    draws = 4000
    tree = approx.sample(model, "laplace", draws=draws, seed=3)
    post = tree["posterior"]
    assert dict(post.sizes) == {"chain": 1, "draw": draws}
    sd = np.sqrt(np.diag(cov))
    for i, name in enumerate(("a", "b")):
        x = post[name].values.ravel()
        # Monte Carlo: the mean of n draws has sd sd/sqrt(n), the sd about sd/sqrt(2n);
        # 4 of those is a 6e-5 two-sided miss per check if the draws are right
        assert abs(x.mean() - mean[i]) < 4 * sd[i] / math.sqrt(draws)
        assert abs(x.std(ddof=1) - sd[i]) < 4 * sd[i] / math.sqrt(2 * draws)
    # deterministics are pushed through with the draws
    np.testing.assert_allclose(post["slope_squared"].values, post["b"].values ** 2)
    # q is the posterior: lp - log q is the log normaliser, the same for every draw
    info = json.loads(tree.attrs["approximation"])
    assert info["pareto_k"] == -math.inf
    lw = tree["sample_stats"]["log_weight"].values
    assert np.ptp(lw) < approx.EQUAL_LOG_WEIGHTS


def test_laplace_transforms_a_positive_parameter():
    # sigma ~ HalfNormal: the Gaussian lives on log sigma, so every draw is positive, and
    # the mode of log sigma (Jacobian included) is where d/du [log p(e^u) + u] = 0
    with pm.Model() as model:
        pm.HalfNormal("sigma", 1.0)
    tree = approx.sample(model, "laplace", draws=500, seed=1)
    sigma = tree["posterior"]["sigma"].values
    assert np.all(sigma > 0)
    # log p(e^u) + u = -e^{2u}/2 + u: the mode is u = 0, the curvature there -2
    log_sigma = np.log(sigma)
    assert abs(log_sigma.mean()) < 4 * math.sqrt(0.5) / math.sqrt(500)
    assert abs(log_sigma.std(ddof=1) - math.sqrt(0.5)) < 4 * math.sqrt(0.5) / math.sqrt(1000)


def test_hessian_fd_matches_the_analytic_hessian():
    # f = x0^2 x1 + sin(x1): H = [[2 x1, 2 x0], [2 x0, -sin x1]]
    def grad(x):
        return np.array([2 * x[0] * x[1], x[0] ** 2 + math.cos(x[1])])

    x = np.array([0.7, -1.3])
    expected = np.array([[2 * x[1], 2 * x[0]], [2 * x[0], -math.sin(x[1])]])
    # central differences: error h^2 f''' / 6 with h = 1e-4 * max(1, |x|) ~ 1e-8
    np.testing.assert_allclose(approx.hessian_fd(grad, x, 1e-4), expected, atol=1e-7)


@pytest.mark.parametrize("step", [0.0, -1e-4, math.nan])
def test_hessian_fd_rejects_bad_steps(step):
    with pytest.raises(ValueError, match="step must be a finite number > 0"):
        approx.hessian_fd(lambda x: x, np.zeros(2), step)


def test_pareto_k_of_heavy_and_light_tails():
    rng = np.random.default_rng(0)
    # log-weights of a Pareto(alpha) variable: k = 1/alpha
    heavy = np.log(rng.pareto(1.0, 4000) + 1)  # k = 1
    light = rng.normal(0.0, 0.1, 4000)  # nearly equal weights: k well below 0.5
    assert approx.pareto_k(heavy) > approx.PARETO_K_OK
    assert approx.pareto_k(light) < 0.5
    assert approx.pareto_k(np.r_[light, -np.inf]) == math.inf


def test_pareto_k_rejects_too_few_weights():
    with pytest.raises(ValueError, match="at least 10 values"):
        approx.pareto_k(np.zeros(5))


@pytest.fixture(scope="module")
def sweep():
    ds = load_default()
    keep = np.flatnonzero(ds["scene"].values.astype(str) == "load_sweep")
    out = ds.isel(obs=keep)
    out.attrs = dict(ds.attrs)
    return out


@pytest.fixture(scope="module")
def runs(sweep):
    settings = Settings("load")
    return {
        method: fit.calibrate(
            sweep,
            settings,
            sampler=method,
            draws=DRAWS,
            seed=2,
            progress=False,
            options=None if method == "laplace" else ADVI_STEPS,
        )
        for method in approx.GAUSSIAN_METHODS
    }


def _expected_names(sweep):
    """What a NUTS run of the same model holds, from the model itself."""
    model = build_model(prepare(sweep), Settings("load"))
    posterior = {rv.name for rv in model.free_RVs} | {d.name for d in model.deterministics}
    posterior.discard("collapse_loglik")  # moved to log_likelihood as "collapse"
    observed = {rv.name for rv in model.observed_RVs}
    return posterior, observed


@pytest.mark.slow  # fits a model
@pytest.mark.parametrize("method", approx.GAUSSIAN_METHODS)
def test_approximate_run_has_the_groups_and_names_of_a_nuts_run(runs, sweep, method):
    run = runs[method]
    posterior, observed = _expected_names(sweep)
    assert {
        "posterior",
        "posterior_predictive",
        "log_likelihood",
        "observed_data",
        "sample_stats",
        "constant_data",
        "evertcal_data",
    } <= set(run.children)
    post = run["posterior"]
    assert set(post.data_vars) == posterior
    assert dict(post.sizes)["chain"] == 1 and dict(post.sizes)["draw"] == DRAWS
    assert set(run["log_likelihood"].data_vars) == observed | {"collapse"}
    assert set(run["posterior_predictive"].data_vars) == observed
    assert set(run["observed_data"].data_vars) == observed
    sampler = json.loads(run.attrs["sampler"])
    assert sampler["sampler"] == method and sampler["approximate"] is True
    assert sampler["inference_s"] <= sampler["wall_s"]
    # stage times: built, sampled and the observed terms, within the call's wall time
    st = sampler["stages"]
    assert {"build_s", "sample_s", "terms_s"} <= set(st) and min(st.values()) >= 0
    assert sum(st[k] for k in ("build_s", "sample_s", "terms_s")) <= sampler["wall_s"]
    assert fit.run_settings(run) == Settings("load")
    # every draw of the collapse term is a finite log-probability (<= 0)
    ll = run["log_likelihood"]["collapse"].values
    assert np.all(np.isfinite(ll)) and np.all(ll <= 0)


@pytest.mark.slow  # fits a model
@pytest.mark.parametrize("method", approx.GAUSSIAN_METHODS)
def test_summary_and_diagnostics_of_an_approximate_run(runs, method):
    run = runs[method]
    table = fit.summary(run)
    assert {"modulus[LDPE]", "collapse_scatter", "sigma[nylon,straight]"} <= set(table)
    for row in table.values():
        assert row["q05"] <= row["mean"] <= row["q95"] and row["sd"] > 0
    diag = fit.diagnostics(run)
    assert math.isnan(diag["max_r_hat"])  # one pseudo-chain: R-hat does not apply
    assert diag["divergences"] == 0
    assert diag["method"] == method and "R-hat" in diag["note"]
    warnings = fit.diagnostic_warnings(diag)
    assert any(method in w and "NUTS" in w for w in warnings)


@pytest.mark.slow  # fits a model
@pytest.mark.parametrize("method", approx.GAUSSIAN_METHODS)
def test_approximate_run_round_trips_through_a_file(runs, sweep, tmp_path, method):
    run = runs[method]
    back = fit.load_run(fit.save_run(run, tmp_path / f"{method}.nc"), sweep)
    np.testing.assert_array_equal(
        back["posterior"]["collapse_factor"].values, run["posterior"]["collapse_factor"].values
    )
    assert fit.approximation(back) == fit.approximation(run)
    assert fit.diagnostics(back)["method"] == method


def test_the_flat_space_sees_the_potentials(sweep):
    # the specimen collapse variables are pm.Flat with their law in a Potential: the
    # log-density the approximations fit must be the model's full one, Potentials included
    model = build_model(prepare(sweep), Settings("load"))
    space = approx.FlatSpace(model)
    x = space.x0 + np.random.default_rng(5).normal(0.0, 0.05, space.size)
    point = space.point(x)
    parts = {
        name: float(
            model.compile_fn(term, inputs=model.value_vars, on_unused_input="ignore")(point)
        )
        for name, term in (
            ("free", model.varlogp),
            ("observed", model.observedlogp),
            ("potentials", model.potentiallogp),
        )
    }
    assert abs(parts["potentials"]) > 1.0  # the Potential is not negligible here
    lp, grad = space.logp_grad(x)
    assert lp == pytest.approx(sum(parts.values()), rel=1e-12)
    # the gradient is that of the same density: a central difference along a random line
    d = np.random.default_rng(6).normal(size=space.size)
    h = 1e-6
    slope = (space.logp_grad(x + h * d)[0] - space.logp_grad(x - h * d)[0]) / (2 * h)
    assert slope == pytest.approx(grad @ d, rel=1e-5)


@pytest.mark.slow  # fits a model
def test_laplace_under_the_displacement_law(sweep):
    # the displacement law's collapse term is a Potential on the model deflections
    run = fit.calibrate(
        sweep, Settings("displacement"), sampler="laplace", draws=DRAWS, progress=False
    )
    assert "displacement_threshold" in run["posterior"]
    assert "collapse_factor" in run["posterior"]  # the deflection model still has f_s
    ll = run["log_likelihood"]["collapse"].values
    assert np.all(np.isfinite(ll)) and np.all(ll <= 0)
    assert fit.run_settings(run).collapse_law == "displacement"


def test_smc_refuses_the_flat_specimen_variables(sweep):
    with pytest.raises(approx.ApproximationError, match=r"pm\.Flat"):
        fit.calibrate(sweep, sampler="smc", draws=10, progress=False)


@pytest.mark.slow
def test_smc_runs_where_the_model_has_no_flat_variables():
    model, mean, cov = _regression()
    tree = approx.sample(model, "smc", draws=500, seed=4, options={"chains": 2})
    x = tree["posterior"]["b"]
    ess = float(az.ess(tree, var_names=["b"])["b"])
    sd = math.sqrt(cov[1, 1])
    # the Monte Carlo sd of the mean is sd / sqrt(ESS): 4 of them, 6e-5 two-sided
    assert abs(float(x.mean()) - mean[1]) < 4 * sd / math.sqrt(ess)
    assert json.loads(tree.attrs["approximation"])["method"] == "smc"


@pytest.mark.slow
def test_approximate_and_nuts_runs_have_the_same_structure(runs, sweep):
    nuts = fit.calibrate(sweep, Settings("load"), draws=50, tune=50, chains=1, progress=False)
    for method, run in runs.items():
        assert set(run.children) == set(nuts.children), method
        for group in ("posterior", "log_likelihood", "posterior_predictive", "observed_data"):
            assert set(run[group].data_vars) == set(nuts[group].data_vars), (method, group)
            for name in run[group].data_vars:
                assert run[group][name].dims == nuts[group][name].dims, (method, name)
        assert set(nuts.attrs) <= set(run.attrs), method
        assert set(fit.summary(run)) == set(fit.summary(nuts)), method


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"sampler": "vb"}, "sampler must be one of"),
        ({"sampler": "nutpie", "options": {"n": 10}}, "options are for the approximate methods"),
        ({"sampler": "advi", "options": {"steps": 10}}, r"unknown options \['steps'\]"),
    ],
)
def test_calibrate_rejects_bad_methods_and_options(sweep, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit.calibrate(sweep, progress=False, **kwargs)


def test_sample_rejects_an_unknown_method():
    model, _, _ = _regression()
    with pytest.raises(ValueError, match="method must be one of"):
        approx.sample(model, "mcmc")
