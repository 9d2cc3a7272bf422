"""The ``predict`` and ``allowable`` commands: their JSON and tables against the library.

The runs are built by hand (:func:`evertcal.testing.hand_run`) and saved; every number
the command prints is checked against :mod:`evertcal.calib.predict` on the same run.
"""

import json

import numpy as np
import pytest

from evertcal.calib import fit
from evertcal.calib import predict as pr
from evertcal.cli import main
from evertcal.testing import hand_run

R, T = 0.0127, 50.8e-6  # the seed's tube radius and LDPE wall thickness, m
G0 = 9.80665  # standard gravity: "15.8g" as a load
LOADS = np.array([0.0, 1e-4, 0.02, 0.08, 0.12, 0.15, 0.17, 0.19, 0.3])  # N; 0.3 N is past the hinge
COND = {"length": 0.357, "pressure": 10.34e3, "radius": R, "thickness": T}


def table(m="LDPE", c="everted", **over):
    """The library's condition table for one group (as tests/calib/test_predict.py builds it)."""
    base = {"material": m, "construction": c, "load": LOADS, **COND}
    base.update(over)
    return base


@pytest.fixture(scope="module")
def run_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    return {
        law: str(fit.save_run(hand_run(law), out / f"run_{law}.nc"))
        for law in ("load", "displacement")
    }


TUBE = [
    "--material",
    "LDPE",
    "--construction",
    "everted",
    "--radius",
    "12.7mm",
    "--thickness",
    "0.0508mm",
]


def cli_json(capsys, argv):
    assert main(argv) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_cli_predict_json_matches_the_library(capsys, run_files, collapse_law):
    argv = [
        "predict",
        run_files[collapse_law],
        *TUBE,
        "--load",
        "15.8g",
        "--length",
        "357mm",
        "--pressure",
        "10.34kPa",
        "--json",
    ]
    doc, err = cli_json(capsys, argv)
    want = pr.predict(fit.load_run(run_files[collapse_law]), table(load=15.8e-3 * G0))
    for name, unit in (("collapse_probability", "1"), ("tip_deflection", "m")):
        assert set(doc[name]) == {"mean", "q05", "q95", "unit"}
        assert doc[name]["unit"] == unit
        for s in ("mean", "q05", "q95"):
            assert doc[name][s] == pytest.approx(want[name].sel(stat=s).item(), rel=1e-15)
    assert doc["extrapolation"] is False
    assert doc["warnings"] == []
    assert err == ""
    assert doc["conditions"]["pressure"] == {"value": pytest.approx(10340.0), "unit": "Pa"}
    assert doc["conditions"]["load"]["value"] == pytest.approx(15.8e-3 * G0, rel=1e-15)


def test_cli_predict_warns_about_extrapolation_and_nulls_infinities(capsys, run_files):
    argv = [
        "predict",
        run_files["load"],
        *TUBE,
        "--load",
        "0.5N",
        "--length",
        "0.357m",
        "--pressure",
        "10.34kPa",
        "--json",
    ]
    doc, err = cli_json(capsys, argv)
    assert doc["extrapolation"] is True
    assert len(doc["warnings"]) == 1 and "load 0.5 N is above" in doc["warnings"][0]
    assert "WARNING: extrapolation" in err
    td = doc["tip_deflection"]
    assert td["mean"] is None and td["q95"] is None
    assert "hinge" in td["note"]
    assert doc["collapse_probability"]["mean"] == pytest.approx(1.0)


def test_cli_predict_human_table(capsys, run_files):
    argv = [
        "predict",
        run_files["load"],
        *TUBE,
        "--load",
        "0.1N",
        "--length",
        "35.7cm",
        "--pressure",
        "10.34kPa",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "collapse probability" in out
    assert "tip deflection [mm]" in out
    assert "pressure 10.34 kPa" in out and "length 357 mm" in out


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_cli_allowable_json_matches_the_library(capsys, run_files, collapse_law):
    argv = [
        "allowable",
        run_files[collapse_law],
        *TUBE,
        "--solve-for",
        "length",
        "--load",
        "0.15N",
        "--pressure",
        "10.34kPa",
        "--alpha",
        "0.1",
        "--json",
    ]
    doc, _ = cli_json(capsys, argv)
    want = pr.allowable(
        fit.load_run(run_files[collapse_law]),
        "LDPE",
        "everted",
        "length",
        alpha=0.1,
        load=0.15,
        pressure=10.34e3,
        radius=R,
        thickness=T,
    )
    assert set(doc["length"]) == {"mean", "q05", "q95", "unit"}
    assert doc["length"]["unit"] == "m"
    for i, s in enumerate(("mean", "q05", "q95")):
        assert doc["length"][s] == pytest.approx(want["length"].values[0, i], rel=1e-15)
    assert doc["alpha"] == 0.1 and doc["solve_for"] == "length"
    assert doc["extrapolation"] is False and doc["warnings"] == []


def test_cli_allowable_infinite_pressure_is_null_with_a_note(capsys, tmp_path):
    path = fit.save_run(hand_run("displacement", threshold=(1e-3,) * 4), tmp_path / "r.nc")
    argv = [
        "allowable",
        str(path),
        *TUBE,
        "--solve-for",
        "pressure",
        "--load",
        "0.12N",
        "--length",
        "0.357m",
        "--json",
    ]
    doc, _ = cli_json(capsys, argv)
    assert doc["pressure"]["mean"] is None
    assert "no finite pressure" in doc["pressure"]["note"]


def test_cli_allowable_human(capsys, run_files):
    argv = [
        "allowable",
        run_files["load"],
        *TUBE,
        "--solve-for",
        "load",
        "--length",
        "0.357m",
        "--pressure",
        "10.34kPa",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "largest load at P(collapse) = 0.05" in out
    assert "90 % band" in out


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--alpha", "1.5"], r"alpha must lie in \(0, 1\)"),
        (["--material", "PVC"], "material 'PVC' is not in the run"),
        (["--pressure", "10.34"], "has no unit"),
        (["--max-draws", "0"], "max_draws must be an integer >= 1"),
    ],
)
def test_cli_allowable_errors(capsys, run_files, extra, match):
    argv = [
        "allowable",
        run_files["load"],
        *TUBE,
        "--solve-for",
        "load",
        "--length",
        "0.357m",
        "--pressure",
        "10.34kPa",
        *extra,
    ]
    with pytest.raises(SystemExit) as err:
        main(argv)
    assert err.value.code == 2
    assert pytest.importorskip("re").search(match, capsys.readouterr().err)


def test_cli_predict_missing_run_file(capsys, tmp_path):
    argv = [
        "predict",
        str(tmp_path / "nope.nc"),
        *TUBE,
        "--load",
        "0.1N",
        "--length",
        "0.3m",
        "--pressure",
        "10kPa",
    ]
    with pytest.raises(SystemExit):
        main(argv)
    assert "no such run file" in capsys.readouterr().err


def test_cli_predict_reports_the_groups_own_law(capsys, tmp_path):
    path = fit.save_run(hand_run("displacement"), tmp_path / "r.nc")
    tube = [a if a != "everted" else "straight" for a in TUBE]
    argv = ["predict", str(path), *tube, "--load", "0.1N", "--length", "0.3m"]
    doc, _ = cli_json(capsys, [*argv, "--pressure", "10kPa", "--json"])
    assert doc["collapse_law"] == "load"
    assert main([*argv, "--pressure", "10kPa"]) == 0
    assert "collapse law load" in capsys.readouterr().out
