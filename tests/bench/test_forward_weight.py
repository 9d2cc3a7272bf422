"""The self-weight row of the forward benchmark: measured, printed, and in the report."""

import json
import math

import pytest

from evertcal.bench import forward as bench_forward
from evertcal.cli import main
from evertcal.reports import forward_report


@pytest.fixture(scope="module")
def weight():
    return bench_forward.weight_ratios(repeat=1, n=2000)


def test_weight_ratios_are_same_run_ratios(weight):
    assert weight["n"] == 2000
    for key in ("weighted", "weighted_total", "weighted_slope"):
        assert weight[f"{key}_seconds"] > 0
        assert math.isclose(
            weight[f"{key}_vs_weightless_ratio"],
            weight[f"{key}_seconds"] / weight["weightless_seconds"],
        )
    assert weight["cpus"] >= 1 and weight["loadavg_start"] >= 0
    assert bench_forward.TARGETS["weighted_vs_weightless_ratio_max"] == 5.0


def test_weight_configurations_are_wrinkled_and_alike():
    import numpy as np

    q0, q, w, L, p, R, _t, _e = bench_forward._weight_configs(1000)
    xi0 = q0 * L / (p * R**3)
    xi = (q * L + w * L**2 / 2) / (p * R**3)
    np.testing.assert_allclose(xi, xi0, rtol=1e-13)
    assert (xi0 > np.pi / 2).all() and (xi0 < np.pi).all()
    assert (w >= 0).all() and w.max() > 0


def _results(weight):
    """A forward benchmark's results with made-up numbers where they are not under test."""
    row = {
        "method": "fast",
        "law": "comer",
        "max_rel_error": 1e-14,
        "median_rel_error": 1e-16,
        "seconds_per_eval": 1e-8,
        "points": 10,
        "failures": 0,
    }
    ratios = {
        "n": 10**6,
        "exp_seconds": 0.004,
        "fast_seconds": 0.03,
        "inverse_seconds": 0.1,
        "ode_seconds_per_eval": 0.5,
        "fast_vs_exp_ratio": 7.5,
        "inverse_vs_forward_ratio": 3.3,
        "fast_vs_ode_speedup": 1.6e7,
        "inverse_max_rel_roundtrip": 1e-14,
        "numba": True,
    }
    out = {
        "accuracy": [row],
        "ratios": ratios,
        "targets": dict(bench_forward.TARGETS),
        "error_curve": {"xi": [2.0], "condition_bound": [1e-16], "comer": [1e-16]},
        "seed_maxima": [],
        "stability": [{"check": "x", "passed": True, "n": 1}],
        "quick": True,
    }
    if weight is not None:
        out["weight"] = weight
    return out


def test_report_shows_the_weight_row_and_reads_older_results(weight):
    html = dict(forward_report.forward_section(_results(weight)))["Speed targets"]
    assert "tip_deflection with self-weight / with w = 0" in html
    assert f"{weight['weighted_vs_weightless_ratio']:.2f}" in html
    assert f"{weight['weightless_seconds'] * 1e3:.2f} ms" in html
    old = _results(None)
    del old["targets"]["weighted_vs_weightless_ratio_max"]
    html = dict(forward_report.forward_section(old))["Speed targets"]
    assert "self-weight" not in html


def test_bench_forward_prints_the_weight_ratio_beside_its_baseline(
    monkeypatch, tmp_path, capsys, weight
):
    results = _results(weight)
    monkeypatch.setattr(bench_forward, "run", lambda quick=False, progress=print: results)
    monkeypatch.setattr(forward_report, "write", lambda r, out: out / "index.html")
    assert main(["bench", "forward", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("weighted tip deflection"))
    assert f"{weight['weighted_vs_weightless_ratio']:.3g}" in line and "target <= 5" in line
    assert f"w = 0 ({weight['weightless_seconds'] * 1e3:.1f} ms" in out
    assert "load average" in out


@pytest.mark.slow
def test_bench_forward_saves_the_weight_results(tmp_path, capsys):
    assert main(["bench", "forward", "--quick", "--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["method"] for r in rows} == {"fast", "quad", "ode", "poly5"}  # unchanged
    saved = forward_report.read(tmp_path / "bench_forward.json")
    w = saved["weight"]
    assert w["n"] == 10**5
    assert 0 < w["weighted_vs_weightless_ratio"] < 50
    assert "tip_deflection with self-weight" in (tmp_path / "index.html").read_text()


def test_report_shows_the_elastica_rows_where_the_benchmark_has_them(weight):
    results = _results(weight)
    assert "Large rotation: the elastica's cost" not in dict(
        forward_report.forward_section(results)
    )
    common = {"n": 1000, "cpus": 2, "loadavg_start": 0.5, "loadavg_end": 1.25}
    results["elastica"] = {
        **common,
        "elastica_vs_small_ratio": 31.4,
        "elastica_seconds_per_eval": 2.5e-6,
        "mean_iterations": 3.2,
        "max_iterations": 7,
        "max_rel_residual": 1e-15,
    }
    results["elastica_weight"] = {
        **common,
        "weighted_seconds": 0.012,
        "weighted_vs_weightless_ratio": 6.3,
        "weighted_total_vs_weightless_ratio": 4.8,
        "weighted_seconds_per_eval": 7e-6,
        "mean_evaluations": 7.1,
        "max_evaluations": 12,
    }
    sections = forward_report.forward_section(results)
    names = [name for name, _ in sections]
    assert names.index("Large rotation: the elastica's cost") == 2
    html = dict(sections)["Large rotation: the elastica's cost"]
    for text in ("31.4", "2.50", "6.3", "12.00", "4.8", "7.00", "7.1 integrations", "0.50 to 1.25"):
        assert text in html, text
