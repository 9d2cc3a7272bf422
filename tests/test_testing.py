"""evertcal.testing: its analytic cases hold, and its runs load and predict like real ones."""

import pytest

from evertcal import testing
from evertcal.calib import fit
from evertcal.calib import predict as pr


@pytest.mark.parametrize("case", testing.CASES, ids=lambda c: c.name)
def test_analytic_cases_hold(case):
    testing.check_case(case)


def test_a_wrong_answer_is_reported():
    case = testing.CASES[0]
    wrong = testing.Case(case.name, case.function, case.kwargs, case.expected * 1.01, case.rtol)
    with pytest.raises(AssertionError, match=case.function):
        testing.check_case(wrong)


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_hand_run_has_the_model_layout_and_round_trips(tmp_path, collapse_law):
    run = testing.hand_run(collapse_law, draws=10)
    post = run["posterior"]
    if collapse_law == "displacement":
        # as calib/model.py writes it
        assert post["displacement_threshold"].dims[-1] == "threshold_construction"
        assert list(post["threshold_construction"].values) == ["everted"]
        assert list(post["factor_construction"].values) == ["straight"]
    loaded = fit.load_run(fit.save_run(run, tmp_path / "run.nc"))
    table = {"material": "LDPE", "construction": "everted", "load": 0.1, "length": 0.3}
    ds = pr.predict(loaded, {**table, "pressure": 1e4, "radius": 0.0127, "thickness": 50.8e-6})
    assert 0.0 <= float(ds["collapse_probability"].isel(condition=0, stat=0)) <= 1.0


def test_known_run_gives_its_values():
    run = testing.known_run(2e8, 0.9, n=5)
    post = run["posterior"]
    assert float(post["modulus"].sel(material="LDPE").mean()) == 2e8
    assert float(post["collapse_factor"].sel(material="LDPE", construction="everted")[0, 0]) == 0.9
