"""The model-discrepancy term: off is today's model, on is its numpy twin; priors, input, draws.

No sampling here (the recovery tests are in test_discrepancy_recovery.py, marked slow).
"""

import json

import numpy as np
import pymc as pm
import pytensor
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib import discrepancy as dc
from evertcal.calib.draws import discrepancy_factor, posterior_parameters
from evertcal.calib.model import SMOOTH, Settings, build_model, prepare
from evertcal.calib.prediction import evaluate
from evertcal.datasets import load_default
from evertcal.testing import hand_run

RTOL = 1e-10  # graph against numpy twin: rounding of a few hundred terms


@pytest.fixture(scope="module")
def ds():
    return load_default()


@pytest.fixture(scope="module")
def data(ds):
    keep = np.isin(ds["scene"].values, ["load_sweep", "pressure_sweep", "profile"])
    return prepare(ds.isel(obs=np.flatnonzero(keep)))


def _random_point(model, seed):
    rng = np.random.default_rng(seed)
    point = model.initial_point()
    return {k: v + rng.normal(0, 0.3, v.shape) for k, v in point.items()}


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    fn = pytensor.function(model.value_vars, outs, on_unused_input="ignore")
    return fn(**{k: v for k, v in point.items()})


def test_off_is_the_default_and_adds_nothing(data):
    assert Settings().discrepancy == "none"
    model = build_model(data, Settings())
    names = [v.name for v in model.free_RVs + model.deterministics]
    assert not [n for n in names if "discrepancy" in n]
    assert not [c for c in model.coords if "discrepancy" in c]


def test_on_with_zero_coefficients_is_todays_model_plus_its_priors(data):
    """delta = 0 when every coefficient is 0: each data term's log-density is today's."""
    off = build_model(data, Settings())
    on = build_model(data, Settings(discrepancy="hsgp"))
    point = _random_point(on, 5)
    point["discrepancy_coef"] = np.zeros_like(point["discrepancy_coef"])
    shared = {k: v for k, v in point.items() if k in off.initial_point()}
    a, b = off.point_logps(shared, round_vals=20), on.point_logps(point, round_vals=20)
    for term in ("tip", "marker", "specimen_collapse_prior"):
        np.testing.assert_allclose(b[term], a[term], rtol=RTOL)
    # the coefficients are the term's only variables: its amplitude and lengthscale are fixed
    assert set(b) - set(a) == {"discrepancy_coef"}
    assert {v.name for v in on.free_RVs} - {v.name for v in off.free_RVs} == {"discrepancy_coef"}


def _delta_twin(data, beta, m, c_box, by_specimen):
    """delta at the tip observations from PyMC's own HSGP pieces, centred per group or
    per specimen (the constants of the moduli the model has)."""
    d = data.tip
    xi = d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3)
    mat, con = data.spec_material[d["spec"]], data.spec_construction[d["spec"]]
    ell = dc.LENGTHSCALE * np.ptp(xi)
    gp = pm.gp.HSGP(m=[m], c=c_box, cov_func=pm.gp.cov.ExpQuad(1, ls=ell))
    phi, sqrt_psd = gp.prior_linearized(xi[:, None])
    phi, sqrt_psd = phi.eval(), sqrt_psd.eval()  # sqrt_psd at unit amplitude
    out = np.empty(xi.size)
    for i in range(len(data.materials)):
        for k in range(len(data.constructions)):
            g = (mat == i) & (con == k)
            units = [d["spec"] == s for s in np.unique(d["spec"][g])] if by_specimen else [g]
            for u in units:
                centred = phi[u] - phi[u].mean(axis=0)
                out[u] = centred @ (dc.AMPLITUDE * sqrt_psd * beta[i, k])
    return out, xi, mat, con


@pytest.mark.parametrize("by_specimen", [True, False], ids=["specimen-moduli", "one-modulus"])
def test_tip_term_equals_a_twin_built_from_pymcs_hsgp(data, by_specimen):
    model = build_model(data, Settings(discrepancy="hsgp", specimen_modulus=by_specimen))
    point = _random_point(model, 7)
    names = ("discrepancy_coef", "specimen_collapse_factor", "sigma", "modulus")
    beta, f_s, sigma, modulus = _values(model, names, point)
    if by_specimen:
        (log_e,) = _values(model, ("specimen_log_modulus",), point)
    else:
        log_e = np.log(modulus[data.spec_material])
    m = model.coords["discrepancy_basis"].__len__()
    d = data.tip
    xi = d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3)
    ell = dc.LENGTHSCALE * np.ptp(xi)
    # PyMC's rule for a lengthscale range [ell, ell (1 + 1e-9)]: the fixed ell's m and c
    m_ref, c_ref = pm.gp.hsgp_approx.approx_hsgp_hyperparams(
        [xi.min(), xi.max()], [ell, ell * (1 + 1e-9)], "expquad"
    )
    assert m == m_ref
    delta, xi, mat, con = _delta_twin(data, beta, m, c_ref, by_specimen)
    # the discrepancy is orthogonal to the moduli's constants: over each specimen's data
    # (or each group's, with one modulus per material)
    units = d["spec"] if by_specimen else mat * 2 + con
    for u in np.unique(units):
        g = units == u
        assert abs(delta[g].mean()) < 1e-12 * max(1.0, np.abs(delta[g]).max())
    assert np.abs(delta).max() > 1e-3  # a random point has a visible discrepancy
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    sp = d["spec"]
    y0 = forward.tip_deflection(
        d["load"],
        d["length"],
        d["pressure"] * scale[sp],
        d["radius"],
        d["thickness"],
        np.exp(log_e[sp]),
    )
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    twin = stats.norm.logpdf(d["y"], y0 * np.exp(delta), sd).sum()
    np.testing.assert_allclose(model.point_logps(point, round_vals=20)["tip"], twin, rtol=RTOL)


def test_the_grid_deterministic_is_the_same_function(data):
    """The posterior's delta grid equals the basis evaluated there (what predictions read)."""
    model = build_model(data, Settings(discrepancy="hsgp"))
    point = _random_point(model, 11)
    beta, grid_delta = _values(model, ("discrepancy_coef", "discrepancy"), point)
    d = data.tip
    xi = d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3)
    sp = d["spec"]
    basis = dc.build_basis(
        xi, data.spec_material[sp], data.spec_construction[sp], len(data.materials), 2
    )
    grid = np.asarray(model.coords["discrepancy_xi"], dtype=float)
    np.testing.assert_allclose(grid, np.linspace(xi.min(), xi.max(), dc.GRID_POINTS))
    for i in range(len(data.materials)):
        for k in range(2):
            w = beta[i, k] * basis.sqrt_psd(dc.AMPLITUDE, dc.LENGTHSCALE * np.ptp(xi))
            np.testing.assert_allclose(
                grid_delta[i, k], basis.centred(grid, i, k) @ w, rtol=1e-12, atol=1e-14
            )


def test_basis_is_pymcs_laplacian_eigenbasis():
    xi = np.linspace(0.4, 3.0, 37)
    basis = dc.build_basis(xi, np.zeros(37, int), np.zeros(37, int), 1, 1)
    L = np.array([basis.half_width])
    eig = pm.gp.hsgp_approx.calc_eigenvalues(L, [basis.m])
    ref = pm.gp.hsgp_approx.calc_eigenvectors(
        (xi - basis.centre)[:, None], L, eig, [basis.m]
    ).eval()
    np.testing.assert_allclose(basis.phi(xi), ref, rtol=1e-12, atol=1e-14)
    psd = pm.gp.cov.ExpQuad(1, ls=0.9).power_spectral_density(np.sqrt(eig)).eval()
    np.testing.assert_allclose(basis.sqrt_psd(1.0, 0.9), np.sqrt(psd), rtol=1e-12)
    # beyond the data the basis is held at the range's edges
    np.testing.assert_array_equal(basis.phi([0.0, 9.0]), basis.phi([0.4, 3.0]))


def test_priors_are_the_documented_ones():
    # a 20 % misfit at a given xi_L has prior probability 5 % (two-sided), before centring
    np.testing.assert_allclose(2 * stats.norm.sf(0.2 / dc.AMPLITUDE), 0.05, rtol=1e-12)
    # the fixed lengthscale lies between the mode, beta / (alpha + 1), and the median of
    # the former ell / Delta ~ InverseGamma(9, 7)
    assert 7.0 / 10.0 <= dc.LENGTHSCALE <= stats.invgamma(9.0, scale=7.0).median()
    # Riutort-Mayol et al.'s m and c for one lengthscale: PyMC's own rule
    for span, ell in ((2.0, 1.5), (2.68, 0.75 * 2.68), (1.0, 0.1)):
        want = pm.gp.hsgp_approx.approx_hsgp_hyperparams(
            [0.0, span], [ell, ell * (1 + 1e-12)], "expquad"
        )
        m, c = dc.basis_size(span, ell)
        assert m == want[0]
        np.testing.assert_allclose(c, want[1], rtol=1e-9)
    # by hand: S = 1, c = 3.2 x 1.5 / 1 = 4.8, m = floor(1.75 x 4.8 / 1.5) = floor(5.6) = 5
    m, c = dc.basis_size(2.0, 1.5)
    assert m == 5
    np.testing.assert_allclose(c, 4.8, rtol=1e-12)


def test_the_prior_of_delta_is_the_stated_gp(data):
    """The coefficients' log-density is N(0, 1); delta's prior covariance is the SE kernel's
    (HSGP approximation, uncentred) at the fixed eta and ell, to a few per cent."""
    model = build_model(data, Settings(discrepancy="hsgp"))
    point = _random_point(model, 3)
    logps = model.point_logps(point, round_vals=20)
    want = stats.norm.logpdf(point["discrepancy_coef"]).sum()
    np.testing.assert_allclose(logps["discrepancy_coef"], want, rtol=RTOL)
    d = data.tip
    xi = d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3)
    sp = d["spec"]
    basis = dc.build_basis(
        xi, data.spec_material[sp], data.spec_construction[sp], len(data.materials), 2
    )
    x = np.linspace(xi.min(), xi.max(), 7)
    phi = basis.phi(x) * basis.sqrt_psd(dc.AMPLITUDE, basis.lengthscale)
    ell = dc.LENGTHSCALE * np.ptp(xi)
    exact = dc.AMPLITUDE**2 * np.exp(-0.5 * (x[:, None] - x[None, :]) ** 2 / ell**2)
    np.testing.assert_allclose(phi @ phi.T, exact, atol=0.03 * dc.AMPLITUDE**2)


def test_bad_settings_and_data_are_refused(ds, data):
    with pytest.raises(
        ValueError, match=r"discrepancy must be one of \('none', 'hsgp'\), got 'gp'"
    ):
        Settings(discrepancy="gp")
    profile_only = prepare(ds.isel(obs=np.flatnonzero(ds["scene"].values == "profile")))
    with pytest.raises(ValueError, match=r"discrepancy='hsgp' needs sweep tip deflections"):
        build_model(profile_only, Settings(discrepancy="hsgp"))
    with pytest.raises(ValueError, match=r"two or more distinct xi_L .* got 1 observations"):
        dc.build_basis([1.0], [0], [0], 1, 1)
    with pytest.raises(ValueError, match=r"got 3 observations spanning \[1, 1\]"):
        dc.build_basis([1.0, 1.0, 1.0], [0, 0, 0], [0, 0, 0], 1, 1)


def test_the_settings_record_the_choice():
    s = Settings(discrepancy="hsgp")
    assert json.loads(json.dumps(s.to_dict()))["discrepancy"] == "hsgp"
    assert Settings(**s.to_dict()) == s


def test_interpolation_matches_numpy_and_holds_the_edges():
    rng = np.random.default_rng(0)
    grid = np.linspace(0.5, 3.0, 41)
    values = rng.normal(size=(5, 41))
    xi = np.array([0.1, 0.5, 0.77, 1.9, 3.0, 4.0])
    got = dc.interpolate_delta(grid, values, xi)
    for k in range(5):
        np.testing.assert_allclose(got[k], np.interp(xi, grid, values[k]), rtol=1e-14)


def _with_discrepancy(run, delta_of_xi):
    grid = np.linspace(1.0, 2.5, dc.GRID_POINTS)
    post = run["posterior"].to_dataset()
    shape = (post.sizes["chain"], post.sizes["draw"], post.sizes["material"], 2, grid.size)
    scale = np.random.default_rng(2).uniform(0.5, 1.5, shape[:2])[..., None, None, None]
    values = np.broadcast_to(delta_of_xi(grid), shape) * scale
    post["discrepancy"] = (("chain", "draw", "material", "construction", "discrepancy_xi"), values)
    post = post.assign_coords(discrepancy_xi=grid)
    run["posterior"] = post
    return run, scale.reshape(-1)


def test_new_tube_predictions_carry_the_groups_discrepancy():
    base = hand_run(draws=30)
    run, scale = _with_discrepancy(hand_run(draws=30), lambda x: 0.1 * (x - 1.75))
    params = posterior_parameters(run, "LDPE", "everted")
    assert posterior_parameters(base, "LDPE", "everted")["discrepancy"] is None
    assert discrepancy_factor(posterior_parameters(base, "LDPE", "everted"), 1.0) is None
    Q, L, p, R, t = 0.1, 0.3, 10e3, 0.0127, 50.8e-6
    xi = Q * L / (p * R**3)
    assert 1.0 < xi < 2.5
    _, y0 = evaluate(posterior_parameters(base, "LDPE", "everted"), Q, L, p, R, t)
    _, y1 = evaluate(params, Q, L, p, R, t)
    # the same draws of everything else (hand_run's seed), times exp(delta(xi)) per draw
    np.testing.assert_allclose(y1, y0 * np.exp(0.1 * (xi - 1.75) * scale), rtol=1e-12)


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_heldout_score_carries_the_discrepancy(ds, law):
    """A constant delta = c is a modulus E exp(-c): y scales as 1 / E (Comer's law)."""
    import xarray as xr

    from evertcal.calib import crossval as cv

    c = 0.15

    def make(delta: bool, shift: bool):
        run = hand_run(law, draws=40)
        post = run["posterior"].to_dataset()
        n_m = post.sizes["material"]
        post = post.assign_coords(construction=["everted", "straight"])  # as a real run has
        post["sigma"] = (
            ("chain", "draw", "material", "construction"),
            np.full((2, 40, n_m, 2), 2e-3),
        )
        if delta:
            grid = np.linspace(0.1, 4.0, dc.GRID_POINTS)
            post["discrepancy"] = (
                ("chain", "draw", "material", "construction", "discrepancy_xi"),
                np.full((2, 40, n_m, 2, grid.size), c),
            )
            post = post.assign_coords(discrepancy_xi=grid)
        if shift:
            post["modulus"] = post["modulus"] * np.exp(-c)
        run["posterior"] = xr.DataTree(post)
        return run

    names = ["LDPE-everted-load-1", "LDPE-straight-load-1"]
    specimens = ds["specimen"].values.astype(str)
    held = ds.isel(obs=np.flatnonzero(np.isin(specimens, names)))
    a = cv.heldout_score(make(True, False), held)
    b = cv.heldout_score(make(False, True), held)
    plain = cv.heldout_score(make(False, False), held)
    assert [r["specimen"] for r in a] == names
    for ra, rb, rp in zip(a, b, plain, strict=True):
        np.testing.assert_allclose(ra["logp"], rb["logp"], rtol=1e-9)
        assert np.abs(ra["logp"] - rp["logp"]).max() > 1.0  # the term is not ignored


def test_the_reports_deflection_bands_carry_the_discrepancy():
    from evertcal.reports import validation

    base = hand_run(draws=30)
    run, scale = _with_discrepancy(hand_run(draws=30), lambda x: 0.1 * (x - 1.75))
    q = np.linspace(0.05, 0.12, 5)[None, :]  # a load sweep, as the report draws it
    args = ("LDPE", "everted", q, 0.3, 10e3, 0.0127, 50.8e-6)
    with_term, without = validation.typical_bands(run, *args), validation.typical_bands(base, *args)
    xi = q[0] * 0.3 / (10e3 * 0.0127**3)
    assert xi.min() < 1.0 < xi.max()  # the first point lies below the grid: its edge value
    # bands of y exp(delta), delta = 0.1 (clip(xi, 1, 2.5) - 1.75) s per draw
    ratio = np.exp(0.1 * (np.clip(xi, 1.0, 2.5) - 1.75))
    assert set(with_term) == set(without)
    for key in with_term:
        lo, hi = (
            np.minimum(ratio ** scale.min(), ratio ** scale.max()),
            np.maximum(ratio ** scale.min(), ratio ** scale.max()),
        )
        got = with_term[key] / without[key]
        assert np.all((got >= lo * (1 - 1e-9)) & (got <= hi * (1 + 1e-9))), key
        assert not np.allclose(got, 1.0)
