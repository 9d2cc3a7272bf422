# ruff: noqa: RUF001  (the multiplication sign of "×10⁷" is the output under test)
"""Honest rounding: the uncertainty to 2 significant digits, the value to the same decimal place.

Reference values are worked by hand from that rule (half away from zero on the decimal
expansion); the property tests parse the output back and check the rule itself.
"""

import math
import re
from decimal import Decimal

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evertcal.reports.rounding import format_interval, format_pm, round_to_uncertainty

SUPER = str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789")


@pytest.mark.parametrize(
    ("value", "unc", "text"),
    [
        (231.5791, 4.3912, "231.6 ± 4.4"),  # the usual case
        (0.0996, 0.0996, "0.10 ± 0.10"),  # 0.0996 -> 0.100 carries: one decimal fewer
        (9.96, 0.996, "10.0 ± 1.0"),  # 0.996 -> 1.00 carries; the value follows
        (0.125, 0.0125, "0.125 ± 0.013"),  # half away from zero, as the decimal reads
        (-12.3456, 0.00999, "-12.346 ± 0.010"),  # negative value
        (-0.001, 0.05, "-0.001 ± 0.050"),
        (-0.0004, 0.05, "0.000 ± 0.050"),  # rounds to zero: no minus sign
        (56789.0, 1234.0, "56800 ± 1200"),  # decimal place left of the point
        (0.0, 0.0123, "0.000 ± 0.012"),
        (0.00123, 0.00045, "0.00123 ± 0.00045"),  # 1.23e-3: still plain
        (999999.0, 0.5, "999999.00 ± 0.50"),  # below 1e6: plain
    ],
)
def test_reference_cases(value, unc, text):
    assert format_pm(value, unc) == text


@pytest.mark.parametrize(
    ("value", "unc", "text"),
    [
        (2.27e8, 4.3e6, "(2.270 ± 0.043)×10⁸"),  # huge: a common power of ten
        (1.5e-6, 2.5e-8, "(1.500 ± 0.025)×10⁻⁶"),  # small
        (1e300, 1e290, "(1.00000000000 ± 0.00000000010)×10³⁰⁰"),  # near the float maximum
        (-3.3e-9, 1.26e-10, "(-3.30 ± 0.13)×10⁻⁹"),
        (1234567.0, 89.0, "(1.234567 ± 0.000089)×10⁶"),
    ],
)
def test_huge_and_small_magnitudes_factor_out_a_power_of_ten(value, unc, text):
    assert format_pm(value, unc) == text


def test_zero_uncertainty_is_an_exact_number():
    assert format_pm(0.155, 0.0) == "0.155 ± 0"  # trailing zeros dropped
    assert format_pm(2.0 / 3.0, 0.0) == "0.666667 ± 0"  # at most 6 significant digits
    assert format_pm(2.0 / 3.0, 0.0, exact_digits=3) == "0.667 ± 0"
    assert format_pm(0.0, 0.0) == "0 ± 0"
    assert format_pm(5e-324, 0.0) == "(5 ± 0)×10⁻³²⁴"  # the smallest subnormal


def test_infinite_uncertainty_keeps_only_the_order_of_magnitude():
    assert format_pm(2.345, math.inf) == "2.3 ± inf"
    assert format_pm(-2.345e7, math.inf) == "(-2.3 ± inf)×10⁷"


def test_infinite_values_pass_through():
    assert format_pm(math.inf, 1.0, unit="mm") == "inf mm"
    assert format_pm(-math.inf, 0.0) == "-inf"


def test_units_and_broadcasting():
    out = format_pm([1.0, 2.0], [0.1, 0.25], unit="mm")
    assert isinstance(out, np.ndarray) and out.dtype == object
    assert list(out) == ["1.00 ± 0.10 mm", "2.00 ± 0.25 mm"]
    assert format_pm(np.ones((2, 3)), 0.5).shape == (2, 3)
    assert format_pm(np.ones((0,)), 0.5).shape == (0,)
    assert isinstance(format_pm(np.float64(1.0), np.float64(0.1)), str)


def test_round_to_uncertainty_returns_numbers_and_the_decimal_place():
    v, u, d = round_to_uncertainty([231.5791, 56789.0, 0.155], [4.3912, 1234.0, 0.0])
    assert v.tolist() == [231.6, 56800.0, 0.155]
    assert u.tolist() == [4.4, 1200.0, 0.0]
    assert d.tolist() == [1, -2, 6]  # 0.155 exact: 6 significant digits -> 6 decimals
    v, u, d = round_to_uncertainty(math.inf, 2.0)
    assert (float(v), float(u), int(d)) == (math.inf, 2.0, 0)


@pytest.mark.parametrize("sig", [1, 3])
def test_other_numbers_of_significant_digits(sig):
    text = format_pm(231.5791, 4.3912, sig=sig)
    assert text == {1: "232 ± 4", 3: "231.58 ± 4.39"}[sig]


def test_interval_to_the_decimal_place_of_its_uncertainty():
    assert format_interval(224.3712, 239.0541, 4.3912, unit="MPa") == "[224.4, 239.1] MPa"
    assert format_interval(1e-6, 3e-6, 1e-7) == "[1.00, 3.00]×10⁻⁶"
    assert format_interval(-math.inf, 3.0, 0.1) == "[-inf, 3.00]"  # 0.1 -> 0.10: hundredths
    assert format_interval(0.1, 0.2, 0.0) == "[0.1, 0.2]"


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: format_pm(math.nan, 1.0), r"value must not be NaN, got nan"),
        (lambda: format_pm(1.0, math.nan), r"uncertainty must be >= 0 .*got nan"),
        (lambda: format_pm(1.0, -0.1), r"uncertainty must be >= 0 .*got -0.1"),
        (lambda: format_pm(1.0, 0.1, sig=0), r"sig must be an integer >= 1, got 0"),
        (lambda: format_pm(1.0, 0.1, sig=2.0), r"sig must be an integer >= 1, got 2.0"),
        (lambda: format_pm(1.0, 0.1, sig=True), r"sig must be an integer >= 1, got True"),
        (lambda: format_pm(1.0, 0.0, exact_digits=0), r"exact_digits must be an integer >= 1"),
        (lambda: round_to_uncertainty([1.0, math.nan], 0.1), r"value must not be NaN"),
        (lambda: round_to_uncertainty(1.0, [0.1, -1.0]), r"uncertainty must be >= 0.*got -1.0"),
        (lambda: round_to_uncertainty(1.0, 0.1, sig=-1), r"sig must be an integer >= 1, got -1"),
        (lambda: format_interval(2.0, 1.0, 0.1), r"low must be <= high, got low=2.0 > high=1.0"),
        (lambda: format_interval(math.nan, 1.0, 0.1), r"low must not be NaN"),
        (lambda: format_interval(0.0, math.nan, 0.1), r"high must not be NaN"),
        (lambda: format_interval(0.0, 1.0, -1.0), r"uncertainty must be >= 0"),
        (lambda: format_interval(0.0, 1.0, 0.1, sig=0), r"sig must be an integer >= 1"),
    ],
)
def test_invalid_input_raises_naming_the_parameter(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def _parse(text: str) -> tuple[Decimal, Decimal, str, str, int]:
    """(value, uncertainty, their digit strings, power of ten) back from format_pm's text."""
    m = re.fullmatch(r"\((.*) ± (.*)\)×10(.*)", text)
    if m:
        a, b, e = m.group(1), m.group(2), int(m.group(3).translate(SUPER))
    else:
        a, b = text.split(" ± ")
        e = 0
    return Decimal(a).scaleb(e), Decimal(b).scaleb(e), a, b, e


def _decimals(text: str) -> int:
    return len(text.split(".")[1]) if "." in text else 0


@settings(max_examples=400, deadline=None)
@given(
    value=st.floats(-1e12, 1e12, allow_nan=False),
    unc=st.floats(1e-12, 1e12, allow_nan=False),
)
def test_property_two_digits_same_place_and_nearest(value, unc):
    text = format_pm(value, unc)
    v, u, vt, ut, e = _parse(text)
    _, _, place = round_to_uncertainty(value, unc)  # the decimal place both were rounded to
    unit = Decimal(1).scaleb(-int(place))
    # value and uncertainty are written to the same decimal place, that one
    assert _decimals(vt) == _decimals(ut) == max(int(place) + e, 0), text
    # the uncertainty is 2 significant digits at that place: 10..99 units (10 after a carry)
    units = u / unit
    assert units == units.to_integral_value() and 10 <= units <= 99, text
    # each is the nearest number at that place (half a unit at most), half away from zero
    assert abs(v - Decimal(repr(value))) <= unit / 2, text
    assert abs(u - Decimal(repr(unc))) <= unit / 2, text
