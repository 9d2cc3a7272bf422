"""The refit model: its log-density is build_model's, with data swapped and rows left out.

Every comparison is at fixed points with ``model.compile_logp()``: nothing here samples,
except the one slow test that compares a refit's posterior with a fresh fit's.
"""

import numpy as np
import pymc as pm
import pytensor
import pytest
from scipy import stats

from evertcal.calib import refit as rf
from evertcal.calib.model import (
    UNBOUNDED_STEP,
    Settings,
    build_model,
    factor_constructions,
    prepare,
)
from evertcal.datasets import load_default

LAWS = [Settings(), Settings(collapse_law="displacement")]


@pytest.fixture(scope="module")
def ds():
    return load_default()


def _point(model, seed=1, scale=0.1):
    rng = np.random.default_rng(seed)
    ip = model.initial_point()
    return {k: v + scale * rng.standard_normal(np.shape(v)) for k, v in ip.items()}


def _drop(ds, specimen):
    return ds.isel(obs=np.flatnonzero(ds["specimen"].values.astype(str) != specimen))


def _logp_grad_fn(model):
    """point -> (logp, {value variable: gradient}); Python-mode graphs compile fastest.

    The model's ``pm.Data`` are read at each call, so ``pm.set_data`` acts without
    compiling again.
    """
    logp = model.logp()
    names = [v.name for v in model.value_vars]
    fn = pytensor.function(
        model.value_vars,
        [logp, *pytensor.grad(logp, model.value_vars)],
        mode="FAST_COMPILE",
        on_unused_input="ignore",
    )

    def call(point):
        out = fn(**{k: point[k] for k in names})
        return float(out[0]), dict(zip(names, map(np.asarray, out[1:]), strict=True))

    return call


def _logp_grad(model, point):
    return _logp_grad_fn(model)(point)


def _flat(grads):
    return np.concatenate([np.ravel(grads[k]) for k in sorted(grads)])


@pytest.mark.parametrize("settings", LAWS, ids=lambda s: s.collapse_law)
def test_with_every_weight_1_the_refit_model_is_build_models(ds, settings):
    data = prepare(ds)
    plain = build_model(data, settings)
    refit = build_model(data, settings, refit=True)
    assert not refit.observed_RVs  # the observed terms are weighted potentials
    f_plain, f_refit = _logp_grad_fn(plain), _logp_grad_fn(refit)
    for seed in (1, 2):
        point = _point(plain, seed)
        a, ga = f_plain(point)
        b, gb = f_refit(point)
        assert b == pytest.approx(a, rel=1e-9)
        ga, gb = _flat(ga), _flat(gb)
        np.testing.assert_allclose(gb, ga, rtol=1e-7, atol=1e-9 * np.abs(ga).max())


def _modulus_key(point):
    """The specimens' free log-modulus variable: with obstacle tubes in the data it is
    ``specimen_log_modulus_free`` (log E_s itself for every tube with known-load rows)."""
    free = "specimen_log_modulus_free"
    return free if free in point else "specimen_log_modulus"


def _left_out_point(full_point, data, k, j):
    """The point of the model without specimen k (j-th of those with a collapse factor)."""
    out = dict(full_point)
    key = _modulus_key(full_point)
    out[key] = np.delete(full_point[key], k)
    out["specimen_collapse_w"] = np.delete(full_point["specimen_collapse_w"], j)
    return out


@pytest.mark.parametrize("settings", LAWS, ids=lambda s: s.collapse_law)
def test_a_left_out_specimen_adds_only_its_prior(ds, settings):
    # a straight load-sweep specimen (it has a collapse factor under both laws): its tip
    # deflections and its collapse bracket leave
    data = prepare(ds)
    name = next(s for s in data.specimens if "load" in s and "straight" in s)
    k = data.specimens.index(name)
    factor_cons = factor_constructions(data, settings)
    cons = np.asarray(data.constructions)[data.spec_construction]
    j = int(np.flatnonzero(np.isin(cons, factor_cons)).tolist().index(k))
    refit = build_model(data, settings, refit=True)
    point = _point(refit, seed=3)
    pm.set_data(rf.keep_weights(data, leave_out=[name]), model=refit)
    a, ga = _logp_grad(refit, point)

    without = prepare(_drop(ds, name))
    reduced = build_model(without, settings)
    b, gb = _logp_grad(reduced, _left_out_point(point, data, k, j))

    # the left-out specimen's latents under the population law, by scipy at the same
    # point (the shared parameters' values read from the model)
    names = ["modulus", "specimen_modulus_scatter", "collapse_factor", "collapse_scatter"]
    outs = refit.replace_rvs_by_values([refit[v] for v in names])
    fn = pytensor.function(refit.value_vars, outs, mode="FAST_COMPILE", on_unused_input="ignore")
    vals = dict(zip(names, fn(**point), strict=True))
    m, c = data.spec_material[k], data.spec_construction[k]
    log_e = point[_modulus_key(point)][k]  # a load-sweep tube: its v_s is log E_s
    prior = stats.norm.logpdf(log_e, np.log(vals["modulus"][m]), vals["specimen_modulus_scatter"])
    w = point["specimen_collapse_w"][j]
    f = UNBOUNDED_STEP * np.exp(w)  # no bracket: f = 0.05 exp(w) on (0, inf)
    cf = vals["collapse_factor"][m, factor_cons.index(data.constructions[c])]
    prior += (
        stats.lognorm.logpdf(f, s=vals["collapse_scatter"], scale=cf)
        + np.log(UNBOUNDED_STEP)
        + w  # the transform's Jacobian
    )
    assert a == pytest.approx(b + prior, rel=1e-9)
    # the gradient in the noise scales, which no latent of the left-out specimen touches,
    # is the reduced model's
    for v in ("sigma_log__", "sigma_marker_log__"):
        np.testing.assert_allclose(ga[v], gb[v], rtol=1e-7)


def _new_data(ds, seed=0):
    """Other data of the same structure: deflections and pressures moved by about 1 %."""
    rng = np.random.default_rng(seed)
    out = ds.copy()
    for v in ("tip_deflection", "deflection", "pressure"):
        out[v] = out[v] * (1.0 + 0.01 * rng.standard_normal(out.sizes["obs"]))
    return out


@pytest.mark.parametrize("settings", LAWS, ids=lambda s: s.collapse_law)
def test_swapped_data_give_the_model_built_on_them(ds, settings):
    data, new = prepare(ds), prepare(_new_data(ds))
    assert not np.allclose(new.tip["y"], data.tip["y"])  # the swap changes something
    refitter = rf.Refitter(ds, settings)  # compiles nothing until a fit
    f_refit = _logp_grad_fn(refitter.model)
    fresh = build_model(new, settings)
    point = _point(fresh, seed=4)
    before = f_refit(point)[0]
    pm.set_data(refitter.values(new), model=refitter.model)
    a, ga = f_refit(point)
    b, gb = _logp_grad(fresh, point)
    assert a == pytest.approx(b, rel=1e-9)
    ga, gb = _flat(ga), _flat(gb)
    np.testing.assert_allclose(ga, gb, rtol=1e-7, atol=1e-9 * np.abs(gb).max())
    # and differs from the logp at the build data: the data were swapped
    assert abs(before - a) > 1e-6 * abs(a)


def test_a_structure_mismatch_names_what_differs(ds):
    refitter = rf.Refitter(ds)
    name = refitter.data.specimens[0]
    with pytest.raises(ValueError, match="specimen count"):
        refitter.values(_drop(ds, name))
    cons = ds["construction"].values.astype(str).copy()
    rows = ds["specimen"].values.astype(str) == name
    cons[rows] = "straight" if cons[rows][0] == "everted" else "everted"
    other = ds.assign(construction=("obs", cons))
    with pytest.raises(ValueError, match="specimen groups"):
        refitter.values(other)
    with pytest.raises(ValueError, match=r"settings \(collapse_law: 'load' vs 'displacement'\)"):
        rf.check_structure(refitter.structure, refitter.data, Settings(collapse_law="displacement"))
    # the same structure passes, whatever the values
    rf.check_structure(refitter.structure, prepare(_new_data(ds)), Settings())


def test_refit_refuses_what_it_cannot_build(ds):
    with pytest.raises(ValueError, match="discrepancy='hsgp'"):
        rf.Refitter(ds, Settings(discrepancy="hsgp"))
    with pytest.raises(ValueError, match="errors in variables"):
        build_model(prepare(ds), Settings(pressure_accuracy=300.0), refit=True)
    assert rf.supported(prepare(ds), Settings()) is None


def test_weights_are_checked(ds):
    data = prepare(ds)
    with pytest.raises(ValueError, match="specimen 'nope' is not in the data"):
        rf.keep_weights(data, leave_out=["nope"])
    with pytest.raises(ValueError, match=r"leave_out index must be in \[0, 76\)"):
        rf.keep_weights(data, leave_out=[len(data.specimens)])
    with pytest.raises(ValueError, match="unknown names"):
        rf.keep_weights(data, weights={"tips": np.ones(3)})
    with pytest.raises(ValueError, match=r"weights\['tip'\] must be"):
        rf.keep_weights(data, weights={"tip": np.full(data.tip["n"], 0.5)})
    w = rf.keep_weights(data, leave_out=[0], weights={"tip": np.ones(data.tip["n"])})
    assert w["tip_keep"].sum() == data.tip["n"] - np.count_nonzero(data.tip["spec"] == 0)
    assert w["collapse_keep"].sum() == data.collapse["n"] - np.count_nonzero(
        data.collapse["spec"] == 0
    )


@pytest.mark.slow
def test_a_refit_agrees_with_a_fresh_fit(ds):
    import arviz as az

    from evertcal.calib.fit import calibrate

    sub = ds.isel(obs=np.flatnonzero(ds["scene"].values.astype(str) == "load_sweep"))
    refitter = rf.Refitter(sub)
    name = refitter.data.specimens[0]
    a = refitter.fit(leave_out=[name], draws=200, tune=200, chains=2, seed=1)
    b = calibrate(_drop(sub, name), draws=200, tune=200, chains=2, seed=2, progress=False)
    pa, pb = a["posterior"].to_dataset(), b["posterior"].to_dataset()
    for v in ("modulus", "collapse_factor", "sigma", "collapse_scatter"):
        ma, mb = pa[v].mean(("chain", "draw")), pb[v].mean(("chain", "draw"))
        se = np.sqrt(az.mcse(pa[[v]])[v] ** 2 + az.mcse(pb[[v]])[v] ** 2)
        z = np.abs(ma - mb) / se
        assert float(z.max()) < 4.5, (v, z.values)


# --- padding to a step plan (SBC's replications) -----------------------------------------


@pytest.mark.parametrize("law", ["load", "displacement"])
def test_a_padded_replication_has_the_log_density_of_its_own_model(law):
    """SBC's datasets end each sweep at its collapse; padded into the design's template
    (every step held, no collapse) with the later steps at weight 0 and the brackets copied,
    the compiled template has the log-density and gradient of the model built on the data."""
    from evertcal.calib import sbc

    design = sbc.Design.default(law)
    template = prepare(sbc.load_dataset(design, sbc.template_frame(design)))
    refit = build_model(template, design.settings(), refit=True)
    f_refit = _logp_grad_fn(refit)
    for rep in (0, 1):
        frame, _, _ = sbc.simulate_accepted(design, np.random.default_rng([7, rep]))
        data = prepare(sbc.load_dataset(design, frame))
        assert data.tip["n"] < template.tip["n"]  # the sweeps did end early
        padded, weights = rf.pad(template, data)
        assert weights["tip"].sum() == data.tip["n"]
        pm.set_data(
            {
                **rf.data_values(padded, design.settings()),
                **rf.keep_weights(padded, weights=weights),
            },
            model=refit,
        )
        fresh = build_model(data, design.settings())
        point = _point(fresh, seed=rep + 3)
        a, ga = f_refit(point)
        b, gb = _logp_grad(fresh, point)
        assert a == pytest.approx(b, rel=1e-9)
        ga, gb = _flat(ga), _flat(gb)
        np.testing.assert_allclose(ga, gb, rtol=1e-7, atol=1e-9 * np.abs(gb).max())


def test_pad_refuses_data_of_another_experiment(ds):
    from evertcal.calib import sbc

    design = sbc.Design.default("load")
    template = prepare(sbc.load_dataset(design, sbc.template_frame(design)))
    with pytest.raises(ValueError, match="pad: the data's materials are not the template's"):
        rf.pad(template, prepare(ds))
    longer = sbc.Design.default("load", loads_g=tuple(float(g) for g in range(4, 42)))
    more = prepare(sbc.load_dataset(longer, sbc.template_frame(longer)))
    with pytest.raises(ValueError, match=r"holds 38 steps, the template's plan 37"):
        rf.pad(template, more)
    heavier = sbc.Design.default("load", loads_g=tuple(float(g) for g in range(5, 42)))
    other = prepare(sbc.load_dataset(heavier, sbc.template_frame(heavier)))
    with pytest.raises(ValueError, match="load at its steps is not the template's plan"):
        rf.pad(template, other)
    import dataclasses

    bundled = prepare(ds)
    same, weights = rf.pad(bundled, bundled)  # its own template: every weight 1
    assert weights["tip"].all() and weights["collapse"].all()
    np.testing.assert_array_equal(same.tip["y"], bundled.tip["y"])
    moved = dataclasses.replace(
        bundled, profile={**bundled.profile, "y": bundled.profile["y"] + 1e-3}
    )
    with pytest.raises(ValueError, match="the profile term differs from the template's"):
        rf.pad(bundled, moved)
