"""The synthetic generator and the bundled default data: determinism, truth, seed summaries.

Summaries are computed from the data (as the seed computed them from its
measurements) and compared with the seed's reported numbers; each tolerance
says where it comes from.
"""

from __future__ import annotations

import io
import json

import numpy as np
import pandas as pd
import pytest

from evertcal.datasets import (
    collapse_intervals,
    default_materials_path,
    default_path,
    default_truth,
    default_truth_path,
    load,
    reported_value,
)
from evertcal.datasets import synthetic as syn
from evertcal.datasets.seed import implied_collapse_factors
from evertcal.forward import deflection_profile, load_from_tip_deflection, tip_deflection

SWEEPS = ["load_sweep", "length_sweep", "pressure_sweep"]
SCENES = [*SWEEPS, "profile", "obstacle"]
# Comparing with the model at the *tensile* modulus, as the seed did, only where eq. 1 is
# finite and not within a step of its hinge (the seed's model curve ends at collapse).
XI_MAX = 0.9 * np.pi


def values(ds, name, mask=None):
    v = ds[name].values
    return v if mask is None else v[mask]


# --- determinism and the bundled files ------------------------------------------------------


# The bundled files must regenerate wherever the package installs, but numpy's exp and log
# are not bit-identical across CPUs and library builds (a last-digit difference was seen in
# default_truth.json on another machine). Regenerated numbers are therefore compared with a
# tolerance: the truth's floats to REGEN_RTOL (a few ulps, amplified by the few hundred
# operations behind each derived number, stays far below it), and the CSVs' printed numbers
# to one unit of their last printed digit (a value on a rounding boundary may round the
# other way). Within one process, generation is bit-for-bit deterministic.
REGEN_RTOL = 1e-9


def _same_json(a, b, path="truth"):
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        for k in a:
            _same_json(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_json(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        assert b == pytest.approx(a, rel=REGEN_RTOL, abs=0), path
    else:
        assert a == b, path


def _same_csv(a: str, b: str, name: str):
    ta = pd.read_csv(io.StringIO(a), dtype=str, keep_default_na=False)
    tb = pd.read_csv(io.StringIO(b), dtype=str, keep_default_na=False)
    assert list(ta.columns) == list(tb.columns), name
    assert ta.shape == tb.shape, name
    for col in ta.columns:
        x, y = ta[col].to_numpy(), tb[col].to_numpy()
        fx = pd.to_numeric(pd.Series(x), errors="coerce").to_numpy()
        fy = pd.to_numeric(pd.Series(y), errors="coerce").to_numpy()
        text = np.isnan(fx) & (x != "")
        if text.any() or not np.isfinite(fx).any():
            np.testing.assert_array_equal(x, y, err_msg=f"{name}: {col}")
            continue
        decimals = max((len(v.split(".")[1]) for v in x if "." in v), default=0)
        np.testing.assert_array_equal(np.isnan(fx), np.isnan(fy), err_msg=f"{name}: {col}")
        ok = ~np.isnan(fx)
        unit = 10.0**-decimals
        np.testing.assert_allclose(fx[ok], fy[ok], rtol=0, atol=unit * (1 + 1e-9), err_msg=col)


def test_generate_is_deterministic_and_the_bundled_files_are_fresh(generated, tmp_path):
    frame, truth = generated
    # a second, independent run (the command line, which generates again) gives the same
    # bytes on this machine, and the bundled files the same numbers within the tolerances
    # above: they cannot go stale without this test failing
    assert syn.main(["--out", str(tmp_path)]) == 0
    fresh = {"default.csv": syn.to_csv(frame), "materials.csv": syn.to_csv(syn.materials_frame())}
    for name, bundled in [
        ("default.csv", default_path()),
        ("materials.csv", default_materials_path()),
    ]:
        written = (tmp_path / name).read_text()
        assert written == fresh[name], name
        _same_csv(written, bundled.read_text(), name)
    written = json.loads((tmp_path / "default_truth.json").read_text())
    assert written == json.loads(json.dumps(truth))
    _same_json(written, json.loads(default_truth_path().read_text()))
    _same_json(default_truth(), json.loads(json.dumps(truth)))


def test_the_regeneration_check_sees_a_real_change(generated):
    frame, truth = generated
    text = syn.to_csv(frame)
    # a last-digit flip passes, a change of two units in the last digit does not
    row = text.splitlines()[1].split(",")
    col = next(i for i, v in enumerate(row) if "." in v and v.replace(".", "").isdigit())
    dec = len(row[col].split(".")[1])
    for units, ok in ((1, True), (3, False)):
        changed = row.copy()
        changed[col] = f"{float(row[col]) + units * 10.0**-dec:.{dec}f}"
        lines = text.splitlines()
        lines[1] = ",".join(changed)
        other = "\n".join(lines) + "\n"
        if ok:
            _same_csv(text, other, "default.csv")
        else:
            with pytest.raises(AssertionError):
                _same_csv(text, other, "default.csv")
    moved = json.loads(json.dumps(truth))
    moved["seed"] = moved["seed"]
    _same_json(json.loads(json.dumps(truth)), moved)
    first = next(k for k, v in moved.items() if isinstance(v, float))
    moved[first] *= 1 + 1e-6
    with pytest.raises(AssertionError):
        _same_json(json.loads(json.dumps(truth)), moved)


def test_a_different_seed_gives_different_data(generated):
    frame, _ = generated
    other, truth = syn.generate(seed=1, n_specimens=1, n_marker_specimens=1)
    assert truth["seed"] == 1
    first = other[other["scene"] == "load_sweep"]["tip_deflection_mm"].to_numpy()
    mine = frame[frame["specimen"] == "LDPE-everted-load-1"]["tip_deflection_mm"].to_numpy()
    assert not np.array_equal(first[:5], mine[:5])


def test_round_trip_through_csv_is_si(generated, tmp_path):
    frame, _ = generated
    path = tmp_path / "gen.csv"
    path.write_text(syn.to_csv(frame))
    ds = load(path)
    g0 = 9.80665
    np.testing.assert_allclose(
        ds["load"].values, frame["load_g"].to_numpy() * 1e-3 * g0, rtol=1e-14
    )
    np.testing.assert_allclose(ds["length"].values, frame["length_m"].to_numpy(), rtol=0)
    np.testing.assert_allclose(
        ds["pressure"].values, frame["pressure_kPa"].to_numpy() * 1e3, rtol=1e-15
    )
    for name, col, scale in [
        ("radius", "radius_mm", 1e-3),
        ("thickness", "thickness_mm", 1e-3),
        ("tip_deflection", "tip_deflection_mm", 1e-3),
        ("position", "position_cm", 1e-2),
        ("deflection", "deflection_mm", 1e-3),
    ]:
        np.testing.assert_allclose(ds[name].values, frame[col].to_numpy() * scale, rtol=1e-15)
    assert ds["collapsed"].values.tolist() == frame["collapsed"].astype(bool).tolist()
    assert ds["step"].values.tolist() == frame["step"].tolist()  # derived steps agree


# --- shape of the data -------------------------------------------------------------------


def test_every_scene_material_construction_has_several_specimens(default_ds):
    df = default_ds[["specimen"]].to_dataframe()
    counts = df.groupby(["scene", "material", "construction"])["specimen"].nunique()
    assert len(counts) == 5 * 2 * 2
    assert counts.loc[SWEEPS].min() >= 3 and counts.min() >= 2
    assert 300 <= default_ds.sizes["obs"] <= 2000


def test_conditions_and_steps(default_ds):
    ds = default_ds
    scene = values(ds, "scene")
    assert np.isnan(values(ds, "load", scene == "obstacle")).all()
    assert np.isfinite(values(ds, "tip_deflection", scene == "obstacle")).all()
    np.testing.assert_allclose(values(ds, "length", scene == "load_sweep"), 0.357)
    np.testing.assert_allclose(values(ds, "length", scene == "obstacle"), 0.305)
    first_pressure = ds["pressure"].values[(scene == "pressure_sweep") & (ds["step"].values == 0)]
    np.testing.assert_allclose(first_pressure, 27580.0)
    prof = ds.isel(obs=np.flatnonzero((scene == "profile") & ~ds["collapsed"].values))
    assert set(np.round(prof["length"].values, 3)) <= {0.254, 0.305, 0.33, 0.356}
    spacing = np.diff(np.unique(prof["position"].values))
    np.testing.assert_allclose(spacing, 0.0254, rtol=1e-9)


def test_no_nan_or_inf_where_a_measurement_is(default_ds):
    ds = default_ds
    scene, collapsed = values(ds, "scene"), ds["collapsed"].values
    held_sweep = np.isin(scene, SWEEPS) & ~collapsed
    assert np.isfinite(values(ds, "tip_deflection", held_sweep)).all()
    markers = np.isin(scene, ["profile", "obstacle"]) & np.isfinite(ds["position"].values)
    assert np.isfinite(values(ds, "deflection", markers)).all()
    assert np.isnan(values(ds, "tip_deflection", np.isin(scene, SWEEPS) & collapsed)).all()
    # straight tubes held beyond the theoretical collapse (Q L > pi p R^3), with finite data
    xi = (
        ds["load"].values * ds["length"].values / (ds["pressure"].values * ds["radius"].values ** 3)
    )
    beyond = held_sweep & (xi > np.pi)
    assert beyond.sum() >= 5
    assert set(values(ds, "construction", beyond)) == {"straight"}


# --- the truth and the data agree ----------------------------------------------------------


def _truth_by_specimen(truth):
    return {s["specimen"]: s for s in truth["specimens"]}


def test_residuals_against_the_truth_are_the_stated_noise(default_ds):
    truth = default_truth()
    sp = _truth_by_specimen(truth)
    ds = default_ds
    spec = values(ds, "specimen")
    E = np.array([sp[s]["modulus"] for s in spec])
    w = np.array([sp[s]["wrinkle_scale"] for s in spec])
    args = [ds[n].values for n in ("load", "length", "pressure", "radius", "thickness")]
    held = np.isin(values(ds, "scene"), SWEEPS) & ~ds["collapsed"].values
    Q, L, p, R, t = (a[held] for a in args)
    resid = ds["tip_deflection"].values[held] - tip_deflection(Q, L, w[held] * p, R, t, E[held])
    # sd of the sample sd of n normal draws is about sd / sqrt(2 n): n ~ 400 gives 3.5 %;
    # 10 % is about 3 of those, plus rounding to 0.01 mm
    assert np.std(resid) == pytest.approx(truth["noise"]["tip_deflection_sd"], rel=0.10)
    assert abs(np.mean(resid)) < 4 * truth["noise"]["tip_deflection_sd"] / np.sqrt(held.sum())
    prof = (values(ds, "scene") == "profile") & np.isfinite(ds["position"].values)
    Q, L, p, R, t = (a[prof] for a in args)
    y = deflection_profile(ds["position"].values[prof], Q, L, w[prof] * p, R, t, E[prof])
    resid = ds["deflection"].values[prof] - y
    assert np.std(resid) == pytest.approx(truth["noise"]["marker_deflection_sd"], rel=0.10)


def test_collapse_intervals_contain_the_truth(default_ds):
    sp = _truth_by_specimen(default_truth())
    ci = collapse_intervals(default_ds)
    checked = 0
    for k in range(ci.sizes["sweep"]):
        s = sp[str(ci["specimen"].values[k])]
        if ci["kind"].values[k] != "interval":
            continue
        if ci["scene"].values[k] == "obstacle":
            if s["collapse_law"] == "displacement":  # interval on the tip displacement itself
                assert (
                    ci["held"].values[k]
                    < s["displacement_threshold"]
                    <= (ci["collapsed"].values[k])
                )
                checked += 1
            continue
        lo, hi = ci["moment_fraction_held"].values[k], ci["moment_fraction_collapsed"].values[k]
        assert lo < s["implied_collapse_factor"] <= hi, s["specimen"]
        checked += 1
    assert checked >= 30


def test_binary_observations_agree_with_the_truth(default_ds):
    sp = _truth_by_specimen(default_truth())
    ci = collapse_intervals(default_ds)
    binary = np.flatnonzero(ci["kind"].values == "binary")
    outcomes = ci["outcome"].values[binary]
    assert outcomes.any() and not outcomes.all()  # both a held and a collapsed one
    for k in binary:
        f = sp[str(ci["specimen"].values[k])]["implied_collapse_factor"]
        if ci["outcome"].values[k]:
            assert f <= ci["moment_fraction_collapsed"].values[k]
        else:
            assert f > ci["moment_fraction_held"].values[k]


def test_truth_matches_the_seed():
    truth = default_truth()
    assert truth["modulus"]["LDPE"] == pytest.approx(227e6)
    assert truth["modulus"]["nylon"] == pytest.approx(0.25 * 495e6)
    assert truth["modulus_ratio"]["nylon"] == 0.25
    for s in truth["specimens"]:
        f = s["implied_collapse_factor"]
        if s["construction"] == "straight":
            assert 1.02 <= s["collapse_factor"] <= 1.09
            assert s["wrinkle_scale"] == s["collapse_factor"]
        elif s["material"] == "nylon":
            assert 0.80 <= s["collapse_factor"] <= 0.88 and s["wrinkle_scale"] == 1.0
        else:
            assert s["collapse_law"] == "displacement"
            assert 0.75 <= f <= 0.90, s["specimen"]  # the obstacle's shorter tube is highest
    assert truth["collapse"]["LDPE"]["everted"]["law"] == "displacement"
    assert truth["collapse"]["nylon"]["straight"]["law"] == "load"


# --- the seed's summaries, computed from the data ------------------------------------------


def _sweep_intervals(ds):
    ci = collapse_intervals(ds)
    df = ci.to_dataframe()
    df = df[df["scene"].isin(SWEEPS) & (df["kind"] == "interval")]
    df = df.assign(mid=(df["moment_fraction_held"] + df["moment_fraction_collapsed"]) / 2)
    return df


def test_collapse_factors_reproduce_the_seed(default_ds):
    df = _sweep_intervals(default_ds)
    assert len(df) == 3 * 4 * 3
    means = df.groupby(["material", "construction"])["mid"].mean()
    # the brief's ranges: everted 0.80-0.88 and straight 1.02-1.09 of the theoretical condition;
    # the midpoint of an interval is within half a step of the truth, and a step is 5-6 % of
    # the condition in load and length sweeps, 12-25 % in pressure sweeps: about +-0.03 on a
    # mean over the three sweeps
    for (_, construction), mean in means.items():
        lo, hi = (0.80, 0.88) if construction == "everted" else (1.02, 1.09)
        assert lo - 0.03 <= mean <= hi + 0.03, (construction, mean)
    # every everted tube collapsed early, every straight one late
    assert (df[df["construction"] == "everted"]["moment_fraction_held"] < 1.0).all()
    assert (df[df["construction"] == "straight"]["moment_fraction_collapsed"] > 1.0).all()
    # against the seed's per-material averages (Discussion); +-0.06 is the mean half-width of
    # the intervals, since the seed's numbers are step values too
    seed = implied_collapse_factors().set_index(["scene", "material", "construction"])
    for material in ("LDPE", "nylon"):
        for construction in ("everted", "straight"):
            target = seed.loc[("all", material, construction), "collapse_factor"]
            assert means.loc[(material, construction)] == pytest.approx(target, abs=0.06)


def test_ldpe_everted_collapse_displacements(default_ds):
    df = _sweep_intervals(default_ds)
    mine = df[(df["material"] == "LDPE") & (df["construction"] == "everted")]
    for scene in ("length_sweep", "pressure_sweep"):
        d = mine[mine["scene"] == scene]["tip_deflection_held"]
        target = reported_value(
            "collapse_displacement", scene=scene, material="LDPE", construction="everted"
        )
        # 3 specimens with a last-held sd of about 5 mm: 2 standard errors is 6 mm
        assert d.mean() == pytest.approx(target, abs=6e-3), scene
        assert d.std() <= 8e-3
    # the displacement law: everted LDPE tubes collapse at similar displacements in every sweep
    by_scene = mine.groupby("scene")["tip_deflection_held"].mean()
    assert by_scene.max() - by_scene.min() < 8e-3


def _tip_errors(ds):
    held = np.isin(values(ds, "scene"), SWEEPS) & ~ds["collapsed"].values
    args = {
        n: ds[n].values[held]
        for n in (
            "load",
            "length",
            "pressure",
            "radius",
            "thickness",
            "tensile_modulus",
            "tip_deflection",
        )
    }
    xi = args["load"] * args["length"] / (args["pressure"] * args["radius"] ** 3)
    model = tip_deflection(
        args["load"],
        args["length"],
        args["pressure"],
        args["radius"],
        args["thickness"],
        args["tensile_modulus"],
    )
    df = pd.DataFrame(
        {
            "scene": ds["scene"].values[held],
            "material": ds["material"].values[held],
            "construction": ds["construction"].values[held],
            "error": np.abs(args["tip_deflection"] - model),
            "xi": xi,
        }
    )
    return df[df["xi"] < XI_MAX]


def test_tip_deflection_errors_reproduce_the_seed(default_ds):
    df = _tip_errors(default_ds)
    groups = df.groupby(["material", "scene", "construction"])["error"].mean()
    # seed: LDPE 2.2-9.3 mm per sweep and construction, nylon 8.3-29.1 mm
    assert groups.loc["LDPE"].between(1e-3, 10e-3).all()
    assert groups.loc["nylon"].between(5e-3, 35e-3).all()
    overall = df.groupby("material")["error"].mean()
    # seed: 6 mm for LDPE, 16.4 mm for nylon (Discussion)
    assert 2e-3 <= overall["LDPE"] <= 9e-3
    assert overall["nylon"] == pytest.approx(16.4e-3, abs=5e-3)


def test_nylon_effective_modulus_is_a_quarter_of_tensile(default_ds):
    ds = default_ds
    held = (
        np.isin(values(ds, "scene"), SWEEPS)
        & ~ds["collapsed"].values
        & (values(ds, "construction") == "everted")
    )
    for material, target in (("nylon", 0.25), ("LDPE", 1.0)):
        m = held & (values(ds, "material") == material)
        xi = (
            ds["load"].values[m]
            * ds["length"].values[m]
            / (ds["pressure"].values[m] * ds["radius"].values[m] ** 3)
        )
        m[m] = xi < XI_MAX
        # y = a / E: least squares in 1/E is closed form
        a = tip_deflection(
            *(ds[n].values[m] for n in ("load", "length", "pressure", "radius", "thickness")), 1.0
        )
        y = ds["tip_deflection"].values[m]
        modulus = np.sum(a * a) / np.sum(a * y)
        ratio = modulus / ds["tensile_modulus"].values[m][0]
        # 9 sweep specimens with a 10 % modulus scatter: 3.3 % standard error; 3 of them
        assert ratio == pytest.approx(target, rel=0.10), material


def test_profile_and_obstacle_errors_are_the_seeds_size(default_ds):
    ds = default_ds
    df = ds.to_dataframe().reset_index()
    prof = df[
        (df["scene"] == "profile")
        & (df["material"] == "LDPE")
        & (df["construction"] == "everted")
        & ~df["collapsed"]
    ]
    for (_, length), s in prof.groupby(["specimen", "length"]):
        model = deflection_profile(
            s["position"].values,
            s["load"].values,
            length,
            s["pressure"].values,
            s["radius"].values,
            s["thickness"].values,
            s["tensile_modulus"].values,
        )
        # seed: 1.1-4.9 mm
        assert np.abs(s["deflection"].values - model).mean() < 5e-3
    obst = df[
        (df["scene"] == "obstacle") & (df["material"] == "LDPE") & (df["construction"] == "everted")
    ]
    for (_, delta), s in obst.groupby(["specimen", "tip_deflection"]):
        L, p, R, t, E = (
            s[n].values[0] for n in ("length", "pressure", "radius", "thickness", "tensile_modulus")
        )
        if s["collapsed"].values[0]:  # buckled: the seed's straight line
            model = delta * (L - s["position"].values) / L
        else:
            Q = load_from_tip_deflection(delta, L, p, R, t, E)
            model = deflection_profile(s["position"].values, Q, L, p, R, t, E)
        # seed: 0.7-0.9 mm (curved), 1.1-1.4 mm (straight line)
        assert np.abs(s["deflection"].values - model).mean() < 2e-3
