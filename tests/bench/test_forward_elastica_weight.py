"""The weighted-elastica row of the forward benchmark: same-run ratios, and printed."""

import math

import pytest

from evertcal.bench import forward as bench_forward
from evertcal.cli import main
from evertcal.forward.elastica_weight import MAX_ROOT
from evertcal.reports import forward_report


@pytest.fixture(scope="module")
def heavy():
    return bench_forward.elastica_weight_ratios(repeat=1, n=300)


def test_weighted_elastica_ratios_are_same_run_ratios(heavy):
    assert heavy["n"] == 300
    assert heavy["weightless_seconds"] > 0 and heavy["weighted_seconds"] > 0
    assert math.isclose(
        heavy["weighted_vs_weightless_ratio"],
        heavy["weighted_seconds"] / heavy["weightless_seconds"],
    )
    assert math.isclose(
        heavy["weighted_total_vs_weightless_ratio"],
        heavy["weighted_total_seconds"] / heavy["weightless_seconds"],
    )
    assert math.isclose(heavy["weighted_seconds_per_eval"], heavy["weighted_total_seconds"] / 300)
    assert 2 <= heavy["mean_evaluations"] <= heavy["max_evaluations"] < MAX_ROOT


def test_bench_forward_prints_the_weighted_elastica_ratios(monkeypatch, tmp_path, capsys, heavy):
    from tests.bench.test_forward_weight import _results

    results = _results(None)
    results["elastica_weight"] = heavy
    monkeypatch.setattr(bench_forward, "run", lambda quick=False, progress=print: results)
    monkeypatch.setattr(forward_report, "write", lambda r, out: out / "index.html")
    assert main(["bench", "forward", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("weighted elastica"))
    assert f"{heavy['weighted_vs_weightless_ratio']:.3g}" in line
    assert f"weightless elastica ({heavy['weightless_seconds'] * 1e3:.1f} ms" in out
    total = next(
        s
        for s in out.splitlines()
        if s.startswith("... total, not relative") and "integrations" in s
    )
    assert f"{heavy['weighted_total_vs_weightless_ratio']:.3g}" in total
