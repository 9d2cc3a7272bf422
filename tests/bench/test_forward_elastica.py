"""The elastica row of the forward benchmark: a same-run ratio, and printed beside its baseline."""

import math

import pytest

from evertcal.bench import forward as bench_forward
from evertcal.cli import main
from evertcal.forward.elastica import MAX_ITER
from evertcal.reports import forward_report


@pytest.fixture(scope="module")
def large():
    return bench_forward.elastica_ratios(repeat=1, n=500)


def test_elastica_ratio_is_a_same_run_ratio(large):
    assert large["n"] == 500
    assert large["elastica_seconds"] > 0 and large["small_seconds"] > 0
    assert math.isclose(
        large["elastica_vs_small_ratio"], large["elastica_seconds"] / large["small_seconds"]
    )
    assert math.isclose(large["elastica_seconds_per_eval"], large["elastica_seconds"] / 500)
    # the solver's own residual of the length equation, and an elastica that deflects
    # less than the small-rotation beam (its moment arm is shorter)
    assert large["max_rel_residual"] < 1e-12
    assert 0 < large["deflection_ratio_min"] <= large["deflection_ratio_max"] < 1
    assert 1 <= large["mean_iterations"] <= large["max_iterations"] < MAX_ITER


def test_bench_forward_prints_the_elastica_ratio(monkeypatch, tmp_path, capsys, large):
    from tests.bench.test_forward_weight import _results

    results = _results(None)
    results["elastica"] = large
    monkeypatch.setattr(bench_forward, "run", lambda quick=False, progress=print: results)
    monkeypatch.setattr(forward_report, "write", lambda r, out: out / "index.html")
    assert main(["bench", "forward", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("elastica tip deflection"))
    assert f"{large['elastica_vs_small_ratio']:.3g}" in line
    assert f"{large['elastica_seconds_per_eval'] * 1e6:.2f} us per evaluation" in line
    assert f"({large['small_seconds'] * 1e3:.2f} ms" in out
