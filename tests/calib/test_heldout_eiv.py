"""Grouped-CV scores of errors-in-variables and elastica runs against independent integrals.

References: (i) errors in variables: the plain new-tube score (itself checked against
brute-force Monte Carlo in test_crossval.py) of the specimen's rows with its recorded
pressure or radius shifted in the data by a z, integrated over z ~ Normal(0, 1) by
scipy's adaptive Gauss-Kronrod (``quad_vec``) on the support found by a scan written
here; (ii) the elastica: the new tube's modulus integrated by Simpson's rule on a fine
grid of :func:`evertcal.forward.elastica.elastica_tip` deflections (not the Op's numpy
path that the score uses), its bracket by the Normal CDF.
"""

import json

import numpy as np
import pytest
from scipy import integrate, special, stats

from evertcal.calib import crossval as cv
from evertcal.calib import heldout_eiv
from evertcal.calib.model import prepare
from evertcal.datasets import load_default
from evertcal.forward.elastica import elastica_tip
from tests.calib.test_crossval import HELD, _subset, hand_posterior

EVERTED = ["LDPE-everted-load-1", "LDPE-everted-pressure-2"]


@pytest.fixture(scope="module")
def data():
    return load_default()


def _plain(run):
    """The same posterior, fitted without errors in variables."""
    s = json.loads(run.attrs["settings"])
    s["pressure_accuracy"] = s["radius_accuracy"] = 0.0
    out = run.copy()
    out.attrs["settings"] = json.dumps(s)
    return out


def latent_reference(run, held, column, accuracy, lo=-8.0, hi=8.0):
    """log int phi(z) exp(plain score at column + accuracy z) dz per draw (module docstring)."""
    plain = _plain(run)

    def logp(z):
        (r,) = cv.heldout_score(plain, held.assign({column: held[column] + accuracy * z}))
        return r["logp"]

    grid = np.linspace(lo, hi, 33)
    f = np.array([logp(z) - 0.5 * z * z for z in grid])  # (33, S)
    top = f.max(0)
    inside = (f > top - 40).any(1)
    a = grid[max(np.flatnonzero(inside)[0] - 1, 0)]
    b = grid[min(np.flatnonzero(inside)[-1] + 1, grid.size - 1)]
    vals, _ = integrate.quad_vec(
        lambda z: np.exp(logp(z) - 0.5 * z * z - top), a, b, epsrel=1e-5, epsabs=0, limit=400
    )
    return np.log(vals) + top - 0.5 * np.log(2 * np.pi)


@pytest.mark.parametrize(
    ("law", "name", "column", "options", "accuracy"),
    [
        ("load", "LDPE-everted-load-1", "pressure", {"pressure_accuracy": 345.0}, 345.0),
        ("load", "LDPE-everted-pressure-2", "pressure", {"pressure_accuracy": 345.0}, 345.0),
        ("displacement", "LDPE-everted-load-1", "radius", {"radius_accuracy": 1e-4}, 1e-4),
        pytest.param(
            "load",
            "LDPE-straight-load-1",
            "pressure",
            {"pressure_accuracy": 345.0},
            345.0,
            marks=pytest.mark.slow,  # the reference's ~1000 plain scores of a spiky integrand
        ),
    ],
)
def test_latent_condition_integral_matches_an_adaptive_quadrature(
    data, law, name, column, options, accuracy
):
    """345 Pa is the seed's transducer accuracy; 0.1 mm of radius. The straight tube's
    integrand has a near-hinge spike and cliff in z (scaled law), so it takes the dense
    Gauss-Legendre path, the everted tubes adaptive Gauss-Hermite."""
    held = _subset(data, [name])
    run = hand_posterior(law, draws=1 if "straight" in name else 2, **options)
    (row,) = cv.heldout_score(run, held)
    ref = latent_reference(run, held, column, accuracy)
    np.testing.assert_allclose(row["logp"], ref, atol=2e-3, rtol=0)
    (exact,) = cv.heldout_score(_plain(run), held)
    assert np.abs(exact["logp"] - row["logp"]).max() > 0.01  # 5x the tolerance: they matter


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_accuracy_zero_is_the_plain_score(data, law):
    """Settings' accuracies 0 and a data column of zeros: no latent, the plain score."""
    held = _subset(data, list(HELD))
    zeros = np.zeros(held.sizes["obs"])
    held0 = held.assign(pressure_accuracy=("obs", zeros), radius_accuracy=("obs", zeros))
    plain = cv.heldout_score(hand_posterior(law), held)
    zero = cv.heldout_score(hand_posterior(law, pressure_accuracy=0.0), held0)
    for a, b in zip(plain, zero, strict=True):
        for key in ("logp", "logp_tip", "logp_collapse"):
            np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-10)


def test_an_accuracy_column_gives_latents_only_where_it_is_positive(data):
    """pressure_accuracy 345 Pa on one specimen's rows (a data column), 0 elsewhere."""
    held = _subset(data, EVERTED)
    acc = np.where(held["specimen"].values.astype(str) == EVERTED[0], 345.0, 0.0)
    rows = cv.heldout_score(hand_posterior("load"), held.assign(pressure_accuracy=("obs", acc)))
    plain = cv.heldout_score(hand_posterior("load"), held)
    with_eiv = cv.heldout_score(hand_posterior("load", pressure_accuracy=345.0), held)
    np.testing.assert_allclose(rows[1]["logp"], plain[1]["logp"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(rows[0]["logp"], with_eiv[0]["logp"], rtol=0, atol=1e-10)
    assert np.abs(rows[0]["logp"] - plain[0]["logp"]).max() > 0.05


def test_the_nodes_converge(data):
    """Adaptive Gauss-Hermite: 4, 8 (default) and 16 nodes per latent agree on the everted
    tubes with one latent, 4, 8 and 12 with two (pressure and radius). (The dense rule of
    a straight tube is checked against the adaptive quadrature above.)"""
    for options, ns, names, draws in (
        ({"pressure_accuracy": 345.0}, (4, 8, 16), EVERTED, 2),
        ({"pressure_accuracy": 345.0, "radius_accuracy": 1e-4}, (4, 8, 12), EVERTED[:1], 1),
    ):
        held = _subset(data, names)
        run = hand_posterior("load", draws=draws, **options)
        by_n = [cv.heldout_score(run, held, eiv_nodes=n) for n in ns]
        for a, b, c in zip(*by_n, strict=True):
            np.testing.assert_allclose(a["logp"], c["logp"], atol=2e-2, rtol=0)
            np.testing.assert_allclose(b["logp"], c["logp"], atol=1e-3, rtol=0)
            np.testing.assert_allclose(b["logp_collapse"], c["logp_collapse"], atol=1e-3, rtol=0)


def test_hermite_nodes_are_exact_for_a_gaussian_times_a_polynomial():
    """Off-centre nodes (c, L) in 2-D: int phi(z) g(z) dz with g = (q / phi) (1 + z_1^2 +
    z_1 z_2), q = Normal(c, L L^T), is E_q[1 + z_1^2 + z_1 z_2] = 1 + c_1^2 + S_11 +
    c_1 c_2 + S_12 (analytic moments), which 3 nodes per axis integrate exactly."""
    c = np.array([[0.3, -0.2]])
    chol = np.array([[[0.5, 0.0], [0.1, 0.7]]])
    cov = chol[0] @ chol[0].T
    z, log_w = heldout_eiv.hermite_nodes(c, chol, 3)
    zz = z[0]
    log_q = stats.multivariate_normal(c[0], cov).logpdf(zz)
    log_phi = stats.multivariate_normal(np.zeros(2), np.eye(2)).logpdf(zz)
    poly = 1 + zz[:, 0] ** 2 + zz[:, 0] * zz[:, 1]
    got = np.exp(special.logsumexp(log_w[0] + log_q - log_phi + np.log(poly)))
    want = 1 + c[0, 0] ** 2 + cov[0, 0] + c[0, 0] * c[0, 1] + cov[0, 1]
    assert got == pytest.approx(want, rel=1e-12)


def test_refusals(data):
    straight = _subset(data, ["LDPE-straight-load-1"])
    both = hand_posterior("load", pressure_accuracy=345.0, radius_accuracy=1e-4)
    with pytest.raises(ValueError, match="adaptive Gauss-Hermite does not resolve"):
        cv.heldout_score(both, straight)
    with pytest.raises(ValueError, match="eiv_nodes must be an integer >= 1"):
        cv.heldout_score(hand_posterior("load"), straight, eiv_nodes=0)
    # one tube with three sweeps and a radius error: four latents
    three = _subset(data, ["LDPE-everted-load-1", "LDPE-everted-length-1", EVERTED[1]])
    three = three.assign(specimen=("obs", np.full(three.sizes["obs"], "LDPE-everted-joined")))
    with pytest.raises(ValueError, match="has 4 latent conditions"):
        cv.heldout_score(both, three)
    # a discrepancy term with errors in variables
    run = hand_posterior("load", pressure_accuracy=345.0)
    post = run["posterior"].to_dataset()
    grid = np.linspace(0.0, 4.0, 5)
    post["discrepancy"] = (
        ("chain", "draw", "material", "construction", "discrepancy_xi"),
        np.zeros((1, 3, 2, 2, grid.size)),
    )
    post = post.assign_coords(discrepancy_xi=grid)
    run["posterior"] = type(run)(post)
    with pytest.raises(ValueError, match="discrepancy term and errors in variables"):
        cv.heldout_score(run, _subset(data, [EVERTED[0]]))


# --- the elastica ------------------------------------------------------------------


def elastica_reference(run, held, n_grid=4001):
    """Per specimen and draw: Simpson's rule in u = log E_new of prior x deflections x
    bracket, the elastica's deflections from forward.elastica.elastica_tip."""
    from evertcal.calib.draws import posterior_parameters

    d = prepare(held)
    post = run["posterior"]
    res = json.loads(run.attrs["settings"])["threshold_resolution"]
    out = {}
    for i, name in enumerate(d.specimens):
        m = d.materials[d.spec_material[i]]
        c = d.constructions[d.spec_construction[i]]
        p = posterior_parameters(run, m, c)
        sig = post["sigma"].sel(material=m, construction=c).values.ravel()
        t = np.flatnonzero(d.tip["spec"] == i)
        b = np.flatnonzero(d.collapse["spec"] == i)
        lps = []
        for s in range(p["modulus"].size):
            mu0, tau = np.log(p["modulus"][s]), p["modulus_scatter"][s]
            u = np.linspace(mu0 - 8 * tau, mu0 + 8 * tau, n_grid)
            E = np.exp(u)[:, None]
            logf = stats.norm.logpdf(u, mu0, tau)
            if t.size:
                args = [d.tip[k][t] for k in ("load", "length", "pressure", "radius", "thickness")]
                y = elastica_tip(*args, E).tip_deflection
                logf = logf + stats.norm.logpdf(d.tip["y"][t], y, sig[s]).sum(-1)
            col = d.collapse
            if p["collapse_law"] == "load" and b.size:
                lo, hi = np.max(col["lo"][b]), np.min(col["hi"][b])
                zf = [
                    (np.log(v) - np.log(p["collapse_factor"][s])) / p["collapse_scatter"][s]
                    for v in (lo, hi)
                ]
                logf = logf + np.log(stats.norm.cdf(zf[1]) - stats.norm.cdf(zf[0]))
            elif b.size:
                spread = np.hypot(post["threshold_scatter"].values.ravel()[s], res)
                for j in b:
                    ends = []
                    for end, has, absent in (
                        ("held", "has_lo", 0.0),
                        ("collapsed", "has_hi", np.inf),
                    ):
                        args = [
                            col[f"{k}_{end}"][j]
                            for k in ("load", "length", "pressure", "radius", "thickness")
                        ]
                        y = elastica_tip(*args, E[:, 0]).tip_deflection
                        ends.append(y if col[has][j] else np.full(n_grid, absent))
                    thr = np.log(p["displacement_threshold"][s])
                    with np.errstate(divide="ignore"):  # far from the peak: P = 0 there
                        za, zb = ((np.log(e) - thr) / spread for e in ends)
                        logf = logf + np.log(stats.norm.cdf(zb) - stats.norm.cdf(za))
            top = logf.max()
            lps.append(np.log(integrate.simpson(np.exp(logf - top), x=u)) + top)
        out[name] = np.array(lps)
    return out


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_elastica_score_matches_a_direct_quadrature(data, law):
    held = _subset(data, ["LDPE-everted-load-1", "LDPE-straight-load-1", "LDPE-everted-pressure-2"])
    run = hand_posterior(law, draws=2, straight_near_hinge="elastica")
    rows = {r["specimen"]: r for r in cv.heldout_score(run, held)}
    ref = elastica_reference(run, held)
    plain = {r["specimen"]: r for r in cv.heldout_score(hand_posterior(law, draws=2), held)}
    for name, lp in ref.items():
        np.testing.assert_allclose(rows[name]["logp"], lp, atol=1e-6, rtol=1e-9)
    # large rotation moves the straight tube's score (it held loads beyond Q_max)
    assert abs(rows["LDPE-straight-load-1"]["elpd"] - plain["LDPE-straight-load-1"]["elpd"]) > 1


def test_elastica_with_errors_in_variables_converges(data):
    held = _subset(data, EVERTED[:1])
    run = hand_posterior("load", draws=2, straight_near_hinge="elastica", pressure_accuracy=345.0)
    a = cv.heldout_score(run, held, eiv_nodes=8)
    b = cv.heldout_score(run, held, eiv_nodes=12)
    for ra, rb in zip(a, b, strict=True):
        np.testing.assert_allclose(ra["logp"], rb["logp"], atol=1e-3, rtol=0)
    (exact,) = cv.heldout_score(_plain(run), held)
    assert np.abs(exact["logp"] - a[0]["logp"]).max() > 0.01  # the offset matters here
