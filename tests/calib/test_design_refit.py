"""Refits where a design's reweighting degenerates: the bridge estimator and the stratified mean."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special, stats

from evertcal.calib import design_refit
from evertcal.calib.design_refit import bridge_log_evidence, stratified


def _gaussian(y, s, n, seed):
    """Old posterior N(0, 1), outcome y ~ N(theta, s^2): draws of both posteriors, log p(y|th)."""
    rng = np.random.default_rng(seed)
    old = rng.standard_normal(n)
    v = s * s / (1 + s * s)
    new = y / (1 + s * s) + np.sqrt(v) * rng.standard_normal(n)
    ll = lambda th: stats.norm.logpdf(y, th, s)  # noqa: E731
    exact = stats.norm.logpdf(y, 0.0, np.sqrt(1 + s * s))  # closed form: p(y) = N(y; 0, 1 + s^2)
    return ll(old), ll(new), exact


def test_bridge_sampling_recovers_the_linear_gaussian_evidence():
    # the closed form, where the old draws overlap the new posterior well and with many draws
    ll_old, ll_new, exact = _gaussian(1.0, 0.5, 200_000, 0)
    assert bridge_log_evidence(ll_old, ll_new) == pytest.approx(exact, abs=0.01)


def test_bridge_sampling_holds_where_the_reweighting_degenerates():
    # y = 2.5 with s = 0.2: the outcome moves the posterior 2.4 sd, the old draws' weights
    # are heavy-tailed; over 20 seeded replications of 1000 draws each, the bridge's error
    # is below half the importance-sampling estimate's (rms; measured 0.14 against 0.26)
    bridge, naive = [], []
    for seed in range(20):
        ll_old, ll_new, exact = _gaussian(2.5, 0.2, 1000, seed)
        bridge.append(bridge_log_evidence(ll_old, ll_new) - exact)
        naive.append(special.logsumexp(ll_old) - np.log(ll_old.size) - exact)
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    assert rms(bridge) < 0.2
    assert rms(bridge) < 0.75 * rms(naive)


def test_bridge_sampling_refuses_what_it_cannot_use():
    with pytest.raises(ValueError, match=r"need >= 2 draws of each posterior, got 1 and 3"):
        bridge_log_evidence([0.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="zero likelihood"):
        bridge_log_evidence([0.0, 1.0], [0.0, -np.inf])


def test_the_stratified_mean_replaces_the_flagged_stratum_by_its_refits():
    values = np.array([1.0, 2.0, 3.0, 10.0, 20.0])
    flagged = np.array([False, False, False, True, True])
    refitted = np.array([0.5, 1.5])
    mean, err = stratified(values, flagged, refitted)
    # (1 - phi) mean(unflagged) + phi mean(refitted), phi = 2 / 5
    assert mean == pytest.approx(0.6 * 2.0 + 0.4 * 1.0)
    want = np.sqrt(0.6**2 * np.var([1, 2, 3], ddof=1) / 3 + 0.4**2 * np.var([0.5, 1.5], ddof=1) / 2)
    assert err == pytest.approx(want)
    # nothing flagged: the plain mean and its standard error
    plain = stratified(values, np.zeros(5, bool), [])
    assert plain == pytest.approx((values.mean(), values.std(ddof=1) / np.sqrt(5)))
    with pytest.raises(ValueError, match="need >= 2 refitted outcomes for the flagged stratum"):
        stratified(values, flagged, [1.0])


@pytest.fixture(scope="module")
def hand_design():
    """A two-law design of one candidate on the hand-made runs (no sampling)."""
    from evertcal.calib.design import evaluate
    from evertcal.calib.design_candidates import Candidate

    from .test_design import pair

    runs = pair()
    cand = Candidate(
        "LDPE",
        "everted",
        "load_sweep",
        {"length": 0.357, "pressure": 10.34e3, "radius": 0.0127, "thickness": 50.8e-6},
        0.04,
        0.01,
    )
    return runs, evaluate(runs, [cand], n_sim=12, seed=3)


def test_a_design_tube_is_added_to_the_runs_own_data(hand_design):
    import xarray as xr

    from evertcal.calib.model import prepare
    from evertcal.datasets import load_default

    _, d = hand_design
    ds = load_default()  # a run carries the loaded table it was fitted to
    run = xr.DataTree()
    run["evertcal_data"] = xr.DataTree(ds)
    both = design_refit._with_tube(run, d.candidates[0], d.outcomes[0][0], 0)
    k = int(d.outcomes[0][0]["k"][0])
    n_new = min(k + 1, d.candidates[0].steps()["load"].size)
    assert both.sizes["obs"] == ds.sizes["obs"] + n_new
    assert set(both.data_vars) == set(ds.data_vars)
    new = both.isel(obs=slice(ds.sizes["obs"], None))
    held = ~new["collapsed"].values
    # the simulated deflections, back in SI through the loader
    np.testing.assert_allclose(
        new["tip_deflection"].values[held], d.outcomes[0][0]["y"][0, : held.sum()], rtol=1e-12
    )
    assert len(set(both["row"].values.tolist())) == both.sizes["obs"]
    assert len(prepare(both).specimens) == len(prepare(ds).specimens) + 1


def test_refit_candidate_takes_the_flagged_stratum_from_the_refits(hand_design, monkeypatch):
    # the refits and the bridge are stubbed: this checks which outcomes are refitted, how
    # often, and that the utility is the stratified mean of the module docstring
    runs, d = hand_design
    flags = [design_refit.flagged_outcomes(d, 0, a) for a in (0, 1)]
    forced = [np.zeros(12, bool) for _ in (0, 1)]
    for f in forced:
        f[[1, 4, 7, 9]] = True  # four flagged outcomes per law, whatever the hand runs give
    monkeypatch.setattr(design_refit, "flagged_outcomes", lambda d, i, a: forced[a])
    fits = []
    built = []

    class FakeTube:  # the compile-once refit, stubbed: one per run and candidate
        def __init__(self, run, candidate):
            built.append(run)

        def fit(self, outcome, j, **kw):
            return fits.append(kw) or runs[0]

    monkeypatch.setattr(design_refit, "TubeRefitter", FakeTube)
    evidence = {0: -1.0, 1: -3.0}  # log p_X(y | D) per run X, from the stub
    calls = []

    def fake_bridge(old, new):
        for (a, b), m in d.ll[0].items():  # which run's draws scored this outcome
            if any(np.array_equal(old, row) for row in m):
                calls.append((a, b))
                return evidence[b]
        raise AssertionError("an outcome the design did not simulate")

    monkeypatch.setattr(design_refit, "bridge_log_evidence", fake_bridge)
    r = design_refit.refit_candidate(d, runs, 0, 3, fit_kwargs={"draws": 5, "tune": 5, "chains": 1})
    # 3 of the 4 flagged outcomes per law, each refitted under both laws
    assert len(fits) == 12 and r["refit"]["fits"] == 12 and len(calls) == 12
    assert len(built) == 2  # each run's model compiled once, not once per fit
    assert [s["refitted"] for s in r["refit"]["sources"]] == [3, 3]
    assert [s["flagged"] for s in r["refit"]["sources"]] == [4, 4]
    want = []
    for a in (0, 1):
        v = design_refit.outcome_values(d, 0, a)
        refitted = np.full(3, evidence[a] - evidence[1 - a])  # log p_a - log p_b
        want.append(stratified(v, forced[a], refitted)[0])
    assert r["utility"] == pytest.approx(0.5 * want[0] + 0.5 * want[1], rel=1e-12)
    assert flags[0].shape == (12,)
    assert sorted(set(calls)) == [(0, 0), (0, 1), (1, 0), (1, 1)]


def test_refit_asks_for_two_outcomes_at_least(hand_design):
    runs, d = hand_design
    with pytest.raises(ValueError, match=r"refit must be an integer >= 2 \(outcomes per run\)"):
        design_refit.refit_candidate(d, runs, 0, 1, fit_kwargs={})


def test_design_refuses_a_refit_of_one(hand_design):
    from evertcal.calib.design import design

    runs, d = hand_design
    with pytest.raises(ValueError, match=r"refit must be 0 or an integer >= 2"):
        design(runs, d.candidates, n_sim=12, refit=1)


def _bundled_run(law: str):
    """A run-shaped tree holding the bundled data and the settings of ``law`` (no draws)."""
    import json

    import xarray as xr

    from evertcal.calib.model import Settings
    from evertcal.datasets import load_default

    tree = xr.DataTree()
    tree["evertcal_data"] = xr.DataTree(load_default())
    tree.attrs["settings"] = json.dumps(Settings(collapse_law=law).to_dict())
    return tree


def _seed_outcome(k: int):
    """Held deflections of the seed's sweep at E = 0.25 GPa, collapsed at step ``k``."""
    from evertcal.calib.design_study import SEED_CANDIDATE
    from evertcal.forward import tip_deflection

    st = SEED_CANDIDATE.steps()
    s = st["load"].size
    y = tip_deflection(
        st["load"], st["length"], st["pressure"], st["radius"], st["thickness"], 2.5e8
    )
    y = np.where(np.isfinite(y), y, 0.1)  # beyond the hinge: any finite reading
    held = np.arange(s) < k
    return {"y": np.where(held, y, 0.0)[None, :], "held": held[None, :], "k": np.array([k])}


@pytest.mark.parametrize("law", ["load", "displacement"])
@pytest.mark.parametrize("k", [0, 5, 11])
def test_a_padded_tube_has_the_log_density_of_the_model_built_on_its_rows(law, k):
    """The compile-once refit of a design tube: the template's structure, with the tube's
    first k deflections and its bracket filled in and the later steps at weight 0, has
    the log-density and gradient of the model built on the outcome's own rows."""
    import pymc as pm
    import pytensor

    from evertcal.calib.design_study import SEED_CANDIDATE
    from evertcal.calib.fit import run_settings
    from evertcal.calib.model import build_model, prepare

    run = _bundled_run(law)
    tube = design_refit.TubeRefitter(run, SEED_CANDIDATE)
    assert tube.refitter is not None, tube.reason
    out = _seed_outcome(k)
    md, weights = tube.padded(out, 0)
    assert weights["tip"].sum() == weights["tip"].size - (tube.n_steps - 1 - k)
    model = tube.refitter.model
    pm.set_data(tube.refitter.values(md, weights=weights), model=model)
    fresh = build_model(
        prepare(design_refit._with_tube(run, SEED_CANDIDATE, out, 0)), run_settings(run)
    )

    def logp_grad(m):
        lp = m.logp()
        return pytensor.function(
            m.value_vars, [lp, *pytensor.grad(lp, m.value_vars)], mode="FAST_COMPILE"
        ), [v.name for v in m.value_vars]

    (f_pad, names), (f_fresh, names_fresh) = logp_grad(model), logp_grad(fresh)
    assert sorted(names) == sorted(names_fresh)
    rng = np.random.default_rng(k)
    ip = fresh.initial_point()
    point = {n: v + 0.1 * rng.standard_normal(np.shape(v)) for n, v in ip.items()}
    a = f_pad(**{n: point[n] for n in names})
    b = f_fresh(**{n: point[n] for n in names_fresh})
    assert float(a[0]) == pytest.approx(float(b[0]), rel=1e-9)
    ga = dict(zip(names, a[1:], strict=True))
    gb = dict(zip(names_fresh, b[1:], strict=True))
    for n in names:
        np.testing.assert_allclose(ga[n], gb[n], rtol=1e-7, atol=1e-9 * np.abs(gb[n]).max() + 1e-12)


def test_a_tube_that_outlasts_its_plan_falls_back_to_calibrate():
    from evertcal.calib.design_study import SEED_CANDIDATE

    tube = design_refit.TubeRefitter(_bundled_run("load"), SEED_CANDIDATE)
    assert tube.padded(_seed_outcome(tube.n_steps), 0) is None  # one more held step
    assert tube.padded(_seed_outcome(tube.n_steps - 1), 0) is not None
