"""``sweep`` warns where its grid leaves the calibrated range, as predict does (issue 15).

The command's warning is tested in tests/cli/test_sweep_extrapolation_cli.py.
"""

import pytest

from evertcal.calib import sweep as sw

GRID = """material: LDPE
construction: everted
load: {start: 0.01, stop: 0.2, num: 5, unit: N}
length: {start: 0.25, stop: %s, num: 4, unit: m}
pressure: 10.34 kPa
radius: 12.7 mm
thickness: 0.0508 mm
"""


def _grid(text):
    import yaml

    return sw.parse_grid(yaml.safe_load(text))


def test_a_grid_beyond_the_range_warns_naming_the_condition(hand_run, with_data):
    warnings = sw.extrapolation_warnings(with_data(hand_run()), _grid(GRID % "0.6"))
    assert len(warnings) == 1
    assert warnings[0].startswith(
        "extrapolation: the grid's length 0.6 m is above the calibrated 0.25 m to 0.36 m of "
        "LDPE/everted (margin 10%)"
    )


@pytest.mark.parametrize("stop", ["0.36", "0.3"])
def test_no_warning_inside(hand_run, with_data, stop):
    assert sw.extrapolation_warnings(with_data(hand_run()), _grid(GRID % stop)) == []


def test_a_run_without_data_says_the_range_is_unknown(hand_run):
    assert sw.extrapolation_warnings(hand_run(), _grid(GRID % "0.36")) == [
        "extrapolation unknown: the run carries no calibration data, so whether the grid "
        "lies inside the calibrated range cannot be checked"
    ]
