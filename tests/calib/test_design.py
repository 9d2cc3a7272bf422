"""Experiment design: candidates, the outcome likelihood, the utilities against closed forms.

Nothing here samples: runs are made by hand (:mod:`evertcal.testing`).
"""

import json

import numpy as np
import pytest
import xarray as xr
from scipy import integrate, special, stats

from evertcal.calib import design_core as dc
from evertcal.calib.design import design, evaluate, unsupported
from evertcal.calib.design_candidates import (
    REACH,
    default_candidates_path,
    load_candidates,
    parse_candidates,
)
from evertcal.datasets import default_truth
from evertcal.forward import collapse_load, load_from_tip_deflection
from evertcal.testing import hand_run, known_run

BEAM = {"radius": "12.7 mm", "thickness": "0.0508 mm"}


def block(**kw):
    spec = {
        "material": "LDPE",
        "construction": "everted",
        "scene": "load_sweep",
        "length": "0.357 m",
        "pressure": "10.34 kPa",
        "step": "1 g",
        **BEAM,
    }
    spec.update(kw)
    return {"candidates": [{k: v for k, v in spec.items() if v is not None}]}


def with_sigma(run, sigma=2e-3):
    """A hand-made run with a tip-noise draw per material x construction."""
    post = run["posterior"].to_dataset()
    shape = (post.sizes["chain"], post.sizes["draw"], post.sizes["material"], 2)
    if "construction" not in post.dims:  # the displacement layout has no such axis
        post = post.assign_coords(construction=["everted", "straight"])
    post["sigma"] = (("chain", "draw", "material", "construction"), np.full(shape, sigma))
    run["posterior"] = xr.DataTree(post)
    return run


def pair(draws=150):
    runs = [
        with_sigma(hand_run(law, draws=draws, chains=1, seed=3)) for law in ("load", "displacement")
    ]
    runs[1].attrs["data_sha256"] = runs[0].attrs["data_sha256"]  # the same (made-up) data
    return runs


# --------------------------------------------------------------------------- candidates


def test_load_sweep_steps_reach_past_the_collapse_at_the_given_step():
    (c,) = parse_candidates(block(start="4 g"))
    s = c.steps()
    g = 9.80665e-3
    np.testing.assert_allclose(np.diff(s["load"]), g, rtol=1e-12)  # 1 g steps
    assert s["load"][0] == pytest.approx(4 * g, rel=1e-12)
    mf = c.moment_fraction()  # Q L / (pi p R^3), seed eq. 7
    assert mf[-1] >= REACH > mf[-2]
    np.testing.assert_allclose(s["length"], 0.357)


def test_pressure_sweep_falls_and_blocks_make_an_outer_product():
    spec = block(
        scene="pressure_sweep",
        pressure=None,
        load="15.8 g",
        length=["0.3 m", "0.4 m"],
        start="27.58 kPa",
        step="0.25 psi",
    )
    spec["candidates"][0]["material"] = ["LDPE", "nylon"]
    cands = parse_candidates(spec)
    assert len(cands) == 4
    p = cands[0].steps()["pressure"]
    assert p[0] == pytest.approx(27.58e3) and np.all(np.diff(p) < 0)
    assert cands[0].moment_fraction()[-1] >= REACH


def test_bundled_candidates_are_at_the_seeds_tube_size():
    cands = load_candidates(default_candidates_path())
    assert len(cands) > 10
    assert {c.fixed["radius"] for c in cands} == {0.0127}


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (block(scene="bend"), "scene must be one of"),
        (block(load="5 g"), "sweeps the load"),
        (block(step=None), "missing key 'step'"),
        (block(colour="red"), "unknown key 'colour'"),
        (block(step="1 m"), "step"),
        (block(pressure="-3 kPa"), "pressure must be > 0"),
        (block(scene="pressure_sweep", pressure=None, load="1 g", step="1 kPa"), "needs 'start'"),
        ({"candidates": []}, "non-empty list"),
        ({"grid": 1}, "'candidates' list"),
    ],
)
def test_bad_candidates_raise(spec, match):
    with pytest.raises(ValueError, match=match):
        parse_candidates(spec)


# --------------------------------------------------------------------------- the figures


def test_the_laws_part_at_high_pressure_under_the_bundled_truth():
    """Issue 13: 0.81 Q_max for both laws at the seed's set-up, 0.40 vs 0.81 at 27.6 kPa."""
    truth = default_truth()
    E = truth["modulus"]["LDPE"]
    d = truth["collapse"]["LDPE"]["everted"]["displacement_threshold"]["mean"]
    f = truth["collapse"]["LDPE"]["everted"]["implied_collapse_factor"]["load_sweep"]
    R, t, L = 0.0127, 50.8e-6, 0.357

    def displacement_law(p):  # the load at which the tip deflection reaches the threshold
        return float(load_from_tip_deflection(d, L, p, R, t, E) / collapse_load(L, p, R))

    assert displacement_law(10.34e3) == pytest.approx(0.81, abs=0.01)
    assert displacement_law(27.58e3) == pytest.approx(0.40, abs=0.01)
    assert f == pytest.approx(0.81, abs=0.02)  # the load law's factor, pressure-independent


# --------------------------------------------------------------------------- simulate / score


def test_simulated_load_law_tube_collapses_at_its_factor():
    run = known_run(collapse_factor=0.87, n=40)
    (c,) = parse_candidates(block())
    p = dc.group_draws(run, "LDPE", "everted")
    out = dc.simulate(p, c, np.random.default_rng(0))
    mf = c.moment_fraction()
    expected = int(np.argmax(mf >= 0.87))  # no scatter: the first step at f pi p R^3
    assert np.all(out["k"] == expected)
    assert np.all(out["held"].sum(1) == expected)


def _log_integrand(z, p, j, a, mf, y, h, k):
    """Log of the outcome's density at tube modulus E_j exp(tau_j z), times phi(z)."""
    E = p["modulus"][j] * np.exp(p["modulus_scatter"][j] * z)
    lp = stats.norm.logpdf(y[h], a[j, h] / E, p["sigma"][j]).sum() + stats.norm.logpdf(z)
    if p["collapse_law"] == "load":
        ends = [mf[k - 1] if k else 0.0, mf[k]]
        med, sd = p["collapse_factor"][j], p["collapse_scatter"][j]
    else:
        ends = [a[j, k - 1] / E if k else 0.0, a[j, k] / E]
        med, sd = p["displacement_threshold"][j], p["threshold_spread"][j]
    with np.errstate(divide="ignore"):
        zz = (np.log(ends) - np.log(med)) / sd
    return lp + np.log(special.ndtr(zz[1]) - special.ndtr(zz[0]))


def test_outcome_loglik_equals_quadrature_over_the_tube_modulus():
    """Gauss-Hermite in log E_new against scipy's adaptive quadrature over z_E."""
    runs = pair(40)
    (c,) = parse_candidates(block(pressure="20 kPa"))
    mf = c.moment_fraction()
    for run in runs:
        p = dc.group_draws(run, "LDPE", "everted")
        out = dc.simulate(p, c, np.random.default_rng(2))
        ll = dc.outcome_loglik(p, c, out, nodes=12)
        a = dc._unit(c.steps(), p["wrinkle_scale"], p["law"])
        for s, j in ((0, 1), (3, 7), (5, 5)):
            args = (p, j, a, mf, out["y"][s], out["held"][s], out["k"][s])
            grid = np.linspace(-8, 8, 801)
            vals = np.array([_log_integrand(z, *args) for z in grid])
            top, z0 = vals.max(), grid[vals.argmax()]
            val, _ = integrate.quad(
                lambda z, args=args, top=top: np.exp(_log_integrand(z, *args) - top),
                -8,
                8,
                points=[z0],
                limit=200,
                epsabs=0,
                epsrel=1e-10,
            )
            assert ll[s, j] == pytest.approx(top + np.log(val), abs=1e-3)


@pytest.mark.slow  # no sampling: the nested adaptive reference costs about 20 s
def test_a_straight_tubes_outcome_integrates_its_own_collapse_factor():
    """Near the hinge a straight tube's deflections depend on its own f_new (its wrinkle scale
    smoothmax(1, f_new)): the joint likelihood against scipy's nested adaptive quadrature over
    f_new in the bracket (in its CDF) and the tube's log modulus."""
    from evertcal import forward
    from evertcal.calib.draws import smoothmax1

    (c,) = parse_candidates(block(construction="straight"))
    mf, st = c.moment_fraction(), c.steps()
    p = dc.group_draws(pair(40)[0], "LDPE", "straight")
    assert dc._scale_varies(p)  # f around 1.0-1.07: the joint path
    out = dc.simulate(p, c, np.random.default_rng(5))
    ll = dc.outcome_loglik(p, c, out, nodes=12)

    def log_dens(z, u, j, s):
        f = p["collapse_factor"][j] * np.exp(p["collapse_scatter"][j] * special.ndtri(u))
        E = p["modulus"][j] * np.exp(p["modulus_scatter"][j] * z)
        h = out["held"][s]
        a = forward.tip_deflection(
            st["load"][h], st["length"][h], st["pressure"][h] * smoothmax1(f), st["radius"][h],
            st["thickness"][h], 1.0,
        )  # fmt: skip
        return stats.norm.logpdf(out["y"][s][h], a / E, p["sigma"][j]).sum() + stats.norm.logpdf(z)

    def dens(zz, u, j, s, top):
        return np.exp(log_dens(zz, u, j, s) - top)

    def inner(u, j, s, top):
        return integrate.quad(dens, -8, 8, args=(u, j, s, top), limit=200, epsrel=1e-9)[0]

    checked = 0
    for s, j in ((0, 1), (3, 7), (6, 2)):
        k = out["k"][s]
        ends = [mf[k - 1] if k else 0.0, mf[k] if k < mf.size else np.inf]
        with np.errstate(divide="ignore"):
            zz = (np.log(ends) - np.log(p["collapse_factor"][j])) / p["collapse_scatter"][j]
        pa, pb = special.ndtr(zz)
        grid = [(z, u) for z in np.linspace(-6, 6, 61) for u in np.linspace(pa, pb, 43)[1:-1]]
        top = max(log_dens(z, u, j, s) for z, u in grid)  # the peak, against overflow
        val, _ = integrate.quad(inner, pa, pb, args=(j, s, top), limit=400, epsrel=1e-8)
        assert ll[s, j] == pytest.approx(top + np.log(val), abs=2e-3)
        checked += 1
    assert checked == 3


def test_a_straight_tubes_joint_likelihood_converges_in_its_nodes():
    # the default panels (16 nodes, 3 refinements) against twice the nodes and refinements
    (c,) = parse_candidates(block(construction="straight"))
    p = dc.group_draws(pair(12)[0], "LDPE", "straight")
    out = dc.simulate(p, c, np.random.default_rng(5))
    ll = dc._joint_loglik(p, c, out, 12, dc.F_NODES, dc.F_ROUNDS)
    fine = dc._joint_loglik(p, c, out, 12, 2 * dc.F_NODES, 2 * dc.F_ROUNDS)
    assert np.all(np.isfinite(fine))
    np.testing.assert_allclose(ll, fine, atol=2e-3, rtol=0)


def test_the_joint_path_is_the_factorised_one_where_the_scale_stays_1():
    # an everted tube (f well below 1): smoothmax(1, f_new) = 1 to rounding, so integrating
    # f_new jointly gives the product of the bracket's probability and the deflections' term
    (c,) = parse_candidates(block(pressure="20 kPa"))
    p = dc.group_draws(pair(40)[0], "LDPE", "everted")
    p = p | {"collapse_factor": 0.7 * p["collapse_factor"] / p["collapse_factor"].max()}
    assert not dc._scale_varies(p)
    out = dc.simulate(p, c, np.random.default_rng(2))
    np.testing.assert_allclose(
        dc._joint_loglik(p, c, out, 12, 8), dc.outcome_loglik(p, c, out, nodes=12), rtol=1e-9
    )


# --------------------------------------------------------------------------- closed forms


def test_expected_log_bayes_factor_of_two_gaussian_models():
    """theta ~ N(mu_r, 1), y ~ N(theta, 1): predictive N(mu_r, 2); E_A[log BF] = KL (closed)."""
    rng = np.random.default_rng(0)
    mu, n_out, n_in, V = (0.0, 3.0), 2000, 2000, 2.0
    theta_out = [m + rng.standard_normal(n_out) for m in mu]
    theta_in = [m + rng.standard_normal(n_in) for m in mu]
    ys = [t + rng.standard_normal(n_out) for t in theta_out]
    ll = {
        (a, b): stats.norm.logpdf(ys[a][:, None], theta_in[b][None, :], 1.0)
        for a in (0, 1)
        for b in (0, 1)
    }
    r = dc.discrimination(ll, (0.5, 0.5))
    kl = (mu[0] - mu[1]) ** 2 / (2 * V)  # KL(N(mu_A, V) || N(mu_B, V)), both directions
    assert abs(r["utility"] - kl) < 4 * r["mc_error"]
    # log BF under A is Normal(kl, |mu_A - mu_B| / sqrt(V)): decisive when >= log 19
    p_dec = stats.norm.sf(np.log(19.0), loc=kl, scale=abs(mu[0] - mu[1]) / np.sqrt(V))
    assert abs(r["p_decisive"] - p_dec) < 4 * r["p_decisive_error"] + 0.01


def test_information_gain_of_a_linear_gaussian_update():
    """x ~ N(0, 1), y ~ N(x, 1): E_y KL(post || prior) = log(1 + v0 / s^2) / 2 (closed form)."""
    rng = np.random.default_rng(1)
    x = rng.standard_normal(4000)
    y = rng.standard_normal(600) + rng.standard_normal(600)
    ll = stats.norm.logpdf(y[:, None], x[None, :], 1.0)
    r = dc.information_gain(ll, x)
    assert abs(r["utility"] - 0.5 * np.log(2.0)) < 4 * r["mc_error"] + 0.01
    assert np.median(r["khat"]) < 0.5  # most outcomes: a reliable update


def test_weighted_quantiles_follow_the_weights():
    x = np.linspace(0.0, 1.0, 1001)
    flat = np.full(x.size, -np.log(x.size))
    np.testing.assert_allclose(dc.weighted_quantiles(x, flat), [0.05, 0.95], atol=1e-3)
    half = np.where(x <= 0.5, 0.0, -np.inf)  # all weight on the lower half
    np.testing.assert_allclose(dc.weighted_quantiles(x, half), [0.025, 0.475], atol=2e-3)


# --------------------------------------------------------------------------- design()


def test_the_laws_are_told_apart_at_high_pressure_not_at_the_seeds():
    runs = pair()
    cands = parse_candidates(block(pressure=["10.34 kPa", "27.58 kPa"]))
    r = design(runs, cands, goal="discriminate", n_sim=40, max_draws=150)
    best = r["candidates"][0]
    assert best["pressure"] == pytest.approx(27.58e3)
    assert best["utility"] > r["candidates"][1]["utility"] + 3 * best["mc_error"]
    disp = best["collapse"]["displacement"]["moment_fraction"]
    assert disp < best["collapse"]["load"]["moment_fraction"] - 0.2  # the laws part
    assert [b["index"] for b in design(runs, cands, tubes=2, n_sim=20, max_draws=60)["batch"]]


def test_allowable_and_modulus_goals_give_bounded_utilities():
    run = pair(120)[1]
    cands = parse_candidates(block(pressure=["10.34 kPa", "20 kPa"]))
    target = {"length": 0.357, "pressure": 10.34e3, "radius": 0.0127, "thickness": 50.8e-6}
    r = design([run], cands, goal="allowable", target=target, n_sim=30, max_draws=120)
    assert all(row["utility"] < 1.0 for row in r["candidates"])
    m = design([run], cands, goal="modulus", n_sim=30, max_draws=120)
    assert all(row["utility"] >= 0.0 for row in m["candidates"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"goal": "win"}, "goal must be one of"),
        ({"tubes": 0}, "tubes must be an integer"),
        ({"tubes": 5}, "exceeds the number of candidates"),
        ({"probs": (0.7, 0.7)}, "probs must be two probabilities"),
        ({"n_sim": 1000}, "n_sim must leave"),
        ({"goal": "allowable", "target": {"solve_for": "load"}}, "needs"),
        ({"goal": "allowable", "target": {"colour": 1}}, "unknown key 'colour'"),
    ],
)
def test_bad_design_arguments_raise(kwargs, match):
    cands = parse_candidates(block())
    with pytest.raises(ValueError, match=match):
        design(pair(30), cands, **{"n_sim": 10, "max_draws": 30, **kwargs})


def test_discriminate_needs_two_runs_of_different_laws():
    runs = pair(30)
    cands = parse_candidates(block())
    with pytest.raises(ValueError, match="needs two runs"):
        evaluate(runs[:1], cands, n_sim=10)
    with pytest.raises(ValueError, match="different collapse laws"):
        evaluate([runs[0], runs[0]], cands, n_sim=10)


def test_psis_weights_are_proportional_to_the_likelihood():
    """Self-normalised importance sampling: prior N(0, 1), y = 1 ~ N(x, 1): mean 1/2."""
    x = np.random.default_rng(4).standard_normal(8000)
    lw, k = dc.psis(stats.norm.logpdf(1.0, x, 1.0)[None, :])
    assert np.exp(lw[0]) @ x == pytest.approx(0.5, abs=0.03)  # posterior N(1/2, 1/2)
    assert k[0] < 0.5


def test_a_simulated_tube_loads_as_a_sweep_with_its_bracket():
    """The study adds a simulated tube to the table: the loader reads back its steps."""
    import pandas as pd

    from evertcal.calib.design_study import SEED_CANDIDATE, outcome_rows
    from evertcal.datasets import default_materials_path, default_path, load
    from evertcal.datasets.intervals import collapse_intervals

    p = dc.group_draws(known_run(collapse_factor=0.81, n=5), "LDPE", "everted")
    out = dc.simulate(p, SEED_CANDIDATE, np.random.default_rng(0))
    rows = outcome_rows(SEED_CANDIDATE, out, 0, "LDPE-everted-design")
    frame = pd.concat([pd.read_csv(default_path()), rows], ignore_index=True)
    ds = load(frame, materials=default_materials_path())
    mine = ds.isel(obs=np.flatnonzero(ds["specimen"].values.astype(str) == "LDPE-everted-design"))
    k = int(out["k"][0])
    np.testing.assert_allclose(mine["tip_deflection"].values[:k], out["y"][0, :k], rtol=1e-12)
    ci = collapse_intervals(mine)
    mf = SEED_CANDIDATE.moment_fraction()
    assert ci["moment_fraction_held"].values[0] == pytest.approx(mf[k - 1], rel=1e-9)
    assert ci["moment_fraction_collapsed"].values[0] == pytest.approx(mf[k], rel=1e-9)


@pytest.mark.parametrize(
    ("log_bf", "verdict"),
    [
        (np.log(19.0) + 1e-6, "right"),  # posterior 19:1 = 0.95 for the true law
        (-np.log(19.0) - 1e-6, "wrong"),
        (np.log(19.0) - 1e-3, "undecided"),
        (0.0, "undecided"),
    ],
)
def test_study_verdict_is_the_designs_decisive_rule(log_bf, verdict):
    """From 1/2 each, a log Bayes factor of log 19 takes a law to DECISIVE = 0.95."""
    from evertcal.calib.design_study import _verdict

    assert dc.DECISIVE == 0.95
    assert _verdict(log_bf) == verdict


def test_study_evidence_reweights_and_refits_where_k_fails(monkeypatch):
    """Sound weights: the evidence is log mean_j p(y | theta_j) over the draws, the truth's
    own left out; degenerate ones (here k is NaN) are refitted and bridged."""
    from evertcal.calib import design_refit, design_study

    run = known_run(collapse_factor=0.81, n=400)
    rng = np.random.default_rng(3)
    ll_sound = rng.normal(0.0, 0.1, 400)
    calls = {"fits": 0}

    def fake_ll(params, candidate, outcome):
        n = params["modulus"].size
        return (ll_sound[:n] if n < 400 else ll_sound)[None, :]

    monkeypatch.setattr(dc, "outcome_loglik", fake_ll)
    out = {"k": np.array([3])}
    e = design_study._evidence(
        run, "load", "load", 399, design_study.SEED_CANDIDATE, out, False, 1, {}
    )
    assert not e["flagged"] and "bridge" not in e
    assert e["log_evidence"] == pytest.approx(special.logsumexp(ll_sound[:399]) - np.log(399))

    degenerate = np.full(400, -np.inf)
    degenerate[0] = 0.0  # one draw explains the outcome: no tail to fit

    class FakeRefitter:
        def __init__(self, run, candidate):
            pass

        def fit(self, outcome, j, seed, **kw):
            calls["fits"] += 1
            return run

    monkeypatch.setattr(dc, "outcome_loglik", lambda p, c, o: degenerate[None, :])
    monkeypatch.setattr(design_refit, "TubeRefitter", FakeRefitter)
    monkeypatch.setattr(design_study, "_REFITTERS", {})
    monkeypatch.setattr(design_refit, "bridge_log_evidence", lambda old, new: -7.5)
    e = design_study._evidence(
        run, "load", "displacement", 0, design_study.SEED_CANDIDATE, out, False, 1, {}
    )
    assert e["flagged"] and calls["fits"] == 1 and e["log_evidence"] == -7.5
    assert e["reweighted"] == pytest.approx(-np.log(400))


def test_study_check_summary_compares_estimates_and_counts_verdicts_that_needed_refits():
    from evertcal.calib.design_study import _check_summary

    sound = {"reweighted": 1.0, "bridge": 1.2, "flagged": False}
    bad = {"reweighted": 10.0, "bridge": 14.0, "flagged": True}
    results = [
        {"log_bf": 5.0, "evidence": {"load": sound, "displacement": bad}},  # 5 - log 19 < 4
        {"log_bf": 50.0, "evidence": {"load": sound, "displacement": bad}},
        {"log_bf": 0.1, "evidence": {"load": {"reweighted": 0.0, "flagged": False}}},
    ]
    c = _check_summary(results)
    assert c["n"] == 2 and c["mean_diff"] == pytest.approx(-0.2)
    assert c["refits_where_k_failed"] == 2 and c["needed_refit"] == 1


def test_study_rates_count_and_refuse_no_replications():
    from evertcal.calib.design_study import _rate, study

    r = _rate([{"verdict": v} for v in ("right", "right", "wrong", "undecided")])
    assert (r["n"], r["right"], r["wrong"], r["undecided"]) == (4, 2, 1, 1)
    assert r["rate"] == 0.5 and r["se"] == pytest.approx(0.25)  # sqrt(0.5 * 0.5 / 4)
    with pytest.raises(ValueError, match="replications must be an integer >= 1"):
        study(0)
    with pytest.raises(ValueError, match=r"check must be an integer in \[0, replications=2\]"):
        study(2, check=3)


def test_study_resumes_in_its_folder_and_refuses_another_configuration(tmp_path, monkeypatch):
    """A stopped study keeps what it finished; a rerun does only the rest, with the same draws."""
    import types

    from evertcal.calib import design as design_mod
    from evertcal.calib import design_study, fit

    post = types.SimpleNamespace(sizes={"chain": 2, "draw": 50})
    monkeypatch.setattr(fit, "load_run", lambda path: {"posterior": post})
    monkeypatch.setattr(
        design_mod, "design", lambda runs, cands, seed: {"candidates": [{"index": 0}]}
    )
    calls = []

    def fake_replicate(truth, draw, arm, candidate, runs, seed, fit_kwargs, refit):
        calls.append((seed, truth, arm, draw))
        if len(calls) == 5 and stop["now"]:
            raise KeyboardInterrupt  # stopped during the fifth replication
        return {"truth": truth, "arm": arm, "draw": draw, "seed": seed, "verdict": "right"}

    monkeypatch.setattr(design_study, "replicate", fake_replicate)
    runs = {"load": "a.nc", "displacement": "b.nc"}
    kw = {"runs": runs, "candidates": [design_study.SEED_CANDIDATE], "out_dir": tmp_path}
    stop = {"now": True}
    with pytest.raises(KeyboardInterrupt):
        design_study.study(3, **kw)
    first = list(calls)
    assert len(first) == 5
    stop["now"] = False
    calls.clear()
    result = design_study.study(3, **kw)
    assert len(calls) == 12 - 4  # only the unfinished ones, the fifth again
    assert calls[0] == first[4]  # same seed, truth, arm and draw as before the stop
    assert result["rates"]["best"]["n"] == result["rates"]["seed"]["n"] == 6
    calls.clear()
    assert design_study.study(3, **kw)["rates"]["best"]["n"] == 6 and not calls
    with pytest.raises(ValueError, match="another configuration"):
        design_study.study(3, **kw, seed=5)


def _two_law_design(ll: dict, n: int):
    """A discriminate Design of one candidate from its log-likelihoods, every draw inner."""
    return dc.Design(
        candidates=[None],
        names=["load", "displacement"],
        probs=(0.5, 0.5),
        ll=[ll],
        inner=[np.arange(n)] * 2,
    )


def test_khat_counts_the_other_laws_evidence_and_an_unfittable_k():
    """For ``discriminate`` an outcome is flagged when its evidence under the other law is
    unreliable too; a k that cannot be fitted (NaN: one draw carries all the weight) is
    flagged and counts as infinite. Both made the demo's top utilities look sound (765 nats
    reweighted where refits gave 20-45)."""
    from evertcal.calib import design_refit

    rng = np.random.default_rng(0)
    n_out, n = 4, 400
    ll = {key: rng.normal(0.0, 0.1, (n_out, n)) for key in ((0, 0), (0, 1), (1, 0), (1, 1))}
    d = _two_law_design(ll, n)
    kmax, share = d.khat([0])
    assert share == 0.0 and kmax < 0.5
    one = np.full(n, -1e4)
    one[0] = 0.0  # the other law explains outcome 2 of law 1 at one draw only
    ll[(1, 0)][2] = one
    assert np.isnan(dc.psis(one[None])[1][0])
    d = _two_law_design(ll, n)
    kmax, share = d.khat([0])
    assert kmax == np.inf and share == pytest.approx(1 / 8)  # 1 of 2 x 4 outcomes
    flags = design_refit.flagged_outcomes(d, 0, 1)
    assert flags.tolist() == [False, False, True, False]
    # another goal reads the update under the outcome's own run only
    d.goal = "modulus"
    d.__dict__.pop("_psis", None)
    assert d.khat([0])[1] == 0.0


@pytest.mark.parametrize(
    ("change", "construction", "match"),
    [
        (
            {"self_weight": "data"},
            "everted",
            r"self_weight='data': the design's tube is .* weightless",
        ),
        ({"discrepancy": "hsgp"}, "everted", "discrepancy='hsgp'"),
        ({"pressure_accuracy": 345.0}, "everted", r"errors in variables \(pressure accuracy"),
        ({"radius_accuracy": 1e-4}, "everted", r"errors in variables \(radius accuracy"),
        ({"straight_near_hinge": "hinge"}, "straight", "straight_near_hinge='hinge'"),
        ({"straight_near_hinge": "elastica"}, "straight", "straight_near_hinge='elastica'"),
    ],
)
def test_runs_with_physics_the_design_tube_lacks_are_refused(change, construction, match):
    """Their candidates would be simulated and scored as the plain model: wrong, silently."""
    runs = pair(30)
    settings = {**json.loads(runs[1].attrs["settings"]), **change}
    runs[1].attrs["settings"] = json.dumps(settings)
    cands = parse_candidates(block(construction=construction))
    with pytest.raises(ValueError, match="the design cannot use this run: " + match):
        evaluate(runs, cands, n_sim=10)


def test_a_hinge_run_still_designs_everted_tubes_and_data_accuracy_is_read():
    runs = pair(30)
    settings = {**json.loads(runs[1].attrs["settings"]), "straight_near_hinge": "hinge"}
    runs[1].attrs["settings"] = json.dumps(settings)
    assert unsupported(runs[1], parse_candidates(block())) is None
    data = runs[0]["evertcal_data"].to_dataset()
    data["pressure_accuracy"] = ("obs", np.full(data.sizes["obs"], 345.0))
    data["pressure_accuracy"].attrs["units"] = "Pa"
    runs[0]["evertcal_data"] = xr.DataTree(data)
    assert "pressure accuracy" in unsupported(runs[0], parse_candidates(block()))
