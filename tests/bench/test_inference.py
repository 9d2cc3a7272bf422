"""The inference benchmark: its error metrics on known inputs, its verdicts, and a tiny run."""

import json
import math

import numpy as np
import pytest

from evertcal.bench import inference as bi


def _phi(z):
    # the standard normal CDF from math.erf, independent of scipy's ndtr
    return 0.5 * (1.0 + math.erf(z / math.sqrt(2.0)))


def test_moment_errors_on_known_samples():
    # ref: mean 1, sd (ddof 1) sqrt(2); draws: mean 5, sd 2 sqrt(2)
    mean_error, sd_ratio = bi.moment_errors([3.0, 7.0], [0.0, 2.0])
    assert mean_error == pytest.approx(4 / math.sqrt(2), rel=1e-15)
    assert sd_ratio == pytest.approx(2.0, rel=1e-15)


def test_moment_errors_are_zero_against_themselves_and_scale_free():
    x = np.random.default_rng(1).normal(3.0, 0.2, (4, 50))
    assert bi.moment_errors(x, x) == (0.0, 1.0)
    # modulus and modulus_ratio differ by a constant factor: the errors are the same
    y = x + np.linspace(0, 0.1, x.size).reshape(x.shape)
    np.testing.assert_allclose(bi.moment_errors(227e6 * y, 227e6 * x), bi.moment_errors(y, x))


@pytest.mark.parametrize(
    ("draws", "ref", "match"),
    [
        ([1.0, 2.0], [1.0, 1.0], "ref_draws must have an sd > 0"),
        ([1.0], [0.0, 1.0], "draws must hold at least 2 finite values"),
        ([1.0, 2.0], [0.0, math.nan], "ref_draws must hold at least 2 finite values"),
    ],
)
def test_moment_errors_reject_bad_samples(draws, ref, match):
    with pytest.raises(ValueError, match=match):
        bi.moment_errors(draws, ref)


def test_collapse_probability_of_a_single_draw_is_the_normal_cdf():
    # log x - log cf = 0.1 = one scatter: P = Phi(1)
    p = bi.collapse_probability([1.0], [0.1], math.exp(0.1))
    assert float(p) == pytest.approx(_phi(1.0), rel=1e-14)


def test_collapse_probability_averages_over_draws_and_broadcasts():
    cf, sc = np.array([0.8, 1.0]), np.array([0.05, 0.2])
    x = np.array([[0.8, 1.0], [0.9, 1.2]])
    p = bi.collapse_probability(cf, sc, x)
    assert p.shape == x.shape
    expected = [
        [0.5 * sum(_phi(math.log(xi / c) / s) for c, s in zip(cf, sc, strict=True)) for xi in row]
        for row in x
    ]
    np.testing.assert_allclose(p, expected, rtol=1e-13)
    # at the group's median factor P is 1/2, whatever the scatter
    assert bi.collapse_probability([0.9], [0.01], 0.9) == pytest.approx(0.5, rel=1e-15)


@pytest.mark.parametrize(
    ("cf", "sc", "x", "match"),
    [
        ([1.0], [0.0], 1.0, "collapse_scatter must be finite and > 0"),
        ([-1.0], [0.1], 1.0, "collapse_factor must be finite and > 0"),
        ([1.0], [0.1], 0.0, "moment_fraction must be finite and > 0"),
        ([1.0, 1.1], [0.1], 1.0, "equally many draws"),
    ],
)
def test_collapse_probability_rejects_bad_input(cf, sc, x, match):
    with pytest.raises(ValueError, match=match):
        bi.collapse_probability(cf, sc, x)


def _method(wall, mean_error=0.1, sd=(0.9, 1.1), dp=0.01, r_hat=None, ess=None, div=0):
    return {
        "status": "ok",
        "wall_s": wall,
        "inference_s": wall / 2,
        "time_ratio": wall / 100,
        "cpu_s": wall,
        "cpu_ratio": wall / 100,
        "loadavg_before": 1.0,
        "mean_error_max": mean_error,
        "worst_parameter": "collapse_scatter",
        "sd_ratio_min": sd[0],
        "sd_ratio_max": sd[1],
        "prob_error_max": dp,
        "parameters": {"collapse_scatter": {"mean_error": mean_error, "sd_ratio": sd[0]}},
        "diagnostics": {"max_r_hat": r_hat, "min_ess_bulk": ess, "divergences": div},
    }


def _results(methods):
    for m in methods.values():
        if m["status"] == "ok":
            m["acceptable"] = bi._acceptable(m)
    results = {
        "size": "full",
        "settings": {
            "rows": 10,
            "scenes": "all scenes",
            "collapse_law": "load",
            "reference": {"sampler": "nutpie", "chains": 4, "draws": 2000, "tune": 1000},
            "fractions": list(bi.FRACTIONS),
        },
        "reference": {
            "wall_s": 100.0,
            "inference_s": 90.0,
            "cpu_s": 100.0,
            "loadavg_before": 1.0,
            "diagnostics": {"max_r_hat": 1.001, "min_ess_bulk": 3000.0, "divergences": 0},
        },
        "methods": methods,
        "machine": {"cpus": 2, "loadavg_start": [1.0, 1, 1], "loadavg_end": [2.0, 1, 1]},
    }
    results["recommendation"] = bi.recommend(results)
    return results


def test_recommendation_is_the_fastest_acceptable_approximation_and_passing_nuts():
    results = _results(
        {
            "laplace": _method(5.0, mean_error=3.0),  # fastest, but its means are off
            "advi": _method(20.0),
            "nutpie_2chains": _method(30.0, r_hat=1.001, ess=300.0),  # acceptable but slower
            "fullrank_advi": _method(15.0, sd=(0.3, 1.0)),  # sds too narrow
            "smc": {"status": "skipped", "reason": "pm.Flat"},
            "nuts_pymc": _method(200.0, r_hat=1.002, ess=900.0),
            "nutpie": _method(50.0, r_hat=1.02, ess=900.0),  # R-hat fails
        }
    )
    assert results["recommendation"] == {"exploration": "advi", "paper": "nuts_pymc"}
    table = bi.format_table(results)
    assert "recommendation: advi for exploration" in table
    assert "nuts_pymc for the paper" in table
    assert "smc            skipped: pm.Flat" in table


def test_recommendation_when_nothing_qualifies():
    results = _results(
        {
            "laplace": _method(5.0, dp=0.3),
            "nutpie": _method(50.0, r_hat=1.001, ess=900.0, div=3),
        }
    )
    assert results["recommendation"] == {"exploration": None, "paper": None}
    table = bi.format_table(results)
    assert "no approximation is acceptable" in table
    assert "no NUTS run passed its diagnostics" in table


def test_run_rejects_an_unknown_size():
    with pytest.raises(ValueError, match="size must be one of"):
        bi.run(size="huge")


@pytest.mark.slow
def test_tiny_benchmark_runs_end_to_end():
    lines = []
    results = bi.run(progress=lines.append, size="tiny")
    text = json.dumps(results, allow_nan=False)  # strict JSON: no NaN or inf
    assert json.loads(text)["size"] == "tiny"
    assert set(results["methods"]) == set(bi.METHODS)
    assert results["methods"]["smc"]["status"] == "skipped"
    assert "pm.Flat" in results["methods"]["smc"]["reason"]
    for name in bi.METHODS:
        r = results["methods"][name]
        if name == "smc":
            continue
        assert r["status"] == "ok", (name, r.get("reason"))
        assert r["wall_s"] > r["inference_s"] > 0
        ref = results["reference"]
        assert r["time_ratio"] == pytest.approx(r["wall_s"] / ref["wall_s"])
        assert r["cpu_ratio"] == pytest.approx(r["cpu_s"] / ref["cpu_s"])
        assert r["mean_error_max"] >= 0 and r["sd_ratio_min"] > 0
        assert 0 <= r["prob_error_max"] <= 1
        # every key parameter of the load-sweep model is compared
        assert {"modulus[LDPE]", "sigma[nylon,straight]", "collapse_scatter"} <= set(
            r["parameters"]
        )
    assert len(results["conditions"]) == 4 * len(bi.FRACTIONS)  # 2 materials x 2 constructions
    table = bi.format_table(results)
    for name in bi.METHODS:
        assert any(line.startswith(name + " ") for line in table.splitlines()), name
    assert "recommendation:" in table
    assert len(lines) == len(bi.METHODS) + 2
