"""The model is assembled from the data, and its log-density equals an independent numpy twin."""

import numpy as np
import pytensor
import pytest
from scipy import stats

from evertcal import forward
from evertcal.calib import likelihood as lk
from evertcal.calib.model import (
    SMOOTH,
    THRESHOLD_RESOLUTION,
    UNBOUNDED_STEP,
    Settings,
    build_model,
    prepare,
)
from evertcal.datasets import load_default


@pytest.fixture(scope="module")
def ds():
    return load_default()


def _subset(ds, scenes):
    return ds.isel(obs=np.flatnonzero(np.isin(ds["scene"].values, scenes)))


def test_a_held_step_without_a_reading_bounds_the_collapse(ds):
    # the tube held at that step whether or not its deflection was read: it is the lower
    # end of the collapse bracket, and it is used, not left out
    sub = _subset(ds, ["load_sweep"])
    spec = sub["specimen"].values.astype(str)
    cons = sub["construction"].values.astype(str)
    name = next(s for s, c in zip(spec, cons, strict=True) if c == "straight")
    rows = np.flatnonzero((spec == name) & ~sub["collapsed"].values)
    last = rows[-1]
    y = sub["tip_deflection"].values.copy()
    y[rows[-2:]] = np.nan  # the two last held steps were not read
    blank = sub.assign(tip_deflection=("obs", y, sub["tip_deflection"].attrs))
    data = prepare(blank)
    c = data.collapse
    k = int(np.flatnonzero(c["spec"] == data.specimens.index(name))[0])
    q, length, p, r = (sub[v].values[last] for v in ("load", "length", "pressure", "radius"))
    # eq. 7 of the seed: the moment fraction Q L / (pi p R^3) at the last held step
    assert c["lo"][k] == pytest.approx(q * length / (np.pi * p * r**3), rel=1e-14)
    assert data.tip["n"] == prepare(sub).tip["n"] - 2
    # the last held step is used; the one below it is implied by it, and counted so
    reasons = data.excluded
    assert "rows with no observable for any term" not in reasons
    assert (
        reasons["held steps without a reading below the last held one (its bound implies them)"]
        == 1
    )
    # the model's factor for that specimen lies above the held step
    model = build_model(data, Settings())
    f_s = _values(model, ["specimen_collapse_factor"], model.initial_point())[0]
    assert f_s[data.specimens.index(name)] > c["lo"][k]


def test_a_table_of_deflections_alone_builds_no_collapse_parameter(ds):
    sub = _subset(ds, ["load_sweep"])
    held = sub.isel(obs=np.flatnonzero(~sub["collapsed"].values))
    held = held.assign_attrs(collapse_observed=0)
    data = prepare(held)
    assert not data.collapse
    names = set(build_model(data, Settings()).named_vars)
    assert "tip" in names
    for name in ("collapse_factor", "collapse_scatter", "specimen_collapse_factor", "collapse"):
        assert name not in names
    names = set(build_model(data, Settings("displacement")).named_vars)
    assert "displacement_threshold" not in names and "collapse_factor" not in names


def test_every_row_is_used_or_counted(ds):
    data = prepare(ds)
    used = sum(t["n"] for t in (data.tip, data.profile, data.obstacle))
    collapsed_in_brackets = int(data.collapse["has_hi"].sum())
    excluded_rows = sum(v for k, v in data.excluded.items() if "brackets" not in k)
    # each collapse bracket's collapsed step is a single row in the sweep scenes, but a
    # profile step has one row per marker: count the collapsed rows directly instead
    collapsed_rows = int(ds["collapsed"].values[ds["scene"].values != "obstacle"].sum())
    assert collapsed_in_brackets <= collapsed_rows
    assert used + collapsed_rows + excluded_rows == ds.sizes["obs"]


@pytest.mark.parametrize(
    ("scenes", "present", "absent"),
    [
        (["load_sweep"], {"tip", "collapse_loglik"}, {"marker", "obstacle_marker"}),
        (["profile"], {"marker"}, {"tip", "obstacle_marker"}),
        (["obstacle"], {"obstacle_marker", "obstacle_tip"}, {"tip", "marker", "collapse_loglik"}),
    ],
)
def test_only_terms_with_data_are_built(ds, scenes, present, absent):
    model = build_model(prepare(_subset(ds, scenes)), Settings())
    names = set(model.named_vars)
    assert present <= names
    assert not (absent & names)


def test_displacement_law_adds_its_threshold(ds):
    names = set(
        build_model(prepare(_subset(ds, ["load_sweep"])), Settings("displacement")).named_vars
    )
    assert {"displacement_threshold", "threshold_scatter", "collapse"} <= names


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"collapse_law": "weight"}, "collapse_law must be one of"),
        ({"law": "euler"}, "law must be 'comer' or 'seed-eq8'"),
        ({"threshold_resolution": -0.1}, r"threshold_resolution must be in \[0, 1\]"),
        ({"threshold_resolution": "fine"}, "threshold_resolution must be in"),
        ({"noise_groups": "specimen"}, r"noise_groups must be one of \('group', 'material'\)"),
    ],
)
def test_settings_reject_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Settings(**kwargs)


def _values(model, names, point):
    outs = model.replace_rvs_by_values([model[n] for n in names])
    fn = pytensor.function(model.value_vars, outs, on_unused_input="ignore")
    return fn(**point)


def test_model_logp_equals_its_numpy_twin(ds):
    data = prepare(_subset(ds, ["load_sweep", "profile"]))
    model = build_model(data, Settings())
    rng = np.random.default_rng(3)
    point = model.initial_point()
    for name in point:
        point[name] = point[name] + rng.normal(0, 0.1, point[name].shape)
    names = (
        "modulus",
        "specimen_collapse_factor",
        "collapse_factor",
        "sigma",
        "sigma_marker",
        "collapse_scatter",
        "specimen_modulus_scatter",
        "specimen_log_modulus",
        "collapse_loglik",
    )
    E, f_s, cf, sigma, sigma_m, scatter, sig_e, log_e, ll = _values(model, names, point)
    e_s = np.exp(log_e)
    # the centred specimen moduli around their material's population value
    logps = model.point_logps(point, round_vals=12)
    spec_prior = stats.norm.logpdf(log_e, np.log(E[data.spec_material]), sig_e).sum()
    np.testing.assert_allclose(logps["specimen_log_modulus"], spec_prior, rtol=1e-10)
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    # tip term: h(xi / s) is the deflection at pressure p s (xi = Q L / (p R^3))
    t = data.tip
    mu = forward.tip_deflection(
        t["load"],
        t["length"],
        t["pressure"] * scale[t["spec"]],
        t["radius"],
        t["thickness"],
        e_s[t["spec"]],
    )
    # the tip noise of each material x construction group (Settings.noise_groups = "group")
    sp = t["spec"]
    sd = sigma[data.spec_material[sp], data.spec_construction[sp]]
    tip = stats.norm.logpdf(t["y"], mu, sd).sum()
    m = data.profile
    mu = forward.deflection_profile(
        m["x"],
        m["load"],
        m["length"],
        m["pressure"] * scale[m["spec"]],
        m["radius"],
        m["thickness"],
        e_s[m["spec"]],
    )
    marker = stats.norm.logpdf(m["y"], mu, sigma_m).sum()
    np.testing.assert_allclose(logps["tip"], tip, rtol=1e-10)
    np.testing.assert_allclose(logps["marker"], marker, rtol=1e-10)
    # the collapse bracket's log-likelihood under the population law
    c = data.collapse
    group = cf[data.spec_material[c["spec"]], data.spec_construction[c["spec"]]]
    np.testing.assert_allclose(
        ll, lk.interval_logp_np(c["lo"], c["hi"], group, scatter), rtol=1e-10
    )
    # every specimen's collapse factor lies in its bracket
    lo = np.zeros(len(data.specimens))
    hi = np.full(len(data.specimens), np.inf)
    lo[c["spec"]], hi[c["spec"]] = c["lo"], c["hi"]
    assert np.all((f_s > lo) & (f_s <= hi))
    assert UNBOUNDED_STEP > 0


HINGE_RTOL = 1e-6  # loose: see its use


def _sigmoid(w):
    return 1.0 / (1.0 + np.exp(-w))


def _capped_tip(q, length, p, r, t, e):
    # the model caps xi at pi (1 - 1e-9): at the hinge the deflection is huge, not infinite
    p_cap = np.maximum(p, q * length / (r**3 * np.pi * (1 - 1e-9)))
    return forward.tip_deflection(q, length, p_cap, r, t, e)


def _displacement_joint_np(data, settings, v):
    """The displacement model's log density (constrained space), each bracket once."""
    from evertcal.calib.priors import PRIORS

    governed = settings.threshold_constructions
    cons = np.array(data.constructions)[data.spec_construction]
    thr_spec = np.isin(cons, governed)
    total = PRIORS["modulus_ratio"].scipy().logpdf(v["modulus_ratio"]).sum()
    total += stats.halfnorm(scale=0.15).logpdf(v["specimen_modulus_scatter"])
    log_modulus = np.log(v["modulus"][data.spec_material])
    total += stats.norm.logpdf(v["log_e"], log_modulus, v["specimen_modulus_scatter"]).sum()
    total += PRIORS["sigma"].scipy().logpdf(v["sigma"]).sum()
    total += PRIORS["displacement_threshold"].scipy().logpdf(v["thr"]).sum()
    total += PRIORS["collapse_scatter"].scipy().logpdf(v["thr_scatter"])
    scale = np.ones(len(data.specimens))
    c = data.collapse
    if (~thr_spec).any():
        # the load law's specimens: a factor inside the own bracket, population law on it
        total += PRIORS["collapse_factor"].scipy().logpdf(v["cf"]).sum()
        total += PRIORS["collapse_scatter"].scipy().logpdf(v["cf_scatter"])
        members = np.flatnonzero(~thr_spec)
        lo, hi = np.zeros(len(data.specimens)), np.full(len(data.specimens), np.inf)
        lo[c["spec"]], hi[c["spec"]] = c["lo"], c["hi"]
        lo, hi, w = lo[members], hi[members], v["w"]
        bounded = np.isfinite(hi)
        width = np.where(bounded, hi - lo, 1.0)
        f = np.where(bounded, lo + width * _sigmoid(w), lo + UNBOUNDED_STEP * np.exp(w))
        jac = np.where(
            bounded,
            np.log(width) + np.log(_sigmoid(w)) + np.log(_sigmoid(-w)),
            np.log(UNBOUNDED_STEP) + w,
        )
        factor_cons = [k for k in data.constructions if k not in governed]
        col = np.array([factor_cons.index(k) for k in cons[members]])
        median = v["cf"][data.spec_material[members], col]
        total += (stats.lognorm.logpdf(f, s=v["cf_scatter"], scale=median) + jac).sum()
        scale[members] = 1 + SMOOTH * np.logaddexp(0, (f - 1) / SMOOTH)
    e_s = np.exp(v["log_e"])
    t = data.tip
    sp = t["spec"]
    mu = _capped_tip(
        t["load"], t["length"], t["pressure"] * scale[sp], t["radius"], t["thickness"], e_s[sp]
    )
    sd = v["sigma"][data.spec_material[sp], data.spec_construction[sp]]
    total += stats.norm.logpdf(t["y"], mu, sd).sum()
    # each threshold specimen's bracket, once: between the modelled deflections of its last
    # held and its collapsed step, seen through the resolution
    sp = c["spec"]
    by_thr = thr_spec[sp]

    def tip(end):
        q, length, p, r, t_ = (
            c[f"{k}_{end}"] for k in ("load", "length", "pressure", "radius", "thickness")
        )
        return _capped_tip(q, length, p * scale[sp], r, t_, e_s[sp])

    a = np.where(c["has_lo"], tip("held"), 1e-12)
    b = np.where(c["has_hi"], tip("collapsed"), 1e3)
    col = np.array([list(governed).index(k) if k in governed else 0 for k in cons[sp]])
    median = v["thr"][data.spec_material[sp], col]
    spread = np.hypot(v["thr_scatter"], settings.threshold_resolution)
    ll = lk.interval_logp_np(a, b, median, spread)
    return total + ll[by_thr].sum(), ll, by_thr


@pytest.mark.parametrize(
    ("resolution", "governed"),
    [(THRESHOLD_RESOLUTION, ("everted",)), (0.0, ("everted",)), (0.0, ("everted", "straight"))],
)
def test_displacement_model_log_density_counts_each_bracket_once(ds, resolution, governed):
    data = prepare(_subset(ds, ["load_sweep", "length_sweep"]))
    settings = Settings(
        "displacement", threshold_resolution=resolution, threshold_constructions=governed
    )
    model = build_model(data, settings)
    rng = np.random.default_rng(5)
    point = model.initial_point()
    for name in point:
        point[name] = point[name] + rng.normal(0, 0.3, point[name].shape)
    every = set(governed) == set(data.constructions)
    names = [
        "modulus_ratio",
        "modulus",
        "specimen_modulus_scatter",
        "specimen_log_modulus",
        "sigma",
        "displacement_threshold",
        "threshold_scatter",
        "collapse_loglik",
    ]
    if not every:
        names += ["collapse_factor", "collapse_scatter", "specimen_collapse_w"]
    vals = dict(zip(names, _values(model, names, point), strict=True))
    v = {
        "modulus_ratio": vals["modulus_ratio"],
        "modulus": vals["modulus"],
        "specimen_modulus_scatter": vals["specimen_modulus_scatter"],
        "log_e": vals["specimen_log_modulus"],
        "sigma": vals["sigma"],
        "thr": vals["displacement_threshold"],
        "thr_scatter": vals["threshold_scatter"],
    }
    if not every:
        v.update(
            cf=vals["collapse_factor"],
            cf_scatter=vals["collapse_scatter"],
            w=vals["specimen_collapse_w"],
        )
    want, ll, by_thr = _displacement_joint_np(data, settings, v)
    assert np.isfinite(want)
    got = model.compile_logp(jacobian=False)(point)
    # with the straight tubes governed by a threshold, their held steps beyond Q_max sit at
    # the capped hinge, where d log h / d log xi is about 1e9: one rounding of xi there moves
    # the tip term by ~1e-7 of itself (HINGE_RTOL); elsewhere the two agree to rounding
    np.testing.assert_allclose(got, want, rtol=HINGE_RTOL if every else 1e-9)
    np.testing.assert_allclose(
        vals["collapse_loglik"][by_thr], ll[by_thr], rtol=HINGE_RTOL if every else 1e-8
    )
    # the threshold constructions have no collapse factor: none exists for their groups
    assert list(model.coords["threshold_construction"]) == list(governed)
    if every:
        for name in ("collapse_factor", "collapse_scatter", "specimen_collapse_factor"):
            assert name not in model.named_vars
    else:
        left = [k for k in data.constructions if k not in governed]
        assert list(model.coords["factor_construction"]) == left
        cons = np.array(data.constructions)[data.spec_construction]
        members = [s for s, k in zip(data.specimens, cons, strict=True) if k not in governed]
        assert list(model.coords["factor_specimen"]) == members


def test_displacement_law_ties_no_everted_bracket_to_the_load_law(ds):
    # the gradient of the log density in collapse_factor and collapse_scatter must not
    # change when the everted (threshold) specimens' brackets change
    data = prepare(_subset(ds, ["load_sweep"]))
    settings = Settings("displacement")
    model = build_model(data, settings)
    point = model.initial_point()
    names = ("collapse_factor", "collapse_scatter")

    def grads(d):
        m = build_model(d, settings)
        return m.compile_dlogp(vars=[m[n] for n in names])(point)

    before = grads(data)
    moved = prepare(_subset(ds, ["load_sweep"]))
    cons = np.array(moved.constructions)[moved.spec_construction[moved.collapse["spec"]]]
    everted = cons == "everted"
    assert everted.any() and (~everted).any()
    moved.collapse["lo"] = np.where(everted, 0.5 * moved.collapse["lo"], moved.collapse["lo"])
    moved.collapse["hi"] = np.where(everted, 0.9 * moved.collapse["hi"], moved.collapse["hi"])
    np.testing.assert_array_equal(grads(moved), before)
    # ... while under the load law the same change moves them
    load = Settings("load")
    m0, m1 = build_model(data, load), build_model(moved, load)
    p0 = m0.initial_point()
    g0 = m0.compile_dlogp(vars=[m0["collapse_factor"]])(p0)
    g1 = m1.compile_dlogp(vars=[m1["collapse_factor"]])(p0)
    assert not np.allclose(g0, g1)


def test_threshold_constructions_are_checked():
    with pytest.raises(ValueError, match="threshold_constructions must be a non-empty subset"):
        Settings("displacement", threshold_constructions=("inverted",))
    with pytest.raises(ValueError, match="threshold_constructions must be a non-empty subset"):
        Settings("displacement", threshold_constructions=())
    # a JSON round trip gives a list back; the settings stay equal
    assert Settings(threshold_constructions=["everted"]) == Settings()


def test_tip_slope_term_equals_its_numpy_twin(ds):
    # a profile subset with a tip-slope column: one slope per step, at the tip marker
    sub = _subset(ds, ["profile"])
    at_tip = (sub["position"].values == 0) & ~sub["collapsed"].values
    slope = np.where(at_tip, 0.05, np.nan)
    sub = sub.assign(tip_slope=("obs", slope))
    data = prepare(sub)
    assert data.slope["n"] == int(at_tip.sum())
    model = build_model(data, Settings())
    point = model.initial_point()
    names = ("specimen_collapse_factor", "specimen_log_modulus", "sigma_slope")
    f_s, log_e, sigma_t = _values(model, names, point)
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    d = data.slope
    mu = forward.tip_slope(
        d["load"],
        d["length"],
        d["pressure"] * scale[d["spec"]],
        d["radius"],
        d["thickness"],
        np.exp(log_e)[d["spec"]],
    )
    want = stats.norm.logpdf(d["y"], mu, sigma_t).sum()
    np.testing.assert_allclose(model.point_logps(point, round_vals=12)["slope"], want, rtol=1e-10)


def test_no_slope_term_without_a_slope_column(ds):
    assert "slope" not in build_model(prepare(ds), Settings()).named_vars


@pytest.mark.parametrize(
    ("groups", "dims"), [("group", ("material", "construction")), ("material", ("material",))]
)
def test_tip_noise_per_group_or_per_material(ds, groups, dims):
    data = prepare(_subset(ds, ["load_sweep"]))
    model = build_model(data, Settings(noise_groups=groups))
    assert model.named_vars_to_dims["sigma"] == dims
    point = model.initial_point()
    shape = point["sigma_log__"].shape  # distinct noise scales, so a wrong index shows
    point["sigma_log__"] = np.log(np.arange(1, np.prod(shape) + 1) * 1e-3).reshape(shape)
    f_s, log_e, sigma = _values(
        model, ["specimen_collapse_factor", "specimen_log_modulus", "sigma"], point
    )
    t = data.tip
    sp = t["spec"]
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    mu = forward.tip_deflection(
        t["load"],
        t["length"],
        t["pressure"] * scale[sp],
        t["radius"],
        t["thickness"],
        np.exp(log_e)[sp],
    )
    m, c = data.spec_material[sp], data.spec_construction[sp]
    sd = sigma[m, c] if groups == "group" else sigma[m]
    want = stats.norm.logpdf(t["y"], mu, sd).sum()
    got = model.point_logps(point, round_vals=12)["tip"]
    np.testing.assert_allclose(got, want, rtol=1e-10)


def _obstacle_models(ds, monkeypatch):
    """The model on the bundled data, and the same model with every modulus centred."""
    import evertcal.calib.model as model_module

    data = prepare(ds)
    new = build_model(data, Settings())
    with monkeypatch.context() as m:
        m.setattr(model_module, "_ratio_only", lambda data: np.zeros(0, dtype=int))
        centred = build_model(data, Settings())
    return data, new, centred


def test_obstacle_tubes_sample_the_ratio_their_data_fix(ds, monkeypatch):
    from evertcal.calib.model import _ratio_only

    data, new, centred = _obstacle_models(ds, monkeypatch)
    # functions of the whole point
    every = {"inputs": new.value_vars, "point_fn": True, "on_unused_input": "ignore"}
    only = _ratio_only(data)
    # the obstacle tubes have no known-load rows (the bundled data's obstacle scene)
    names = np.asarray(data.specimens)[only]
    assert only.size and all("obstacle" in n for n in names)
    assert "specimen_log_modulus_free" in new.named_vars
    assert "specimen_log_modulus_free" not in centred.named_vars
    rng = np.random.default_rng(4)
    point = new.initial_point()
    for k in point:
        point[k] = point[k] + rng.normal(0, 0.3, np.shape(point[k]))
    # the straight obstacle tubes past the hinge scaling's kink (no bracket: f = 0.05 e^w)
    straight = [i for i in only if data.constructions[data.spec_construction[i]] == "straight"]
    assert straight
    w = point["specimen_collapse_w"].copy()
    w[straight] = np.log(1.1 / UNBOUNDED_STEP)
    point["specimen_collapse_w"] = w
    log_e = new.compile_fn(new.replace_rvs_by_values([new["specimen_log_modulus"]])[0], **every)(
        point
    )
    f_s = new.compile_fn(new.replace_rvs_by_values([new["specimen_collapse_factor"]])[0], **every)(
        point
    )
    np.testing.assert_allclose(f_s[straight], 1.1, rtol=1e-12)
    # the shift is log s_s on those tubes alone
    scale = 1 + SMOOTH * np.logaddexp(0, (f_s - 1) / SMOOTH)
    shift = np.zeros(len(data.specimens))
    shift[only] = np.log(scale[only])
    assert np.abs(shift).max() > 1e-3
    np.testing.assert_allclose(log_e - point["specimen_log_modulus_free"], shift, atol=1e-12)
    # a change of variables with Jacobian 1: the joint log-density is the centred model's
    other = {k: v for k, v in point.items() if k != "specimen_log_modulus_free"}
    other["specimen_log_modulus"] = log_e
    a, b = new.compile_logp()(point), centred.compile_logp()(other)
    np.testing.assert_allclose(a, b, rtol=1e-10)
    # and the obstacle markers see E_s / s_s only: moving an obstacle tube's collapse
    # factor at a fixed v_s leaves their log-likelihood unchanged
    moved = dict(point)
    w = moved["specimen_collapse_w"].copy()
    w[straight] = np.log(1.2 / UNBOUNDED_STEP)
    moved["specimen_collapse_w"] = w
    terms = new.compile_fn(
        [new.logp(vars=[new["obstacle_marker"]]), new.logp(vars=[new["obstacle_tip"]])],
        **every,
    )
    f_moved = new.compile_fn(
        new.replace_rvs_by_values([new["specimen_collapse_factor"]])[0], **every
    )(moved)
    np.testing.assert_allclose(f_moved[straight], 1.2, rtol=1e-12)  # so s_s moves by 9 %
    np.testing.assert_allclose(terms(moved), terms(point), rtol=1e-10)
