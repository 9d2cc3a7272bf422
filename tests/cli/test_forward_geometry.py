"""``evertcal forward --geometry``: the small-rotation beam or the elastica."""

import json
import math

import pytest

from evertcal import forward
from evertcal.cli import main

SI = (0.2, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)  # 107 % of the small-rotation Q_max
BEAM = [
    "--load",
    "0.2N",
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


def test_elastica_json_matches_the_library(capsys):
    doc = _json(capsys, "--geometry", "elastica")
    e = forward.elastica_tip(*SI)
    Q, L, p, R, t, _ = SI
    assert doc["geometry"] == "elastica"
    for key in ("tip_deflection", "horizontal_shortening", "tip_slope", "tip_angle"):
        assert math.isclose(doc[key]["value"], float(getattr(e, key)), rel_tol=1e-14), key
    assert math.isclose(doc["root_moment_ratio"]["value"], float(e.root_moment_ratio))
    # the root moment is Q X(L): the stress is that of a beam of length X(L)
    arm = L - float(e.horizontal_shortening)
    assert math.isclose(doc["root_stress"]["value"], float(forward.root_stress(Q, arm, p, R, t)))
    assert math.isclose(doc["collapse_margin"]["value"], 1 - float(e.root_moment_ratio))
    # beyond the small-rotation Q_max the elastica holds with a finite deflection
    assert Q > doc["collapse_load"]["value"] and doc["collapsed"] is False
    assert 0 < doc["tip_deflection"]["value"] < L


def test_small_geometry_is_the_default_and_unchanged(capsys):
    default = _json(capsys)
    small = _json(capsys, "--geometry", "small")
    assert default == small and small["geometry"] == "small"
    # 107 % of Q_max: the small-rotation beam has collapsed (no finite deflection)
    assert small["collapsed"] is True and small["tip_deflection"]["value"] is None


def test_elastica_text_output(capsys):
    assert main(["forward", *BEAM, "--geometry", "elastica"]) == 0
    out = capsys.readouterr().out
    y = float(forward.elastica_tip(*SI).tip_deflection)
    assert "geometry         elastica" in out
    assert f"tip deflection   {y * 1e3:.4g} mm (vertical)" in out
    assert "COLLAPSED" not in out


def test_elastica_with_self_weight_matches_the_library(capsys):
    doc = _json(capsys, "--geometry", "elastica", "--weight-per-length", "0.07N/m")
    e = forward.elastica_tip(*SI, weight_per_length=0.07)
    _, L, p, R, t, E = SI
    for key in ("tip_deflection", "horizontal_shortening", "tip_slope", "tip_angle"):
        assert math.isclose(doc[key]["value"], float(getattr(e, key)), rel_tol=1e-14), key
    assert doc["weight_per_length"]["value"] == 0.07
    assert doc["measured_from"] == "unloaded, sagging"
    sag = forward.elastica_tip(0.0, L, p, R, t, E, weight_per_length=0.07)
    assert sag.tip_deflection == 0.0  # measured from the sagging state: nothing unloaded
    total = forward.elastica_tip(
        0.0, L, p, R, t, E, weight_per_length=0.07, relative_to_unloaded=False
    )
    assert math.isclose(doc["self_weight_sag"]["value"], float(total.tip_deflection))
    # the weight adds to the root moment: a smaller margin than without it
    assert math.isclose(doc["collapse_margin"]["value"], 1 - float(e.root_moment_ratio))
    weightless = forward.elastica_tip(*SI)
    assert float(e.root_moment_ratio) > float(weightless.root_moment_ratio)
    moment = float(e.root_moment_ratio) * math.pi * p * R**3
    assert math.isclose(
        doc["root_stress"]["value"], float(forward.root_stress(moment / L, L, p, R, t))
    )


def test_elastica_with_self_weight_text_output(capsys):
    assert main(["forward", *BEAM, "--geometry", "elastica", "--weight-per-length", "0.07N/m"]) == 0
    out = capsys.readouterr().out
    y = float(forward.elastica_tip(*SI, weight_per_length=0.07).tip_deflection)
    assert "self-weight 0.07 N/m: the unloaded tube sags" in out
    assert f"tip deflection   {y * 1e3:.4g} mm (vertical)" in out


def test_elastica_refuses_a_load_against_gravity_with_weight(capsys):
    beam = ["--load=-0.2N", *BEAM[2:]]  # BEAM starts with --load 0.2N
    with pytest.raises(SystemExit) as exc:
        main(["forward", *beam, "--geometry", "elastica", "--weight-per-length", "0.07N/m"])
    assert exc.value.code == 2
    assert "load must be >= 0 N where weight_per_length > 0" in capsys.readouterr().err


def test_unknown_geometry_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["forward", *BEAM, "--geometry", "hinge"])
    assert "invalid choice: 'hinge'" in capsys.readouterr().err
