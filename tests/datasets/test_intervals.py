"""collapse_intervals(): interval-censored, binary and censored collapse observations."""

from __future__ import annotations

import numpy as np
import pytest

from evertcal.datasets import DataWarning, collapse_intervals, load

HEADER = (
    "material,construction,specimen,scene,load_N,length_m,pressure_kPa,radius_mm,"
    "thickness_mm,tip_deflection_mm,position_cm,deflection_mm,collapsed\n"
)
BODY = """\
LDPE,everted,A,load_sweep,0.10,0.357,10.34,12.7,0.0508,18.0,,,0
LDPE,everted,A,load_sweep,0.14,0.357,10.34,12.7,0.0508,31.0,,,0
LDPE,everted,A,load_sweep,0.15,0.357,10.34,12.7,0.0508,,,,1
LDPE,everted,B,pressure_sweep,0.155,0.357,12.07,12.7,0.0508,35.0,,,0
LDPE,everted,B,pressure_sweep,0.155,0.357,10.34,12.7,0.0508,,,,1
nylon,straight,C,length_sweep,0.155,0.30,10.34,12.7,0.12,20.0,,,0
nylon,straight,C,length_sweep,0.155,0.33,10.34,12.7,0.12,25.0,,,0
nylon,straight,D,load_sweep,0.19,0.357,10.34,12.7,0.12,,,,1
nylon,straight,E,load_sweep,0.12,0.357,10.34,12.7,0.12,14.0,,,0
LDPE,everted,F,obstacle,,0.305,10.34,12.7,0.0508,34,0,34.1,0
LDPE,everted,F,obstacle,,0.305,10.34,12.7,0.0508,34,2.54,30.2,0
LDPE,everted,F,obstacle,,0.305,10.34,12.7,0.0508,70,0,70.2,1
LDPE,everted,F,obstacle,,0.305,10.34,12.7,0.0508,70,2.54,64.5,1
"""


@pytest.fixture
def intervals(tmp_path):
    path = tmp_path / "sweeps.csv"
    path.write_text(HEADER + BODY)
    ds = load(path)
    return ds, collapse_intervals(ds)


def test_kinds_and_ends(intervals):
    _, ci = intervals
    assert ci["specimen"].values.tolist() == ["A", "B", "C", "D", "E", "F"]
    assert ci["kind"].values.tolist() == [
        "interval",
        "interval",
        "censored",
        "binary",
        "binary",
        "interval",
    ]
    assert ci["variable"].values.tolist() == [
        "load",
        "pressure",
        "length",
        "load",
        "load",
        "tip_deflection",
    ]
    assert ci["direction"].values.tolist() == [1, -1, 1, 1, 1, 1]
    assert ci["outcome"].values.tolist() == [True, True, False, True, False, True]
    np.testing.assert_allclose(ci["held"].values[:3], [0.14, 12070.0, 0.33])
    np.testing.assert_allclose(ci["collapsed"].values[[0, 1, 3, 5]], [0.15, 10340.0, 0.19, 0.07])
    assert np.isnan(ci["collapsed"].values[2]) and np.isnan(ci["held"].values[3])
    np.testing.assert_allclose(ci["held"].values[[4, 5]], [0.12, 0.034])
    assert ci["n_steps"].values.tolist() == [3, 2, 2, 1, 1, 2]
    # the obs indices point at the first row of each step
    assert ci["held_obs"].values.tolist() == [1, 3, 6, -1, 8, 9]
    assert ci["collapsed_obs"].values.tolist() == [2, 4, -1, 7, -1, 11]
    np.testing.assert_allclose(ci["tip_deflection_held"].values[:3], [0.031, 0.035, 0.025])


def test_moment_fractions(intervals):
    _, ci = intervals
    r3 = 0.0127**3
    expect_held = 0.14 * 0.357 / (np.pi * 10340 * r3)
    expect_coll = 0.155 * 0.357 / (np.pi * 10340 * r3)
    assert ci["moment_fraction_held"].values[0] == pytest.approx(expect_held, rel=1e-12)
    assert ci["moment_fraction_collapsed"].values[1] == pytest.approx(expect_coll, rel=1e-12)
    # a pressure sweep's fraction grows towards collapse too
    assert ci["moment_fraction_held"].values[1] < ci["moment_fraction_collapsed"].values[1]
    # obstacle loads are unknown
    assert np.isnan(ci["moment_fraction_held"].values[5])
    np.testing.assert_allclose(ci["pressure_collapsed"].values[1], 10340.0)
    np.testing.assert_allclose(ci["length_held"].values[2], 0.33)


def test_non_monotone_sweep_warns(tmp_path):
    body = BODY.replace("LDPE,everted,A,load_sweep,0.14", "LDPE,everted,A,load_sweep,0.08")
    path = tmp_path / "odd.csv"
    path.write_text(HEADER + body)
    ds = load(path)
    with pytest.warns(DataWarning, match="specimen 'A' \\(load_sweep\\) does not move steadily"):
        collapse_intervals(ds)
