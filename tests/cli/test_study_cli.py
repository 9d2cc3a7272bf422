"""The ``study`` command: sizes from its flags, the saved summary, the table and JSON.

Replications are faked (``replicate`` of each study module is replaced): nothing
samples here.
"""

import json

import pytest

from evertcal import cli
from evertcal.calib import power, study


def _fake_study(calls, fail=()):
    def fake(case, rep, config):
        calls.append((case.key, rep, config))
        if (case.key, rep) in fail:
            return {"case": case.to_dict(), "rep": rep, "error": "RuntimeError: boom"}
        mats = {
            m: {
                "true": 1.0,
                "mean": 1.05,
                "q05": 0.9,
                "q95": 1.2,
                "bias": 0.05 if m == "LDPE" else -0.1,
                "covered": m == "LDPE",
                "predictive_coverage": 0.85,
                "n_predicted": 20,
                "misfit": m == "nylon",
                "flagged_groups": [],
            }
            for m in ("LDPE", "nylon")
        }
        return {
            "case": case.to_dict(),
            "rep": rep,
            "config": config.fit_key(),
            "materials": mats,
            "divergences": 0,
            "n_rows": 10,
            "wall_s": 1.5,
        }

    return fake


def test_quick_misspecification_prints_the_table_and_saves_the_summary(
    tmp_path, monkeypatch, capsys
):
    calls = []
    monkeypatch.setattr(study, "replicate", _fake_study(calls))
    out = tmp_path / "ms"
    assert cli.main(["study", "misspecification", "--quick", "--out", str(out)]) == 0
    # --quick: the QUICK size, every case
    assert {c[2] for c in calls} == {study.QUICK}
    assert len(calls) == len(study.CASES) * study.QUICK.reps
    text = capsys.readouterr()
    assert "| case | material |" in text.out
    assert "| all | nylon | 3 | -10.0% ± 0.0% | 0.00 [0.00, 0.71] | 0.85 | 1.00 |" in text.out
    assert "[study]" in text.err and text.err.count(" s, LDPE bias") == len(calls)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_results"] == len(calls)
    # a second run finds every replication saved
    calls.clear()
    assert cli.main(["study", "misspecification", "--quick", "--out", str(out), "--json"]) == 0
    assert calls == []
    assert json.loads(capsys.readouterr().out)["n_results"] == len(study.CASES) * 3


def test_flags_override_the_size_and_a_failure_is_exit_status_1(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(study, "replicate", _fake_study(calls, fail={("none", 0)}))
    sizes = ["--reps", "1", "--draws", "50", "--tune", "10", "--specimens", "1", "--seed", "4"]
    code = cli.main(["study", "misspecification", *sizes, "--out", str(tmp_path)])
    assert code == 1
    config = calls[0][2]
    assert (config.reps, config.draws, config.tune, config.n_specimens, config.seed) == (
        1,
        50,
        10,
        1,
        4,
    )
    assert "FAILED RuntimeError: boom" in capsys.readouterr().err


def test_power_runs_both_laws_at_the_chosen_design(tmp_path, monkeypatch, capsys):
    calls = []

    def fake(law, rep, config):
        calls.append((law, rep, config.design))
        return {
            "law": law,
            "rep": rep,
            "config": config.fit_key(),
            "best": "load",
            "elpd_diff": 5.0,
            "se": 1.0,
            "leaning": "load",
            "verdict": power.verdict(law, "load", True),
            "groups": {},
            "loo_reliable": False,
            "pareto_k_max": {},
            "divergences": {},
            "n_rows": 1,
            "wall_s": 1.0,
        }

    monkeypatch.setattr(power, "replicate", fake)
    argv = ["study", "power", "--design", "high-pressure", "--reps", "2", "--cv", "loo"]
    code = cli.main([*argv, "--out", str(tmp_path)])
    assert code == 0
    assert sorted(calls) == [
        (law, r, "high-pressure") for law in ("displacement", "load") for r in (0, 1)
    ]
    out = capsys.readouterr().out
    # each rate with its Clopper-Pearson interval: 2 of 2 is [0.025^(1/2), 1]
    assert (
        "| load | 2 | 1.00 [0.16, 1.00] | 0.00 [0.00, 0.84] | 0.00 [0.00, 0.84] | 1.00 | 1.00 |"
        in out
    )
    row = "| displacement | 2 | 0.00 [0.00, 0.84] | 1.00 [0.16, 1.00] | 0.00 [0.00, 0.84] |"
    assert row + " 0.00 | 1.00 |" in out
    assert json.loads((tmp_path / "high-pressure" / "summary.json").read_text())["rows"]


@pytest.mark.parametrize(
    "argv",
    [
        ["study", "power", "--design", "tall"],
        ["study", "misspecification", "--reps", "0"],
        ["study", "misspecification", "--workers", "0"],
    ],
)
def test_bad_flags_are_refused_by_the_parser(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2


def test_power_by_grouped_refits_says_psis_loo_was_not_asked(tmp_path, monkeypatch, capsys):
    seen = []

    def fake(law, rep, config, template=None):
        seen.append((config.cv, template))
        return {
            "law": law,
            "rep": rep,
            "config": config.fit_key(),
            "best": law,
            "elpd_diff": 5.0,
            "se": 1.0,
            "leaning": law,
            "verdict": "right",
            "groups": {},
            "loo_reliable": None,
            "n_rows": 1,
            "wall_s": 1.0,
        }

    monkeypatch.setattr(power, "replicate", fake)
    monkeypatch.setattr(power, "template_frame", lambda config, progress=None: "the template")
    argv = ["study", "power", "--cv", "kfold:3", "--reps", "1", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    assert seen == [("kfold:3", "the template")] * 2
    out = capsys.readouterr().out
    assert "grouped refits, kfold:3" in out and "| load | 1 | 1.00 [0.03, 1.00] |" in out
    assert "| 1.00 | not asked |" in out
    with pytest.raises(SystemExit) as exc:
        cli.main(["study", "power", "--cv", "auto", "--out", str(tmp_path)])
    assert exc.value.code == 2 and "cv must be 'loo'" in capsys.readouterr().err
