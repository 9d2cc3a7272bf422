"""`evertcal demo`, the README's first command: six stages, a report, what to measure next.

The calibrations are the session's short bundled runs (tests/reports/conftest.py): the
demo's own 4 x 1000 fits are what `make demo` runs; here the stages around them are tested.
"""

import pytest


@pytest.mark.slow
def test_demo_runs_its_six_stages_and_writes_the_report(
    bundled_runs, tmp_path, monkeypatch, capsys
):
    from evertcal.calib import crossval, fit
    from evertcal.cli import main

    calls = []

    def short_fit(ds, settings, **kw):
        calls.append((settings.collapse_law, kw["chains"], kw["draws"], kw["tune"]))
        return fit.load_run(bundled_runs[settings.collapse_law])

    monkeypatch.setattr(fit, "calibrate", short_fit)
    asked = []

    def short_cv(runs, cv, progress):
        # the refits themselves are compare_cv's (tests/calib/test_crossval.py); here: the
        # demo asks for them and its verdict and report are theirs, not PSIS-LOO's
        asked.append((sorted(runs), cv))
        row = {"n_specimens": 9, "elpd": {"load": -40.0, "displacement": -30.0}, "diff": -10.0}
        row |= {"se": 3.0, "better": "displacement", "decisive": True, "same_law": False}
        group = {"material": "LDPE", "construction": "everted", **row}
        # the laws differ only for the everted tubes: the verdict is theirs, not the total's
        total = row | {"diff": -1.0, "se": 3.0, "better": "displacement", "decisive": False}
        return {"cv": cv, "names": ["load", "displacement"], "n_folds": 5, "total": total,
                "differing": row, "by_group": [group], "refit_s": 12.0}  # fmt: skip

    monkeypatch.setattr(crossval, "compare_cv", short_cv)
    out = tmp_path / "report"
    assert main(["demo", "--fast", "--out", str(out)]) == 0
    # --fast: the inference benchmark's quick look, two nutpie chains with the measured
    # warm-up of evertcal calibrate (evertcal.sampling.TUNE)
    from evertcal.sampling import TUNE

    assert calls == [("load", 2, 1000, TUNE), ("displacement", 2, 1000, TUNE)]
    captured = capsys.readouterr()
    for i in range(1, 7):
        assert f"[{i}/6]" in captured.err
    assert "within 2 standard errors" in captured.err or "clear;" in captured.err
    # the verdict is said to be on synthetic data that encode the seed's claim
    assert "encodes the seed's claim, a displacement law, for LDPE everted" in captured.err
    # the short runs' PSIS-LOO has Pareto k far above ArviZ's threshold: the demo says so
    # and its verdict is the exact grouped refits'
    assert "PSIS-LOO unreliable" in captured.err and asked == [
        (["displacement", "load"], "kfold:5")
    ]
    assert "grouped cross-validation (kfold:5, 5 folds" in captured.err
    assert "verdict where the laws differ: displacement\n" in captured.err
    assert "posterior under the preferred (displacement) law" in captured.out
    assert (out / "index.html").is_file()
    assert {p.name for p in out.glob("run_*.nc")} == {"run_load.nc", "run_displacement.nc"}
    assert f"report written to {(out / 'index.html').resolve()}" in captured.out
    # it ends with what to measure next: three candidates for each goal
    tail = captured.out.split("what to measure next")[1]
    assert tail.count("    1. ") == 2 and tail.count("    3. ") == 2
    assert "to decide the collapse law" in tail and "allowable load" in tail
    html = (out / "index.html").read_text(encoding="utf-8")
    assert "Exact grouped cross-validation (kfold:5, 5 refits per law)" in html
    assert "allowable load" in html
    assert "What to measure next" in html and (out / "design_discriminate.png").is_file()
