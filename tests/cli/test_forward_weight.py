"""``evertcal forward --weight-per-length``: every printed quantity includes the self-weight."""

import json
import math
import re

import pytest

from evertcal import forward
from evertcal.cli import main
from evertcal.datasets.units import parse

G0 = 9.80665
SI = (0.155, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
BEAM = [
    "--load",
    "0.155N",
    "--length",
    "0.357m",
    "--pressure",
    "10.34kPa",
    "--radius",
    "12.7mm",
    "--thickness",
    "0.0508mm",
    "--modulus",
    "227MPa",
]


def _json(capsys, *extra):
    assert main(["forward", *BEAM, *extra, "--json"]) == 0
    text = capsys.readouterr().out
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict token {c}"))


@pytest.mark.parametrize(("text", "w"), [("0.07N/m", 0.07), ("7.5g/m", 7.5e-3 * G0)])
def test_forward_json_with_weight_matches_the_library(capsys, text, w):
    doc = _json(capsys, "--weight-per-length", text)
    Q, L, p, R, t, E = SI
    want = {
        "tip_deflection": forward.tip_deflection(Q, L, p, R, t, E, weight_per_length=w),
        "tip_slope": forward.tip_slope(Q, L, p, R, t, E, weight_per_length=w),
        "root_stress": forward.root_stress(Q, L, p, R, t, weight_per_length=w),
        "collapse_load": forward.collapse_load(L, p, R, weight_per_length=w),
        "collapse_margin": forward.collapse_margin(Q, L, p, R, weight_per_length=w),
        "self_weight_sag": forward.self_weight_tip_deflection(w, L, p, R, t, E),
        "weight_per_length": w,
    }
    for key, value in want.items():
        assert math.isclose(doc[key]["value"], float(value), rel_tol=1e-14), key
    assert doc["weight_per_length"]["unit"] == "N/m"
    assert math.isclose(doc["tip_angle"]["value"], math.atan(doc["tip_slope"]["value"]))
    assert doc["measured_from"] == "unloaded, sagging" and doc["collapsed"] is False
    # measured from the sagging state: the total less the unloaded sag
    total = forward.tip_deflection(
        Q, L, p, R, t, E, weight_per_length=w, relative_to_unloaded=False
    )
    assert math.isclose(
        doc["tip_deflection"]["value"] + doc["self_weight_sag"]["value"],
        float(total),
        rel_tol=1e-12,
    )
    # and every quantity moved: the weight is in all of them
    plain = _json(capsys)
    for key in ("tip_deflection", "tip_slope", "root_stress"):
        assert doc[key]["value"] > plain[key]["value"], key
    for key in ("collapse_load", "collapse_margin"):
        assert doc[key]["value"] < plain[key]["value"], key


def test_forward_without_weight_is_the_weightless_model(capsys):
    doc = _json(capsys)
    assert doc["weight_per_length"] == {"value": 0.0, "unit": "N/m"}
    assert doc["self_weight_sag"]["value"] == 0.0
    assert doc["measured_from"] == "unloaded, straight"
    assert doc["tip_deflection"]["value"] == float(forward.tip_deflection(*SI))
    assert _json(capsys, "--weight-per-length", "0N/m") == doc


def test_forward_text_with_weight(capsys):
    w = 0.07
    assert main(["forward", *BEAM, "--weight-per-length", "70mN/m"]) == 0
    out = capsys.readouterr().out
    Q, L, p, R, t, E = SI
    y = float(forward.tip_deflection(Q, L, p, R, t, E, weight_per_length=w))
    sag = float(forward.self_weight_tip_deflection(w, L, p, R, t, E))
    qmax = float(forward.collapse_load(L, p, R, weight_per_length=w))
    margin = float(forward.collapse_margin(Q, L, p, R, weight_per_length=w))
    stress = float(forward.root_stress(Q, L, p, R, t, weight_per_length=w))
    assert f"self-weight      0.07 N/m: the unloaded tube sags {sag * 1e3:.4g} mm" in out
    assert "measured from that sagging state" in out
    assert f"tip deflection   {y * 1e3:.4g} mm" in out
    assert f"root stress      {stress / 1e6:.4g} MPa" in out
    assert f"collapse load    {qmax:.4g} N (Q_max = pi p R^3 / L - w L / 2)" in out
    assert f"margin           {100 * margin:.2f} %" in out
    assert main(["forward", *BEAM]) == 0
    assert "self-weight      neglected" in capsys.readouterr().out


def test_forward_says_when_the_tube_cannot_carry_its_own_weight(capsys):
    args = [a if a != "0.357m" else "1.5m" for a in BEAM]
    args = [a if a != "0.155N" else "0N" for a in args]
    assert main(["forward", *args, "--weight-per-length", "0.07N/m"]) == 0
    out = capsys.readouterr().out
    own = 0.5 * 0.07 * 1.5**2 / (math.pi * 10.34e3 * 0.0127**3)
    assert "more than the unloaded tube can carry" in out
    assert "COLLAPSED under its own weight: its root moment w L^2 / 2 exceeds pi p R^3 by " in out
    assert f"{100 * (own - 1):.1f} %" in out
    assert main(["forward", *args, "--weight-per-length", "0.07N/m", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["collapsed"] is True and doc["collapse_load"]["value"] < 0
    assert doc["self_weight_sag"]["value"] is None  # inf, as strict JSON


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--weight-per-length", "1N"], r"'1N' is not a force per length \(its unit is N\)"),
        (["--weight-per-length", "0.07"], "has no unit"),
        (["--weight-per-length=-1N/m"], r"weight_per_length must be finite and >= 0 N/m"),
    ],
)
def test_forward_rejects_bad_weights(capsys, extra, match):
    with pytest.raises(SystemExit) as exc:
        main(["forward", *BEAM, *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert re.search(match, err)


def test_forward_refuses_a_load_against_gravity_with_weight(capsys):
    args = [a if a != "0.155N" else "-0.1N" for a in BEAM]
    args = [f"--load={a}" if a == "-0.1N" else a for a in args]
    args.remove("--load")
    with pytest.raises(SystemExit):
        main(["forward", *args, "--weight-per-length", "0.07N/m"])
    assert "a tip load against gravity" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "want"),
    [("0.07N/m", 0.07), ("70 mN/m", 0.07), ("7.5g/m", 7.5e-3 * G0), ("1 kg/km", G0 * 1e-3)],
)
def test_parse_force_per_length(text, want):
    assert parse(text, "force per length", "--weight-per-length") == pytest.approx(want, rel=1e-14)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("7g", r"'7g' is not a force per length \(its unit is g\)"),
        ("1kPa", "is not a force per length"),
        ("1N/s", r"is not a force per length \(its unit is N / s\)"),
    ],
)
def test_parse_force_per_length_rejects_other_kinds(text, match):
    with pytest.raises(ValueError, match=match):
        parse(text, "force per length", "--weight-per-length")
