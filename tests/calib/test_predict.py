"""Predictions from a run: collapse probability, deflection bands and allowables.

Most tests use a run built by hand: posterior draws with known values and the coordinates,
attributes and calibration data of a real run, so every expected number can be computed
independently here (scipy.stats.norm, evertcal.forward.tip_deflection, scipy brentq). One
slow test fits a small real run. The ``predict`` and ``allowable`` commands are tested in
tests/cli/test_predict_cli.py.
"""

import json
import math
import tracemalloc

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy import optimize, stats

from evertcal import forward
from evertcal.calib import fit, kernels
from evertcal.calib import predict as pr
from evertcal.calib.model import Settings
from evertcal.testing import hand_run

MATERIALS = ["LDPE", "nylon"]
CONSTRUCTIONS = ["everted", "straight"]
R, T = 0.0127, 50.8e-6  # the seed's tube radius and LDPE wall thickness, m
G0 = 9.80665  # standard gravity: "15.8g" as a load
# Agreement with the independent scipy/forward computation: the two round z and the
# deflection prefactor in a different order (a few ulps), which the normal CDF's tail
# amplifies by up to |z| phi(z) / Phi(z) (about 40 at z = -38, the deepest tail here).
RTOL = 1e-12
# P(collapse) at the solved allowable: the bisection brackets x to 4e-16 relative, and P
# moves by at most a few times that per relative change of x at these conditions.
ALPHA_RTOL = 1e-9
# The per-draw allowables against scipy's brentq at xtol 1e-15 relative.
BRENTQ_RTOL = 1e-10


@pytest.fixture(scope="module")
def runs():
    return {law: hand_run(law) for law in ("load", "displacement")}


def draws_of(run, name, **sel):
    """Independent flattening: chain-major, as ``stack(sample=("chain", "draw"))``."""
    da = run["posterior"][name]
    if sel:
        da = da.sel(sel)
    return da.stack(sample=("chain", "draw")).values


def smoothmax1(f):
    # the model's smoothmax(1, f), written out: 1 + 0.005 log(1 + exp((f - 1) / 0.005))
    return 1.0 + 0.005 * np.log1p(np.exp((f - 1.0) / 0.005))


def reference(run, m, c, load, length, pressure, radius, thickness):
    """P and y per draw (rows) and condition (columns), from scipy and the forward model."""
    law = fit.run_settings(run)
    post = run["posterior"]
    E = draws_of(run, "modulus", material=m)
    by_threshold = (
        "displacement_threshold" in post
        and c in post["displacement_threshold"]["threshold_construction"].values
    )
    if by_threshold:  # a threshold tube has no collapse factor: it wrinkles at scale 1
        s = np.ones(E.size)
    else:
        dim = (
            "construction"
            if "construction" in post["collapse_factor"].dims
            else "factor_construction"
        )
        f = draws_of(run, "collapse_factor", material=m, **{dim: c})
        s = smoothmax1(f)
    rows_p, rows_y = [], []
    for i in range(E.size):
        y = forward.tip_deflection(load, length, pressure * s[i], radius, thickness, E[i])
        if not by_threshold:
            cs = draws_of(run, "collapse_scatter")[i]
            with np.errstate(divide="ignore"):
                z = (np.log(load * length / (np.pi * pressure * radius**3)) - np.log(f[i])) / cs
            p = stats.norm.cdf(z)
        else:
            d = draws_of(run, "displacement_threshold", material=m, threshold_construction=c)[i]
            # a new tube's own threshold and its own modulus: y_new / d_new is log-normal
            # with sd sqrt(threshold_scatter^2 + resolution^2 + modulus_scatter^2)
            sd_e = (
                draws_of(run, "specimen_modulus_scatter")[i]
                if "specimen_modulus_scatter" in post
                else 0.0
            )
            spread = math.sqrt(
                draws_of(run, "threshold_scatter")[i] ** 2 + law.threshold_resolution**2 + sd_e**2
            )
            with np.errstate(divide="ignore"):
                p = np.where(np.isinf(y), 1.0, stats.norm.cdf((np.log(y) - np.log(d)) / spread))
        rows_p.append(p)
        rows_y.append(y)
    return np.array(rows_p), np.array(rows_y)


LOADS = np.array([0.0, 1e-4, 0.02, 0.08, 0.12, 0.15, 0.17, 0.19, 0.3])  # N; 0.3 N is past the hinge
COND = {"length": 0.357, "pressure": 10.34e3, "radius": R, "thickness": T}


def table(m="LDPE", c="everted", **over):
    base = {"material": m, "construction": c, "load": LOADS, **COND}
    base.update(over)
    return base


# --------------------------------------------------------------------------- posterior_parameters


def test_posterior_parameters_are_the_flattened_draws(runs):
    run = runs["load"]
    p = pr.posterior_parameters(run, "nylon", "straight")
    np.testing.assert_array_equal(p["modulus"], draws_of(run, "modulus", material="nylon"))
    f = draws_of(run, "collapse_factor", material="nylon", construction="straight")
    np.testing.assert_array_equal(p["collapse_factor"], f)
    np.testing.assert_allclose(p["wrinkle_scale"], smoothmax1(f), rtol=1e-15)
    np.testing.assert_array_equal(p["collapse_scatter"], draws_of(run, "collapse_scatter"))
    np.testing.assert_array_equal(p["modulus_scatter"], draws_of(run, "specimen_modulus_scatter"))
    assert p["collapse_law"] == "load"
    assert p["law"] == "comer"
    assert "displacement_threshold" not in p


def test_posterior_parameters_of_a_threshold_group(runs):
    run = runs["displacement"]
    p = pr.posterior_parameters(run, "nylon", "everted")
    assert p["collapse_law"] == "displacement"
    d = draws_of(run, "displacement_threshold", material="nylon", threshold_construction="everted")
    np.testing.assert_array_equal(p["displacement_threshold"], d)
    # resolution 0.05: the run's settings (the Settings default)
    spread = np.sqrt(draws_of(run, "threshold_scatter") ** 2 + 0.05**2)
    np.testing.assert_allclose(p["threshold_spread"], spread, rtol=1e-15)
    # a new tube's modulus scatter widens its collapse law (its deflection scales as 1 / E)
    sd_e = draws_of(run, "specimen_modulus_scatter")
    np.testing.assert_allclose(p["collapse_spread"], np.hypot(spread, sd_e), rtol=1e-15)
    # no collapse factor, and the plain wrinkling law
    assert "collapse_factor" not in p and "collapse_scatter" not in p
    np.testing.assert_array_equal(p["wrinkle_scale"], np.ones(d.size))


def test_only_the_threshold_constructions_collapse_at_a_displacement():
    # the model defines the threshold over the constructions it governs (everted by
    # default, calib/model.py); the others keep the load law, in prediction too
    run = hand_run("displacement")
    thr = run["posterior"]["displacement_threshold"].rename(threshold_construction="construction")
    everted = pr.posterior_parameters(run, "nylon", "everted")
    straight = pr.posterior_parameters(run, "nylon", "straight")
    assert pr.group_collapse_law(run, "everted") == everted["collapse_law"] == "displacement"
    assert pr.group_collapse_law(run, "straight") == straight["collapse_law"] == "load"
    np.testing.assert_array_equal(
        everted["displacement_threshold"], thr.sel(material="nylon").values.ravel()
    )
    assert "displacement_threshold" not in straight
    # the straight tube's probability is the load law's: Phi(log(m / f) / scatter)
    q, length, p, r = 0.2, 0.36, 1e4, 0.0127
    prob, _ = pr.evaluate(straight, q, length, p, r, 120e-6)
    m = q * length / (np.pi * p * r**3)
    want = stats.norm.cdf(np.log(m / straight["collapse_factor"]) / straight["collapse_scatter"])
    np.testing.assert_allclose(prob, want, rtol=1e-12)


def test_posterior_parameters_without_specimen_scatter():
    p = pr.posterior_parameters(hand_run(specimen_scatter=False), "LDPE", "everted")
    np.testing.assert_array_equal(p["modulus_scatter"], np.zeros(200))


def test_max_draws_is_a_deterministic_subset(runs):
    run = runs["load"]
    full = pr.posterior_parameters(run, "LDPE", "everted")["modulus"]
    a = pr.posterior_parameters(run, "LDPE", "everted", max_draws=50)["modulus"]
    b = pr.posterior_parameters(run, "LDPE", "everted", max_draws=50)["modulus"]
    c = pr.posterior_parameters(run, "LDPE", "everted", max_draws=50, seed=7)["modulus"]
    assert a.size == 50
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.isin(a, full).all()
    assert np.unique(a).size == 50  # without replacement
    keep = np.flatnonzero(np.isin(full, a))
    np.testing.assert_array_equal(full[keep], a)  # in sampling order
    every = pr.posterior_parameters(run, "LDPE", "everted", max_draws=10_000)["modulus"]
    np.testing.assert_array_equal(every, full)


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_max_draws_must_be_a_positive_integer(runs, bad):
    with pytest.raises(ValueError, match="max_draws must be an integer >= 1"):
        pr.posterior_parameters(runs["load"], "LDPE", "everted", max_draws=bad)


def test_unknown_group_raises_naming_the_runs_values(runs):
    with pytest.raises(
        ValueError, match=r"material 'PVC' is not in the run; .*\['LDPE', 'nylon'\]"
    ):
        pr.posterior_parameters(runs["load"], "PVC", "everted")
    with pytest.raises(ValueError, match=r"construction 'woven' .*\['everted', 'straight'\]"):
        pr.posterior_parameters(runs["load"], "LDPE", "woven")


def test_a_run_must_be_a_datatree(runs):
    with pytest.raises(TypeError, match=r"run must be an xarray\.DataTree"):
        pr.posterior_parameters(runs["load"]["posterior"].to_dataset(), "LDPE", "everted")


# --------------------------------------------------------------------------- evaluate


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
@pytest.mark.parametrize(("m", "c"), [("LDPE", "everted"), ("nylon", "straight")])
def test_evaluate_matches_scipy_and_the_forward_model(runs, collapse_law, m, c):
    run = runs[collapse_law]
    params = pr.posterior_parameters(run, m, c)
    t = T if m == "LDPE" else 120e-6
    prob, y = pr.evaluate(params, LOADS, 0.357, 10.34e3, R, t)
    want_p, want_y = reference(run, m, c, LOADS, 0.357, 10.34e3, R, t)
    assert prob.shape == y.shape == (200, LOADS.size)
    np.testing.assert_allclose(prob, want_p, rtol=RTOL, atol=0)
    np.testing.assert_allclose(y, want_y, rtol=RTOL, atol=0)
    assert not np.isnan(prob).any() and not np.isnan(y).any()
    assert (prob[:, 0] == 0).all() and (y[:, 0] == 0).all()  # no load
    assert np.isinf(y[:, -1]).all()  # past every draw's hinge
    if params["collapse_law"] == "displacement":
        assert (prob[:, -1] == 1).all()  # the hinge is a collapse


def test_evaluate_broadcasts_conditions_after_the_draw_axis(runs):
    params = pr.posterior_parameters(runs["load"], "LDPE", "everted")
    load = np.array([0.05, 0.1, 0.15])[:, None]
    length = np.array([0.25, 0.3, 0.33, 0.357])[None, :]
    prob, y = pr.evaluate(params, load, length, 10.34e3, R, T)
    assert prob.shape == y.shape == (200, 3, 4)
    p1, y1 = pr.evaluate(params, 0.1, 0.33, 10.34e3, R, T)
    assert p1.shape == (200,)
    np.testing.assert_array_equal(prob[:, 1, 2], p1)
    np.testing.assert_array_equal(y[:, 1, 2], y1)


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("load", -0.1, r"load must be >= 0 N, got -0.1"),
        ("load", np.nan, r"load must be finite"),
        ("length", 0.0, r"length must be finite and > 0 m, got 0.0"),
        ("pressure", -3.0, r"pressure must be finite and > 0 Pa, got -3.0"),
        ("radius", np.inf, r"radius must be finite and > 0 m"),
        ("thickness", np.nan, r"thickness must be finite and > 0 m"),
    ],
)
def test_evaluate_rejects_invalid_conditions(runs, name, value, match):
    params = pr.posterior_parameters(runs["load"], "LDPE", "everted")
    args = {"load": 0.1, **COND, name: value}
    with pytest.raises(ValueError, match=match):
        pr.evaluate(params, *(args[k] for k in pr.CONDITIONS))


# --------------------------------------------------------------------------- predict


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_predict_summarises_the_draws(runs, collapse_law):
    run = runs[collapse_law]
    ds = pr.predict(run, table())
    want_p, want_y = reference(run, "LDPE", "everted", LOADS, **COND)
    assert ds["collapse_probability"].dims == ("condition", "stat")
    assert list(ds["stat"].values) == ["mean", "q05", "q95"]
    cp = ds["collapse_probability"]
    np.testing.assert_allclose(cp.sel(stat="mean"), want_p.mean(axis=0), rtol=RTOL, atol=0)
    np.testing.assert_allclose(
        cp.sel(stat=["q05", "q95"]).T, np.quantile(want_p, [0.05, 0.95], axis=0), rtol=RTOL, atol=0
    )
    finite = np.isfinite(want_y).all(axis=0)
    td = ds["tip_deflection"]
    np.testing.assert_allclose(
        td.sel(stat="mean")[finite], want_y[:, finite].mean(axis=0), rtol=RTOL, atol=0
    )
    np.testing.assert_allclose(
        td.sel(stat=["q05", "q95"])[finite].T,
        np.quantile(want_y[:, finite], [0.05, 0.95], axis=0),
        rtol=RTOL,
        atol=0,
    )
    assert np.isinf(td.values[~finite]).all()  # every draw past its hinge at 0.3 N
    assert ds["tip_deflection"].attrs["units"] == "m"
    assert ds["collapse_probability"].attrs["units"] == "1"
    assert ds["load"].attrs["units"] == "N"
    np.testing.assert_array_equal(ds["load"], LOADS)
    assert (ds["material"] == "LDPE").all()
    assert ds.attrs["collapse_law"] == collapse_law
    assert json.loads(ds.attrs["draws"]) == {"LDPE/everted": 200}


def test_deflection_quantiles_keep_a_partial_hinge_infinite(runs):
    # Q = 0.19 N: xi_L = 3.1 at p s with s ~ 1, so some draws reach the hinge and some not
    run = runs["load"]
    params = pr.posterior_parameters(run, "LDPE", "straight")
    q = 0.9999 * np.pi * 10.34e3 * R**3 / 0.357 * np.median(params["wrinkle_scale"])
    _, y = pr.evaluate(
        params, q, **{k: COND[k] for k in ("length", "pressure", "radius", "thickness")}
    )
    hinge = np.isinf(y).mean()
    assert 0.1 < hinge < 0.9  # the case under test
    ds = pr.predict(run, table(c="straight", load=q))
    td = ds["tip_deflection"].values[0]
    assert np.isinf(td[0])  # the mean: some draws are infinite
    assert np.isinf(td[2])  # q95: more than 5 % are
    finite = np.sort(y[np.isfinite(y)])
    assert td[1] == pytest.approx(np.quantile(finite, 0.05 / (1 - hinge)), rel=0.05)


def test_predict_accepts_frames_dicts_and_datasets(runs):
    run = runs["load"]
    cols = table()
    want = pr.predict(run, cols)
    frame = pd.DataFrame({k: np.broadcast_to(v, LOADS.shape) for k, v in cols.items()})
    dset = xr.Dataset({k: ("condition", np.broadcast_to(v, LOADS.shape)) for k, v in cols.items()})
    for other in (frame, dset):
        got = pr.predict(run, other)
        for name in ("collapse_probability", "tip_deflection"):
            np.testing.assert_array_equal(got[name], want[name])


def test_chunks_and_threads_do_not_change_the_numbers(runs):
    run = runs["displacement"]
    rng = np.random.default_rng(5)
    n = 257
    cols = table(load=rng.uniform(0, 0.2, n), length=rng.uniform(0.25, 0.36, n))
    want = pr.predict(run, cols, chunk_size=n, workers=1)
    for kw in ({"chunk_size": 1, "workers": 2}, {"chunk_size": 10}, {}):
        got = pr.predict(run, cols, **kw)
        for name in ("collapse_probability", "tip_deflection"):
            np.testing.assert_array_equal(got[name], want[name])


def test_groups_are_predicted_with_their_own_draws(runs):
    run = runs["load"]
    mixed = {
        "material": ["LDPE", "nylon", "LDPE", "nylon"],
        "construction": ["everted", "straight", "straight", "everted"],
        "load": [0.1, 0.12, 0.14, 0.16],
        **COND,
    }
    ds = pr.predict(run, mixed)
    for i in range(4):
        one = pr.predict(run, {k: (v[i] if isinstance(v, list) else v) for k, v in mixed.items()})
        for name in ("collapse_probability", "tip_deflection"):
            np.testing.assert_array_equal(ds[name].values[i], one[name].values[0])
    assert len(json.loads(ds.attrs["draws"])) == 4


def test_predict_names_the_law_of_each_condition():
    run = hand_run("displacement")
    cols = {"material": "nylon", "construction": ["everted", "straight"], "load": 0.1, **COND}
    cols["thickness"] = 120e-6
    ds = pr.predict(run, cols)
    assert list(ds["collapse_law"].values) == ["displacement", "load"]
    assert ds.attrs["collapse_law"] == "displacement"  # the run's
    straight = pr.posterior_parameters(run, "nylon", "straight")
    prob, _ = pr.evaluate(straight, 0.1, 0.357, 10.34e3, R, 120e-6)
    assert ds["collapse_probability"].values[1, 0] == pytest.approx(prob.mean(), rel=RTOL)


def test_max_draws_in_predict(runs):
    ds = pr.predict(runs["load"], table(), max_draws=30)
    assert json.loads(ds.attrs["draws"]) == {"LDPE/everted": 30}
    params = pr.posterior_parameters(runs["load"], "LDPE", "everted", max_draws=30)
    prob, _ = pr.evaluate(params, LOADS, **COND)
    np.testing.assert_allclose(ds["collapse_probability"].sel(stat="mean"), prob.mean(axis=0))


def test_extrapolation_is_flagged_with_a_reason(runs):
    # LDPE/everted rows span loads 0.04-0.2 N, lengths 0.25-0.36 m, pressures 7-28 kPa
    cols = {
        "material": "LDPE",
        "construction": "everted",
        "load": [0.0, 0.1, 0.1, 0.1, 0.21, 0.1],
        "length": [0.3, 0.3, 0.9, 0.3, 0.3, 0.23],
        "pressure": [1e4, 1e4, 1e4, 40e3, 1e4, 1e4],
        "radius": R,
        "thickness": T,
    }
    ds = pr.predict(runs["load"], cols)
    flags = ds["extrapolation"].values
    reasons = ds["extrapolation_reason"].values
    # no load, inside, too long, too much pressure, load within the 10 % margin, length within
    np.testing.assert_array_equal(flags, [False, False, True, True, False, False])
    assert reasons[0] == reasons[1] == reasons[4] == reasons[5] == ""
    assert reasons[2].startswith("length 0.9 m is above the calibrated 0.25 m to 0.36 m of LDPE")
    assert "pressure 4e+04 Pa is above" in reasons[3]


def test_a_run_without_data_flags_everything():
    ds = pr.predict(hand_run(data=False), table())
    assert ds["extrapolation"].all()
    assert "range is unknown" in str(ds["extrapolation_reason"].values[0])


def test_pairs_not_in_the_run_are_never_answered(runs):
    with pytest.raises(ValueError, match=r"material 'PVC' is not in the run"):
        pr.predict(runs["load"], table(m=np.array(["LDPE"] * 8 + ["PVC"])))
    run = hand_run(pairs=[("LDPE", "everted"), ("nylon", "everted")])
    with pytest.raises(ValueError, match=r"\('LDPE', 'straight'\) has no calibration data"):
        pr.predict(run, table(c="straight"))


@pytest.mark.parametrize(
    ("over", "error", "match"),
    [
        ({"pressure": -1.0}, ValueError, r"pressure must be finite and > 0 Pa, got -1.0"),
        ({"load": [0.1, -0.2]}, ValueError, r"load must be >= 0 N"),
        ({"length": [0.3, 0.3, 0.3]}, ValueError, r"columns of different lengths"),
        ({"radius": [[R]]}, ValueError, r"conditions\['radius'\] must be 1-D"),
        ({"material": 3}, TypeError, r"conditions\['material'\] must hold strings"),
        ({"load": ["heavy", "light"]}, TypeError, r"load must be a real number"),
    ],
)
def test_bad_conditions_raise(runs, over, error, match):
    cols = table(load=[0.1, 0.2])
    cols.update(over)
    with pytest.raises(error, match=match):
        pr.predict(runs["load"], cols)


def test_missing_columns_and_wrong_types_raise(runs):
    cols = table()
    del cols["thickness"]
    with pytest.raises(ValueError, match=r"conditions lack \['thickness'\]"):
        pr.predict(runs["load"], cols)
    with pytest.raises(TypeError, match="conditions must be a pandas DataFrame"):
        pr.predict(runs["load"], [1, 2, 3])
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="chunk_size must be an integer >= 1"):
            pr.predict(runs["load"], table(), chunk_size=bad)
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        pr.predict(runs["load"], table(), workers=0)


# --------------------------------------------------------------------------- summaries


def test_compiled_quantiles_equal_numpys_with_ties_and_infinities():
    rng = np.random.default_rng(3)
    for n, c in ((4000, 70), (1, 5), (2, 5), (601, 9), (5000, 3), (37, 11)):
        x = np.round(rng.normal(size=(n, c)), 1)  # ties
        x[rng.random((n, c)) < 0.1] = np.inf
        mean, quant = kernels.summarise(x)
        # numpy's linear method, on a copy where +inf is a huge finite stand-in (numpy
        # interpolates inf - inf to NaN); the interval between two infinities is inf
        big = np.where(np.isinf(x), 1e300, x)
        want = np.quantile(big, [0.05, 0.95], axis=0)
        want[want >= 1e299] = np.inf
        np.testing.assert_allclose(quant, want, rtol=1e-15, atol=0)
        np.testing.assert_allclose(mean, x.mean(axis=0), rtol=1e-13)


def test_numpy_fallback_of_the_summaries_agrees(monkeypatch):
    rng = np.random.default_rng(4)
    x = rng.lognormal(size=(3001, 40))
    x[rng.random(x.shape) < 0.07] = np.inf
    want = kernels.summarise(x)
    monkeypatch.setattr(kernels, "_numba", None)
    got = kernels.summarise(x)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_allclose(got[0], want[0], rtol=1e-13)


# --------------------------------------------------------------------------- allowable

GIVEN = {
    "load": {"length": 0.357, "pressure": 10.34e3},
    "length": {"load": 0.12, "pressure": 10.34e3},
    "pressure": {"load": 0.12, "length": 0.357},
}


def group_draws(run, m="LDPE", c="everted"):
    """The draws the reference needs, flattened once (xarray selection is slow per call)."""
    settings = fit.run_settings(run)
    out = {"law": settings.collapse_law, "E": draws_of(run, "modulus", material=m)}
    if settings.collapse_law == "displacement":  # everted: a threshold, no collapse factor
        out["f"] = np.ones(out["E"].size)  # smoothmax(1, f) = 1: the plain wrinkling law
        out["d"] = draws_of(run, "displacement_threshold", material=m, threshold_construction=c)
        # a new tube: its threshold's spread and its modulus scatter
        out["spread"] = np.sqrt(
            draws_of(run, "threshold_scatter") ** 2
            + settings.threshold_resolution**2
            + draws_of(run, "specimen_modulus_scatter") ** 2
        )
    else:
        out["f"] = draws_of(run, "collapse_factor", material=m, construction=c)
        out["cs"] = draws_of(run, "collapse_scatter")
    return out


def p_one(g, i, load, length, pressure):
    """P_draw for draw i at one condition: scipy's normal CDF and the forward model."""
    f = g["f"][i]
    scale = 1.0 if g["law"] == "displacement" else smoothmax1(f)
    y = float(forward.tip_deflection(load, length, pressure * scale, R, T, g["E"][i]))
    if g["law"] == "load":
        z = (math.log(load * length / (math.pi * pressure * R**3)) - math.log(f)) / g["cs"][i]
        return float(stats.norm.cdf(z))
    if math.isinf(y):
        return 1.0
    return float(stats.norm.cdf((math.log(y) - math.log(g["d"][i])) / g["spread"][i]))


def per_draw_brentq(run, solve_for, alpha, given):
    """Each draw's P_draw(x) = alpha by brentq on the independent reference P.

    +inf where P_draw stays above alpha however far x goes (a pressure, whose deflection
    tends to the unwrinkled one: 1 GPa is far into that regime here).
    """
    g = group_draws(run)
    out = []
    for i in range(g["E"].size):

        def f(logx, i=i):
            args = {**given, solve_for: math.exp(logx)}
            return p_one(g, i, args["load"], args["length"], args["pressure"]) - alpha

        a, b = math.log(1e-3), math.log(1e9)
        if solve_for == "pressure" and f(b) > 0:
            out.append(np.inf)
            continue
        out.append(math.exp(optimize.brentq(f, a, b, xtol=1e-15, rtol=1e-15)))
    return np.array(out)


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
@pytest.mark.parametrize("solve_for", ["load", "length", "pressure"])
def test_allowable_meets_alpha_and_its_band_matches_brentq(collapse_law, solve_for):
    run = hand_run(collapse_law, draws=40)
    alpha = 0.05
    ds = pr.allowable(
        run, "LDPE", "everted", solve_for, alpha=alpha, radius=R, thickness=T, **GIVEN[solve_for]
    )
    value, q05, q95 = ds[solve_for].values[0]
    assert ds[solve_for].attrs["units"] == pr.UNITS[solve_for]
    check = pr.predict(
        run,
        {
            "material": "LDPE",
            "construction": "everted",
            "radius": R,
            "thickness": T,
            **GIVEN[solve_for],
            solve_for: value,
        },
    )
    assert check["collapse_probability"].sel(stat="mean").item() == pytest.approx(
        alpha, rel=ALPHA_RTOL
    )
    per = per_draw_brentq(run, solve_for, alpha, GIVEN[solve_for])
    want = np.quantile(per, [0.05, 0.95])
    assert q05 == pytest.approx(want[0], rel=BRENTQ_RTOL)
    assert q95 == pytest.approx(want[1], rel=BRENTQ_RTOL)
    assert per.min() <= value <= per.max()


def test_load_law_per_draw_allowables_are_closed_form():
    # P_draw = alpha at Q L / (pi p R^3) = f exp(c Phi^-1(alpha)): the closed form, against
    # brentq on P_draw in the test above; here against the bisection of the mixture for
    # one draw (a one-draw run: the mixture is that draw)
    run = hand_run("load", chains=1, draws=1)
    f = draws_of(run, "collapse_factor", material="LDPE", construction="everted")[0]
    cs = draws_of(run, "collapse_scatter")[0]
    alpha = 0.01
    ds = pr.allowable(
        run, "LDPE", "everted", "load", alpha=alpha, radius=R, thickness=T, **GIVEN["load"]
    )
    closed = np.pi * 10.34e3 * R**3 * f * np.exp(cs * stats.norm.ppf(alpha)) / 0.357
    np.testing.assert_allclose(ds["load"].values[0], closed, rtol=1e-15)


def test_allowable_is_vectorised_over_condition_sets(runs):
    run = runs["displacement"]
    lengths = np.array([0.25, 0.3, 0.357])
    ds = pr.allowable(
        run, "LDPE", "everted", "load", length=lengths, pressure=10.34e3, radius=R, thickness=T
    )
    assert ds["load"].shape == (3, 3)
    for i, length in enumerate(lengths):
        one = pr.allowable(
            run, "LDPE", "everted", "load", length=length, pressure=10.34e3, radius=R, thickness=T
        )
        np.testing.assert_array_equal(ds["load"].values[i], one["load"].values[0])
    assert (np.diff(ds["load"].sel(stat="mean").values) < 0).all()  # longer tubes hold less


def test_no_pressure_is_enough_when_the_threshold_is_below_the_unwrinkled_deflection():
    # thresholds of 1 mm: a 0.12 N tip load on a 0.357 m LDPE tube deflects about 2.5 cm
    # even unwrinkled (Q L^3 / (3 pi E t R^3)), so P_draw > alpha at every pressure
    run = hand_run("displacement", threshold=(1e-3, 1e-3, 1e-3, 1e-3))
    ds = pr.allowable(
        run, "LDPE", "everted", "pressure", radius=R, thickness=T, **GIVEN["pressure"]
    )
    assert np.isinf(ds["pressure"].values[0]).all()


def test_pressure_band_with_some_draws_unreachable():
    # thresholds spread around the unwrinkled deflection: some draws need infinite pressure
    E = 204e6
    y0 = float(forward.tip_deflection(0.12, 0.357, 1e9, R, T, E))  # unwrinkled
    # log(d / y0) ~ log 1.3 +- 0.07 against 1.645 spread ~ 0.2: some 15 % of the draws
    # never get below alpha, while the mixture does (its limit is about 0.02)
    run = hand_run("displacement", threshold=(y0 * 1.3, 0.08, 0.05, 0.09), seed=3)
    ds = pr.allowable(
        run, "LDPE", "everted", "pressure", alpha=0.05, radius=R, thickness=T, **GIVEN["pressure"]
    )
    value, q05, q95 = ds["pressure"].values[0]
    assert np.isfinite(value) and np.isfinite(q05)
    assert np.isinf(q95)
    check = pr.predict(
        run,
        {
            "material": "LDPE",
            "construction": "everted",
            "load": 0.12,
            "length": 0.357,
            "pressure": value,
            "radius": R,
            "thickness": T,
        },
    )
    assert check["collapse_probability"].sel(stat="mean").item() == pytest.approx(
        0.05, rel=ALPHA_RTOL
    )


@pytest.mark.parametrize("alpha", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_alpha_outside_the_unit_interval_raises(runs, alpha):
    with pytest.raises(ValueError, match=r"alpha must lie in \(0, 1\)"):
        pr.allowable(
            runs["load"],
            "LDPE",
            "everted",
            "load",
            alpha=alpha,
            radius=R,
            thickness=T,
            **GIVEN["load"],
        )


def test_allowable_argument_errors(runs):
    run = runs["load"]
    with pytest.raises(TypeError, match="alpha must be a number"):
        pr.allowable(
            run, "LDPE", "everted", "load", alpha=True, radius=R, thickness=T, **GIVEN["load"]
        )
    with pytest.raises(ValueError, match=r"solve_for must be one of \('load', 'length', 'pres"):
        pr.allowable(run, "LDPE", "everted", "radius", radius=R, thickness=T, **GIVEN["load"])
    with pytest.raises(ValueError, match="load is solved for; do not give it"):
        pr.allowable(
            run, "LDPE", "everted", "load", load=0.1, radius=R, thickness=T, **GIVEN["load"]
        )
    with pytest.raises(ValueError, match="pressure is required when solving for load"):
        pr.allowable(run, "LDPE", "everted", "load", length=0.3, radius=R, thickness=T)
    with pytest.raises(ValueError, match="load must be > 0 N when solving for length"):
        pr.allowable(
            run, "LDPE", "everted", "length", load=0.0, pressure=1e4, radius=R, thickness=T
        )
    with pytest.raises(ValueError, match="material 'PVC' is not in the run"):
        pr.allowable(run, "PVC", "everted", "load", radius=R, thickness=T, **GIVEN["load"])
    with pytest.raises(ValueError, match="thickness must be finite and > 0 m"):
        pr.allowable(run, "LDPE", "everted", "load", radius=R, thickness=-T, **GIVEN["load"])


def test_allowable_flags_an_extrapolated_solution(runs):
    # at 0.25 m and 28 kPa the 5 % load (about 0.4 N) lies above the calibrated 0.04-0.2 N
    ds = pr.allowable(
        runs["load"], "LDPE", "everted", "load", length=0.25, pressure=28e3, radius=R, thickness=T
    )
    assert ds["load"].sel(stat="mean").item() > 0.22
    assert ds["extrapolation"].item()
    assert "load" in str(ds["extrapolation_reason"].item())


# --------------------------------------------------------------------------- scale


@pytest.mark.slow
def test_1e5_conditions_by_4000_draws_in_bounded_memory():
    run = hand_run("load", chains=4, draws=1000)
    n = 100_000
    rng = np.random.default_rng(0)
    cols = table(
        load=rng.uniform(0, 0.25, n),
        length=rng.uniform(0.25, 0.36, n),
        pressure=rng.uniform(7e3, 28e3, n),
    )
    tracemalloc.start()
    try:
        ds = pr.predict(run, cols)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # unchunked, the two draws x conditions arrays alone would take 2 x 3.2 GB
    assert peak < 300e6
    cp = ds["collapse_probability"].values
    assert cp.shape == (n, 3)
    assert ((cp >= 0) & (cp <= 1)).all()
    # spot check against the unchunked evaluation of a few conditions
    params = pr.posterior_parameters(run, "LDPE", "everted")
    pick = rng.choice(n, 5, replace=False)
    prob, _ = pr.evaluate(
        params, cols["load"][pick], cols["length"][pick], cols["pressure"][pick], R, T
    )
    np.testing.assert_allclose(cp[pick, 0], prob.mean(axis=0), rtol=RTOL)


@pytest.mark.slow
def test_on_a_real_short_fit(tmp_path):
    from evertcal.datasets import load_default

    ds = load_default()
    keep = np.isin(ds["scene"].values, ["load_sweep"]) & (ds["material"].values == "LDPE")
    sub = ds.isel(obs=np.flatnonzero(keep))
    sub.attrs = dict(ds.attrs)
    tree = fit.calibrate(
        sub, Settings("load"), draws=100, tune=150, chains=1, progress=False, sampler="pymc"
    )
    tree = fit.load_run(fit.save_run(tree, tmp_path / "run.nc"))
    params = pr.posterior_parameters(tree, "LDPE", "everted")
    assert params["modulus"].size == 100
    got = pr.allowable(
        tree, "LDPE", "everted", "load", length=0.357, pressure=10.34e3, radius=R, thickness=T
    )
    q = got["load"].sel(stat="mean").item()
    check = pr.predict(tree, table(load=q))
    assert check["collapse_probability"].sel(stat="mean").item() == pytest.approx(
        0.05, rel=ALPHA_RTOL
    )
    assert not check["extrapolation"].item()


# ------------------------------------------------------------------ a new tube, by brute force

MC_TUBES = 2000  # new tubes simulated per posterior draw
MC_SIGMAS = 4.5  # agreement within this many Monte Carlo standard errors


def brute_force_collapse(run, m, c, load, length, pressure, rng):
    """Fraction of simulated new tubes that collapse: every draw, MC_TUBES tubes each.

    Each new tube gets its own modulus (specimen_modulus_scatter) and its own collapse
    point (a factor under the load law, a displacement under the displacement law) and
    is simulated with evertcal.forward, independently of evertcal.calib.
    """
    settings = fit.run_settings(run)
    post = run["posterior"]
    E = draws_of(run, "modulus", material=m)[:, None]
    sd_e = draws_of(run, "specimen_modulus_scatter")[:, None]
    e_new = E * np.exp(sd_e * rng.standard_normal((E.size, MC_TUBES)))
    t = T if m == "LDPE" else 120e-6
    if settings.collapse_law == "displacement" and c in post["threshold_construction"].values:
        d = draws_of(run, "displacement_threshold", material=m, threshold_construction=c)
        spread = np.hypot(draws_of(run, "threshold_scatter"), settings.threshold_resolution)
        d_new = d[:, None] * np.exp(spread[:, None] * rng.standard_normal(e_new.shape))
        y_new = forward.tip_deflection(load, length, pressure, R, t, e_new)
        return float(np.mean(y_new >= d_new))
    dim = (
        "construction" if "construction" in post["collapse_factor"].dims else "factor_construction"
    )
    f = draws_of(run, "collapse_factor", material=m, **{dim: c})[:, None]
    cs = draws_of(run, "collapse_scatter")[:, None]
    f_new = f * np.exp(cs * rng.standard_normal(e_new.shape))
    return float(np.mean(load * length / (np.pi * pressure * R**3) >= f_new))


@pytest.mark.parametrize(
    ("collapse_law", "c"),
    [("load", "everted"), ("displacement", "everted"), ("displacement", "straight")],
)
def test_new_tube_collapse_probability_and_allowable_match_brute_force(runs, collapse_law, c):
    run = runs[collapse_law]
    rng = np.random.default_rng(11)
    given = {"length": 0.357, "pressure": 10.34e3}
    q = pr.allowable(run, "LDPE", c, "load", radius=R, thickness=T, **given)["load"]
    q = q.sel(stat="mean").item()
    n = run["posterior"].sizes["chain"] * run["posterior"].sizes["draw"] * MC_TUBES
    for load in (0.9 * q, q, 1.05 * q):
        want = brute_force_collapse(run, "LDPE", c, load, rng=rng, **given)
        got = pr.predict(run, table(c=c, load=load))["collapse_probability"]
        got = got.sel(stat="mean").item()
        se = math.sqrt(max(want * (1 - want), 1e-4) / n)
        assert abs(got - want) < MC_SIGMAS * se, (load, got, want, se)
    # at the allowable itself, the brute-force new tubes collapse with probability alpha
    want = brute_force_collapse(run, "LDPE", c, q, rng=rng, **given)
    assert abs(want - 0.05) < MC_SIGMAS * math.sqrt(0.05 * 0.95 / n)


# --------------------------------------------------------------------------- a loaded run


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
@pytest.mark.parametrize(("m", "c"), [("LDPE", "everted"), ("nylon", "straight")])
def test_predictor_predict_is_the_function_to_the_last_bit(runs, collapse_law, m, c):
    from evertcal.calib.predictor import Predictor

    run = runs[collapse_law]
    t = T if m == "LDPE" else 120e-6
    for max_draws in (None, 77):
        fast = Predictor(run, max_draws=max_draws)
        for load in (LOADS, 0.12, np.array([0.05, 0.4])):
            want = pr.predict(run, table(m, c, load=load, thickness=t), max_draws=max_draws)
            got = fast.predict(m, c, load, 0.357, 10.34e3, R, t)
            for name in ("collapse_probability", "tip_deflection", "extrapolation"):
                np.testing.assert_array_equal(got[name], want[name].values, err_msg=name)
            assert got["collapse_law"] == str(want["collapse_law"].values[0])
    with pytest.raises(ValueError, match="material 'PVC' is not in the run"):
        fast.predict("PVC", c, 0.1, 0.357, 10.34e3, R, t)
