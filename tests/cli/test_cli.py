"""The command line: unit strings, JSON shapes, and the calibrate/compare round trip."""

import json
import math

import numpy as np
import pytest

from evertcal import forward
from evertcal.cli import main
from evertcal.datasets import default_materials_path, default_path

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


def test_forward_json_matches_the_library(capsys):
    assert main(["forward", *BEAM, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    want = forward.tip_deflection(0.155, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    assert math.isclose(doc["tip_deflection"]["value"], float(want), rel_tol=1e-14)
    assert doc["tip_deflection"]["unit"] == "m"
    assert math.isclose(doc["collapse_load"]["value"], np.pi * 10.34e3 * 0.0127**3 / 0.357)
    assert doc["collapsed"] is False


def test_forward_accepts_a_hung_mass_as_load(capsys):
    args = [a if a != "0.155N" else "15.8g" for a in BEAM]
    assert main(["forward", *args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    want = forward.tip_deflection(15.8e-3 * 9.80665, 0.357, 10.34e3, 0.0127, 50.8e-6, 227e6)
    assert math.isclose(doc["tip_deflection"]["value"], float(want), rel_tol=1e-14)


def test_forward_reports_collapse(capsys):
    args = [a if a != "0.155N" else "0.2N" for a in BEAM]
    assert main(["forward", *args]) == 0
    assert "COLLAPSED" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("0.357m", "0.357kPa", "is not a length"),
        ("10.34kPa", "10.34", "has no unit"),
        ("227MPa", "lots", "cannot read 'lots'"),
    ],
)
def test_forward_rejects_bad_units(capsys, old, new, match):
    args = [a if a != old else new for a in BEAM]
    with pytest.raises(SystemExit):
        main(["forward", *args])
    assert match in capsys.readouterr().err


@pytest.mark.slow
def test_calibrate_and_compare_json(tmp_path, capsys):
    import pandas as pd

    frame = pd.read_csv(default_path())
    small = frame[frame["scene"] == "load_sweep"]
    data = tmp_path / "small.csv"
    small.to_csv(data, index=False)
    runs = []
    for law in ("load", "displacement"):
        out = tmp_path / f"{law}.nc"
        code = main(
            [
                "calibrate",
                str(data),
                "--materials",
                str(default_materials_path()),
                "--collapse-law",
                law,
                "--out",
                str(out),
                "--draws",
                "200",
                "--tune",
                "200",
                "--chains",
                "2",
                "--json",
            ]
        )
        assert code == 0
        doc = json.loads(capsys.readouterr().out)
        assert set(doc) == {"parameters", "diagnostics", "excluded_rows", "output"}
        assert set(doc["diagnostics"]) == {"max_r_hat", "min_ess_bulk", "divergences"}
        # under the displacement law the everted tubes collapse at a threshold alone
        group = (
            "collapse_factor[LDPE,everted]" if law == "load" else "collapse_factor[LDPE,straight]"
        )
        names = ["modulus[LDPE]", "modulus_ratio[nylon]", group]
        if law == "displacement":
            names.append("displacement_threshold[LDPE,everted]")
            assert "collapse_factor[LDPE,everted]" not in doc["parameters"]
        for name in names:
            assert set(doc["parameters"][name]) == {"mean", "sd", "q05", "q95", "unit"}
        assert doc["parameters"]["modulus[LDPE]"]["unit"] == "Pa"
        assert doc["output"] == str(out) and out.exists()
        runs.append(str(out))
    assert main(["compare", *runs, "--json"]) == 0
    cmp = json.loads(capsys.readouterr().out)
    assert {"ranking", "elpd_diff", "dse", "weight"} <= set(cmp)
    assert set(cmp["ranking"]) == {"load", "displacement"}
    # the load sweep has all four material x construction groups
    assert len(cmp["by_group"]) == 4
    for row in cmp["by_group"]:
        assert {"material", "construction", "n", "elpd", "diff", "se", "better"} <= set(row)
    assert main(["compare", *runs]) == 0
    assert "per group (load minus displacement" in capsys.readouterr().out


def test_python_dash_m_runs_the_same_command_line():
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "evertcal", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("evertcal ")


@pytest.mark.slow
def test_bench_forward_json_rows(tmp_path, capsys):
    assert main(["bench", "forward", "--quick", "--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    keys = {"method", "law", "max_rel_error", "median_rel_error", "seconds_per_eval"}
    assert {(r["method"], r["law"]) for r in rows} == {
        (m, law) for m in ("fast", "quad", "ode", "poly5") for law in ("comer", "seed-eq8")
    }
    for r in rows:
        assert keys <= set(r)
        assert r["seconds_per_eval"] > 0
    fast = [r for r in rows if r["method"] == "fast"]
    assert all(r["max_rel_error"] < 1e-12 for r in fast)
    for name in ("index.html", "bench_forward.json", "forward_error_vs_time.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_bench_inference_writes_json_and_prints_the_table(monkeypatch, tmp_path, capsys):
    from evertcal.bench import inference as bench_inference

    calls = []
    result = {"methods": [{"method": "laplace", "wall_s": 1.5}]}

    def fake_run(quick=False, progress=print):
        calls.append(quick)
        return result

    monkeypatch.setattr(bench_inference, "run", fake_run)
    monkeypatch.setattr(bench_inference, "format_table", lambda r: f"TABLE {len(r['methods'])}")
    assert main(["bench", "inference", "--quick", "--out", str(tmp_path)]) == 0
    assert calls == [True]
    assert "TABLE 1" in capsys.readouterr().out
    assert json.loads((tmp_path / "bench_inference.json").read_text()) == result
    assert main(["bench", "inference", "--json", "--out", str(tmp_path)]) == 0
    assert json.loads(capsys.readouterr().out) == result
    assert calls == [True, False]


def test_calibrate_and_the_cli_warm_up_for_the_measured_tuning_length():
    """evertcal.sampling.TUNE (its docstring gives the ESS-per-second measurement)."""
    import inspect

    from evertcal.calib.fit import calibrate
    from evertcal.cli import build_parser
    from evertcal.sampling import TUNE

    assert TUNE == 500
    assert inspect.signature(calibrate).parameters["tune"].default == TUNE
    args = build_parser().parse_args(["calibrate", str(default_path()), "--out", "x.nc"])
    assert args.tune == TUNE
