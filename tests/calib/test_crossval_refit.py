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
