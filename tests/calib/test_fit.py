"""Calibration runs: recovery of the generator's truth, saving, loading, comparing.

The sampling tests are slow (tens of seconds each) and share two runs per session.
"""

import json

import numpy as np
import pytest
import xarray as xr
from scipy import stats

from evertcal.calib import fit
from evertcal.calib.comparison import compare_by_group
from evertcal.calib.model import Settings
from evertcal.datasets import default_truth, load_default

# A parameter is recovered when the truth lies within Z_TOL posterior standard deviations
# of the posterior mean. Over the ~15 parameters checked, a 3.3-sd miss has probability
# about 1.5 % in all (0.1 % each) if the posterior is calibrated, so a failure means a bug.
Z_TOL = 3.3


@pytest.fixture(scope="module")
def ds():
    return load_default()


@pytest.fixture(scope="module")
def sweeps(ds):
    keep = np.isin(ds["scene"].values, ["load_sweep", "length_sweep", "pressure_sweep"])
    out = ds.isel(obs=np.flatnonzero(keep))
    out.attrs = dict(ds.attrs)
    return out


@pytest.fixture(scope="module")
def run_load(ds):
    return fit.calibrate(ds, Settings("load"), draws=500, tune=500, chains=2, progress=False)


@pytest.fixture(scope="module")
def run_pair(sweeps):
    kw = {"draws": 400, "tune": 400, "chains": 2, "progress": False}
    return {law: fit.calibrate(sweeps, Settings(law), **kw) for law in ("load", "displacement")}


def _z(post, truth):
    return abs(float(post.mean()) - truth) / float(post.std())


@pytest.mark.slow
def test_recovers_the_generator_truth(run_load):
    truth = default_truth()
    post = run_load["posterior"]
    for m, E in truth["modulus"].items():
        assert _z(post["modulus"].sel(material=m), E) < Z_TOL, m
    assert _z(post["modulus_ratio"].sel(material="nylon"), truth["modulus_ratio"]["nylon"]) < Z_TOL
    for m, per in truth["collapse"].items():
        for c, spec in per.items():
            if spec["law"] != "load":
                continue
            realized = spec["collapse_factor"]["realized_mean"]
            assert _z(post["collapse_factor"].sel(material=m, construction=c), realized) < Z_TOL
    for m in ("LDPE", "nylon"):
        assert _z(post["sigma"].sel(material=m), truth["noise"]["tip_deflection_sd"]) < Z_TOL
    assert _z(post["sigma_marker"], truth["noise"]["marker_deflection_sd"]) < Z_TOL
    assert _z(post["specimen_modulus_scatter"], truth["specimen_log_modulus_sd"]) < Z_TOL


@pytest.mark.slow
def test_diagnostics_pass_and_groups_are_complete(run_load):
    diag = fit.diagnostics(run_load)
    # A short run (2 chains x 500): for chains of the same posterior, R-hat^2 - 1 is about
    # B / (W n_eff) with B / W ~ chi2(m - 1) / (m - 1) per quantity (Gelman and Rubin 1992),
    # so R-hat - 1 stays below chi2_0.999(m - 1) / (2 n_eff per chain) unless the chains
    # disagree. With the bulk ESS of this run (about 170 in all) that bound is near 1.06: a
    # fixed 1.02 failed on a well-mixed run (collapse_scatter at 1.0216, ESS 168).
    chains = run_load["posterior"].sizes["chain"]
    assert diag["min_ess_bulk"] > 100
    per_chain = diag["min_ess_bulk"] / chains
    bound = 1 + 0.5 * stats.chi2.ppf(0.999, chains - 1) / per_chain
    assert diag["max_r_hat"] < bound
    assert diag["divergences"] == 0
    for group in ("posterior", "posterior_predictive", "log_likelihood", "observed_data"):
        assert group in run_load.children
    ll = run_load["log_likelihood"]
    assert {"tip", "marker", "obstacle_marker", "collapse"} <= set(ll.data_vars)
    attrs = run_load.attrs
    assert json.loads(attrs["settings"])["collapse_law"] == "load"
    assert attrs["data_sha256"] == load_default().attrs["sha256"]
    assert attrs["created_utc"].endswith("+00:00")


@pytest.mark.slow
def test_posterior_predictive_covers_the_tip_deflections(run_load):
    # 90 % predictive intervals should hold about 90 % of the observations: with n of
    # them, a calibrated model gives a fraction within 0.9 +- 3 sqrt(0.09 / n).
    rep = run_load["posterior_predictive"]["tip"].values.reshape(
        -1, run_load["observed_data"]["tip"].size
    )
    obs = run_load["observed_data"]["tip"].values
    lo, hi = np.quantile(rep, [0.05, 0.95], axis=0)
    inside = np.mean((obs >= lo) & (obs <= hi))
    assert abs(inside - 0.9) < 3 * np.sqrt(0.09 / obs.size)


@pytest.mark.slow
def test_displacement_law_recovers_the_everted_ldpe_threshold(run_pair):
    truth = default_truth()["collapse"]["LDPE"]["everted"]["displacement_threshold"]
    post = run_pair["displacement"]["posterior"]["displacement_threshold"]
    assert (
        _z(post.sel(material="LDPE", threshold_construction="everted"), truth["realized_mean"])
        < Z_TOL
    )
    diag = fit.diagnostics(run_pair["displacement"])
    assert diag["divergences"] == 0
    assert diag["max_r_hat"] < 1.02


@pytest.mark.slow
def test_per_group_comparison_adds_up_to_the_total(run_pair):
    rows = compare_by_group(run_pair)
    groups = {(r["material"], r["construction"]) for r in rows}
    assert groups == {(m, c) for m in ("LDPE", "nylon") for c in ("everted", "straight")}
    assert sum(r["n"] for r in rows) == run_pair["load"]["log_likelihood"].sizes["collapse_obs"]
    # the groups partition the observations, so their elpd add up to ArviZ's totals
    total = fit.compare(run_pair)["elpd_loo"]
    for law in ("load", "displacement"):
        assert sum(r["elpd"][law] for r in rows) == pytest.approx(total[law], rel=1e-9)
    for r in rows:
        assert r["diff"] == pytest.approx(r["elpd"]["load"] - r["elpd"]["displacement"])
        assert r["se"] > 0
        assert r["better"] in (None, "load", "displacement")


def test_per_group_comparison_needs_two_runs_of_the_same_data():
    with pytest.raises(ValueError, match="exactly two runs, got 1"):
        compare_by_group({"load": xr.DataTree()})
    a, b = xr.DataTree(), xr.DataTree()
    a.attrs["data_sha256"], b.attrs["data_sha256"] = "0" * 64, "1" * 64
    with pytest.raises(ValueError, match="fitted to different data"):
        compare_by_group({"a": a, "b": b})


@pytest.mark.slow
def test_compare_ranks_the_collapse_laws(run_pair):
    result = fit.compare(run_pair)
    assert set(result["ranking"]) == {"load", "displacement"}
    assert result["elpd_diff"][result["ranking"][0]] == 0.0
    assert result["elpd_diff"][result["ranking"][1]] <= 0.0  # each run minus the best
    assert abs(sum(result["weight"].values()) - 1.0) < 1e-9
    assert all(np.isfinite(v) for v in result["dse"].values())


@pytest.mark.slow
def test_save_and_load_round_trip(run_pair, sweeps, tmp_path):
    run = run_pair["load"]
    path = fit.save_run(run, tmp_path / "run.nc")
    back = fit.load_run(path, sweeps)
    np.testing.assert_array_equal(
        back["posterior"]["modulus"].values, run["posterior"]["modulus"].values
    )
    assert fit.run_settings(back) == Settings("load")
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]  # no temporary left behind
    other = sweeps.copy()
    other.attrs = {**sweeps.attrs, "sha256": "0" * 64}
    with pytest.raises(fit.RunError, match="fitted to data with SHA-256"):
        fit.load_run(path, other)


@pytest.mark.slow
def test_an_interrupted_save_keeps_the_old_run(run_pair, tmp_path, monkeypatch):
    path = fit.save_run(run_pair["load"], tmp_path / "run.nc")
    before = path.read_bytes()

    def boom(self, target, **kwargs):
        with open(target, "wb") as fh:
            fh.write(b"half a file")
        raise KeyboardInterrupt

    monkeypatch.setattr(xr.DataTree, "to_netcdf", boom)
    with pytest.raises(KeyboardInterrupt):
        fit.save_run(run_pair["load"], path)
    assert path.read_bytes() == before  # the existing file untouched (nothing regenerated)
    assert [p.name for p in tmp_path.iterdir()] == ["run.nc"]


def test_load_run_rejects_what_is_not_a_run(tmp_path):
    with pytest.raises(fit.RunError, match="no such run file"):
        fit.load_run(tmp_path / "missing.nc")
    bad = tmp_path / "bad.nc"
    bad.write_text("not netcdf")
    with pytest.raises(fit.RunError, match="not a readable run file"):
        fit.load_run(bad)
    other = tmp_path / "other.nc"
    xr.DataTree(xr.Dataset({"x": ("a", [1.0])})).to_netcdf(other, engine="h5netcdf")
    with pytest.raises(fit.RunError, match="schema None, expected"):
        fit.load_run(other)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"draws": 0}, "draws must be an integer >= 1"),
        ({"chains": 1.5}, "chains must be an integer >= 1"),
        ({"tune": -1}, "tune must be an integer >= 0"),
        ({"sampler": "emcee"}, "sampler must be one of"),
    ],
)
def test_calibrate_rejects_bad_arguments(ds, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit.calibrate(ds, **kwargs)


def test_compare_needs_two_runs():
    with pytest.raises(ValueError, match="at least two runs"):
        fit.compare({"a": None})


@pytest.mark.slow
def test_posterior_predictive_checks(run_load):
    from evertcal.calib import ppc

    cov = ppc.deflection_coverage(run_load)
    assert set(cov) == {"tip", "marker", "obstacle_marker"}
    for row in cov.values():
        # binomial bounds: a calibrated model's coverage within 3 sd of nominal
        for prob in (0.5, 0.9):
            sd = np.sqrt(prob * (1 - prob) / row["n"])
            assert abs(row[f"coverage{int(prob * 100)}"] - prob) < 3 * sd + 0.02
    pit = ppc.collapse_pit(run_load)
    assert np.all((0 <= pit["lo"]) & (pit["lo"] <= pit["hi"]) & (pit["hi"] <= 1))
    assert np.all((pit["lo"] <= pit["pit"]) & (pit["pit"] <= pit["hi"]))
    assert 0 <= pit["ks_pvalue"] <= 1
    held = ppc.held_out_pit(run_load, "tip")
    assert held["pit"].shape == (run_load["observed_data"]["tip"].size,)
    assert np.all((held["pit"] >= 0) & (held["pit"] <= 1))
    # the generator's noise is the model's: the held-out PIT is uniform (0.1 % level)
    assert held["ks_pvalue"] > 1e-3


def test_loading_sees_a_run_saved_again_to_the_same_path(tmp_path):
    def tiny(value):
        tree = xr.DataTree.from_dict(
            {"posterior": xr.Dataset({"modulus": (("chain", "draw"), [[value]])})}
        )
        tree.attrs.update(
            schema=fit.SCHEMA,
            settings=json.dumps(Settings().to_dict()),
            evertcal_version="test",
            created_utc="2026-01-01T00:00:00+00:00",
        )
        return tree

    path = tmp_path / "run.nc"
    fit.save_run(tiny(1.0), path)
    assert fit.load_run(path)["posterior"]["modulus"].values.item() == 1.0
    # a second run to the same path must be read back, not the first from a cache
    fit.save_run(tiny(2.0), path)
    assert fit.load_run(path)["posterior"]["modulus"].values.item() == 2.0
