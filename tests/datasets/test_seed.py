"""The seed's reported conditions and summary numbers, as bundled data."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from evertcal.datasets import reported, reported_value
from evertcal.datasets.seed import COLUMNS, conditions, implied_collapse_factors

# the seed's LaTeX, in the shared folder beside the repository (or where EVERTCAL_SEED_TEXT says)
SEED_TEXT = Path(
    os.environ.get(
        "EVERTCAL_SEED_TEXT",
        Path(__file__).resolve().parents[3] / "shared" / "seed" / "000_328b1b0d8100a239.txt",
    )
)


def test_columns_and_keys():
    df = reported()
    assert tuple(df.columns) == COLUMNS
    key = ["quantity", "scene", "material", "construction", "at"]
    assert not df.duplicated(key).any()
    assert (df["source"].str.len() > 20).all()
    assert len(df) > 100


# Values as printed in the seed (section, sentence in data/seed_reported.csv).
@pytest.mark.parametrize(
    ("quantity", "key", "value", "unit"),
    [
        ("radius", {}, 1.27, "cm"),
        ("thickness", {"material": "LDPE"}, 2, "thou"),
        ("thickness", {"material": "nylon"}, 0.12, "mm"),
        ("pressure", {}, 10.34, "kPa"),
        ("load", {}, 0.155, "N"),
        ("load_mass", {"scene": "length_sweep"}, 15.8, "g"),
        ("length", {}, 0.357, "m"),
        ("pressure_start", {"scene": "pressure_sweep"}, 27.58, "kPa"),
        ("tensile_modulus", {"material": "LDPE"}, 227, "MPa"),
        ("tensile_modulus", {"material": "nylon"}, 495, "MPa"),
        ("effective_modulus_ratio", {"material": "nylon"}, 25, "%"),
        ("max_tip_deflection", {"scene": "load_sweep", "material": "LDPE"}, 0.088, "m"),
        ("max_tip_deflection", {"scene": "length_sweep", "material": "LDPE"}, 0.119, "m"),
        ("max_tip_deflection", {"scene": "pressure_sweep", "material": "LDPE"}, 0.0747, "m"),
        (
            "collapse_displacement",
            {"scene": "length_sweep", "material": "LDPE", "construction": "everted"},
            0.029,
            "m",
        ),
        (
            "collapse_displacement_sd",
            {"scene": "length_sweep", "material": "LDPE", "construction": "everted"},
            4,
            "mm",
        ),
        (
            "collapse_displacement",
            {"scene": "pressure_sweep", "material": "LDPE", "construction": "everted"},
            0.038,
            "m",
        ),
        (
            "collapse_displacement_sd",
            {"scene": "pressure_sweep", "material": "LDPE", "construction": "everted"},
            1,
            "mm",
        ),
        (
            "tip_deflection_mae",
            {"scene": "pressure_sweep", "material": "nylon", "construction": "everted"},
            29.1,
            "mm",
        ),
        ("collapse_ratio", {"scene": "all", "material": "all", "construction": "everted"}, 83, "%"),
        (
            "tip_slope_error",
            {
                "scene": "profile",
                "material": "LDPE",
                "construction": "everted",
                "at": "length=0.356 m",
            },
            0.02,
            "rad",
        ),
        (
            "marker_error_mean",
            {
                "scene": "obstacle",
                "material": "LDPE",
                "construction": "everted",
                "at": "tip_displacement=34 mm",
            },
            0.9,
            "mm",
        ),
    ],
)
def test_reported_values(quantity, key, value, unit):
    df = reported()
    hit = df[
        (df["quantity"] == quantity)
        & (df["scene"] == key.get("scene", ""))
        & (df["material"] == key.get("material", ""))
        & (df["construction"] == key.get("construction", ""))
        & (df["at"] == key.get("at", ""))
    ]
    assert len(hit) == 1
    assert float(hit["value"].iloc[0]) == value
    assert hit["unit"].iloc[0] == unit


def test_si_conversion():
    assert reported_value("thickness", material="LDPE") == pytest.approx(50.8e-6, rel=1e-12)
    assert reported_value("effective_modulus_ratio", material="nylon") == pytest.approx(0.25)
    assert reported_value("pressure") == pytest.approx(10340.0)
    assert reported_value("load_mass", scene="length_sweep") == pytest.approx(0.0158)
    df = reported(si=True)
    assert set(df["unit"]) <= {"m", "Pa", "N", "kg", "1"}
    with pytest.raises(KeyError, match="0 seed rows match"):
        reported_value("nonsense")


def test_conditions():
    c = conditions()
    assert c["profile_lengths"] == pytest.approx([0.254, 0.305, 0.330, 0.356])
    assert c["obstacle_tip_displacements"] == pytest.approx([0.017, 0.021, 0.034])
    assert c["marker_spacing"] == pytest.approx(0.0254)
    assert c["radius"] == pytest.approx(0.0127)
    assert c["tensile_modulus"]["nylon"] * c["effective_modulus_ratio"]["nylon"] == (
        pytest.approx(123.75e6)
    )


def test_implied_collapse_factors_invert_pressure_ratios():
    f = implied_collapse_factors().set_index(["scene", "material", "construction"])
    assert f.loc[("pressure_sweep", "LDPE", "everted"), "collapse_factor"] == pytest.approx(
        1 / 1.20
    )
    assert f.loc[("load_sweep", "nylon", "straight"), "collapse_factor"] == pytest.approx(1.07)
    # every everted tube collapses early, every straight one (bar one pressure sweep) late
    everted = f.xs("everted", level="construction")["collapse_factor"]
    assert everted.between(0.77, 0.88).all()


def test_reported_returns_a_copy():
    df = reported()
    df.loc[0, "value"] = -1.0
    assert reported()["value"].iloc[0] != -1.0


@pytest.mark.skipif(not SEED_TEXT.exists(), reason="the seed's LaTeX source is not available")
def test_every_quote_is_verbatim_in_the_seed():
    def norm(s):
        return re.sub(r"\s+", " ", s.replace("\\%", "%"))

    text = norm(SEED_TEXT.read_text(encoding="utf-8"))
    for source in reported()["source"]:
        quote = source.split(": \u201c", 1)[1].rstrip("\u201d")
        assert norm(quote) in text, quote


def test_collapse_consistency_of_the_seeds_everted_ldpe():
    from evertcal.datasets.seed import collapse_consistency

    c = collapse_consistency()
    # the seed's Results: 80 % of Q_max, 77 % of L_max, 120 % of p_min (factor 1 / 1.2),
    # at 39 (SD 7), 29 (SD 4) and 38 (SD 1) mm
    np.testing.assert_allclose(c["moment_fraction"]["values"], [0.80, 0.77, 1 / 1.2], rtol=1e-12)
    np.testing.assert_allclose(c["displacement"]["values"], [0.039, 0.029, 0.038], rtol=1e-12)
    np.testing.assert_allclose(c["displacement_sd_within"], [0.007, 0.004, 0.001], rtol=1e-12)
    # worked by hand: mean 0.80111, sd 0.031681 -> cv 0.039547; mean 35.333 mm,
    # sd 5.5076 mm -> cv 0.15587; ratio (0.15587 / 0.039547)^2 = 15.536
    assert c["moment_fraction"]["cv"] == pytest.approx(0.0395467, rel=1e-5)
    assert c["displacement"]["cv"] == pytest.approx(0.1558746, rel=1e-5)
    assert c["variance_ratio"] == pytest.approx(15.5357, rel=1e-4)
    # F(2, 2) has survival function 1 / (1 + f): the p-value in closed form
    assert c["p_value"] == pytest.approx(1 / (1 + c["variance_ratio"]), rel=1e-12)
    with pytest.raises(KeyError, match="no collapse ratio for PVC/everted"):
        collapse_consistency("PVC")
