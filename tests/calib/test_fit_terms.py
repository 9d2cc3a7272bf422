"""The observed terms of a run: one numba-compiled graph, the log-likelihood and replicates.

No sampling: the posterior is a set of hand-made draws of a two-variable model, and the
references are scipy's Normal log density and the replicates' standardised moments. The
tests that evaluate the graph are marked slow for its numba compilation (seconds), not
for sampling.
"""

import numpy as np
import pytest
import xarray as xr
from scipy import stats

from evertcal.calib import fit

N_OBS, CHAINS, DRAWS = 5, 2, 400


@pytest.fixture(scope="module")
def model_and_tree():
    import pymc as pm

    y = np.linspace(-1.0, 1.0, N_OBS)
    x_obs = np.arange(N_OBS, dtype=float)
    with pm.Model(coords={"obs": range(N_OBS)}) as model:
        a = pm.Normal("a", 0.0, 1.0)
        s = pm.HalfNormal("s", 1.0)  # a log-transformed variable: the draws are its values
        pm.Normal("y", mu=a * x_obs, sigma=s, observed=y, dims="obs")
    rng = np.random.default_rng(3)
    post = xr.Dataset(
        {
            "a": (("chain", "draw"), rng.normal(0.1, 0.05, (CHAINS, DRAWS))),
            "s": (("chain", "draw"), rng.uniform(0.5, 1.5, (CHAINS, DRAWS))),
        },
        coords={"chain": range(CHAINS), "draw": range(DRAWS)},
    )
    tree = xr.DataTree.from_dict({"posterior": post})
    fit.observed_terms(tree, model, seed=0)
    return model, tree, x_obs, y


def test_the_terms_graph_runs_on_numba_not_c():
    import pymc as pm
    from pytensor.link.numba import NumbaLinker

    with pm.Model() as model:
        pm.Normal("y", mu=pm.Normal("a"), sigma=1.0, observed=np.zeros(3))
    fn, names = fit._terms_function(model)
    assert names == ["y/logp", "y/mu", "y/sigma"]
    assert isinstance(fn.f.maker.linker, NumbaLinker)


@pytest.mark.slow
def test_the_log_likelihood_is_the_normal_density(model_and_tree):
    _, tree, x_obs, y = model_and_tree
    post = tree["posterior"]
    mu = post["a"].values[..., None] * x_obs
    ref = stats.norm.logpdf(y, mu, post["s"].values[..., None])
    ll = tree["log_likelihood"]["y"]
    assert ll.dims == ("chain", "draw", "obs")
    np.testing.assert_allclose(ll.values, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_the_replicates_are_normal_about_the_draws_means(model_and_tree):
    _, tree, x_obs, _ = model_and_tree
    post = tree["posterior"]
    rep = tree["posterior_predictive"]["y"]
    assert rep.dims == ("chain", "draw", "obs")
    z = (rep.values - post["a"].values[..., None] * x_obs) / post["s"].values[..., None]
    # 4000 standard normals: the mean's sd is 0.016 and the sd's about 0.011
    assert abs(z.mean()) < 0.07
    assert abs(z.std() - 1.0) < 0.05
    assert "observed_data" in tree.children


@pytest.mark.slow
def test_the_replicates_are_seeded(model_and_tree):
    model, tree, _, _ = model_and_tree
    again = xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset()})
    fit.observed_terms(again, model, seed=0)
    np.testing.assert_array_equal(
        again["posterior_predictive"]["y"].values, tree["posterior_predictive"]["y"].values
    )
    other = xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset()})
    fit.observed_terms(other, model, seed=1)
    assert not np.array_equal(
        other["posterior_predictive"]["y"].values, tree["posterior_predictive"]["y"].values
    )


def test_a_term_that_is_not_normal_takes_pymcs_path():
    import pymc as pm

    with pm.Model() as model:
        pm.StudentT("y", nu=4.0, mu=pm.Normal("a"), sigma=1.0, observed=np.zeros(3))
    assert fit._terms_function(model) == (None, [])
