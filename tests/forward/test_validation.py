"""Every ValueError and TypeError the public functions raise, with its message.

Issue 2: a non-positive or non-finite length, pressure, radius, thickness or modulus
raises ValueError naming the parameter, its value, the allowed range and the unit.
A wrong kind of object gets a TypeError.
"""

import re

import numpy as np
import pytest

from evertcal.forward import (
    collapse_length,
    collapse_load,
    collapse_margin,
    collapse_pressure,
    curvature_factor,
    deflection_factor,
    deflection_factor_derivative,
    deflection_factor_limit,
    deflection_profile,
    load_from_tip_deflection,
    longitudinal_stress,
    max_tip_deflection,
    root_stress,
    slope_factor,
    slope_factor_derivative,
    tip_deflection,
    tip_pose,
    tip_slope,
    wrinkle_angle,
)

NOMINAL = {
    "load": 0.155,
    "length": 0.357,
    "pressure": 10.34e3,
    "radius": 0.0127,
    "thickness": 50.8e-6,
    "modulus": 227e6,
    "deflection": 0.03,
    "position": 0.1,
}
UNITS = {"length": "m", "pressure": "Pa", "radius": "m", "thickness": "m", "modulus": "Pa"}

# (function, its positional parameters in order)
SIGNATURES = [
    (tip_deflection, ("load", "length", "pressure", "radius", "thickness", "modulus")),
    (tip_slope, ("load", "length", "pressure", "radius", "thickness", "modulus")),
    (tip_pose, ("load", "length", "pressure", "radius", "thickness", "modulus")),
    (
        deflection_profile,
        ("position", "load", "length", "pressure", "radius", "thickness", "modulus"),
    ),
    (
        load_from_tip_deflection,
        ("deflection", "length", "pressure", "radius", "thickness", "modulus"),
    ),
    (root_stress, ("load", "length", "pressure", "radius", "thickness")),
    (longitudinal_stress, ("pressure", "radius", "thickness")),
    (max_tip_deflection, ("length", "pressure", "thickness", "modulus")),
    (collapse_load, ("length", "pressure", "radius")),
    (collapse_length, ("load", "pressure", "radius")),
    (collapse_pressure, ("load", "length", "radius")),
    (collapse_margin, ("load", "length", "pressure", "radius")),
]


def _call(fn, params, **override):
    return fn(*(override.get(name, NOMINAL[name]) for name in params))


POSITIVE_CASES = [(fn, name) for fn, params in SIGNATURES for name in params if name in UNITS]


def _id(case):
    fn, name = case
    return f"{fn.__name__}-{name}"


def test_nominal_calls_are_valid():
    # the baseline for every case below: the same call with valid values does not raise
    for fn, params in SIGNATURES:
        out = np.asarray(_call(fn, params))
        assert not np.any(np.isnan(out))  # (max_tip_deflection under eq. 1 is +inf)


@pytest.mark.parametrize("case", POSITIVE_CASES, ids=[_id(c) for c in POSITIVE_CASES])
@pytest.mark.parametrize("bad", [0.0, -0.0, -1.0, -3.0e4, np.inf, -np.inf, np.nan])
def test_non_positive_or_non_finite_raises_naming_value_range_and_unit(case, bad):
    fn, name = case
    params = dict(SIGNATURES)[fn]
    unit = UNITS[name]
    message = rf"^{name} must be finite and > 0 {unit}, got {re.escape(repr(float(bad)))}"
    with pytest.raises(ValueError, match=message):
        _call(fn, params, **{name: bad})


@pytest.mark.parametrize("case", POSITIVE_CASES, ids=[_id(c) for c in POSITIVE_CASES])
def test_the_first_bad_element_of_an_array_is_echoed(case):
    fn, name = case
    params = dict(SIGNATURES)[fn]
    value = np.array([NOMINAL[name], -2.5, 0.0])
    with pytest.raises(ValueError, match=rf"^{name} must be finite and > 0 .*got -2\.5"):
        _call(fn, params, **{name: value})


LOAD_FUNCTIONS = [(fn, params) for fn, params in SIGNATURES if "load" in params]


@pytest.mark.parametrize(
    ("fn", "params"), LOAD_FUNCTIONS, ids=[fn.__name__ for fn, _ in LOAD_FUNCTIONS]
)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_load_raises(fn, params, bad):
    message = rf"^load must be finite \(in N\), got {re.escape(repr(float(bad)))}; any finite value"
    with pytest.raises(ValueError, match=message):
        _call(fn, params, load=bad)


@pytest.mark.parametrize(("fn", "params"), SIGNATURES, ids=[fn.__name__ for fn, _ in SIGNATURES])
@pytest.mark.parametrize("bad", ["0.357", "10.34kPa", None, [0.1, None], object()])
def test_wrong_kind_of_object_raises_type_error(fn, params, bad):
    name = params[-1]
    with pytest.raises(TypeError, match=rf"^{name} must be a real number or array of them"):
        _call(fn, params, **{name: bad})


@pytest.mark.parametrize(("fn", "params"), SIGNATURES, ids=[fn.__name__ for fn, _ in SIGNATURES])
@pytest.mark.parametrize("bad", [1 + 2j, np.array([0.1 + 0j])])
def test_complex_raises_type_error(fn, params, bad):
    name = params[0]
    with pytest.raises(TypeError, match=rf"^{name} must be real, got a complex value"):
        _call(fn, params, **{name: bad})


LAW_FUNCTIONS = [
    lambda law: tip_deflection(0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8, law=law),
    lambda law: tip_slope(0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8, law=law),
    lambda law: tip_pose(0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8, law=law),
    lambda law: deflection_profile(0.1, 0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8, law=law),
    lambda law: load_from_tip_deflection(0.01, 0.357, 1e4, 0.0127, 5e-5, 2e8, law=law),
    lambda law: max_tip_deflection(0.357, 1e4, 5e-5, 2e8, law=law),
    lambda law: deflection_factor(2.0, law),
    lambda law: slope_factor(2.0, law),
    lambda law: curvature_factor(2.0, law),
    lambda law: deflection_factor_derivative(2.0, law),
    lambda law: slope_factor_derivative(2.0, law),
    lambda law: deflection_factor_limit(law),
]


@pytest.mark.parametrize("call", LAW_FUNCTIONS)
@pytest.mark.parametrize("law", ["Comer", "seed-eq9", "", None])
def test_bad_law_raises(call, law):
    with pytest.raises(ValueError, match=r"^law must be one of \('comer', 'seed-eq8'\), got"):
        call(law)


@pytest.mark.parametrize("fn", [tip_deflection, tip_slope])
@pytest.mark.parametrize("method", ["Fast", "rk45", "", None])
def test_bad_method_raises(fn, method):
    with pytest.raises(
        ValueError, match=r"^method must be one of \('fast', 'quad', 'ode', 'poly5'\)"
    ):
        fn(0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8, method=method)


@pytest.mark.parametrize("position", [-1e-9, -0.1, 0.357 * (1 + 1e-12), 1.0])
def test_position_outside_the_beam_raises(position):
    message = rf"^position must lie in \[0, length\] m, got {re.escape(repr(position))} for length"
    with pytest.raises(ValueError, match=message):
        deflection_profile(position, 0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8)


def test_position_is_checked_against_its_own_broadcast_length():
    # each position against the length it broadcasts with
    length = np.array([0.2, 0.4])
    ok = deflection_profile(np.array([0.2, 0.3]), 0.05, length, 1e4, 0.0127, 5e-5, 2e8)
    assert np.all(np.isfinite(ok))
    with pytest.raises(ValueError, match=r"got 0\.3 for length 0\.2 m"):
        deflection_profile(np.array([0.3, 0.3]), 0.05, length, 1e4, 0.0127, 5e-5, 2e8)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_position_raises(bad):
    with pytest.raises(ValueError, match=r"^position must be finite \(in m\)"):
        deflection_profile(bad, 0.1, 0.357, 1e4, 0.0127, 5e-5, 2e8)


def test_nan_deflection_raises():
    with pytest.raises(ValueError, match=r"^deflection must not be NaN \(in m\)"):
        load_from_tip_deflection(np.array([0.01, np.nan]), 0.357, 1e4, 0.0127, 5e-5, 2e8)


@pytest.mark.parametrize(
    "fn",
    [
        wrinkle_angle,
        deflection_factor,
        slope_factor,
        curvature_factor,
        deflection_factor_derivative,
        slope_factor_derivative,
    ],
)
def test_nan_xi_raises_and_wrong_kinds_are_type_errors(fn):
    with pytest.raises(ValueError, match=r"^xi must not be NaN; the allowed range is \[0, inf\)"):
        fn(np.array([1.0, np.nan]))
    with pytest.raises(TypeError, match=r"^xi must be a real number or array of them"):
        fn("2.0")
    with pytest.raises(TypeError, match=r"^xi must be real, got a complex value"):
        fn(2.0 + 0j)
