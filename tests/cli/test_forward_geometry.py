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


def test_elastica_refuses_self_weight(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["forward", *BEAM, "--geometry", "elastica", "--weight-per-length", "0.07N/m"])
    assert exc.value.code == 2
    assert "--weight-per-length must be 0 with --geometry elastica" in capsys.readouterr().err


def test_unknown_geometry_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["forward", *BEAM, "--geometry", "hinge"])
    assert "invalid choice: 'hinge'" in capsys.readouterr().err
