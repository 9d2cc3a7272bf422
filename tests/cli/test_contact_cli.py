"""The ``contact`` command: its JSON shape, its human output and its errors.

The run is built by hand (:func:`evertcal.testing.known_run`) and saved; the load the
command prints is checked against :func:`evertcal.calib.contact.contact` on the same run.
"""

import json

import pytest

from evertcal.calib import fit
from evertcal.calib.contact import contact
from evertcal.cli import main
from evertcal.testing import known_run

# the seed's obstacle scene: L = 0.305 m, p = 10.34 kPa, LDPE tubes
L, P, R, T = 0.305, 10.34e3, 0.0127, 50.8e-6
BEAM = {"material": "LDPE", "construction": "everted", "radius": R, "thickness": T}


def ev(ds, name, stat="mean"):
    return float(ds[name].sel(stat=stat))


CLI = [
    "--displacement",
    "21mm",
    "--length",
    "0.305m",
    "--pressure",
    "10.34kPa",
    "--material",
    "LDPE",
    "--construction",
    "everted",
    "--radius",
    "12.7mm",
    "--thickness",
    "0.0508mm",
]


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("contact") / "run.nc"
    return fit.save_run(known_run(n=100, modulus_scatter=0.1), path)


def test_cli_json_has_the_documented_shape(run_file, capsys):
    assert main(["contact", str(run_file), *CLI, "--noise", "0.5mm", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    band = {"mean", "q05", "q95", "unit"}
    for key, unit in (("load", "N"), ("buckled_probability", "1"), ("tip_slope", "1")):
        assert set(doc[key]) == band and doc[key]["unit"] == unit
    assert set(doc["tip_pose"]) == {"x", "y", "theta"}
    assert [doc["tip_pose"][k]["unit"] for k in ("x", "y", "theta")] == ["m", "m", "rad"]
    assert len(doc["profile"]["position"]) == len(doc["profile"]["deflection"]) == 13
    assert all(set(b) == band for b in doc["profile"]["deflection"])
    assert doc["extrapolation"] is False and doc["warnings"] == []
    want = contact(fit.load_run(run_file), 0.021, L, P, **BEAM, noise=5e-4)
    assert doc["load"]["mean"] == pytest.approx(ev(want, "load"), rel=1e-14)
    assert doc["load"]["q05"] < doc["load"]["mean"] < doc["load"]["q95"]


def test_cli_human_output_is_in_newtons_millimetres_and_degrees(run_file, capsys):
    assert main(["contact", str(run_file), *CLI]) == 0
    out = capsys.readouterr().out
    assert "force on obstacle" in out and " N" in out
    assert "displacement          21 mm" in out
    assert "deg" in out


def test_cli_reports_bad_input_and_extrapolation(run_file, capsys):
    with pytest.raises(SystemExit) as err:
        main(["contact", str(run_file), *[a if a != "21mm" else "21kPa" for a in CLI]])
    assert err.value.code == 2
    assert "is not a length" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        main(["contact", str(run_file), *[a if a != "LDPE" else "PET" for a in CLI]])
    assert err.value.code == 2
    assert "material 'PET' is not in the run" in capsys.readouterr().err
    assert main(["contact", str(run_file), *[a if a != "21mm" else "60mm" for a in CLI]]) == 0
    assert "WARNING: displacement 0.06 m is above the calibrated" in capsys.readouterr().err
