"""The report's physics table: one row per run, and neglected self-weight said in words."""

from __future__ import annotations

import json

import numpy as np

from evertcal.calib.fit import run_settings
from evertcal.reports.sections_physics import HEADER, physics_section
from evertcal.testing import hand_run


def _with(run, **settings):
    ds = run["evertcal_data"].to_dataset()
    ds["weight_per_length"] = ("obs", np.full(ds.sizes["obs"], 0.07))
    run["evertcal_data"] = ds
    run.attrs["settings"] = json.dumps(run_settings(run).to_dict() | settings)
    return run


def test_one_row_per_run_with_each_runs_physics():
    runs = {
        "weighted": _with(hand_run("load"), self_weight="data", pressure_accuracy=345.0),
        "weightless": _with(hand_run("load")),
    }
    html = physics_section(runs)
    assert html.count("<tr>") == 1 + len(runs)  # header and one row per run
    for h in HEADER:
        assert f">{h}</th>" in html
    rows = html.split("<tr>")[2:]
    assert "self-weight on (w = 0.07 N/m" in rows[0]
    assert "pressure per sweep, accuracy 0.345 kPa" in rows[0]
    assert "self-weight neglected" in rows[1] and "up to 0.07 N/m" in rows[1]
    assert all("small rotation" in r and ">none<" in r for r in rows)
    # the weightless run is named below the table, the weighted one is not
    note = html.split("</table>")[1]
    assert "Self-weight was neglected in weightless" in note
    assert "weighted" not in note.replace("weightless", "")


def test_no_note_when_every_run_has_its_weight():
    html = physics_section({"w": _with(hand_run("load"), self_weight="data")})
    assert "neglected" not in html


def test_the_typical_bands_of_a_weighted_run_carry_its_weight():
    from evertcal import forward
    from evertcal.reports import plots
    from evertcal.reports.validation import typical_bands, typical_specimen

    run = _with(hand_run("load"), self_weight="data")
    q = np.linspace(0.01, 0.12, 5)[None, :]
    args = (0.357, 10.34e3, 0.0127, 50.8e-6)
    got = typical_bands(run, "LDPE", "everted", q, *args)
    E, s = typical_specimen(run, "LDPE", "everted")
    y = forward.tip_deflection(
        q, args[0], args[1] * s[:, None], *args[2:], E[:, None], weight_per_length=0.07
    )
    want = plots.bands(y * 1e3)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], rtol=1e-12)
    weightless = typical_bands(_with(hand_run("load")), "LDPE", "everted", q, *args)
    assert not np.allclose(weightless[0.5], got[0.5], rtol=1e-6)
