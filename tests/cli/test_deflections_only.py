"""A table of deflections alone: no collapse column, no collapse term, and every command works."""

import json

import numpy as np
import pandas as pd
import pytest

from evertcal.cli import main
from evertcal.datasets import default_materials_path, default_path

TUBE = [
    "--material",
    "LDPE",
    "--construction",
    "everted",
    "--length",
    "357mm",
    "--pressure",
    "10.34kPa",
    "--radius",
    "12.7mm",
    "--thickness",
    "0.0508mm",
]


@pytest.fixture(scope="module")
def deflections_only(tmp_path_factory):
    """The bundled load sweeps' held steps below 0.75 Q_max, without a 'collapsed' column."""
    df = pd.read_csv(default_path())
    df = df[(df["scene"] == "load_sweep") & (df["collapsed"] == 0)]
    q = df["load_g"] * 1e-3 * 9.80665
    moment = q * df["length_m"] / (np.pi * df["pressure_kPa"] * 1e3 * (df["radius_mm"] * 1e-3) ** 3)
    df = df[moment < 0.75].drop(columns=["collapsed", "position_cm", "deflection_mm"])
    df = df[df["specimen"].isin(df["specimen"].unique()[::3])]
    path = tmp_path_factory.mktemp("defl") / "deflections.csv"
    df.to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def run(deflections_only, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "run.nc"
    argv = ["calibrate", str(deflections_only), "--materials", str(default_materials_path())]
    argv += ["--out", str(out), "--draws", "200", "--tune", "300", "--chains", "2", "--json"]
    assert main(argv) == 0
    return out


@pytest.mark.slow
def test_calibrate_builds_no_collapse_parameter(run, capsys):
    from evertcal.calib import fit

    tree = fit.load_run(run)
    post = tree["posterior"]
    assert "modulus" in post
    for name in ("collapse_factor", "collapse_scatter", "displacement_threshold"):
        assert name not in post
    assert "collapse" not in tree["log_likelihood"]
    summary = fit.summary(tree)
    assert not any(k.startswith(("collapse", "displacement")) for k in summary)


@pytest.mark.slow
def test_predict_gives_the_deflection_and_says_no_collapse_probability(run, capsys):
    capsys.readouterr()
    assert main(["predict", str(run), *TUBE, "--load", "10g", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["collapse_probability"]["value"] is None
    assert "not available" in doc["collapse_probability"]["note"]
    assert doc["tip_deflection"]["mean"] > 0
    assert main(["predict", str(run), *TUBE, "--load", "10g"]) == 0
    assert "collapse probability not available" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["allowable", str(run), *TUBE[:4], "--solve-for", "load", *TUBE[4:]])
    assert exc.value.code == 2
    assert "no collapse observations" in capsys.readouterr().err


@pytest.mark.slow
def test_report_has_no_collapse_section(run, deflections_only, tmp_path):
    out = tmp_path / "report"
    argv = ["report", str(run), "--data", str(deflections_only)]
    argv += ["--materials", str(default_materials_path()), "--out", str(out)]
    assert main(argv) == 0
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Load sweep" in page
    assert "Collapse probability</h2>" not in page
