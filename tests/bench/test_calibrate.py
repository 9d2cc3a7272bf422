"""The calibration benchmark: the naive baseline Ops, bench.run(quick=True) and its CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytensor
import pytensor.tensor as pt
import pytest

from evertcal import cli
from evertcal.bench import calibrate as bench
from evertcal.bench import naive
from evertcal.calib import ops

LAWS = ("comer", "seed-eq8")
QUANTITIES = ("h", "g")
# below the wrinkling onset, wrinkled, close to collapse, negative (even/odd symmetry)
XI = np.array([0.0, 0.7, 1.5, 1.7, 2.2, 2.8, 3.05, 3.14, -2.4])


@pytest.fixture(scope="module")
def compiled():
    """(naive value, naive gradient, fast value, fast derivative) per law and quantity."""
    x = pt.dvector("x")
    out = {}
    with naive.quiet_c_backend():
        for law in LAWS:
            for q in QUANTITIES:
                y = naive.NaiveUniversalOp(law, q)(x)
                g = pytensor.grad(y.sum(), x)
                slow = pytensor.function([x], [y, g], mode=naive.NAIVE_MODE)
                f, d = ops.UniversalPairOp(law, q)(x)
                out[law, q] = (slow, pytensor.function([x], [f, d]))
    return out


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", QUANTITIES)
def test_naive_op_agrees_with_the_fast_op(compiled, law, q):
    slow, fast = compiled[law, q]
    value, _ = slow(XI)
    expected, _ = fast(XI)
    np.testing.assert_allclose(value, expected, rtol=1e-10, atol=0.0)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("q", QUANTITIES)
def test_finite_difference_gradient_agrees_with_the_closed_form(compiled, law, q):
    slow, fast = compiled[law, q]
    _, grad = slow(XI)
    _, expected = fast(XI)
    flat = np.abs(XI) <= np.pi / 2
    np.testing.assert_array_equal(grad[flat], 0.0)
    np.testing.assert_allclose(grad[~flat], expected[~flat], rtol=1e-5, atol=0.0)


def test_naive_edges_follow_the_fast_op():
    x = np.array([np.nan, np.pi, -np.pi, 4.0, -np.inf])
    value = naive.naive_value(x)
    assert np.isnan(value[0]) and np.all(value[1:] == np.inf)
    d = naive.naive_derivative(x)
    assert np.isnan(d[0])
    np.testing.assert_array_equal(d[1:], [np.inf, -np.inf, np.inf, -np.inf])
    # the step shrinks near collapse: xi + h never crosses pi
    near = math.pi * (1 - 1e-9)
    assert np.isfinite(naive.naive_derivative(np.array([near])))[0]


def test_functions_pair_and_law_check():
    h, g = naive.functions("comer")
    x = pt.dvector("x")
    assert isinstance(h(x, "comer").owner.op, naive.NaiveUniversalOp)
    assert g(x, "comer").owner.op.quantity == "g"
    with pytest.raises(ValueError, match="seed-eq8"):
        h(x, "seed-eq8")
    with pytest.raises(ValueError):
        naive.functions("nope")


@pytest.fixture(scope="module")
def quick_result():
    return bench.run(quick=True, progress=lambda m: None)


def _finite_positive(x):
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


@pytest.mark.slow
def test_quick_run_has_the_documented_keys(quick_result):
    r = quick_result
    assert set(bench.RESULT_KEYS["top"]) <= set(r)
    assert r["quick"] is True
    for name in ("fast_nutpie", "fast_pymc", "naive"):
        run = r[name]
        assert set(bench.RESULT_KEYS["run"]) <= set(run), name
        for key in bench.RESULT_KEYS["run"]:
            if key == "divergences":
                assert isinstance(run[key], int) and run[key] >= 0
            elif key == "max_r_hat" and name == "naive":
                assert run[key] is None  # one chain: R-hat is undefined
            else:
                assert _finite_positive(run[key]), (name, key, run[key])
        assert set(run["ess_bulk"]) == set(bench.ESS_PARAMETERS)
    for group in ("gradient", "ratios"):
        for key in bench.RESULT_KEYS[group]:
            assert _finite_positive(r[group][key]), (group, key)
    # the whole calibration, stage by stage: every stage timed, and they add up
    st = r["stages"]
    assert all(_finite_positive(st[k]) or (k == "compile_s" and st[k] >= 0) for k in bench.STAGES)
    assert st["total_s"] == pytest.approx(sum(st[k] for k in bench.STAGES))
    assert (st["chains"], st["draws"], st["tune"]) == (2, 60, 60)
    # the naive model is the same model: its gradient agrees with the fast one
    assert r["gradient"]["max_rel_diff"] < 1e-6
    assert r["gradient"]["naive_s"] > r["gradient"]["fast_s"]
    assert [c["name"] for c in r["checks"]] == [
        "fast wall time incl. compilation (s)",
        "divergences",
        "max R-hat",
        "ESS/s fast / naive",
    ]
    assert all(isinstance(c["passed"], bool) for c in r["checks"])
    json.dumps(r, allow_nan=False)  # JSON-ready


@pytest.mark.slow
def test_cli_bench_calibrate_writes_json_and_prints_a_table(
    quick_result, monkeypatch, tmp_path, capsys
):
    calls = []

    def fake_run(quick=False, progress=print):
        calls.append(quick)
        return quick_result

    monkeypatch.setattr(bench, "run", fake_run)
    assert cli.main(["bench", "calibrate", "--quick", "--out", str(tmp_path)]) == 0
    assert calls == [True]
    out = capsys.readouterr().out
    for word in ("fast_nutpie", "fast_pymc", "naive", "ESS/s fast / naive", "target"):
        assert word in out
    saved = json.loads((tmp_path / "bench_calibrate.json").read_text())
    assert saved["ratios"] == pytest.approx(quick_result["ratios"])
    assert cli.main(["bench", "calibrate", "--json", "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out)["checks"] == quick_result["checks"]
