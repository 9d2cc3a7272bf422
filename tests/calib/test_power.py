"""The power study of the collapse-law comparison: verdicts, resume and the summary.

The replications are faked where the bookkeeping is tested; one real replication
(two short fits) is slow.
"""

from __future__ import annotations

import json

import pytest

from evertcal.calib import power


@pytest.mark.parametrize(
    ("better", "decisive", "want"),
    [
        ("load", True, "right"),
        ("displacement", True, "wrong"),
        ("load", False, "undecided"),
        (None, True, "undecided"),
    ],
)
def test_a_verdict_is_right_wrong_or_undecided(better, decisive, want):
    assert power.verdict("load", better, decisive) == want


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"reps": 0}, "reps must be an integer >= 1"),
        ({"design": "tall"}, "design must be one of"),
        ({"tune": -2}, "tune must be an integer >= 0"),
        ({"cv": "auto"}, "cv must be 'loo', 'specimen' or 'kfold:K', got 'auto'"),
        ({"cv": "kfold:1"}, "kfold needs an integer number of folds >= 2"),
        ({"cv": "psis"}, "cv must be 'specimen', 'kfold:K' or 'auto'"),
    ],
)
def test_a_power_config_refuses_bad_values(kw, match):
    with pytest.raises(ValueError, match=match):
        power.PowerConfig(**kw)


def _fake(law, rep, config, verdict, leaning, reliable=True, group="right"):
    return {
        "law": law,
        "rep": rep,
        "config": config.fit_key(),
        "best": leaning,
        "elpd_diff": 3.0,
        "se": 1.0,
        "leaning": leaning,
        "verdict": verdict,
        "groups": {"LDPE/everted": {"diff": 1.0, "se": 1.0, "leaning": leaning, "verdict": group}},
        "loo_reliable": reliable,
        "pareto_k_max": {"load": 0.5, "displacement": 0.5},
        "divergences": {"load": 0, "displacement": 0},
        "n_rows": 10,
        "wall_s": 1.0,
    }


def test_the_summary_gives_the_fraction_of_each_verdict_per_true_law():
    config = power.PowerConfig(reps=4)
    results = [
        _fake("load", 0, config, "right", "load"),
        _fake("load", 1, config, "undecided", "load", reliable=False, group="undecided"),
        _fake("load", 2, config, "undecided", "displacement", group="undecided"),
        _fake("load", 3, config, "wrong", "displacement", group="wrong"),
        _fake("displacement", 0, config, "right", "displacement"),
    ]
    rows = {r["law"]: r for r in power.summarize(results, config)["rows"]}
    load = rows["load"]
    assert (load["n"], load["right"], load["wrong"], load["undecided"]) == (4, 0.25, 0.25, 0.5)
    assert load["leaning_right"] == 0.5 and load["loo_unreliable"] == 0.25
    assert load["groups"]["LDPE/everted"] == {
        "n": 4,
        "right": 0.25,
        "wrong": 0.25,
        "undecided": 0.5,
    }
    assert rows["displacement"]["right"] == 1.0 and rows["displacement"]["n"] == 1
    # Clopper-Pearson for 1 of 4, from its definition: P(X >= 1 | lo) = 0.025, closed
    # form 1 - 0.975^(1/4), and P(X <= 1 | hi) = (1 - p)^4 + 4 p (1 - p)^3 = 0.025
    from scipy.optimize import brentq

    lo, hi = load["ci"]["right"]
    assert lo == pytest.approx(1 - 0.975**0.25, rel=1e-9)
    want = brentq(lambda p: (1 - p) ** 4 + 4 * p * (1 - p) ** 3 - 0.025, 0.01, 0.99, xtol=1e-14)
    assert hi == pytest.approx(want, rel=1e-9)
    # 1 of 1: the lower end solves p^1 = 0.025, the upper is 1
    assert rows["displacement"]["ci"]["right"] == pytest.approx([0.025, 1.0], rel=1e-9)


def test_a_power_study_resumes_and_keeps_failures_out(tmp_path, monkeypatch):
    calls, broken = [], {("displacement", 1)}

    def fake(law, rep, config):
        calls.append((law, rep))
        if (law, rep) in broken:
            return {"law": law, "rep": rep, "error": "ValueError: boom"}
        return _fake(law, rep, config, "right", law)

    monkeypatch.setattr(power, "replicate", fake)
    config = power.PowerConfig(reps=2, design="long", cv="loo")
    lines = []
    first = power.run(config, out=tmp_path, progress=lines.append)
    assert first["ran"] == 3 and first["failed"][0]["rep"] == 1
    assert (tmp_path / "long" / "load" / "rep-0001.json").exists()
    assert not (tmp_path / "long" / "displacement" / "rep-0001.json").exists()
    saved = json.loads((tmp_path / "long" / "load" / "rep-0000.json").read_text())
    assert saved["config"]["design"] == "long"
    calls.clear()
    broken.clear()
    second = power.run(config, out=tmp_path)
    assert calls == [("displacement", 1)] and second["n_results"] == 4
    with pytest.raises(ValueError, match="is from another study"):
        power.run(power.PowerConfig(reps=2, design="long", draws=9, cv="loo"), out=tmp_path)


@pytest.mark.slow
def test_one_power_replication_fits_both_laws_and_compares_them():
    config = power.PowerConfig(reps=1, draws=150, tune=250, n_specimens=1, cv="loo")
    res = power.replicate("displacement", 0, config)
    assert "error" not in res, res.get("traceback")
    assert res["verdict"] in power.VERDICTS and res["best"] in ("load", "displacement")
    assert set(res["groups"]) == {"LDPE/everted", "nylon/everted"}
    assert res["se"] > 0 and res["elpd_diff"] >= 0


def test_a_replication_by_grouped_refits_takes_the_verdict_of_the_refits(monkeypatch):
    from evertcal.calib import crossval

    seen = {}

    def fake_cv(settings, ds, cv, **kw):
        seen.update(cv=cv, laws=[s.collapse_law for s in settings.values()], **kw)
        group = {"diff": -6.0, "se": 2.0, "better": "displacement", "decisive": True}
        straight = {"diff": 0.1, "se": 1.0, "better": "load", "decisive": False}
        return {
            "n_folds": 3,
            "refits": {"path": {"load": "refit", "displacement": "refit"}},
            "total": {"diff": -0.5, "se": 2.0, "better": "displacement", "decisive": False},
            # the verdict is over the tubes the two laws treat apart
            "differing": {"diff": -5.0, "se": 2.0, "better": "displacement", "decisive": True},
            "by_group": [
                {"material": "LDPE", "construction": "everted", **group},
                {"material": "LDPE", "construction": "straight", **straight},
            ],
        }

    monkeypatch.setattr(crossval, "compare_cv", fake_cv)
    config = power.PowerConfig(reps=1, n_specimens=1, cv="kfold:3", draws=7, tune=8)
    res = power.replicate("displacement", 0, config)
    assert "error" not in res, res.get("traceback")
    assert seen["cv"] == "kfold:3" and seen["laws"] == ["load", "displacement"]
    assert (seen["draws"], seen["tune"]) == (7, 8)
    assert res["verdict"] == "right" and res["best"] == "displacement"
    assert (res["elpd_diff"], res["se"], res["n_folds"]) == (5.0, 2.0, 3)
    assert res["groups"] == {
        "LDPE/everted": {"diff": -6.0, "se": 2.0, "leaning": "displacement", "verdict": "right"}
    }
    assert res["loo_reliable"] is None
    summary = power.summarize([res], config)
    assert summary["rows"][0]["loo_unreliable"] is None and "grouped refits" in summary["decisive"]
    wrong = power.replicate("load", 0, config)  # the same table for a load-law truth
    assert wrong["verdict"] == "wrong"


def test_results_saved_before_the_choice_of_comparison_count_as_psis_loo(tmp_path):
    config = power.PowerConfig(reps=1, cv="loo")
    old = _fake("load", 0, config, "right", "load")
    old["config"].pop("cv")  # as written before PowerConfig had a cv
    path = power.result_path(tmp_path, config, "load", 0)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(old))
    assert power.pending(tmp_path, config) == [("displacement", 0)]
    with pytest.raises(ValueError, match="is from another study"):
        power.pending(tmp_path, power.PowerConfig(reps=1, cv="kfold:5"))


def test_the_template_holds_every_dataset_of_the_study():
    from evertcal.calib.model import prepare
    from evertcal.calib.refit import pad
    from evertcal.datasets import load

    config = power.PowerConfig(reps=2, n_specimens=1, cv="kfold:2")
    template = power.template_frame(config)
    frames = [
        power.dataset_frame(law, r, config) for law in ("load", "displacement") for r in (0, 1)
    ]
    for name, rows in template.groupby("specimen"):
        assert len(rows) == max(int((f["specimen"] == name).sum()) for f in frames)
    md = prepare(load(template))
    lengths = set()
    for f in frames:
        _, weights = pad(md, prepare(load(f)))
        assert weights["tip"].sum() == f["tip_deflection_m"].notna().sum()
        lengths.add(int(weights["tip"].sum()))
    assert len(lengths) > 1  # the datasets differ in where their sweeps end


def _cv_table(diff):
    row = {"diff": diff, "se": 1.0, "better": "load" if diff > 0 else "displacement"}
    return {
        "n_folds": 2,
        "refits": {"path": {"load": "refit (padded into a template)"}},
        "total": {**row, "decisive": True},
        "differing": {**row, "decisive": True},
        "by_group": [],
    }


def test_replications_share_the_template_models_and_fall_back_past_them(monkeypatch):
    from evertcal.calib import crossval

    calls = []

    def fake_cv(settings, ds, **kw):
        calls.append(kw.get("refitters"))
        if calls[-1] == "too short":
            raise ValueError("pad: sweep 'x' holds 9 steps, the template's plan 8")
        return _cv_table(5.0)

    monkeypatch.setattr(crossval, "compare_cv", fake_cv)
    monkeypatch.setattr(power, "_refitters", lambda template: template)  # the models, faked
    config = power.PowerConfig(reps=1, n_specimens=1, cv="kfold:2")
    res = power.replicate("load", 0, config, "the models")
    assert calls == ["the models"] and "template_note" not in res
    assert res["refit_path"] == {"load": "refit (padded into a template)"}
    calls.clear()
    res = power.replicate("load", 0, config, "too short")
    assert "error" not in res, res.get("traceback")
    assert calls == ["too short", None]  # refitted with its own models
    assert res["template_note"].startswith("not in the template (pad: sweep 'x'")
    assert res["verdict"] == "right"

    def other_error(settings, ds, **kw):
        raise ValueError("kfold:2 needs at least 2 scored specimens")

    monkeypatch.setattr(crossval, "compare_cv", other_error)
    res = power.replicate("load", 0, config, "the models")
    assert res["error"] == "ValueError: kfold:2 needs at least 2 scored specimens"


def test_a_refit_study_sizes_one_template_and_gives_it_to_every_replication(tmp_path, monkeypatch):
    given = []

    def fake(law, rep, config, template=None):
        given.append(template)
        return _fake(law, rep, config, "right", law)

    monkeypatch.setattr(power, "replicate", fake)
    monkeypatch.setattr(power, "template_frame", lambda config, progress=None: "T")
    power.run(power.PowerConfig(reps=2, cv="kfold:2"), out=tmp_path)
    assert given == ["T"] * 4
    given.clear()
    power.run(power.PowerConfig(reps=1, cv="loo"), out=tmp_path / "loo")
    assert given == [None, None]  # PSIS-LOO of two full fits: no template
