"""The self-weight cost benchmark measures both models in one run and reports their ratio."""

import pytest

from evertcal.bench.ops import self_weight_cost


@pytest.mark.slow  # compiles four models' logp and gradient (about 30 s): not for every run
def test_self_weight_cost_reports_a_ratio_of_its_own_two_timings():
    r = self_weight_cost(reps=3, rounds=1)
    assert r["tip_rows"] > 0 and r["weight_per_length_N_m"] == 0.07
    assert r["ratio"] == r["self_weight_logp_dlogp_us"] / r["weightless_logp_dlogp_us"]
    assert r["weightless_logp_dlogp_us"] > 0
    op = r["op"]
    assert op["ratio"] == op["self_weight_ns_per_point"] / op["weightless_ns_per_point"]
    assert op["n"] > 0
    prof = r["profile"]  # the marker term: the model on the profile scene, and its Ops
    assert prof["marker_rows"] > 0 and prof["weightless_logp_dlogp_us"] > 0
    assert prof["ratio"] == prof["self_weight_logp_dlogp_us"] / prof["weightless_logp_dlogp_us"]
    pop = prof["op"]
    assert pop["ratio"] == pop["self_weight_ns_per_marker"] / pop["weightless_ns_per_marker"]
    assert pop["n"] > 0 and pop["markers_per_step"] == 10
