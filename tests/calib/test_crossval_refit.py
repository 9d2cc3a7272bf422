"""Grouped CV's refit loop: one compiled model per run where the settings allow it."""

import pytest

from evertcal.calib import crossval as cv
from evertcal.calib.model import Settings
from evertcal.calib.refit import Refitter
from evertcal.datasets import load_default


@pytest.fixture(scope="module")
def ds():
    return load_default()


def test_the_folds_of_a_run_share_one_refitter_where_the_settings_allow(ds, monkeypatch):
    seen = []

    def fake(train, held, settings, seed, *, refitter=None, **kw):
        seen.append((settings.discrepancy, refitter))
        specs = sorted(set(held["specimen"].values.astype(str).tolist()))
        return [
            {
                "specimen": s,
                "material": "LDPE",
                "construction": "everted",
                "collapse_law": "load",
                "n_tip": 1,
                "n_brackets": 1,
                "elpd": float(seed),
                "elpd_tip": 0.0,
                "elpd_collapse": 0.0,
            }
            for s in specs
        ]

    monkeypatch.setattr(cv, "_refit_scores", fake)
    settings = {"plain": Settings(), "hsgp": Settings(discrepancy="hsgp")}
    out = cv.compare_cv(settings, ds, cv="kfold:3", seed=0)
    plain = [r for d, r in seen if d == "none"]
    hsgp = [r for d, r in seen if d == "hsgp"]
    assert len(plain) == len(hsgp) == 3
    # one model for every fold of the run, built (not compiled: that waits for a fit)
    assert all(isinstance(r, Refitter) for r in plain) and len({id(r) for r in plain}) == 1
    assert plain[0].compile_s is None
    assert hsgp == [None, None, None]  # today's path: calibrate per fold
    assert out["refits"]["path"]["plain"] == "refit"
    assert out["refits"]["path"]["hsgp"].startswith("calibrate: discrepancy='hsgp'")


def test_the_refit_path_says_why_it_is_not_taken(ds):
    assert cv._refit_path(Settings(), ds, "nutpie", None) is None
    assert "sampler 'pymc'" in cv._refit_path(Settings(), ds, "pymc", None)
    assert "dask tasks" in cv._refit_path(Settings(), ds, "nutpie", object())
    assert "errors in variables" in cv._refit_path(
        Settings(radius_accuracy=1e-4), ds, "nutpie", None
    )


@pytest.fixture(scope="module")
def world_template():
    """A world's dataset, and a template: each sweep its longest over six datasets."""
    import pandas as pd

    from evertcal.datasets import load
    from evertcal.datasets.worlds import World, generate

    frame, _ = generate(World(n_specimens=1), seed=3)
    longest = {name: g for name, g in frame.groupby("specimen", sort=False)}
    for law in ("load", "displacement"):
        for seed in range(4, 7):
            other = generate(World(n_specimens=1, everted_law=law), seed=seed)[0]
            for name, g in other.groupby("specimen", sort=False):
                if len(g) > len(longest[name]):
                    longest[name] = g
    return load(frame), load(pd.concat(list(longest.values()), ignore_index=True))


def test_folds_go_through_a_given_template_refitter_padded(world_template, monkeypatch):
    ds, template = world_template
    seen = []

    def fake(train, held, settings, seed, *, refitter=None, data=None, weights=None, **kw):
        seen.append((refitter, data, weights))
        return []

    monkeypatch.setattr(cv, "_refit_scores", fake)
    refitters = {"load": Refitter(template, Settings())}
    settings = {"load": Settings(), "displacement": Settings(collapse_law="displacement")}
    out = cv.compare_cv(settings, ds, cv="kfold:2", seed=0, refitters=refitters)
    given = [s for s in seen if s[0] is refitters["load"]]
    own = [s for s in seen if s[0] is not refitters["load"]]
    assert len(given) == len(own) == 2
    n_tip = int((ds["tip_deflection"].notnull()).sum())
    for _, data, weights in given:
        assert data.tip["n"] == refitters["load"].data.tip["n"] > n_tip
        assert weights["tip"].sum() == n_tip  # the template's later steps weigh nothing
        assert weights["collapse"].sum() == len(ds["specimen"].to_series().unique())
    assert all(data is None and weights is None for _, data, weights in own)
    assert out["refits"]["path"] == {
        "load": "refit (padded into a template)",
        "displacement": "refit",
    }


def test_template_refitters_are_refused_where_they_cannot_serve(world_template):
    ds, template = world_template
    settings = {"load": Settings(), "displacement": Settings(collapse_law="displacement")}
    load_refitter = Refitter(template, Settings())
    with pytest.raises(ValueError, match=r"refitters\['displacement'\] was compiled for other"):
        cv.compare_cv(settings, ds, cv="kfold:2", refitters={"displacement": load_refitter})
    with pytest.raises(ValueError, match=r"refitters: \['eq8'\] are not among the runs"):
        cv.compare_cv(settings, ds, cv="kfold:2", refitters={"eq8": load_refitter})
    with pytest.raises(ValueError, match="cannot go to dask"):
        cv.compare_cv(settings, ds, cv="kfold:2", workers=2, refitters={"load": load_refitter})
    short = Refitter(ds, Settings())  # the data's own lengths: the template's outlast them
    with pytest.raises(ValueError, match=r"^pad: sweep .* holds \d+ steps, the template's plan"):
        cv.compare_cv(settings, template, cv="kfold:2", refitters={"load": short})
