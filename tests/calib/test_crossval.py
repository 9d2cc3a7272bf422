"""Grouped cross-validation: the new-tube score against brute force, folds, PSIS reliability."""

import json

import numpy as np
import pytest
import xarray as xr
from scipy import special

from evertcal.calib import crossval as cv
from evertcal.calib.draws import smoothmax1
from evertcal.calib.model import Settings, prepare
from evertcal.datasets import load_default
from evertcal.forward import tip_deflection

HELD = (
    "LDPE-everted-load-1",
    "LDPE-straight-load-1",
    "LDPE-everted-pressure-2",
    "LDPE-everted-profile-305mm-1",
)


@pytest.fixture(scope="module")
def data():
    return load_default()


def _subset(ds, specimens):
    return ds.isel(obs=np.flatnonzero(np.isin(ds["specimen"].values.astype(str), specimens)))


def hand_posterior(law="load", draws=3, sigma=0.002, seed=1, **options):
    """A run made by hand: LDPE and nylon, everted and straight, ``draws`` draws, 1 chain."""
    rng = np.random.default_rng(seed)
    shape = (1, draws)
    mats, cons = ["LDPE", "nylon"], ["everted", "straight"]

    def near(value, rel, *dims):
        size = shape + tuple(len(d) for d in dims)
        return value * np.exp(rel * rng.normal(size=size))

    mdim = ("chain", "draw", "material")
    post = {
        "modulus": (mdim, near(np.array([2.3e8, 1.2e8]), 0.03, mats)),
        "specimen_modulus_scatter": (("chain", "draw"), near(0.11, 0.1)),
        "sigma": ((*mdim, "construction"), near(sigma, 0.1, mats, cons)),
        "collapse_scatter": (("chain", "draw"), near(0.04, 0.1)),
    }
    coords = {"chain": [0], "draw": np.arange(draws), "material": mats, "construction": cons}
    cf = np.array([[0.82, 1.05], [0.86, 1.07]])
    if law == "load":
        post["collapse_factor"] = ((*mdim, "construction"), near(cf, 0.02, mats, cons))
    else:
        coords |= {"factor_construction": ["straight"], "threshold_construction": ["everted"]}
        post["collapse_factor"] = (
            (*mdim, "factor_construction"),
            near(cf[:, 1:], 0.02, mats, ["straight"]),
        )
        post["displacement_threshold"] = (
            (*mdim, "threshold_construction"),
            near(np.array([[0.040], [0.045]]), 0.03, mats, ["everted"]),
        )
        post["threshold_scatter"] = (("chain", "draw"), near(0.03, 0.1))
    tree = xr.DataTree.from_dict({"posterior": xr.Dataset(post, coords=coords)})
    tree.attrs["settings"] = json.dumps(Settings(collapse_law=law, **options).to_dict())
    return tree


def brute_force(run, held, n=100_000, seed=7, weight=0.0, hinge=False):
    """log mean over simulated new tubes of density x indicator, per specimen and draw.

    ``weight``: every row's self-weight w (N/m): deflections y(Q, w) - y(0, w) from
    :func:`tip_deflection` and brackets in the root moment Q L + w L^2 / 2 (the model of
    ``self_weight="data"``, calib/physics.py). ``hinge``: wrinkle scale 1 (the plain law).
    """
    bracket = "_weighted" if weight > 0 else ""
    from evertcal.calib.draws import posterior_parameters

    rng = np.random.default_rng(seed)
    data = prepare(held)
    post = run["posterior"]
    settings = json.loads(run.attrs["settings"])
    res = settings["threshold_resolution"]
    out = {}
    for i, name in enumerate(data.specimens):
        m = data.materials[data.spec_material[i]]
        c = data.constructions[data.spec_construction[i]]
        p = posterior_parameters(run, m, c)
        sig = post["sigma"].sel(material=m, construction=c).values.ravel()
        t = np.flatnonzero(data.tip["spec"] == i)
        b = np.flatnonzero(data.collapse["spec"] == i)
        lp, se, lp_col = [], [], []
        for s in range(p["modulus"].size):
            z = rng.normal(size=(3, n))
            E = p["modulus"][s] * np.exp(p["modulus_scatter"][s] * z[0])
            log_w = np.zeros(n)
            scale = np.ones(n)
            if p["collapse_law"] == "load":
                f = p["collapse_factor"][s] * np.exp(p["collapse_scatter"][s] * z[1])
                scale = np.ones(n) if hinge else smoothmax1(f)
                inside = np.ones(n, bool)
                col = data.collapse
                for j in b:
                    inside &= (f > col[f"lo{bracket}"][j]) & (f <= col[f"hi{bracket}"][j])
            else:
                spread = np.hypot(post["threshold_scatter"].values.ravel()[s], res)
                d = p["displacement_threshold"][s] * np.exp(spread * z[2])
                inside = np.ones(n, bool)
                col = data.collapse
                for j in b:
                    ends = []
                    for end, has, absent in (
                        ("held", "has_lo", 0.0),
                        ("collapsed", "has_hi", np.inf),
                    ):
                        cond = [
                            col[f"{k}_{end}"][j]
                            for k in ("load", "length", "pressure", "radius", "thickness")
                        ]
                        y_end = tip_deflection(*cond, E, weight_per_length=weight)
                        ends.append(y_end if col[has][j] else np.full(n, absent))
                    inside &= (d > ends[0]) & (d <= ends[1])
            lp_col.append(np.log(inside.mean()))
            d_t = data.tip
            if t.size:
                mu = tip_deflection(
                    d_t["load"][t],
                    d_t["length"][t],
                    d_t["pressure"][t] * scale[:, None],
                    d_t["radius"][t],
                    d_t["thickness"][t],
                    E[:, None],
                    weight_per_length=weight,
                )
                with np.errstate(invalid="ignore"):
                    dens = -0.5 * ((d_t["y"][t] - mu) / sig[s]) ** 2
                dens = dens - np.log(sig[s] * np.sqrt(2 * np.pi))
                log_w = np.where(inside, dens.sum(-1), -np.inf)
            else:
                log_w = np.where(inside, 0.0, -np.inf)
            lp.append(special.logsumexp(log_w) - np.log(n))
            w = np.exp(log_w - log_w.max())
            se.append(w.std() / (np.sqrt(n) * w.mean()))
        out[name] = (np.array(lp), np.array(se), np.array(lp_col))
    return out


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_new_tube_score_matches_brute_force_monte_carlo(data, law):
    run = hand_posterior(law)
    held = _subset(data, list(HELD))
    rows = {r["specimen"]: r for r in cv.heldout_score(run, held)}
    assert set(rows) == set(HELD)
    mc = brute_force(run, held)
    for name, (lp, se, lp_col) in mc.items():
        r = rows[name]
        assert np.all(np.isfinite(r["logp"]))
        assert np.abs(r["logp"] - lp).max() < 4 * se.max() + 2e-3, (name, r["logp"], lp, se)
        # the brackets alone: a probability, MC error about sqrt(p (1 - p) / n) / p
        p = np.exp(lp_col)
        tol = 4 * np.sqrt(np.maximum(p * (1 - p), 1e-6) / 100_000) / np.maximum(p, 1e-3) + 1e-3
        assert np.all(np.abs(r["logp_collapse"] - lp_col) < tol), (name, r["logp_collapse"], lp_col)
        assert r["elpd"] == pytest.approx(special.logsumexp(r["logp"]) - np.log(r["logp"].size))
    assert rows["LDPE-straight-load-1"]["collapse_law"] == "load"
    assert rows["LDPE-everted-load-1"]["collapse_law"] == law
    assert rows["LDPE-everted-profile-305mm-1"]["n_tip"] == 0


def _with_weight(ds, w, resample=False, seed=3):
    """``ds`` with every row's w; ``resample``: tip deflections drawn from the weighted model
    (forward.tip_deflection at the hand posterior's LDPE modulus 2.3e8 Pa and wrinkle scale
    smoothmax(1, 1.05) for straight tubes, plus 2 mm noise; NaN where it has collapsed)."""
    out = ds.assign(weight_per_length=("obs", np.full(ds.sizes["obs"], float(w))))
    if resample:
        scale = np.where(ds["construction"].values.astype(str) == "straight", smoothmax1(1.05), 1)
        cond = [ds[k].values for k in ("load", "length", "pressure", "radius", "thickness")]
        cond[2] = cond[2] * scale
        y = tip_deflection(*cond, 2.3e8, weight_per_length=w)
        y = y + 0.002 * np.random.default_rng(seed).normal(size=y.shape)
        keep = np.isfinite(ds["tip_deflection"].values) & np.isfinite(y)
        out["tip_deflection"] = ("obs", np.where(keep, y, np.nan))
    return out


WEIGHTED = HELD  # the profile specimen scores its collapse bracket (markers are not scored)


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_self_weight_zero_scores_as_the_weightless_run(data, law):
    """w = 0 on every row: a run fitted with self_weight="data" is the weightless model."""
    held = _with_weight(_subset(data, list(HELD)), 0.0)
    off = cv.heldout_score(hand_posterior(law), held)
    on = cv.heldout_score(hand_posterior(law, self_weight="data"), held)
    for a, b in zip(off, on, strict=True):
        assert a["specimen"] == b["specimen"]
        for key in ("logp", "logp_tip", "logp_collapse"):
            np.testing.assert_allclose(b[key], a[key], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_self_weight_score_matches_brute_force_monte_carlo(data, law):
    """w = 0.07 N/m (an everted LDPE tube with its tail, issue 11): new tubes simulated with
    forward.tip_deflection(weight_per_length=w) and brackets in Q L + w L^2 / 2."""
    w = 0.07
    run = hand_posterior(law, self_weight="data")
    held = _with_weight(_subset(data, list(WEIGHTED)), w, resample=True)
    rows = {r["specimen"]: r for r in cv.heldout_score(run, held)}
    assert set(rows) == set(WEIGHTED)
    mc = brute_force(run, held, weight=w)
    weightless = {r["specimen"]: r for r in cv.heldout_score(hand_posterior(law), held)}
    moved, resolved = 0.0, []
    for name, (lp, se, lp_col) in mc.items():
        r = rows[name]
        assert np.all(np.isfinite(r["logp"]))
        # where one simulated tube carries the MC mean (se near 1: the deflections and a
        # displacement bracket pin the modulus to a corner the prior rarely reaches) the
        # MC itself is not resolved and says nothing; elsewhere it must agree
        ok = se < 0.3
        resolved.append(ok)
        assert np.all(np.abs(r["logp"] - lp)[ok] < 4 * se[ok] + 2e-3), (name, r["logp"], lp, se)
        # the brackets alone: the MC error of log p is sqrt((1 - p) / (n p))
        p = np.exp(lp_col)
        tol = 4 * np.sqrt((1 - p) / (100_000 * p)) + 1e-3
        assert np.all(np.abs(r["logp_collapse"] - lp_col) < tol), (name, r["logp_collapse"], lp_col)
        moved = max(moved, float(np.abs(weightless[name]["logp"] - r["logp"]).max()))
    assert np.mean(np.concatenate(resolved)) >= 0.5
    assert moved > 1.0  # the weight matters at this w: the check above has teeth


def test_hinge_score_matches_brute_force_monte_carlo(data):
    """straight_near_hinge="hinge": wrinkle scale 1 (the plain law), new tubes simulated."""
    run = hand_posterior("load", straight_near_hinge="hinge")
    held = _subset(data, ["LDPE-everted-load-1", "LDPE-everted-pressure-2"])
    rows = {r["specimen"]: r for r in cv.heldout_score(run, held)}
    mc = brute_force(run, held, hinge=True)
    for name, (lp, se, _) in mc.items():
        r = rows[name]
        assert np.abs(r["logp"] - lp).max() < 4 * se.max() + 2e-3, (name, r["logp"], lp, se)
        # the plain law's deflections do not move with the collapse factor: joint = sum
        np.testing.assert_allclose(r["logp"], r["logp_tip"] + r["logp_collapse"], atol=1e-9)


def test_hinge_and_scaled_differ_for_a_straight_tube_past_the_hinge(data):
    """Straight LDPE held loads beyond Q_max: the plain law caps them at XI_CAP (huge
    deflections), the scaled law does not, so the scores must differ, hinge far worse."""
    held = _subset(data, ["LDPE-straight-load-1"])
    (scaled,) = cv.heldout_score(hand_posterior("load"), held)
    (hinge,) = cv.heldout_score(hand_posterior("load", straight_near_hinge="hinge"), held)
    assert hinge["elpd_tip"] < scaled["elpd_tip"] - 10


def test_sharp_deflections_are_integrated_by_the_adaptive_nodes(data):
    """Noise 10 x smaller than the fit's: the peak in the modulus is narrow, yet 16 nodes
    agree with 64 (nodes on the prior alone would not)."""
    run = hand_posterior("displacement", sigma=0.0002)
    held = _subset(data, ["LDPE-everted-load-1", "LDPE-straight-load-1"])
    a = cv.heldout_score(run, held, nodes=16)
    b = cv.heldout_score(run, held, nodes=64)
    for ra, rb in zip(a, b, strict=True):
        np.testing.assert_allclose(ra["logp"], rb["logp"], atol=1e-6, rtol=0)


def test_sigma_per_material_is_read_too(data):
    run = hand_posterior("load")
    post = run["posterior"].to_dataset()
    post["sigma"] = post["sigma"].isel(construction=0, drop=True)
    run["posterior"] = xr.DataTree(post)
    held = _subset(data, ["LDPE-everted-load-1"])
    (row,) = cv.heldout_score(run, held)
    assert np.isfinite(row["elpd"])


def test_heldout_score_refuses_too_few_nodes(data):
    with pytest.raises(ValueError, match="nodes must be an integer >= 2"):
        cv.heldout_score(hand_posterior(), _subset(data, ["LDPE-everted-load-1"]), nodes=1)


# --- folds ---------------------------------------------------------------------------


def test_kfold_leaves_every_scored_specimen_out_once_stratified_and_seeded(data):
    folds = cv.make_folds(data, "kfold:5", seed=3)
    specs = cv.scored_specimens(data)
    flat = [s for f in folds for s in f]
    assert sorted(flat) == sorted(specs) and len(flat) == len(set(flat))
    assert len(folds) == 5
    sizes = [len(f) for f in folds]
    assert max(sizes) - min(sizes) <= 1
    group = {
        str(s): (str(m), str(c))
        for s, m, c in zip(
            data["specimen"].values,
            data["material"].values,
            data["construction"].values,
            strict=True,
        )
    }
    for g in set(group.values()):
        per_fold = [sum(group[s] == g for s in f) for f in folds]
        assert max(per_fold) - min(per_fold) <= 1, (g, per_fold)
    assert cv.make_folds(data, "kfold:5", seed=3) == folds
    assert cv.make_folds(data, "kfold:5", seed=4) != folds
    # obstacle specimens have no scored observation: they stay in every training set
    assert not any("obstacle" in s for s in flat)


def test_leave_one_specimen_out(data):
    folds = cv.make_folds(data, "specimen")
    assert [f[0] for f in folds] == cv.scored_specimens(data)
    assert all(len(f) == 1 for f in folds)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("kfold:1", "kfold needs an integer number of folds >= 2"),
        ("kfold:x", "kfold needs an integer number of folds >= 2"),
        ("loo", "cv must be 'specimen', 'kfold:K' or 'auto'"),
    ],
)
def test_parse_cv_refuses(text, match):
    with pytest.raises(ValueError, match=match):
        cv.parse_cv(text)


def test_parse_cv():
    assert cv.parse_cv("kfold:7") == ("kfold", 7)
    assert cv.parse_cv("specimen") == ("specimen", None)
    assert cv.parse_cv("auto") == ("auto", None)


def test_make_folds_refuses(data):
    small = _subset(data, ["LDPE-everted-load-1", "LDPE-straight-load-1"])
    with pytest.raises(ValueError, match="kfold:3 needs at least 3 scored specimens"):
        cv.make_folds(small, "kfold:3")
    with pytest.raises(ValueError, match="make_folds needs specimen or kfold"):
        cv.make_folds(small, "auto")
    obstacle = _subset(data, ["LDPE-everted-obstacle-1"])
    with pytest.raises(ValueError, match="no tip deflection or collapse bracket to score"):
        cv.make_folds(obstacle, "specimen")


def test_compare_cv_refuses_before_refitting(data, hand_run):
    with pytest.raises(ValueError, match="needs exactly two runs or settings"):
        cv.compare_cv([Settings()], data)
    with pytest.raises(ValueError, match="no data: pass ds"):
        cv.compare_cv({"a": hand_run(), "b": hand_run()})
    with pytest.raises(TypeError, match="expected a run"):
        cv.compare_cv({"a": Settings(), "b": "load"}, data)
    a, b = hand_run(), hand_run()
    a.attrs["data_sha256"], b.attrs["data_sha256"] = "x", "y"
    with pytest.raises(ValueError, match="fitted to different data"):
        cv.compare_cv({"a": a, "b": b}, data)
    # one LDPE specimen only: leaving it out leaves no LDPE to refit
    two = _subset(data, ["LDPE-everted-load-1", "nylon-everted-load-1"])
    settings = [Settings(collapse_law="load"), Settings(collapse_law="displacement")]
    with pytest.raises(
        ValueError, match=r"fold 0 leaves out every specimen of material \['LDPE'\]"
    ):
        cv.compare_cv(settings, two, cv="specimen")


def test_summarize_pairs_specimens_and_calls_decisive_differences():
    rows = [
        {"material": "A", "construction": "e", "elpd": {"x": 1.0 + 0.1 * i, "y": 0.0}}
        for i in range(5)
    ] + [
        {"material": "A", "construction": "s", "elpd": {"x": (-1.0) ** i, "y": 0.0}}
        for i in range(4)
    ]
    out = cv.summarize(rows, ["x", "y"], 3, "kfold:3")
    e, s = out["by_group"]
    assert e["diff"] == pytest.approx(6.0)
    assert e["se"] == pytest.approx(np.sqrt(5 * np.var([1.0, 1.1, 1.2, 1.3, 1.4], ddof=1)))
    assert e["better"] == "x" and e["decisive"]
    assert s["diff"] == pytest.approx(0.0) and s["better"] is None and not s["decisive"]
    assert out["total"]["n_specimens"] == 9 and out["n_folds"] == 3
    assert e["same_law"]  # no collapse_law recorded: nothing tells them apart
    assert out["differing"] is None  # no specimen told apart by the runs' laws
    for r in rows[:5]:
        r["collapse_law"] = {"x": "load", "y": "displacement"}
    for r in rows[5:]:
        r["collapse_law"] = {"x": "load", "y": "load"}
    out = cv.summarize(rows, ["x", "y"], 3, "kfold:3")
    assert not out["by_group"][0]["same_law"] and out["by_group"][1]["same_law"]
    # the laws' own comparison: over the five specimens the runs treat differently only
    assert out["differing"]["n_specimens"] == 5
    assert out["differing"]["diff"] == pytest.approx(e["diff"])
    # the rows a table shows: total, the laws' own comparison, then each group, with verdicts
    rows = cv.table_rows(out)
    assert [(r["material"], r["construction"]) for r in rows] == [
        ("total", ""),
        ("laws", "differ"),
        ("A", "e"),
        ("A", "s"),
    ]
    assert rows[2]["verdict"] == "x" and rows[3]["verdict"] == "undecided (not decisive)"


# --- PSIS-LOO reliability ------------------------------------------------------------


def _loo_run(hand_run, heavy: bool, draws=200):
    tree = hand_run(draws=draws, chains=2)
    rng = np.random.default_rng(0)
    ll = rng.normal(-1.0, 0.05, size=(2, draws, 6))
    if heavy:  # one observation whose ratios 1 / p are Pareto with shape k = 1.5
        ll[..., 0] = -1.5 * rng.standard_exponential((2, draws))
    tree["log_likelihood"] = xr.DataTree(
        xr.Dataset({"collapse": (("chain", "draw", "collapse_obs"), ll)})
    )
    return tree


def test_good_k_is_arviz_threshold():
    assert cv.good_k(1000) == pytest.approx(2 / 3)
    assert cv.good_k(100_000) == pytest.approx(0.7)
    assert cv.good_k(1) == 0.7


def test_loo_reliability_flags_pareto_k_and_recommends_refitting(hand_run):
    bad = cv.loo_reliability(_loo_run(hand_run, heavy=True))
    assert not bad["reliable"] and bad["n_bad"] >= 1
    assert bad["good_k"] == pytest.approx(cv.good_k(400))
    assert bad["pareto_k_max"] > bad["good_k"]
    assert "unreliable" in bad["message"] and "--cv kfold:5" in bad["message"]
    good = cv.loo_reliability(_loo_run(hand_run, heavy=False))
    assert good["reliable"] and "is reliable" in good["message"]
    rec = cv.cv_recommendation(
        {"load": _loo_run(hand_run, True), "displacement": _loo_run(hand_run, False)}
    )
    assert rec["refit"] and len(rec["messages"]) == 1 and rec["messages"][0].startswith("load:")


def test_loo_reliability_refuses_a_run_without_the_log_likelihood(hand_run):
    with pytest.raises(ValueError, match="no log-likelihood 'collapse'"):
        cv.loo_reliability(hand_run())


def test_the_summed_rows_match_the_rowwise_log_likelihood_even_on_exact_data():
    """_integrate_modulus sums the rows once (Syy - 2 e^-u Say + e^-2u Saa); the reference
    is the row-by-row sum of log Normal densities at the same nodes, here on data that
    the model reproduces exactly at one modulus (the case where the cancellation is worst)
    and with a small noise scale."""
    rng = np.random.default_rng(5)
    a = rng.uniform(1e-3, 5e-2, size=(3, 7))  # deflections at E = 1, 3 draws, 7 rows
    y = a[0] / 1.0e3  # draw 0's tube at E = 1000 fits exactly
    sigma, m, tau = np.array([1e-5, 2e-3, 1e-4]), np.full(3, np.log(1e3)), np.full(3, 0.1)
    got, alone = cv._integrate_modulus(a, y, sigma, m, tau, None, 16)
    # the reference: the same adaptive nodes, each row's density summed explicitly
    x, wts = np.polynomial.hermite.hermgauss(16)
    c, v = cv._gauss_newton_centre(a, y, sigma, m, tau)
    sd = np.sqrt(v)[:, None]
    u = c[:, None] + np.sqrt(2.0) * sd * x
    log_w = (
        np.log(wts / np.sqrt(np.pi))
        - 0.5 * ((u - m[:, None]) / tau[:, None]) ** 2
        + x**2
        + np.log(sd / tau[:, None])
    )
    mu = a[:, None, :] * np.exp(-u)[..., None]
    s = sigma[:, None, None]
    ll = (-0.5 * ((y - mu) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)).sum(-1)
    want = special.logsumexp(log_w + ll, axis=-1)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(got, alone)  # no bracket: the joint is the tip alone
