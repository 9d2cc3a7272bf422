"""`evertcal compare --cv`: PSIS-LOO's reliability said, and grouped refits on request."""

import json

import numpy as np
import pytest
import xarray as xr

from evertcal.calib import fit
from evertcal.cli import main


def _loo_run(hand_run, seed, heavy=True, draws=200):
    tree = hand_run(draws=draws, chains=2, seed=seed)
    rng = np.random.default_rng(seed)
    ll = rng.normal(-1.0, 0.05, size=(2, draws, 6))
    if heavy:  # ratios 1 / p Pareto with shape 1.5: PSIS cannot be trusted
        ll[..., 0] = -1.5 * rng.standard_exponential((2, draws))
    tree["log_likelihood"] = xr.DataTree(
        xr.Dataset({"collapse": (("chain", "draw", "collapse_obs"), ll)})
    )
    return tree


@pytest.fixture
def three_runs(hand_run, tmp_path):
    paths = []
    for i, heavy in enumerate((True, False, False)):
        path = tmp_path / f"run{i}.nc"
        fit.save_run(_loo_run(hand_run, i, heavy), path)
        paths.append(str(path))
    return paths


def test_compare_says_when_psis_loo_is_unreliable_and_recommends_cv(three_runs, capsys):
    assert main(["compare", *three_runs]) == 0
    out = capsys.readouterr().out
    assert "WARNING" in out and "unreliable" in out and "--cv kfold:5" in out
    assert out.count("WARNING") == 1  # the other two runs' PSIS is sound
    assert main(["compare", *three_runs, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["cv"] is None
    rel = doc["loo_reliability"]
    assert [rel[p]["reliable"] for p in three_runs] == [False, True, True]
    assert rel[three_runs[0]]["good_k"] == pytest.approx(1 - 1 / np.log10(400))


def test_compare_cv_needs_two_runs(three_runs, capsys):
    with pytest.raises(SystemExit):
        main(["compare", *three_runs, "--cv", "kfold:2"])
    assert "compare_cv needs exactly two runs" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("loo", "cv must be 'specimen', 'kfold:K' or 'auto'"),
        ("kfold:x", "kfold needs an integer number of folds >= 2"),
        ("kfold:1", "kfold needs an integer number of folds >= 2"),
    ],
)
def test_compare_refuses_a_bad_cv_before_any_work(three_runs, capsys, bad, match):
    with pytest.raises(SystemExit):
        main(["compare", *three_runs[:2], "--cv", bad])
    assert match in capsys.readouterr().err


@pytest.mark.slow
def test_compare_cv_kfold_2_end_to_end(tmp_path, capsys):
    """Load sweeps of both materials and constructions (12 specimens), short fits."""
    import pandas as pd

    from evertcal.datasets import default_materials_path, default_path

    frame = pd.read_csv(default_path())
    data = tmp_path / "small.csv"
    frame[frame["scene"] == "load_sweep"].to_csv(data, index=False)
    short = ["--draws", "100", "--tune", "150", "--chains", "2"]
    runs = []
    for law in ("load", "displacement"):
        out = tmp_path / f"{law}.nc"
        args = ["calibrate", str(data), "--materials", str(default_materials_path())]
        assert main([*args, "--collapse-law", law, "--out", str(out), *short, "--json"]) == 0
        runs.append(str(out))
    capsys.readouterr()
    assert main(["compare", *runs, "--cv", "kfold:2", *short, "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "refitting" in captured.err  # progress on stderr, never in the JSON
    cvr = doc["cv"]
    assert (
        cvr["cv"] == "kfold:2"
        and cvr["n_folds"] == 2
        and cvr["names"]
        == [
            "load",
            "displacement",
        ]
    )
    assert cvr["refits"] == {
        "draws": 100,
        "tune": 150,
        "chains": 2,
        "sampler": "nutpie",
        # both runs' folds went through one compiled model each (calib/refit.py)
        "path": {"load": "refit", "displacement": "refit"},
    }
    assert sorted(s for f in cvr["folds"] for s in f) == sorted(
        frame.loc[frame["scene"] == "load_sweep", "specimen"].unique()
    )
    assert cvr["total"]["n_specimens"] == 12
    assert len(cvr["by_group"]) == 4
    for row in [cvr["total"], *cvr["by_group"]]:
        assert set(row["elpd"]) == {"load", "displacement"}
        assert row["diff"] == pytest.approx(row["elpd"]["load"] - row["elpd"]["displacement"])
        assert row["se"] >= 0 and isinstance(row["decisive"], bool)
    for r in cvr["pointwise"]:
        assert r["n_tip"] > 0 and r["n_brackets"] == 1
        assert all(np.isfinite(v) for v in r["elpd"].values())
        law = "displacement" if r["construction"] == "everted" else "load"
        assert r["collapse_law"] == {"load": "load", "displacement": law}
    assert set(doc["loo_reliability"]) == {"load", "displacement"}
    same = {r["construction"]: r["same_law"] for r in cvr["by_group"]}
    assert same == {"everted": False, "straight": True}


def test_the_cv_table_in_text(capsys):
    from evertcal.calib.crossval import summarize
    from evertcal.cli.calibrate import _print_cv

    rows = [
        {
            "material": "LDPE",
            "construction": c,
            "elpd": {"load": 1.0 + 0.1 * i, "displacement": 0.0},
            "collapse_law": {"load": "load", "displacement": law},
        }
        for c, law in (("everted", "displacement"), ("straight", "load"))
        for i in range(3)
    ]
    table = summarize(rows, ["load", "displacement"], 3, "kfold:3")
    _print_cv({"loo_reliability": {}, "cv": table})
    out = capsys.readouterr().out
    assert "grouped cross-validation (kfold:3, 3 folds" in out
    assert "LDPE   everted   n=  3" in out and "-> load" in out
    assert out.count("[same law in both runs]") == 1


def test_compare_cv_passes_scheduler_and_workers(hand_run, tmp_path, monkeypatch, capsys):
    from evertcal.calib import comparison, crossval

    monkeypatch.setattr(comparison, "compare_by_group", lambda runs: [])  # needs their data
    runs = []
    for i in range(2):  # two runs of the same (hand-made) data
        runs.append(str(fit.save_run(_loo_run(hand_run, 0, heavy=i == 0), tmp_path / f"{i}.nc")))
    seen = []

    def fake(runs, **kw):
        seen.append({k: kw[k] for k in ("cv", "scheduler", "workers")})
        return None

    monkeypatch.setattr(crossval, "compare_cv", fake)
    assert main(["compare", *runs, "--cv", "kfold:2", "--json"]) == 0
    assert main(["compare", *runs, "--cv", "kfold:2", "--workers", "2", "--json"]) == 0
    argv = ["compare", *runs, "--cv", "specimen", "--scheduler", "tcp://10.1.2.3:8786"]
    assert main([*argv, "--json"]) == 0
    assert seen == [
        {"cv": "kfold:2", "scheduler": None, "workers": None},
        {"cv": "kfold:2", "scheduler": None, "workers": 2},
        {"cv": "specimen", "scheduler": "tcp://10.1.2.3:8786", "workers": None},
    ]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["compare", *runs, "--cv", "kfold:2", "--workers", "0"])
    assert "--workers must be an integer >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_compare_cv_specimen_prefers_self_weight_on_data_with_self_weight(tmp_path, capsys):
    """Data from the self-weight world of datasets/worlds.py (its own beam integration, w =
    rho_A g0 2 pi R n recorded per row): everted LDPE and nylon, load and pressure sweeps
    (the sag's root moment w L^2 / 2 is largest against pi p R^3 at low pressure), two
    tubes each. Two runs that differ only in self_weight; leave-one-specimen-out refits
    must prefer the run that models the weight, in total."""
    from evertcal.datasets.worlds import World, generate

    frame, _ = generate(World(mechanisms=("self_weight",), n_specimens=2, record_weight=True))
    keep = (frame["construction"] == "everted") & frame["scene"].isin(
        ["load_sweep", "pressure_sweep"]
    )
    data = tmp_path / "weighted.csv"
    frame[keep].to_csv(data, index=False)
    short = ["--draws", "200", "--tune", "200", "--chains", "2"]
    runs = []
    for sw in ("data", "off"):
        out = tmp_path / f"sw-{sw}.nc"
        args = ["calibrate", str(data), "--self-weight", sw, "--out", str(out), *short]
        assert main([*args, "--json"]) == 0
        runs.append(str(out))
    capsys.readouterr()
    assert main(["compare", *runs, "--cv", "specimen", *short, "--json"]) == 0
    cvr = json.loads(capsys.readouterr().out)["cv"]
    on, off = runs  # names are the paths: both runs use the load law
    assert cvr["names"] == [on, off]
    assert cvr["n_folds"] == cvr["total"]["n_specimens"] == 8
    assert cvr["settings"][on]["self_weight"] == "data"
    assert cvr["settings"][off]["self_weight"] == "off"
    total = cvr["total"]
    assert total["diff"] == pytest.approx(total["elpd"][on] - total["elpd"][off])
    assert total["better"] == on and total["diff"] > 0, total
    favour = [r["elpd"][on] > r["elpd"][off] for r in cvr["pointwise"]]
    assert sum(favour) >= 6, cvr["pointwise"]  # not one tube's doing
