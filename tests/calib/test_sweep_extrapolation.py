"""``sweep`` warns where its grid leaves the calibrated range, as predict does (issue 15)."""

import numpy as np
import pytest
import xarray as xr

from evertcal.calib import fit
from evertcal.calib import sweep as sw
from evertcal.cli import main

GRID = """material: LDPE
construction: everted
load: {start: 0.01, stop: 0.2, num: 5, unit: N}
length: {start: 0.25, stop: %s, num: 4, unit: m}
pressure: 10.34 kPa
radius: 12.7 mm
thickness: 0.0508 mm
"""


def with_data(run):
    """The run, with calibration rows of LDPE/everted at L = 0.25-0.36 m, p = 7-28 kPa."""
    rows = {
        "load": [0.04, 0.2],
        "length": [0.25, 0.36],
        "pressure": [7e3, 28e3],
        "radius": [0.0127, 0.0127],
        "thickness": [50.8e-6, 50.8e-6],
    }
    data = xr.Dataset(
        {k: ("obs", np.asarray(v)) for k, v in rows.items()},
        coords={"material": ("obs", ["LDPE"] * 2), "construction": ("obs", ["everted"] * 2)},
    )
    run["evertcal_data"] = xr.DataTree(data)
    return run


def _grid(text):
    import yaml

    return sw.parse_grid(yaml.safe_load(text))


def test_a_grid_beyond_the_range_warns_naming_the_condition(hand_run):
    warnings = sw.extrapolation_warnings(with_data(hand_run()), _grid(GRID % "0.6"))
    assert len(warnings) == 1
    assert warnings[0].startswith(
        "extrapolation: the grid's length 0.6 m is above the calibrated 0.25 m to 0.36 m of "
        "LDPE/everted (margin 10%)"
    )


def test_cli_sweep_warns_before_sweeping(hand_run, tmp_path, monkeypatch, capsys):
    run = fit.save_run(with_data(hand_run()), tmp_path / "run.nc")
    grid = tmp_path / "grid.yaml"
    grid.write_text(GRID % "0.6")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "make_client", lambda *a, **k: None)
    monkeypatch.setattr(sw, "_close", lambda c: None)
    monkeypatch.setattr(sw, "sweep", interrupted)
    code = main(["sweep", str(run), "--grid", str(grid), "--out", str(tmp_path / "s.zarr")])
    assert code == 130
    err = capsys.readouterr().err
    assert "WARNING: extrapolation: the grid's length 0.6 m is above the calibrated" in err
    assert err.index("WARNING") < err.index("interrupted")


@pytest.mark.parametrize("stop", ["0.36", "0.3"])
def test_no_warning_inside(hand_run, stop):
    assert sw.extrapolation_warnings(with_data(hand_run()), _grid(GRID % stop)) == []


def test_a_run_without_data_says_the_range_is_unknown(hand_run):
    assert sw.extrapolation_warnings(hand_run(), _grid(GRID % "0.36")) == [
        "extrapolation unknown: the run carries no calibration data, so whether the grid "
        "lies inside the calibrated range cannot be checked"
    ]
