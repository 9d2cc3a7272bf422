"""The scaling benchmark (``evertcal bench calibrate --scale``): its tables, checks and CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evertcal import cli
from evertcal.bench import scale
from evertcal.datasets import load_default


def test_one_times_is_the_bundled_table():
    # the bundled data are the generator's, seed 0, at its default tube counts
    one, bundled = scale.dataset(1), load_default()
    assert one.sizes["obs"] == bundled.sizes["obs"] == 1264
    np.testing.assert_array_equal(one["specimen"].values, bundled["specimen"].values)
    np.testing.assert_allclose(one["tip_deflection"], bundled["tip_deflection"], rtol=1e-12)


def test_k_times_has_k_times_the_tubes_and_rows():
    one, three = scale.dataset(1), scale.dataset(3)
    n1 = len(set(one["specimen"].values.astype(str)))
    n3 = len(set(three["specimen"].values.astype(str)))
    assert n3 == 3 * n1
    # every tube of a scene has the same plan, so rows grow with the tubes (a sweep ends
    # where its tube collapses, so only about)
    assert three.sizes["obs"] == pytest.approx(3 * one.sizes["obs"], rel=0.05)


@pytest.mark.parametrize("factor", [0, -2, 1.5, True, "5"])
def test_a_bad_factor_is_refused(factor):
    with pytest.raises(ValueError, match="factor must be an integer >= 1"):
        scale.dataset(factor)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"factors": (0, 5)}, r"factors must be integers >= 1, got \(0, 5\)"),
        ({"factors": (1.5,)}, r"factors must be integers >= 1, got \(1.5,\)"),
        ({"draws": 0}, "draws must be an integer >= 1, got 0"),
        ({"tune": 2.5}, "tune must be an integer >= 1, got 2.5"),
        ({"chains": True}, "chains must be an integer >= 1, got True"),
    ],
)
def test_run_refuses_bad_settings_before_any_work(kwargs, match):
    seen = []
    with pytest.raises(ValueError, match=match):
        scale.run(progress=seen.append, **kwargs)
    assert not seen  # nothing generated or fitted


def _row(factor, rows, wall, rhat=1.002, ess=900.0, div=0):
    return {
        "factor": factor,
        "rows": rows,
        "specimens": 76 * factor,
        "wall_s": wall,
        "sampling_s": 0.8 * wall,
        "max_r_hat": rhat,
        "min_ess_bulk": ess,
        "min_ess_variable": "obstacle_u",
        "divergences": div,
        "steps_per_draw": 15.0,
        "draws_at_depth_limit": 0,
    }


def test_table_names_the_criteria_and_each_verdict():
    results = {
        "spec": {"draws": 1000, "tune": 500, "chains": 4},
        "criteria": {"max_r_hat": 1.01, "min_ess_bulk": 400.0, "budget": 20.0},
        "rows": [_row(1, 1264, 50.0), _row(20, 25280, 1200.0, rhat=1.05)],
    }
    for r in results["rows"]:
        r["wall_ratio"] = r["wall_s"] / 50.0
        r["rows_ratio"] = r["rows"] / 1264
        r["converged"] = r["max_r_hat"] <= 1.01
        r["within_budget"] = r["wall_ratio"] <= 20.0
    text = scale.format_table(results)
    assert "R-hat <= 1.01" in text and "bulk ESS >= 400" in text and "budget 20x" in text
    lines = text.splitlines()
    assert lines[2].split()[0] == "1x" and lines[3].split()[0] == "20x"
    # the 20x row: 24x the wall time (over budget) and R-hat 1.05 (not converged)
    assert lines[3].split()[4] == "24.00"
    assert lines[3].split()[-3:] == ["no", "no", "obstacle_u"]
    assert lines[2].split()[-3:] == ["yes", "yes", "obstacle_u"]


@pytest.mark.parametrize("what", ["refit", "forward"])
def test_scale_is_refused_for_other_benchmarks(what, tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["bench", what, "--scale", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert f"--scale is an option of 'bench calibrate', not of {what!r}" in err
    assert not any(tmp_path.iterdir())  # refused before any benchmark ran


@pytest.mark.parametrize("text", ["", "1,x", "0,5", "-1"])
def test_scale_factors_are_checked(text, tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["bench", "calibrate", "--scale", text, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert f"--scale must be comma-separated integers >= 1, got {text!r}" in err
    assert not any(tmp_path.iterdir())  # nothing measured, nothing written


def test_cli_writes_the_results_and_prints_the_table(tmp_path, capsys, monkeypatch):
    seen = {}

    def fake_run(quick=False, factors=None, progress=print):
        seen.update(quick=quick, factors=factors)
        rows = [_row(1, 1264, 50.0), _row(5, 6292, 400.0)]
        for r in rows:
            r.update(wall_ratio=r["wall_s"] / 50.0, rows_ratio=r["rows"] / 1264)
            r.update(converged=True, within_budget=r["wall_ratio"] <= 20.0)
        return {
            "spec": {"draws": 1000, "tune": 500, "chains": 4},
            "criteria": {"max_r_hat": 1.01, "min_ess_bulk": 400.0, "budget": 20.0},
            "rows": rows,
        }

    monkeypatch.setattr(scale, "run", fake_run)
    assert cli.main(["bench", "calibrate", "--scale", "5", "--out", str(tmp_path)]) == 0
    assert seen == {"quick": False, "factors": (5,)}
    out = capsys.readouterr().out
    assert "calibration cost against data size" in out and "bench_calibrate_scale.json" in out
    saved = json.loads((tmp_path / "bench_calibrate_scale.json").read_text())
    assert [r["factor"] for r in saved["rows"]] == [1, 5]
    # the default factors when none are given
    assert cli.main(["bench", "calibrate", "--scale", "--out", str(tmp_path)]) == 0
    assert seen["factors"] is None


@pytest.mark.slow
def test_a_small_scale_run_measures_both_sizes_against_the_first():
    # a few steps only: the numbers are the benchmark's to measure, the bookkeeping is ours
    results = scale.run(factors=(2,), draws=30, tune=30, chains=2, progress=lambda m: None)
    rows = results["rows"]
    assert [r["factor"] for r in rows] == [1, 2]  # 1x always first: the baseline
    assert results["spec"] == {"draws": 30, "tune": 30, "chains": 2}
    assert rows[0]["wall_ratio"] == 1.0 and rows[0]["rows_ratio"] == 1.0
    assert rows[1]["rows_ratio"] == pytest.approx(2.0, rel=0.05)
    assert rows[1]["wall_ratio"] == pytest.approx(rows[1]["wall_s"] / rows[0]["wall_s"])
    for r in rows:
        assert r["converged"] == (
            r["max_r_hat"] <= 1.01 and r["divergences"] == 0 and r["min_ess_bulk"] >= 400
        )
        assert r["sampling_s"] < r["wall_s"]
        assert 1.0 <= r["steps_per_draw"] <= 1023.0
