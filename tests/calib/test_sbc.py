"""Simulation-based calibration: the simulator is the model, and the rank tests can fail.

The fast tests check the simulator against the fitted model term by term (the
model's own log-density at the simulator's true parameters) and the rank
statistics on ranks whose answer is known. The slow test runs the CI-size SBC.
The ``sbc`` command is tested in tests/cli/test_sbc_cli.py.
"""

import numpy as np
import pandas as pd
import pytensor
import pytest
import xarray as xr
from scipy import stats

from evertcal import forward
from evertcal.calib import likelihood as lk
from evertcal.calib import sbc
from evertcal.calib.model import SMOOTH, build_model, prepare
from evertcal.calib.priors import PRIORS

N_DATASETS = 40  # simulated datasets per law in the fast checks (a fraction of a second each)


def _datasets(law, n=N_DATASETS, seed=11, **kw):
    design = sbc.Design.default(law, **kw)
    rng = np.random.default_rng(seed)
    return design, [sbc.simulate_accepted(design, rng) for _ in range(n)]


def _by_name(params):
    return {sp["specimen"]: sp for sp in params["specimens"]}


def _true_point(model, data, params, law):
    """The model's free variables (transformed) at the simulator's true parameters."""
    point = model.initial_point()
    spec = _by_name(params)
    names = data.specimens
    point["modulus_log__"] = np.log([params["modulus"]])
    point["specimen_modulus_scatter_log__"] = np.log(params["specimen_modulus_scatter"])
    point["specimen_log_modulus"] = np.log([spec[s]["modulus"] for s in names])
    point["sigma_log__"] = np.log([params["sigma"]])
    if law == "load":
        cf = [[params["collapse_factor"][c] for c in data.constructions]]
        point["collapse_factor_log__"] = np.log(cf)
        point["collapse_scatter_log__"] = np.log(params["collapse_scatter"])
        # invert f_s = lo + (hi - lo) sigmoid(w) (or lo + 0.05 exp(w) without a collapse)
        c = data.collapse
        f = np.array([spec[s]["collapse_factor"] for s in names])
        lo, hi = np.empty(len(names)), np.empty(len(names))
        lo[c["spec"]], hi[c["spec"]] = c["lo"], c["hi"]
        u = (f - lo) / np.where(np.isfinite(hi), hi - lo, 1.0)
        point["specimen_collapse_w"] = np.where(
            np.isfinite(hi), np.log(u / (1 - u)), np.log((f - lo) / 0.05)
        )
    else:
        thr = [[params["displacement_threshold"][c] for c in data.constructions]]
        point["displacement_threshold_log__"] = np.log(thr)
        point["threshold_scatter_log__"] = np.log(params["threshold_scatter"])
    return point


# --- the simulator is the model --------------------------------------------------------------


def test_specimen_modulus_prior_is_the_models():
    # the model sets this HalfNormal inside build_model, not in PRIORS: compare the model's
    # log-density with the simulator's scipy prior
    design, [(frame, _, _)] = _datasets("load", n=1)
    model = build_model(prepare(sbc.load_dataset(design, frame)), design.settings())
    logp = model.compile_logp(vars=[model["specimen_modulus_scatter"]], jacobian=False)
    point = model.initial_point()
    prior = stats.halfnorm(scale=sbc.SPECIMEN_MODULUS_SCATTER)
    for x in (0.003, 0.1, 0.4):
        point["specimen_modulus_scatter_log__"] = np.log(x)
        np.testing.assert_allclose(logp(point), prior.logpdf(x), rtol=1e-10)


@pytest.mark.parametrize(
    ("law", "kw"), [("load", {}), ("displacement", {}), ("load", {"tensile_modulus": 227e6})]
)
def test_ranked_quantities_exist_in_the_model(law, kw):
    # a stand-in posterior with the built model's variables, dims and coordinates: every
    # quantity the design ranks must be one scalar of it
    design, [(frame, params, _)] = _datasets(law, n=1, **kw)
    model = build_model(prepare(sbc.load_dataset(design, frame)), design.settings())
    dims = {k: tuple(v or ()) for k, v in model.named_vars_to_dims.items()}
    post = xr.Dataset(
        {
            name: (
                ("chain", "draw", *dims.get(name, ())),
                np.zeros((1, 3, *(len(model.coords[d]) for d in dims.get(name, ())))),
            )
            for name in model.named_vars
        },
        coords={d: list(v) for d, v in model.coords.items()},
    )
    tree = xr.DataTree.from_dict({"posterior": post})
    ranks = sbc.rank_statistics(tree, sbc.truth_values(design, params), design.quantities(), 3)
    assert list(ranks) == [q.label for q in design.quantities()]
    assert all(r == 3 for r in ranks.values())  # every truth is > 0, every stand-in draw 0


def test_load_law_brackets_contain_each_specimens_factor():
    design, runs = _datasets("load")
    censored = 0
    for frame, params, tries in runs:
        assert tries == 1  # the load law rejects nothing
        data = prepare(sbc.load_dataset(design, frame))
        assert data.excluded == {}
        assert not (data.slope or data.profile or data.obstacle)
        assert data.collapse["n"] == len(params["specimens"]) == len(data.specimens)
        assert data.tip["n"] == int((frame["collapsed"] == 0).sum())
        spec = _by_name(params)
        c = data.collapse
        for i, lo, hi in zip(c["spec"], c["lo"], c["hi"], strict=True):
            f = spec[data.specimens[i]]["collapse_factor"]
            assert lo < f <= hi  # the model's interval censoring (lo < f_s <= hi)
        censored += int((~c["has_hi"]).sum())
    # right-censored sweeps (f_s beyond the plan's 2.1) are kept, not dropped: P(f_s > 2.1)
    # is about 1.4 % under the priors, so 160 sweeps hold a few at most
    assert censored < 10


def test_load_law_model_logp_at_the_truth_is_the_simulators_likelihood():
    design, runs = _datasets("load", n=3)
    for frame, params, _ in runs:
        data = prepare(sbc.load_dataset(design, frame))
        model = build_model(data, design.settings())
        point = _true_point(model, data, params, "load")
        (out,) = model.replace_rvs_by_values([model["specimen_collapse_factor"]])
        f_s = pytensor.function(model.value_vars, out, on_unused_input="ignore")(**point)
        spec = _by_name(params)
        np.testing.assert_allclose(
            f_s, [spec[s]["collapse_factor"] for s in data.specimens], rtol=1e-9
        )
        t = data.tip
        e_s = np.array([spec[s]["modulus"] for s in data.specimens])
        f = np.array([spec[s]["collapse_factor"] for s in data.specimens])
        scale = 1 + SMOOTH * np.logaddexp(0, (f - 1) / SMOOTH)  # model.py: smoothmax(1, f)
        mu = forward.tip_deflection(
            t["load"],
            t["length"],
            t["pressure"] * scale[t["spec"]],
            t["radius"],
            t["thickness"],
            e_s[t["spec"]],
        )
        want = stats.norm.logpdf(t["y"], mu, params["sigma"]).sum()
        got = model.point_logps(point, round_vals=12)["tip"]
        np.testing.assert_allclose(got, want, rtol=1e-9)


def test_tip_noise_is_sigma():
    # pooled standardized residuals of the held steps about the noise-free deflection
    design, runs = _datasets("load", n=200, seed=4)
    z = []
    for frame, params, _ in runs:
        spec = _by_name(params)
        held = frame[frame["collapsed"] == 0]
        e_s = np.array([spec[s]["modulus"] for s in held["specimen"]])
        scale = np.array([spec[s]["scale"] for s in held["specimen"]])
        mu = forward.tip_deflection(
            held["load_N"], design.length, design.pressure * scale, design.radius,
            design.thickness, e_s,
        )  # fmt: skip
        z.append((held["tip_deflection_m"].to_numpy() - mu) / params["sigma"])
    z = np.concatenate(z)
    # standard normal: the mean within 4 standard errors, the sd within 4 of its errors
    assert abs(z.mean()) < 4 / np.sqrt(z.size)
    assert abs(z.std() - 1) < 4 / np.sqrt(2 * z.size)


def test_displacement_law_datasets_collapse_below_the_hinge_at_their_threshold():
    design, runs = _datasets("displacement")
    tries = sum(t for _, _, t in runs)
    assert tries > len(runs)  # some prior draws outlast the plan and are redrawn
    for frame, params, _ in runs:
        data = prepare(sbc.load_dataset(design, frame))
        c = data.collapse
        assert c["has_hi"].all()  # every accepted sweep collapsed within the plan
        assert np.all(c["hi"] <= sbc.HINGE_MARGIN)
        spec = _by_name(params)
        for i in range(c["n"]):
            sp = spec[data.specimens[c["spec"][i]]]

            def y(end, sp=sp, i=i, c=c):
                q = c[f"load_{end}"][i]
                return forward.tip_deflection(
                    q, design.length, design.pressure, design.radius, design.thickness,
                    sp["modulus"],
                )  # fmt: skip

            # the threshold lies between the modelled deflections of the bracket's ends
            below = y("held") if c["has_lo"][i] else 0.0
            assert below < sp["threshold"] <= y("collapsed")


def test_displacement_law_model_collapse_term_at_the_truth():
    design, runs = _datasets("displacement", n=3)
    for frame, params, _ in runs:
        data = prepare(sbc.load_dataset(design, frame))
        model = build_model(data, design.settings())
        point = _true_point(model, data, params, "displacement")
        spec = _by_name(params)
        c = data.collapse
        e_s = np.array([spec[data.specimens[i]]["modulus"] for i in c["spec"]])

        def y(end, e_s=e_s, c=c):
            return forward.tip_deflection(
                c[f"load_{end}"], design.length, design.pressure, design.radius,
                design.thickness, e_s,
            )  # fmt: skip

        a = np.where(c["has_lo"], y("held"), 1e-12)
        spread = np.hypot(params["threshold_scatter"], design.threshold_resolution)
        thr = params["displacement_threshold"]["everted"]
        want = lk.interval_logp_np(a, y("collapsed"), thr, spread).sum()
        # the model's f_s stays below the hinge margin: s_s - 1 < 2.3e-7 moves a deflection
        # by at most 2.5e-6 of itself (calib/sbc.py): hence 1e-5 here, not rounding
        got = model.point_logps(point, round_vals=12)["collapse"]
        np.testing.assert_allclose(got, want, rtol=1e-5)


def test_rejection_redraws_a_dataset_that_does_not_collapse(monkeypatch):
    design = sbc.Design.default("displacement")
    rng = np.random.default_rng(0)
    params = sbc.draw_parameters(design, rng)
    for sp in params["specimens"]:
        sp["threshold"] = 10.0  # 10 m: no step of the plan gets there
    frame, ok = sbc.simulate(design, params, rng)
    assert not ok
    assert frame["collapsed"].sum() == 0
    assert len(frame) == len(design.loads_g) * len(params["specimens"])
    monkeypatch.setattr(sbc, "draw_parameters", lambda d, r: params)
    with pytest.raises(RuntimeError, match="no accepted dataset in 3 tries"):
        sbc.simulate_accepted(design, rng, max_tries=3)


def test_acceptance_reads_the_data_only():
    design = sbc.Design.default("load")
    rng = np.random.default_rng(3)
    frame, _ = sbc.simulate(design, sbc.draw_parameters(design, rng), rng)
    assert sbc.accepts(design, frame)
    huge = frame.assign(tip_deflection_m=10 * frame["tip_deflection_m"])  # extreme data stay
    assert sbc.accepts(design, huge)
    # a sweep without its collapsed row: right-censored, kept under the load law only
    open_end = frame[frame["specimen"] != "everted-1"]
    open_end = pd.concat(
        [open_end, frame[(frame["specimen"] == "everted-1") & (frame["collapsed"] == 0)]]
    )
    assert sbc.accepts(design, open_end)
    disp = sbc.Design(collapse_law="displacement", loads_g=(4.0, 5.0))
    assert not sbc.accepts(disp, open_end)
    assert sbc.accepts(disp, frame)


def test_tensile_modulus_path_uses_modulus_ratio():
    design, [(frame, params, _)] = _datasets("load", n=1, tensile_modulus=227e6)
    ds = sbc.load_dataset(design, frame)
    np.testing.assert_array_equal(ds["tensile_modulus"].values, 227e6)
    model = build_model(prepare(ds), design.settings())
    assert "modulus_ratio" in model.named_vars
    assert params["modulus"] == params["modulus_ratio"] * 227e6
    assert design.quantities()[0].label == "modulus_ratio[LDPE]"
    assert sbc.truth_values(design, params)["modulus_ratio[LDPE]"] == params["modulus_ratio"]


def test_prior_draws_follow_the_priors():
    # 1000 draws of the displacement threshold against its scipy twin (KS at 0.1 %)
    design = sbc.Design.default("displacement")
    rng = np.random.default_rng(8)
    draws = [sbc.draw_parameters(design, rng) for _ in range(1000)]
    thr = [d["displacement_threshold"]["everted"] for d in draws]
    assert stats.kstest(thr, PRIORS["displacement_threshold"].scipy().cdf).pvalue > 1e-3
    e = [d["modulus"] for d in draws]
    assert stats.kstest(e, PRIORS["modulus"].scipy().cdf).pvalue > 1e-3


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"collapse_law": "displacement"}, "below the hinge"),
        ({"specimens": 0}, "specimens must be an integer >= 1"),
        ({"loads_g": (5.0, 4.0)}, "loads_g must be"),
        ({"length": -0.3}, "length must be > 0"),
        ({"tensile_modulus": 0.0}, "tensile_modulus must be > 0 Pa"),
        ({"constructions": ("everted", "everted")}, "constructions must be distinct"),
        ({"collapse_law": "stress"}, "collapse_law must be one of"),
    ],
)
def test_design_rejects_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sbc.Design(**kwargs)


# --- ranks ------------------------------------------------------------------------------------


def _fake_run(values):
    """A run with one posterior variable over (chain, draw, material, construction)."""
    post = xr.Dataset(
        {
            "collapse_factor": (("chain", "draw", "material", "construction"), values),
            "sigma": (("chain", "draw"), values[..., 0, 0]),
        },
        coords={"material": ["LDPE"], "construction": ["everted"]},
    )
    return xr.DataTree.from_dict({"posterior": post})


def test_rank_is_the_count_of_thinned_draws_below_the_truth():
    values = np.arange(2 * 150, dtype=float).reshape(2, 150, 1, 1)  # chain 0: 0..149
    tree = _fake_run(values)
    q = sbc.Quantity("collapse_factor", (("material", "LDPE"), ("construction", "everted")))
    # 99 of the 300 draws, evenly spaced over both chains
    kept = values.reshape(-1)[np.round(np.linspace(0, 299, 99)).astype(int)]
    for truth in (-1.0, 100.5, 299.5):
        ranks = sbc.rank_statistics(tree, {q.label: truth}, [q])
        assert ranks == {q.label: int((kept < truth).sum())}
    assert sbc.rank_statistics(tree, {q.label: -1.0}, [q])[q.label] == 0
    assert sbc.rank_statistics(tree, {q.label: 1e9}, [q])[q.label] == 99


@pytest.mark.parametrize(
    ("quantity", "match"),
    [
        (sbc.Quantity("displacement_threshold"), "no parameter 'displacement_threshold'"),
        (
            sbc.Quantity("collapse_factor", (("material", "LDPE"), ("construction", "straight"))),
            "no construction 'straight'",
        ),
        (sbc.Quantity("collapse_factor", (("specimen", "a"),)), "no dimension 'specimen'"),
        (sbc.Quantity("collapse_factor", (("material", "LDPE"),)), "not a scalar"),
    ],
)
def test_ranking_what_the_run_lacks_names_it(quantity, match):
    tree = _fake_run(np.zeros((1, 120, 1, 1)))
    with pytest.raises(ValueError, match=match):
        sbc.rank_statistics(tree, {quantity.label: 0.0}, [quantity])


def test_rank_statistics_needs_truth_and_enough_draws():
    with pytest.raises(ValueError, match="no true value for 'sigma'"):
        sbc.rank_statistics(_fake_run(np.zeros((1, 120, 1, 1))), {}, [sbc.Quantity("sigma")])
    short = _fake_run(np.zeros((1, 50, 1, 1)))  # fewer draws than the 99 ranked
    with pytest.raises(ValueError, match=r"n_draws must be an integer in \[1, 50\]"):
        sbc.rank_statistics(short, {"sigma": 0.0}, [sbc.Quantity("sigma")])


# --- uniformity and coverage -----------------------------------------------------------------


def test_exactly_uniform_ranks_pass():
    ranks = np.arange(100)  # every rank once: the ECDF is the uniform CDF at every point
    assert sbc.uniformity_test(ranks, 100)["p_value"] == 1.0
    cov = sbc.coverage(ranks, 100)
    assert [c["count"] for c in cov] == [50, 90]
    assert [c["p_value"] for c in cov] == [1.0, 1.0]


@pytest.mark.parametrize(
    "ranks",
    [
        np.repeat(np.arange(0, 30), 1),  # every truth in the lowest third: biased posterior
        np.tile([0, 1, 98, 99], 8),  # U-shape: posterior too narrow
        np.tile(np.arange(40, 60), 2),  # hump: posterior too wide
    ],
    ids=["biased", "overconfident", "underconfident"],
)
def test_clearly_non_uniform_ranks_fail(ranks):
    assert sbc.uniformity_test(ranks, 100)["p_value"] < 1e-3


def test_non_uniform_coverage_fails():
    narrow = np.tile([0, 1, 98, 99], 8)  # the truth never inside the central intervals
    assert all(c["count"] == 0 and c["p_value"] < 1e-6 for c in sbc.coverage(narrow, 100))


def test_uniformity_test_false_alarm_rate_and_band_agree():
    # on 1000 seeded samples of 24 uniform ranks the test rejects at level 5 % in at most
    # 5 % of them (within 3.3 binomial sd: 0.072), and the ECDF leaves the 95 % band in
    # exactly the samples the test rejects at 5 %
    n, n_ranks, alpha = 24, 100, 0.05
    rng = np.random.default_rng(2)
    band = sbc.ecdf_band(n, n_ranks, alpha)
    cuts = np.round(band["z"] * n_ranks).astype(int)
    rejected, outside = [], []
    for _ in range(1000):
        r = rng.integers(0, n_ranks, n)
        rejected.append(sbc.uniformity_test(r, n_ranks, sbc.null_size(alpha))["p_value"] <= alpha)
        ecdf = (r[:, None] < cuts[None, :]).mean(axis=0)
        outside.append(bool(np.any((ecdf < band["lower"]) | (ecdf > band["upper"]))))
    rate = np.mean(rejected)
    assert rate <= alpha + 3.3 * np.sqrt(alpha * (1 - alpha) / 1000)
    assert rate > 0.02  # and it is not vacuous (the discrete statistic costs little level)
    assert rejected == outside


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: sbc.uniformity_test([0, 100], 100), r"ranks must be integers in \[0, 99\]"),
        (lambda: sbc.uniformity_test([0.5, 1.0], 100), "ranks must be integers"),
        (lambda: sbc.uniformity_test([], 100), "non-empty"),
        (lambda: sbc.uniformity_test([0, 1], 1), "n_ranks must be an integer >= 2"),
        (lambda: sbc.coverage([0, 1], 100, levels=(1.0,)), r"level must be in \(0, 1\)"),
        (lambda: sbc.ecdf_band(10, 100, alpha=0.0), r"alpha must be in \(0, 1\)"),
        (lambda: sbc.run(sbc.Design(), 1), "reps must be an integer >= 2"),
        (lambda: sbc.run(sbc.Design(), 5, workers=0), "workers must be an integer >= 1"),
        (lambda: sbc.run(sbc.Design(), 5, alpha=1.5), r"alpha must be in \(0, 1\)"),
        (lambda: sbc.pool(0), "workers must be an integer >= 1"),
    ],
)
def test_statistics_reject_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# --- verdict ------------------------------------------------------------------------------------


def test_summarize_passes_uniform_ranks_and_fails_biased_ones(fake_sbc_results):
    design = sbc.Design()
    ok = fake_sbc_results(design, lambda rng, q: rng.integers(0, 100))
    res = sbc.summarize(design, ok, sbc.Sampler(), alpha=0.01)
    n_checks = len(design.quantities()) * 3
    assert res["alpha_each"] == pytest.approx(0.01 / n_checks)
    assert res["passed"], res["failures"]

    def biased(rng, q):  # the modulus posterior sits above the truth
        return rng.integers(0, 20) if q.var == "modulus" else rng.integers(0, 100)

    bad = sbc.summarize(design, fake_sbc_results(design, biased), sbc.Sampler(), alpha=0.01)
    assert not bad["passed"]
    assert all(f.startswith("modulus[LDPE]") for f in bad["failures"])


# --- the CI-size SBC ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def workers():
    # two spawned processes shared by both laws: each pays its first compilation once
    with sbc.pool(2) as executor:
        yield executor


@pytest.mark.slow
@pytest.mark.parametrize("law", ["load", "displacement"])
def test_ci_size_sbc_passes(law, workers):
    # CI_REPS (100) replications of 3-4 short sweeps, 2 chains x 500 draws thinned to 99,
    # each a refit of one compiled model per worker. Each law's verdict holds its
    # family-wise false-alarm rate at 0.5 % (Bonferroni over its uniformity and coverage
    # tests), so a correct model and sampler fail this pair of tests with probability at
    # most 1 %.
    n = sbc.CI_REPS
    res = sbc.run(sbc.Design.default(law), n, seed=0, alpha=0.005, executor=workers)
    assert res["passed"], res["failures"]
    assert len(res["replications"]) == n
    assert {r["path"] for r in res["replications"]} == {"refit"}
    for q in res["quantities"]:
        assert len(res["ranks"][q]) == n
        assert all(0 <= r <= sbc.N_RANKED_DRAWS for r in res["ranks"][q])


def _ranks(rng, n_rep, sd_ratio, n_draws=sbc.N_RANKED_DRAWS):
    # a posterior N(m, (sd_ratio s)^2) reported for a truth drawn from N(m, s^2): the truth's
    # rank among n_draws posterior draws is Binomial(n_draws, Phi(z / sd_ratio)), z ~ N(0, 1)
    from scipy import stats as st

    z = rng.standard_normal(n_rep)
    return rng.binomial(n_draws, st.norm.cdf(z / sd_ratio))


def _coverage_power(n_rep: int, ratio: float, w: int = 90) -> float:
    """The 90 % coverage test's power at 5 % against a posterior sd ``ratio`` x the right one.

    The middle w of the 100 ranks hold the truth with q = P(Phi(z / ratio) in [lo, lo + w) / 100),
    z ~ N(0, 1); the exact binomial test's rejection region at n_rep gives the power.
    """
    n_ranks = sbc.N_RANKED_DRAWS + 1
    lo = (n_ranks - w) // 2
    q = stats.norm.cdf(stats.norm.ppf((lo + w) / n_ranks) * ratio) - stats.norm.cdf(
        stats.norm.ppf(lo / n_ranks) * ratio
    )
    ks = np.arange(n_rep + 1)
    rejects = np.array([stats.binomtest(int(k), n_rep, w / n_ranks).pvalue < 0.05 for k in ks])
    return float(stats.binom.pmf(ks, n_rep, q)[rejects].sum())


def test_the_ci_size_has_power_where_twenty_had_none():
    # why CI_REPS is 100 (its docstring's figures): against a posterior 50 % too wide, 20
    # replications never reject; 100 almost always do, and likewise 30 % too narrow
    assert _coverage_power(20, 1.5) < 0.01 and _coverage_power(sbc.CI_REPS, 1.5) > 0.95
    assert _coverage_power(20, 0.7) < 0.6 and _coverage_power(sbc.CI_REPS, 0.7) > 0.95
    assert _coverage_power(sbc.CI_REPS, 0.8) > 0.7


def test_the_ci_size_checks_catch_a_posterior_with_its_sd_halved():
    # a CI-size run of ranks; a posterior half as wide as it should be must fail there
    # (power), and a calibrated one must pass about 95 % of the time
    rng = np.random.default_rng(2026)
    n_rep, trials = sbc.CI_REPS, 200
    ecdf_reject = {1.0: 0, 0.5: 0}
    cover_reject = {1.0: 0, 0.5: 0}
    for ratio in (1.0, 0.5):
        for _ in range(trials):
            r = _ranks(rng, n_rep, ratio)
            ecdf_reject[ratio] += sbc.uniformity_test(r, n_null=2000)["p_value"] < 0.05
            c90 = sbc.coverage(r)[1]
            cover_reject[ratio] += c90["p_value"] < 0.05
    # size: at most 5 % plus three binomial sds over 200 trials
    size_max = 0.05 + 3 * np.sqrt(0.05 * 0.95 / trials)
    assert ecdf_reject[1.0] / trials < size_max
    assert cover_reject[1.0] / trials < size_max
    # power against sd halved: the 90 % interval holds the truth with probability
    # q = P(Phi(2 z) in [0.05, 0.95)) ~ P(|z| < 0.82) = 0.59 instead of 0.9
    power = _coverage_power(n_rep, 0.5)
    assert power > 0.99
    sd = np.sqrt(power * (1 - power) / trials)
    assert abs(cover_reject[0.5] / trials - power) < 4 * sd + 0.02  # 0.02: q's rank rounding
    # the ECDF test spreads its power over every rank (about 70 % at 20 replications,
    # measured); at the CI size it must reject nearly all such runs
    assert ecdf_reject[0.5] / trials > 0.95
