"""The environment-interaction inverse: load, buckling, profile and pose from a tip displacement.

Most tests build a small run by hand (a DataTree with known posterior draws), so
every expected value is an independent computation with :mod:`evertcal.forward`
or an analytic limit. One slow test fits the bundled data and checks the loads
against the generator's hidden truth. The ``contact`` command is tested in
tests/cli/test_contact_cli.py.
"""

import doctest

import numpy as np
import pytest
import xarray as xr
from scipy import stats

from evertcal import forward
from evertcal.calib import contact as contact_module
from evertcal.calib import fit
from evertcal.calib.contact import contact, default_positions
from evertcal.datasets import default_truth, load_default
from evertcal.testing import KNOWN_SPECIMEN, known_run

# the seed's obstacle scene: L = 0.305 m, p = 10.34 kPa, LDPE tubes
L, P, R, T, E = 0.305, 10.34e3, 0.0127, 50.8e-6, 227e6
Q_MAX = np.pi * P * R**3 / L  # Q_max = pi p R^3 / L (seed eq. 7)
BEAM = {"material": "LDPE", "construction": "everted", "radius": R, "thickness": T}
EXACT = 1e-9  # relative: the inverse is one table evaluation, accurate to ~1e-14
ROUND = 1e-14  # relative: closed forms, up to the rounding of a mean over equal draws
SPECIMEN = KNOWN_SPECIMEN


def smoothmax1(f):
    # the model's wrinkle scale, written out again here: 1 + 0.005 softplus((f - 1) / 0.005)
    return 1.0 + 0.005 * np.logaddexp(0.0, (np.asarray(f, dtype=float) - 1.0) / 0.005)


def ev(ds, name, stat="mean"):
    return float(ds[name].sel(stat=stat))


# --- round trips -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("q", "cf"),
    [
        (0.05, 0.87),  # below wrinkling (Q < Q_max / 2)
        (0.15, 0.87),  # wrinkled
        (0.185, 0.87),  # just below the everted tube's collapse at 0.87 Q_max = 0.190 N
        (0.225, 1.05),  # straight: above Q_max(p), held through the wrinkle scale
    ],
)
def test_one_point_posterior_recovers_the_load_exactly(q, cf):
    s = smoothmax1(cf)
    d = float(forward.tip_deflection(q, L, P * s, R, T, E))
    ds = contact(known_run(E, cf), d, L, P, **BEAM, noise=0.0)
    for stat in ("mean", "q05", "q95"):
        assert ev(ds, "load", stat) == pytest.approx(q, rel=EXACT)
    assert ev(ds, "buckled_probability") == 0.0


def test_round_trip_at_the_median_modulus_lies_in_the_band():
    rng = np.random.default_rng(1)
    draws = E * np.exp(rng.normal(0.0, 0.05, size=400))
    q = 0.15
    d = float(forward.tip_deflection(q, L, P * smoothmax1(0.87), R, T, np.median(draws)))
    ds = contact(known_run(draws, n=400), d, L, P, **BEAM, specimen="typical")
    assert ev(ds, "load", "q05") < q < ev(ds, "load", "q95")


def test_below_wrinkling_the_band_is_the_modulus_band_times_the_classical_beam():
    # Q = 3 E I d / L^3 with I = pi R^3 t below wrinkling: linear in E, so the load's
    # quantiles are the modulus quantiles times 3 pi R^3 t d / L^3 (numpy's linear
    # quantile interpolation commutes with a linear map)
    rng = np.random.default_rng(2)
    draws = E * np.exp(rng.normal(0.0, 0.1, size=300))
    d = 0.008
    ds = contact(known_run(draws, n=300), d, L, P, **BEAM, specimen="typical", noise=0.0)
    k = 3 * np.pi * R**3 * T * d / L**3
    assert float(np.max(draws)) * k < 0.5 * Q_MAX  # every draw stays below wrinkling
    for stat, want in (
        ("mean", draws.mean()),
        ("q05", np.quantile(draws, 0.05)),
        ("q95", np.quantile(draws, 0.95)),
    ):
        assert ev(ds, "load", stat) == pytest.approx(k * want, rel=EXACT)


def test_profile_and_pose_are_the_forward_model_at_the_recovered_load():
    q, cf = 0.15, 0.87
    ps = P * smoothmax1(cf)
    d = float(forward.tip_deflection(q, L, ps, R, T, E))
    ds = contact(known_run(E, cf), d, L, P, **BEAM, noise=0.0)
    x = np.arange(13) * 0.0254  # the seed's markers every 2.54 cm from the tip, for 0.305 m
    np.testing.assert_allclose(ds["position"].values, x, rtol=0, atol=1e-15)
    want = forward.deflection_profile(x, q, L, ps, R, T, E)
    np.testing.assert_allclose(ds["profile"].sel(stat="mean").values, want, rtol=EXACT)
    tip = float(ds["profile"].sel(stat="mean", position=0.0))
    assert tip == pytest.approx(d, rel=EXACT)  # the tip is at the displacement
    pose = forward.tip_pose(q, L, ps, R, T, E)
    assert ev(ds, "tip_x") == L
    assert ev(ds, "tip_y") == pytest.approx(pose[1, 2], rel=EXACT)
    assert ev(ds, "tip_theta") == pytest.approx(np.arctan2(pose[1, 0], pose[0, 0]), rel=EXACT)
    assert ev(ds, "tip_slope") == pytest.approx(
        float(forward.tip_slope(q, L, ps, R, T, E)), rel=EXACT
    )


def test_given_positions_are_evaluated():
    x = np.array([0.0, 0.1, L])
    d = 0.02
    ds = contact(known_run(), d, L, P, **BEAM, noise=0.0, positions=x)
    q = float(forward.load_from_tip_deflection(d, L, P * smoothmax1(0.87), R, T, E))
    want = forward.deflection_profile(x, q, L, P * smoothmax1(0.87), R, T, E)
    np.testing.assert_allclose(ds["profile"].sel(stat="mean").values, want, rtol=EXACT)
    assert ds["profile"].sel(stat="mean").values[-1] == 0.0  # the clamped root


def test_examples_run():
    result = doctest.testmod(contact_module)
    assert result.attempted > 0 and result.failed == 0


def test_default_positions_follow_the_seed_markers():
    assert default_positions(0.305).tolist() == pytest.approx(np.arange(13) * 0.0254)
    assert default_positions(0.0254 * 3).size == 4  # the root itself, up to rounding


# --- buckling ----------------------------------------------------------------------------


def test_beyond_the_hinge_the_tube_is_a_straight_line_carrying_the_collapse_load():
    # eqs. 8-9 as printed have a finite maximum deflection; f = 1.5 makes the hinge come
    # first (s = smoothmax(1, 1.5) equals 1.5 to the last bit)
    run = known_run(E, 1.5, law="seed-eq8")
    d_max = float(forward.max_tip_deflection(L, 1.5 * P, T, E, law="seed-eq8"))
    d = 1.2 * d_max
    ds = contact(run, d, L, P, **BEAM, noise=0.0)
    assert ev(ds, "buckled_probability") == 1.0
    x = ds["position"].values
    np.testing.assert_allclose(ds["profile"].sel(stat="mean").values, d * (1 - x / L), rtol=ROUND)
    assert ev(ds, "tip_slope") == pytest.approx(d / L, rel=ROUND)
    assert ev(ds, "tip_theta") == pytest.approx(np.arctan(d / L), rel=ROUND)
    assert ev(ds, "tip_y") == pytest.approx(d, rel=ROUND)
    assert ev(ds, "load") == pytest.approx(float(forward.collapse_load(L, 1.5 * P, R)), rel=ROUND)


def test_an_everted_tube_buckles_at_its_collapse_factor_and_carries_that_load():
    # under eq. 1 the hinge is at infinity: the load law's f pi p R^3 decides
    d = float(forward.tip_deflection(0.9 * Q_MAX, L, P, R, T, E))
    ds = contact(known_run(E, 0.87), d, L, P, **BEAM, noise=0.0)
    assert ev(ds, "buckled_probability") == 1.0
    assert ev(ds, "load") == pytest.approx(0.87 * Q_MAX, rel=ROUND)


def test_straddling_the_hinge_buckles_the_fraction_of_draws_beyond_it():
    rng = np.random.default_rng(3)
    draws = E * np.exp(rng.normal(0.0, 0.1, size=200))
    d = float(forward.max_tip_deflection(L, 1.5 * P, T, np.median(draws), law="seed-eq8"))
    run = known_run(draws, 1.5, n=200, law="seed-eq8")
    ds = contact(run, d, L, P, **BEAM, noise=0.0, specimen="typical")
    # independently: a draw has buckled where d reaches its own maximum deflection
    want = np.mean(d >= forward.max_tip_deflection(L, 1.5 * P, T, draws, law="seed-eq8"))
    assert 0.0 < want < 1.0
    assert ev(ds, "buckled_probability") == want


def test_straddling_the_collapse_factor_buckles_the_fraction_of_draws_below_it():
    cf = np.linspace(0.80, 0.95, 200)
    d = float(forward.tip_deflection(0.87 * Q_MAX, L, P, R, T, E))
    ds = contact(known_run(E, cf, n=200), d, L, P, **BEAM, noise=0.0, specimen="typical")
    q = forward.load_from_tip_deflection(d, L, P * smoothmax1(cf), R, T, E)
    buckled = q >= cf * Q_MAX
    assert 0 < buckled.sum() < cf.size
    assert ev(ds, "buckled_probability") == buckled.mean()
    assert ev(ds, "load") == pytest.approx(np.where(buckled, cf * Q_MAX, q).mean(), rel=EXACT)


def test_displacement_law_buckles_at_the_threshold_and_carries_its_load():
    thr = np.linspace(0.030, 0.050, 100)
    d = 0.04
    run = known_run(E, 0.87, n=100, threshold=thr)
    ds = contact(run, d, L, P, **BEAM, noise=0.0, specimen="typical")
    s = smoothmax1(0.87)
    buckled = d >= thr
    q = np.where(
        buckled,
        forward.load_from_tip_deflection(thr, L, P * s, R, T, E),
        forward.load_from_tip_deflection(d, L, P * s, R, T, E),
    )
    assert 0 < buckled.sum() < thr.size
    assert ev(ds, "buckled_probability") == buckled.mean()
    assert ev(ds, "load") == pytest.approx(q.mean(), rel=EXACT)


def test_new_tube_buckles_with_the_population_probability():
    # one-point posterior, collapse scatter 0.03: a new tube's factor is lognormal, so it
    # buckles with probability Phi((log(Q(d) / Q_max) - log f) / 0.03)
    n, sc = 4000, 0.03
    d = float(forward.tip_deflection(0.87 * Q_MAX, L, P, R, T, E))
    ds = contact(known_run(E, 0.87, n=n, collapse_scatter=sc), d, L, P, **BEAM, noise=0.0)
    q = float(forward.load_from_tip_deflection(d, L, P * smoothmax1(0.87), R, T, E))
    want = stats.norm.cdf((np.log(q / Q_MAX) - np.log(0.87)) / sc)
    assert 0.2 < want < 0.8
    mc_sd = np.sqrt(want * (1 - want) / n)  # Monte Carlo sd of the fraction
    assert abs(ev(ds, "buckled_probability") - want) < 4 * mc_sd
    lo, hi = ev(ds, "buckled_probability", "q05"), ev(ds, "buckled_probability", "q95")
    assert lo < ev(ds, "buckled_probability") < hi


def test_new_tube_band_carries_the_specimen_modulus_scatter():
    # below wrinkling Q is proportional to E, so log Q of a new tube is Normal(log Q0, 0.1)
    n, sc, d = 4000, 0.1, 0.006
    ds = contact(known_run(E, n=n, modulus_scatter=sc), d, L, P, **BEAM, noise=0.0)
    q0 = 3 * np.pi * E * R**3 * T * d / L**3
    # standard error of an empirical 5 % quantile in units of sd: sqrt(.05 .95 / n) / phi(1.645)
    tol = 4 * np.sqrt(0.05 * 0.95 / n) / stats.norm.pdf(1.645) * sc
    z = stats.norm.ppf(0.95)
    assert np.log(ev(ds, "load", "q05") / q0) == pytest.approx(-z * sc, abs=tol)
    assert np.log(ev(ds, "load", "q95") / q0) == pytest.approx(z * sc, abs=tol)
    typical = contact(
        known_run(E, n=n, modulus_scatter=sc), d, L, P, **BEAM, noise=0.0, specimen="typical"
    )
    assert ev(typical, "load", "q05") == pytest.approx(q0, rel=EXACT)


def test_a_calibrated_specimen_uses_its_own_modulus():
    e_s = 1.2 * E
    d = 0.02
    run = known_run(E, specimen_modulus=e_s)
    ds = contact(run, d, L, P, **BEAM, noise=0.0, specimen=SPECIMEN)
    want = forward.load_from_tip_deflection(d, L, P * smoothmax1(0.87), R, T, e_s)
    assert ev(ds, "load") == pytest.approx(float(want), rel=EXACT)


# --- noise -------------------------------------------------------------------------------


def test_displacement_noise_widens_the_band_as_the_classical_beam_says():
    n, sigma, d = 4000, 1e-3, 0.006
    ds = contact(known_run(E, n=n), d, L, P, **BEAM, noise=sigma)
    k = 3 * np.pi * E * R**3 * T / L**3  # Q = k d below wrinkling
    tol = 4 * np.sqrt(0.05 * 0.95 / n) / stats.norm.pdf(1.645) * sigma
    assert ev(ds, "load", "q05") / k == pytest.approx(d - 1.645 * sigma, abs=tol)
    assert ev(ds, "load", "q95") / k == pytest.approx(d + 1.645 * sigma, abs=tol)
    assert ev(ds, "load") / k == pytest.approx(d, abs=4 * sigma / np.sqrt(n))


def test_the_noise_defaults_to_sigma_marker_then_to_sigma():
    d = 0.02
    with_marker = known_run(n=200, sigma_marker=1e-3)
    a = contact(with_marker, d, L, P, **BEAM)
    b = contact(with_marker, d, L, P, **BEAM, noise=1e-3)
    assert a.attrs["noise_source"] == "posterior sigma_marker"
    xr.testing.assert_equal(a[["load", "profile"]], b[["load", "profile"]])
    without = known_run(n=200, sigma_marker=None, sigma=(2e-3, 7e-3))
    c = contact(without, d, L, P, **BEAM)
    assert c.attrs["noise_median"] == 2e-3  # LDPE's, not nylon's
    xr.testing.assert_equal(c[["load"]], contact(without, d, L, P, **BEAM, noise=2e-3)[["load"]])


# --- shapes, determinism, extrapolation ------------------------------------------------------


def test_several_displacements_give_a_leading_dimension():
    run = known_run()
    d = [0.01, 0.03]
    ds = contact(run, d, L, P, **BEAM, noise=0.0)
    assert ds["load"].dims == ("displacement", "stat")
    assert ds["profile"].dims == ("displacement", "position", "stat")
    for i, di in enumerate(d):
        one = contact(run, di, L, P, **BEAM, noise=0.0)
        np.testing.assert_array_equal(ds["load"].values[i], one["load"].values)
        np.testing.assert_array_equal(ds["profile"].values[i], one["profile"].values)


def test_same_seed_same_result_and_max_draws_thins():
    run = known_run(n=200, collapse_scatter=0.05, modulus_scatter=0.1)
    a = contact(run, 0.03, L, P, **BEAM, seed=4)
    xr.testing.assert_identical(a, contact(run, 0.03, L, P, **BEAM, seed=4))
    assert ev(a, "load") != ev(contact(run, 0.03, L, P, **BEAM, seed=5), "load")
    assert contact(run, 0.03, L, P, **BEAM, max_draws=20).attrs["draws"] == 20


def test_extrapolation_is_flagged_per_condition():
    # the calibration rows of LDPE/everted: tip deflections 5-45 mm, lengths 0.254-0.357 m;
    # flagged beyond a 10 % margin, as predictions are (calib.predict.RANGE_MARGIN)
    run = known_run()
    inside = contact(run, [0.001, 0.049], L, P, **BEAM)
    assert not inside["extrapolation"].values.any()
    assert inside.attrs["warnings"] == []
    far = contact(run, [0.01, 0.05], L, P, **BEAM)
    assert far["extrapolation"].values.tolist() == [False, True]
    assert far.attrs["warnings"] == [
        "displacement 0.05 m is above the calibrated 0.005 m to 0.045 m of LDPE/everted "
        "(margin 10%)"
    ]
    long = contact(run, 0.01, 0.4, P, **BEAM)
    assert bool(long["extrapolation"])
    assert "length 0.4 m is above the calibrated 0.254 m to 0.357 m" in long.attrs["warnings"][0]
    bare = contact(known_run(data=False), 0.01, L, P, **BEAM)
    assert bool(bare["extrapolation"])
    assert "carries no calibration data" in bare.attrs["warnings"][0]


def test_a_group_without_calibration_rows_is_refused():
    with pytest.raises(ValueError, match=r"\('LDPE', 'straight'\) has no calibration data"):
        contact(known_run(), 0.01, L, P, **{**BEAM, "construction": "straight"})


# --- errors ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"displacement": 0.0}, r"displacement must be finite and in \(0, length\).*got 0.0"),
        ({"displacement": -0.01}, r"displacement must be .*got -0.01"),
        ({"displacement": np.nan}, r"displacement must be .*got nan"),
        ({"displacement": [0.01, np.inf]}, r"displacement must be .*got inf"),
        ({"displacement": 21.0}, r"got 21.0 \(did you pass mm\?\)"),
        ({"displacement": [[0.01]]}, r"displacement must be a number or a 1-D array"),
        ({"length": 0.0}, r"length must be finite and > 0 m, got 0.0"),
        ({"length": [0.3, 0.4]}, r"length must be a single value in m"),
        ({"pressure": -1.0}, r"pressure must be finite and > 0 Pa, got -1.0"),
        ({"radius": np.inf}, r"radius must be finite and > 0 m, got inf"),
        ({"thickness": 0.0}, r"thickness must be finite and > 0 m, got 0.0"),
        ({"positions": [0.0, 0.5]}, r"positions must lie in \[0, length\].*got 0.5"),
        ({"positions": []}, r"positions must be a non-empty 1-D array"),
        ({"noise": -1e-3}, r"noise must be a single finite value >= 0 m, got -0.001"),
        ({"specimen": "old"}, r"specimen must be one of \('new', 'typical'\).*got 'old'"),
        ({"specimen": "nylon-everted-obstacle-1"}, r"is a nylon/everted tube, not LDPE/everted"),
        ({"material": "PET"}, r"material 'PET' is not in the run; its materials are"),
        ({"construction": "woven"}, r"construction 'woven' is not in the run"),
        ({"max_draws": 0}, r"max_draws must be an integer >= 1"),
    ],
)
def test_invalid_input_raises(change, match):
    kw = {"displacement": 0.02, "length": L, "pressure": P, **BEAM, **change}
    with pytest.raises(ValueError, match=match):
        contact(known_run(), kw.pop("displacement"), kw.pop("length"), kw.pop("pressure"), **kw)


def test_a_run_must_be_a_datatree_and_a_specimen_a_string():
    with pytest.raises(TypeError, match=r"run must be an xarray\.DataTree"):
        contact(xr.Dataset(), 0.02, L, P, **BEAM)
    with pytest.raises(TypeError, match="specimen must be a string, got 3"):
        contact(known_run(), 0.02, L, P, **BEAM, specimen=3)


# --- the bundled data --------------------------------------------------------------------

# A truth is consistent with its band when it lies within Z_TOL band-sds of the mean, the
# band-sd being the 90 % band's width / (2 x 1.645). Over the ~40 comparisons a 3.3-sd miss
# has probability about 4 % in all (0.1 % each) if the bands are calibrated.
Z_TOL = 3.3


@pytest.fixture(scope="module")
def real_run():
    return fit.calibrate(load_default(), draws=300, tune=300, chains=2, progress=False)


def _obstacle_specimens():
    return [s for s in default_truth()["specimens"] if s["scene"] == "obstacle"]


@pytest.mark.slow
def test_bundled_obstacle_loads_match_the_hidden_truth(real_run):
    truth = default_truth()
    thickness = truth["conditions"]["thickness"]
    checked = 0
    for sp in _obstacle_specimens():
        m, c = sp["material"], sp["construction"]
        if truth["collapse"][m][c]["law"] != "load":
            continue  # everted LDPE follows the displacement law: this is a load-law run
        steps = truth["conditions"]["obstacle_tip_displacements"][: len(sp["loads"])]
        beam = {
            "material": m,
            "construction": c,
            "radius": truth["conditions"]["radius"],
            "thickness": thickness[m],
        }
        for mode in ("new", sp["specimen"]):
            ds = contact(real_run, steps, 0.305, 10.34e3, **beam, specimen=mode)
            band = ds["load"]
            mean, lo, hi = (band.sel(stat=s).values for s in ("mean", "q05", "q95"))
            z = (np.asarray(sp["loads"]) - mean) / ((hi - lo) / (2 * 1.645))
            assert np.all(np.abs(z) < Z_TOL), (sp["specimen"], mode, z)
            checked += z.size
    assert checked >= 40


@pytest.mark.slow
def test_bundled_buckling_probabilities(real_run):
    truth = default_truth()
    steps = truth["conditions"]["obstacle_tip_displacements"]  # 17, 21, 34, 70 mm
    for m in ("LDPE", "nylon"):
        beam = {
            "radius": truth["conditions"]["radius"],
            "thickness": truth["conditions"]["thickness"][m],
        }
        straight = contact(
            real_run, steps, 0.305, 10.34e3, material=m, construction="straight", **beam
        )
        # straight tubes (f > 1) wrinkle later and collapse at their own hinge: never
        assert straight["buckled_probability"].sel(stat="mean").values.tolist() == [0, 0, 0, 0]
    everted = contact(
        real_run,
        steps,
        0.305,
        10.34e3,
        material="nylon",
        construction="everted",
        radius=truth["conditions"]["radius"],
        thickness=truth["conditions"]["thickness"]["nylon"],
    )
    pb = everted["buckled_probability"].sel(stat="mean").values
    # the generator's everted nylon tubes held at 17 and 21 mm and buckled at 34 mm
    assert pb[0] < 0.05 and pb[-1] > 0.95
    assert np.all(np.diff(pb) >= 0)


# --- a loaded run for a control loop ---------------------------------------------------------


@pytest.mark.parametrize("specimen", ["new", "typical", SPECIMEN])
@pytest.mark.parametrize("threshold", [None, 0.035])
def test_predictor_contact_is_the_function_to_the_last_bit(specimen, threshold):
    from evertcal.calib.predictor import Predictor

    run = known_run(n=300, collapse_scatter=0.03, modulus_scatter=0.1, threshold=threshold)
    fast = Predictor(run, seed=3)
    names = ("load", "buckled_probability", "profile", "tip_slope", "tip_x", "tip_y")
    names += ("tip_theta", "extrapolation")
    for d in (0.01, 0.03, [0.005, 0.02, 0.25]):  # 0.25 m: past the calibrated 0.2 m
        want = contact(run, d, L, P, **BEAM, seed=3, specimen=specimen)
        got = fast.contact(d, L, P, **BEAM, specimen=specimen)
        for name in names:
            np.testing.assert_array_equal(got[name], want[name].values, err_msg=name)
        np.testing.assert_array_equal(got["position"], want["position"].values)
        # the force and buckling alone are the same numbers
        force = fast.contact(d, L, P, **BEAM, specimen=specimen, shape=False)
        assert set(force) == {"load", "buckled_probability", "extrapolation", "position"}
        np.testing.assert_array_equal(force["load"], want["load"].values)
    with pytest.raises(ValueError, match="length must be finite and > 0 m"):
        fast.contact(0.01, -1.0, P, **BEAM)
