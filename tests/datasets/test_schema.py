"""Units: pint's conversions checked against exact definitions that do not come from pint."""

from __future__ import annotations

import pytest

from evertcal.datasets import schema
from evertcal.datasets.schema import QUANTITIES, si_factor, split_column, to_si

# Exact definitions (SI Brochure, 9th ed.; the 1959 international yard and pound agreement;
# 3rd CGPM 1901 for standard gravity). None of these comes from pint.
G0 = 9.80665  # m s^-2
INCH = 0.0254  # m
POUND = 0.45359237  # kg
LBF = POUND * G0  # N, 4.4482216152605
PSI = LBF / INCH**2  # Pa, 6894.757293168361...
REL = 1e-14  # pint multiplies a few exact factors in float64: a few ulp


@pytest.mark.parametrize(
    ("quantity", "unit", "factor"),
    [
        ("load", "N", 1.0),
        ("load", "g", 1e-3 * G0),  # a mass unit is the weight of that mass
        ("load", "kg", G0),
        ("load", "gf", 1e-3 * G0),
        ("load", "lbf", LBF),
        ("load", "lb", LBF),
        ("length", "m", 1.0),
        ("length", "cm", 1e-2),
        ("length", "mm", 1e-3),
        ("length", "in", INCH),
        ("length", "ft", 12 * INCH),
        ("thickness", "thou", 1e-3 * INCH),
        ("radius", "um", 1e-6),
        ("pressure", "Pa", 1.0),
        ("pressure", "kPa", 1e3),
        ("pressure", "psi", PSI),
        ("pressure", "bar", 1e5),
        ("tip_deflection", "mm", 1e-3),
    ],
)
def test_si_factor_matches_exact_definitions(quantity, unit, factor):
    assert si_factor(QUANTITIES[quantity], unit) == pytest.approx(factor, rel=REL)


def test_psi_constant_is_the_exact_definition():
    # 1 psi = 6894.757293168 Pa (exact definition, truncated); our pint-free constant agrees.
    assert PSI == pytest.approx(6894.757293168, abs=1e-9)
    assert float(to_si(1.0, "pressure", "psi")) == pytest.approx(6894.757293168, abs=1e-9)


def test_standard_gravity_constant_agrees_with_pint():
    ureg = schema.registry()
    assert ureg.Quantity(1, "standard_gravity").to("m/s**2").magnitude == pytest.approx(
        schema.STANDARD_GRAVITY, rel=0
    )
    assert schema.STANDARD_GRAVITY == G0


def test_seed_weight_in_grams_is_its_load_in_newtons():
    # the seed's "15.8 g load" is its "0.155 N" (to the 3 digits printed)
    assert float(to_si(15.8, "load", "g")) == pytest.approx(15.8e-3 * G0, rel=REL)
    assert float(to_si(15.8, "load", "g")) == pytest.approx(0.155, abs=5e-4)


def test_modulus_in_mpa():
    assert float(to_si(227, "tensile_modulus", "MPa")) == pytest.approx(227e6, rel=REL)


@pytest.mark.parametrize(
    ("name", "quantity", "unit"),
    [
        ("tip_deflection_mm", "tip_deflection", "mm"),
        ("deflection_mm", "deflection", "mm"),
        ("load_g", "load", "g"),
        ("pressure_kPa", "pressure", "kPa"),
        ("length_cm", "length", "cm"),
        ("position_cm", "position", "cm"),
    ],
)
def test_split_column_longest_prefix(name, quantity, unit):
    q, u = split_column(name)
    assert (q.name, u) == (quantity, unit)


def test_split_column_unrelated_and_bare():
    assert split_column("notes") is None
    with pytest.raises(ValueError, match="needs a unit suffix"):
        split_column("length")


def test_unknown_unit_and_wrong_kind():
    with pytest.raises(ValueError, match="unknown unit 'furlongz'"):
        si_factor(QUANTITIES["length"], "furlongz")
    with pytest.raises(ValueError, match="wrong kind"):
        si_factor(QUANTITIES["length"], "kPa")
    with pytest.raises(ValueError, match="wrong kind"):
        si_factor(QUANTITIES["pressure"], "N")
    with pytest.raises(ValueError, match=r"wrong kind for load: .* expected a mass or a force"):
        si_factor(QUANTITIES["load"], "m")


def test_mil_is_an_angle_in_pint_and_the_error_says_so():
    with pytest.raises(ValueError, match="use 'thou'"):
        si_factor(QUANTITIES["thickness"], "mil")
