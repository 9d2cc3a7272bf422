"""Misfit is caught per group: posterior predictive test statistics of the tip deflections."""

import numpy as np
import pandas as pd
import pytest

from evertcal.calib import adequacy, fit
from evertcal.calib.model import Settings
from evertcal.datasets import default_materials_path, default_path, default_truth, load

SWEEPS = ["load_sweep", "length_sweep", "pressure_sweep"]
G0 = 9.80665  # standard gravity: load_g is a hung mass


def _table(tmp_path, distort=None):
    df = pd.read_csv(default_path())
    df = df[df["scene"].isin(SWEEPS)].copy()
    if distort is not None:
        q = df["load_g"] * 1e-3 * G0
        xi = q * df["length_m"] / (df["pressure_kPa"] * 1e3 * (df["radius_mm"] * 1e-3) ** 3)
        m, c, grow = distort
        rows = (df["material"] == m) & (df["construction"] == c)
        # a different law for this group only: deflections grow faster with xi than
        # Comer's, by up to 60 % at collapse (xi = pi)
        df.loc[rows, "tip_deflection_mm"] *= 1 + grow * (xi[rows] / np.pi) ** 2
    path = tmp_path / "table.csv"
    df.to_csv(path, index=False)
    return load(path, materials=default_materials_path())


@pytest.fixture(scope="module")
def misfit_run(tmp_path_factory):
    ds = _table(tmp_path_factory.mktemp("misfit"), ("nylon", "everted", 0.6))
    return fit.calibrate(ds, Settings("load"), draws=300, tune=300, chains=2, progress=False)


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    ds = _table(tmp_path_factory.mktemp("clean"))
    return fit.calibrate(ds, Settings("load"), draws=300, tune=300, chains=2, progress=False)


@pytest.mark.slow
def test_the_group_that_follows_another_law_is_flagged_and_only_it(misfit_run):
    rows = adequacy.check(misfit_run)
    flagged = {(r["material"], r["construction"]) for r in rows if r["flagged"]}
    assert flagged == {("nylon", "everted")}
    row = next(r for r in rows if (r["material"], r["construction"]) == ("nylon", "everted"))
    assert row["p_trend"] < adequacy.FLAG_P and row["trend"] > 0
    (warning,) = adequacy.misfit_warnings(misfit_run)
    assert "misfit in nylon/everted" in warning and "trend" in warning


@pytest.mark.slow
def test_the_misfit_does_not_leak_into_the_other_groups(misfit_run, clean_run):
    # the other material's modulus is still covered by its 90 % interval; the other
    # nylon group's noise scale (its own, per material x construction) stays where the
    # undistorted data put it; the misfit went into its own group's noise
    truth = default_truth()
    post, clean = misfit_run["posterior"], clean_run["posterior"]
    e = post["modulus"].sel(material="LDPE").values.ravel()
    lo, hi = np.quantile(e, [0.05, 0.95])
    assert lo < truth["modulus"]["LDPE"] < hi
    pick = {"material": "nylon", "construction": "straight"}
    lo, hi = np.quantile(clean["sigma"].sel(pick).values.ravel(), [0.05, 0.95])
    assert lo < np.median(post["sigma"].sel(pick).values) < hi
    own = {"material": "nylon", "construction": "everted"}
    hi = np.quantile(clean["sigma"].sel(own).values.ravel(), 0.95)
    assert np.quantile(post["sigma"].sel(own).values.ravel(), 0.05) > hi


@pytest.mark.slow
def test_data_from_the_model_family_raise_no_flag(clean_run):
    rows = adequacy.check(clean_run)
    assert len(rows) == 4
    assert not any(r["flagged"] for r in rows)
    assert adequacy.misfit_warnings(clean_run) == []


def test_a_run_without_its_groups_is_refused():
    import xarray as xr

    with pytest.raises(ValueError, match="the run has no observed_data group"):
        adequacy.check(xr.DataTree())


def test_statistics_of_a_planted_trend_and_outlier():
    # the statistics themselves, on numbers worked by hand
    xi = np.array([1.0, 2.0, 3.0, 4.0])
    e = np.array([[-1.0, -0.5, 0.5, 1.0]])
    sd = np.ones(4)
    stats = adequacy._statistics(e, sd, xi)
    # correlation of (-1, -0.5, 0.5, 1) with (1, 2, 3, 4): sum e (x - 2.5) = 3.5 over
    # sqrt(sum e^2 = 2.5, sum (x - 2.5)^2 = 5)
    assert stats["trend"][0] == pytest.approx(3.5 / np.sqrt(2.5 * 5.0), rel=1e-14)
    assert stats["tails"][0] == 1.0
    assert stats["scale"][0] == pytest.approx((1 + 0.25 + 0.25 + 1) / 4, rel=1e-14)
