"""The ``design`` command: its JSON against the library, the table, the files, the errors.

The runs are built by hand (:func:`evertcal.testing.hand_run`, with a tip-noise draw
added) and saved; nothing samples.
"""

import json

import numpy as np
import pytest
import xarray as xr

from evertcal.calib import fit
from evertcal.calib.design import design
from evertcal.calib.design_candidates import load_candidates
from evertcal.cli import main
from evertcal.testing import hand_run

CANDIDATES = """
candidates:
  - material: LDPE
    construction: everted
    scene: load_sweep
    length: 0.357 m
    pressure: [10.34 kPa, 27.58 kPa]
    radius: 12.7 mm
    thickness: 0.0508 mm
    step: 1 g
"""
SMALL = ["--n-sim", "20", "--max-draws", "80"]


def _with_sigma(run):
    post = run["posterior"].to_dataset()
    if "construction" not in post.dims:
        post = post.assign_coords(construction=["everted", "straight"])
    shape = (post.sizes["chain"], post.sizes["draw"], post.sizes["material"], 2)
    post["sigma"] = (("chain", "draw", "material", "construction"), np.full(shape, 2e-3))
    run["posterior"] = xr.DataTree(post)
    return run


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    paths = {}
    for law in ("load", "displacement"):
        run = _with_sigma(hand_run(law, draws=80, chains=1, seed=3))
        run.attrs["data_sha256"] = "same-made-up-data"
        paths[law] = str(fit.save_run(run, out / f"run_{law}.nc"))
    cands = out / "candidates.yaml"
    cands.write_text(CANDIDATES)
    paths["candidates"] = str(cands)
    return paths


def test_json_is_the_librarys_ranking_best_first(files, capsys):
    # the displacement run given first: the command puts the load law first
    argv = ["design", files["displacement"], files["load"], "--candidates", files["candidates"]]
    assert main([*argv, *SMALL, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    runs = [fit.load_run(files[k]) for k in ("load", "displacement")]
    ref = design(runs, load_candidates(files["candidates"]), n_sim=20, max_draws=80)
    got = [(c["pressure"], c["utility"], c["mc_error"]) for c in doc["candidates"]]
    want = [(c["pressure"], c["utility"], c["mc_error"]) for c in ref["candidates"]]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    utilities = [c["utility"] for c in doc["candidates"]]
    assert utilities == sorted(utilities, reverse=True)
    assert doc["laws"] == ["load", "displacement"]
    assert doc["candidates"][0]["pressure"] == pytest.approx(27.58e3)  # SI: Pa
    assert set(doc["candidates"][0]["collapse"]) == {"load", "displacement"}


def test_table_and_files(files, tmp_path, capsys):
    out = tmp_path / "d"
    argv = ["design", files["load"], files["displacement"], "--candidates", files["candidates"]]
    assert main([*argv, *SMALL, "--tubes", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "greedy batch of 2" in text and "p 27.58 kPa" in text
    assert (out / "design_discriminate.png").stat().st_size > 1000
    saved = json.loads((out / "design.json").read_text())
    assert len(saved["batch"]) == 2 and saved["batch"][0] != saved["batch"][1]


def test_allowable_goal_with_a_target(files, capsys):
    argv = [
        "design",
        files["displacement"],
        "--candidates",
        files["candidates"],
        "--goal",
        "allowable",
        "--target",
        "length=0.357m",
        "pressure=10.34kPa",
        "radius=12.7mm",
        "thickness=0.0508mm",
    ]
    assert main([*argv, *SMALL, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["target"]["pressure"] == pytest.approx(10.34e3)
    assert all(c["utility"] < 1 for c in doc["candidates"])


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--target", "colour=red"], "unknown key 'colour'"),
        (["--target", "length"], "KEY=VALUE"),
        (["--goal", "allowable", "--target", "length=1kPa"], "length"),
    ],
)
def test_bad_targets_exit_with_the_message(files, capsys, extra, match):
    argv = ["design", files["load"], files["displacement"], "--candidates", files["candidates"]]
    with pytest.raises(SystemExit) as exc:
        main([*argv, *SMALL, *extra])
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


def test_three_runs_and_a_bad_probability_are_refused(files, capsys):
    with pytest.raises(SystemExit):
        main(["design", files["load"], files["load"], files["load"]])
    assert "one or two runs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["design", files["load"], "--prob-load", "2"])
    assert "--prob-load must be a number in (0, 1)" in capsys.readouterr().err


def test_study_prints_rates_beside_the_designs_forecast(tmp_path, capsys, monkeypatch):
    """``--study`` passes its sizes through and prints each arm's rate and prediction."""
    from evertcal.calib import design_study

    seen = {}

    def fake_study(**kw):
        seen.update(kw)
        rate = {"n": 4, "right": 3, "wrong": 0, "undecided": 1, "rate": 0.75, "se": 0.2165}
        return {
            "rates": {"best": rate},
            "predicted": {"best": {"p_decisive": 0.8, "p_decisive_error": 0.03}},
            "check": {
                "n": 2,
                "mean_diff": 0.01,
                "max_abs_diff": 0.02,
                "refits_where_k_failed": 1,
                "needed_refit": 1,
            },
        }

    monkeypatch.setattr(design_study, "study", fake_study)
    args = ["design", "--study", "--replications", "2", "--check", "1", "--out", str(tmp_path)]
    assert main(args) == 0
    assert seen["replications"] == 2 and seen["check"] == 1
    out = capsys.readouterr().out
    assert "right 3/4 = 0.75 +- 0.22" in out and "design predicted 0.80 +- 0.03" in out
    assert "over 2 refits with sound k" in out and "refits where Pareto k failed: 1" in out
    assert "(the refits decided them): 1" in out
    assert json.loads((tmp_path / "design_study.json").read_text())["rates"]["best"]["n"] == 4
