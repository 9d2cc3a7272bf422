"""bench heldout: the ratio of the held-out score's cost to the plain score's."""

import json

import pytest

from evertcal.bench import heldout


def test_quick_run_times_an_option_against_the_plain_score(monkeypatch):
    monkeypatch.setattr(heldout, "SPECIMENS", ("LDPE-everted-load-1",))
    monkeypatch.setattr(heldout, "OPTIONS", {"pressure": heldout.OPTIONS["pressure"]})
    res = heldout.run(quick=True, progress=lambda m: None)
    json.dumps(res)  # JSON-ready
    (row,) = res["rows"]
    assert row["specimen"] == "LDPE-everted-load-1" and row["option"] == "pressure"
    assert row["ratio"] > 1  # one latent: several plain scores per score
    per_draw = row["option_s_per_specimen_draw"] / row["plain_s_per_specimen_draw"]
    assert row["ratio"] == pytest.approx(per_draw, rel=1e-12)
    assert f"{row['ratio']:.1f}" in heldout.format_table(res)
