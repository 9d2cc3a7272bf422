"""Unit strings that end in a clear usage error, and strict JSON everywhere (issue 15)."""

import json
import math

import pytest

from evertcal.cli import main
from evertcal.datasets.units import parse
from evertcal.jsonout import dumps, strict

BEAM = {
    "--load": "0.155N",
    "--length": "0.357m",
    "--pressure": "10.34kPa",
    "--radius": "12.7mm",
    "--thickness": "0.0508mm",
    "--modulus": "227MPa",
}


def beam(**change):
    args = dict(BEAM)
    args.update({f"--{k}": v for k, v in change.items()})
    return [x for kv in args.items() for x in kv]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1N/0", r"cannot read '1N/0' as a force"),  # ZeroDivisionError inside pint
        ("(1", r"cannot read '\(1' as a force"),  # tokenize.TokenError
        ("1N**1000", r"cannot read '1N\*\*1000' as a force"),  # OverflowError
        ("2**2000 N", r"cannot read '2\*\*2000 N' as a force"),  # int too large for a float
        ("1e400 N", r"--load must be finite, got '1e400 N'"),
        ("nan N", r"--load must be finite, got 'nan N'"),
        ("5 mil", r"pint reads 'mil' as a milliradian; use 'thou'"),
        ("5", r"'5' has no unit"),
    ],
)
def test_unparseable_quantities_are_value_errors(text, match):
    with pytest.raises(ValueError, match=match):
        parse(text, "force", "--load")


def test_mil_for_a_length_gives_the_loaders_hint():
    with pytest.raises(ValueError, match=r"milliradian; use 'thou'"):
        parse("5 mil", "length", "--radius")
    assert parse("5 thou", "length", "--radius") == pytest.approx(5 * 25.4e-6)


@pytest.mark.parametrize("text", ["1N/0", "(1", "1N**1000", "2**2000 N"])
def test_cli_unit_errors_are_usage_errors_without_traceback(capsys, text):
    with pytest.raises(SystemExit) as exc:
        main(["forward", *beam(load=text)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "cannot read" in err and "Traceback" not in err


def test_finite_value_error_says_what_is_allowed():
    from evertcal import forward

    with pytest.raises(
        ValueError, match=r"load must be finite \(in N\), got inf; any finite value, of either sign"
    ):
        forward.tip_deflection(math.inf, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    with pytest.raises(ValueError, match=r"finite") as exc:
        forward.tip_deflection(math.nan, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    assert "(-inf, inf)" not in str(exc.value)


def test_forward_prints_the_slope_angle_as_arctan(capsys):
    from evertcal import forward

    load = 0.186  # just below collapse (0.1864 N): a steep tip
    assert main(["forward", *beam(load=f"{load}N")]) == 0
    out = capsys.readouterr().out
    slope = float(forward.tip_slope(load, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6))
    assert slope > 2  # slope x 180/pi would print more than 100 deg
    line = next(x for x in out.splitlines() if x.startswith("tip slope"))
    assert f"angle {math.degrees(math.atan(slope)):.3g} deg" in line


def test_forward_beyond_collapse_angle_is_90_deg_and_json_is_strict(capsys):
    assert main(["forward", *beam(load="0.2N")]) == 0
    assert "angle 90 deg" in capsys.readouterr().out
    assert main(["forward", *beam(load="0.2N"), "--json"]) == 0
    text = capsys.readouterr().out
    assert "inf" not in text.replace("null stands for inf", "")
    assert "Infinity" not in text and "NaN" not in text
    doc = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict token {c}"))
    assert doc["tip_deflection"]["value"] is None
    assert doc["tip_deflection"]["note"] == "null stands for inf (JSON has none): value"
    assert doc["tip_slope"] == {
        "value": None,
        "unit": "1",
        "note": "null stands for inf (JSON has none): value",
    }
    assert doc["tip_angle"]["value"] == pytest.approx(math.pi / 2)


def test_the_json_writer_nulls_every_non_finite_number_with_a_note():
    import numpy as np

    doc = {
        "a": {"value": -math.inf, "unit": "N"},
        "b": [1.0, math.nan, np.float64(math.inf)],
        "c": {"value": math.inf, "note": "the caller's own note"},
        "d": np.arange(2),
    }
    out = strict(doc)
    assert out["a"] == {
        "value": None,
        "unit": "N",
        "note": "null stands for -inf (JSON has none): value",
    }
    assert out["b"] == [1.0, None, None]
    assert (
        out["note"] == "JSON has no inf or NaN, so null stands for them: nulls in b are NaN or inf"
    )
    assert out["c"] == {"value": None, "note": "the caller's own note"}
    assert out["d"] == [0, 1]
    json.loads(dumps(doc), parse_constant=lambda c: pytest.fail(c))


def test_no_command_writes_json_other_than_through_the_one_writer():
    # every JSON a command prints or saves goes through evertcal.jsonout; json.dumps stays
    # only for records inside run files and hashes (json.loads reads those back)
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    allowed = {
        "calib/fit.py",  # run attributes
        "calib/approx.py",  # run attributes
        "calib/refit.py",  # run attributes (the settings of a refit)
        "calib/contact.py",  # result attributes
        "calib/prediction.py",  # result attributes (draws per group)
        "calib/sweep.py",  # store attributes
        "calib/sweep_grid.py",  # the grid's canonical hash text
        "bench/sweep.py",  # store attributes
        "bench/ops.py",  # a child process's line to its parent
        "bench/refit.py",  # a child process's line to its parent
        "datasets/synthetic.py",  # the truth file, already allow_nan=False
        "src/evertcal/testing.py",  # run attributes of the hand-made runs
        "src/evertcal/jsonout.py",
    }
    found = set()
    for folder in ("src", "cli", "bench", "calib", "datasets", "reports", "forward"):
        for path in (root / folder).rglob("*.py"):
            if "json.dumps(" in path.read_text() or "json.dump(" in path.read_text():
                found.add(path.relative_to(root).as_posix())
    assert found <= allowed, found - allowed
