"""The misspecification study: its cases, resumable per-replication files, scores and summary.

The bookkeeping (which replications are pending, what a rerun reuses, how a failure
is kept out) is tested with a replication function stubbed in; the held-out
predictive coverage with a run built by hand; one real replication is slow.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

from evertcal.calib import study
from evertcal.datasets.worlds import MECHANISMS
from evertcal.forward import tip_deflection
from evertcal.testing import hand_run

R, T = 0.0127, 50.8e-6


def test_every_mechanism_has_a_case_and_the_keys_are_distinct():
    keys = [c.key for c in study.CASES]
    assert len(set(keys)) == len(keys)
    assert {c.name for c in study.CASES} >= {"none", "all", *MECHANISMS}
    # each physics option of the model is paired with the mechanism it answers
    paired = {c.key: (c.mechanisms, c.settings) for c in study.CASES if c.settings}
    assert paired == {
        "eq8_curvature+law=seed-eq8": (("eq8_curvature",), {"law": "seed-eq8"}),
        "self_weight+self_weight=data": (("self_weight",), {"self_weight": "data"}),
        "gauge_error+pressure_accuracy=0.345kPa": (
            ("gauge_error",),
            {"pressure_accuracy": 345.0},
        ),
    }
    for case in study.CASES:  # every pair builds valid Settings
        study.Settings(**case.settings)
    weighted = next(c for c in study.CASES if c.settings.get("self_weight") == "data")
    assert weighted.world == {"record_weight": True}  # the model needs w from the data


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"reps": 0}, "reps must be an integer >= 1"),
        ({"draws": 1.5}, "draws must be an integer >= 1"),
        ({"tune": -1}, "tune must be an integer >= 0"),
        ({"n_heldout": True}, "n_heldout must be an integer >= 1"),
    ],
)
def test_a_config_refuses_bad_sizes(kw, match):
    with pytest.raises(ValueError, match=match):
        study.Config(**kw)


def _fake_result(case, rep, config, bias=(0.1, -0.2), covered=(True, False), misfit=(False, True)):
    return {
        "case": case.to_dict(),
        "rep": rep,
        "config": config.fit_key(),
        "materials": {
            m: {
                "true": 1.0,
                "mean": 1.0 + b,
                "q05": 0.0,
                "q95": 2.0,
                "bias": b,
                "covered": c,
                "predictive_coverage": 0.8 + 0.1 * rep,
                "n_predicted": 10,
                "misfit": f,
                "flagged_groups": [f"{m}/everted"] if f else [],
            }
            for m, b, c, f in zip(("LDPE", "nylon"), bias, covered, misfit, strict=True)
        },
        "divergences": rep,
        "n_rows": 100,
        "wall_s": 2.0,
    }


@pytest.fixture
def stub(monkeypatch):
    """A replication function that records its calls and fails where told to."""
    calls, fail = [], set()

    def fake(case, rep, config):
        calls.append((case.key, rep))
        if (case.key, rep) in fail:
            return {"case": case.to_dict(), "rep": rep, "error": "RuntimeError: boom"}
        return _fake_result(case, rep, config, bias=(0.01 * rep, -0.02 * rep))

    monkeypatch.setattr(study, "replicate", fake)
    return calls, fail


def test_a_study_saves_each_replication_and_a_rerun_does_only_what_is_missing(tmp_path, stub):
    calls, fail = stub
    cases = study.CASES[:2]
    config = study.Config(reps=3, draws=10, tune=0)
    fail.add((cases[1].key, 2))
    lines = []
    first = study.run(cases, config, out=tmp_path, progress=lines.append)
    assert len(calls) == 6 and first["ran"] == 5
    assert first["failed"] == [
        {"case": cases[1].to_dict(), "rep": 2, "error": "RuntimeError: boom"}
    ]
    assert any("FAILED" in line for line in lines) and len(lines) == 6
    assert not study.result_path(tmp_path, cases[1], 2).exists()  # not saved: tried again
    saved = json.loads(study.result_path(tmp_path, cases[0], 1).read_text())
    assert saved["materials"]["LDPE"]["bias"] == pytest.approx(0.01)
    fail.clear()
    calls.clear()
    second = study.run(cases, config, out=tmp_path)
    assert calls == [(cases[1].key, 2)]
    assert second["n_results"] == 6 and second["failed"] == []
    # more replications later: only the new ones run
    calls.clear()
    study.run(cases, study.Config(reps=4, draws=10, tune=0), out=tmp_path)
    assert calls == [(cases[0].key, 3), (cases[1].key, 3)]


def test_results_of_another_configuration_are_refused_not_mixed(tmp_path, stub):
    cases = study.CASES[:1]
    study.run(cases, study.Config(reps=1, draws=10, tune=0), out=tmp_path)
    with pytest.raises(ValueError, match="is from another study"):
        study.run(cases, study.Config(reps=1, draws=20, tune=0), out=tmp_path)


def test_the_summary_counts_coverage_bias_and_misfit_per_material():
    case = study.CASES[0]
    config = study.Config(reps=4)
    results = [
        _fake_result(case, 0, config, bias=(0.1, 0.0), covered=(True, True), misfit=(False, True)),
        _fake_result(case, 1, config, bias=(0.3, 0.0), covered=(False, True), misfit=(False, True)),
        _fake_result(case, 2, config, bias=(0.2, 0.0), covered=(True, True), misfit=(True, False)),
        _fake_result(
            case, 3, config, bias=(0.2, 0.0), covered=(True, False), misfit=(False, False)
        ),
    ]
    rows = {r["material"]: r for r in study.summarize(results, [case], config)["rows"]}
    ld = rows["LDPE"]
    assert ld["n"] == 4
    assert ld["bias"] == pytest.approx(0.2)
    assert ld["bias_se"] == pytest.approx(np.std([0.1, 0.3, 0.2, 0.2], ddof=1) / 2)
    assert ld["coverage"] == 0.75
    # Clopper-Pearson for 3 of 4: [Beta(0.025; 3, 2), Beta(0.975; 4, 1)]
    from scipy import stats

    want = [stats.beta.ppf(0.025, 3, 2), stats.beta.ppf(0.975, 4, 1)]
    assert ld["coverage_ci"] == pytest.approx(want, rel=1e-6)
    assert ld["misfit_rate"] == 0.25 and rows["nylon"]["misfit_rate"] == 0.5
    assert ld["predictive_coverage"] == pytest.approx(np.mean([0.8, 0.9, 1.0, 1.1]))
    assert ld["divergences"] == 0 + 1 + 2 + 3


def _run_with_sigma(sigma=2e-3):
    run = hand_run(draws=400, chains=1, data=False)
    post = run["posterior"].to_dataset()
    shape = (1, 400, post.sizes["material"], post.sizes["construction"])
    post["sigma"] = (("chain", "draw", "material", "construction"), np.full(shape, sigma))
    run["posterior"] = xr.DataTree(post)
    return run


def test_held_out_coverage_scores_each_held_step_as_a_new_tube():
    import pandas as pd

    run = _run_with_sigma()
    q, length, p = 0.05, 0.357, 10.34e3
    # the typical tube of LDPE/everted (hand_run's medians: 204 MPa, factor 0.8 < 1)
    typical = float(tip_deflection(q, length, p, R, T, 204e6))
    q_far = 3 * np.pi * p * R**3 / length  # moment fraction 3: no tube of the group holds
    rows = [
        (q, typical, 0),  # inside any sensible interval
        (q, typical + 0.05, 0),  # 50 mm off, 25 noise sd: outside
        (q_far, 0.01, 0),  # a step its tubes cannot hold: a miss
        (q, np.nan, 1),  # collapsed: not scored
    ]
    frame = pd.DataFrame(
        [
            {
                "material": "LDPE",
                "construction": "everted",
                "load_N": a,
                "length_m": length,
                "pressure_Pa": p,
                "radius_m": R,
                "thickness_m": T,
                "tip_deflection_m": y,
                "collapsed": c,
            }
            for a, y, c in rows
        ]
    )
    got = study._predictive_coverage(run, frame, np.random.default_rng(0))
    assert got == {("LDPE", "everted"): [True, False, False]}


@pytest.mark.slow
def test_one_replication_of_the_base_world_recovers_the_moduli():
    config = study.Config(reps=1, draws=150, tune=250, chains=2, n_specimens=1, n_heldout=1)
    res = study.replicate(study.CASES[0], 0, config)
    assert "error" not in res, res.get("traceback")
    for m, v in res["materials"].items():
        # one tube per sweep and group: the population modulus is known to about 10 %
        # / sqrt(6 tubes) ~ 4 % (the tube scatter); 4 such widths allowed
        assert abs(v["bias"]) < 0.16, m
        assert 0 < v["n_predicted"] and 0.0 <= v["predictive_coverage"] <= 1.0
    assert res["config"] == config.fit_key()
