"""The misspecified worlds: physics written apart from the model, and each mechanism's effect.

With every mechanism off, a world is the model's own family: its beam agrees with
:func:`evertcal.forward.tip_deflection`, and both agree with a third computation
written here (scipy quad over x with a brentq wrinkle angle at every node) and with
the classical beam below wrinkling. Each mechanism is then checked for the effect it
should have, against the same seed's base world (the tubes draw the same numbers
whatever the mechanisms), analytically where there is a closed form.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, optimize

from evertcal.datasets import load, worlds
from evertcal.datasets import world_beam as wb
from evertcal.forward import collapse_load, tip_deflection

REPO = Path(__file__).resolve().parents[2]
R, T, P, E, L = 0.0127, 50.8e-6, 10.34e3, 227e6, 0.357
Q_MAX = np.pi * P * R**3 / L
# the forward's tables are accurate to about 1e-14 and this quadrature to about 1e-12
# (measured 2e-12 at 0.99999 Q_max); within 1e-8 of the hinge y moves like 1 / (pi - xi),
# so a relative change of 1e-16 in the inputs moves y by 1e-8: input-limited there
RTOL = 1e-10
RTOL_NEAR_HINGE = 1e-7
FRACTIONS = [0.1, 0.5, 0.5001, 0.6, 0.8, 0.9, 0.95, 0.99, 0.999]


def _reference_tip(q, length, p, r, t, e, w=0.0, law="comer"):
    """y(0) = int_0^L x kappa dx by scipy quad, theta0 by brentq on the seed's eq. 2."""

    def xi_of_theta(th):
        return (
            np.pi
            * (2 * np.pi - 2 * th + np.sin(2 * th))
            / (4 * (np.sin(th) + (np.pi - th) * np.cos(th)))
        )

    def kappa(x):
        m = q * x + 0.5 * w * x * x
        xi = m / (p * r**3)
        if xi <= np.pi / 2:
            return m / (np.pi * e * t * r**3)
        th = optimize.brentq(lambda a: xi_of_theta(a) - xi, 0.0, np.pi - 1e-3, xtol=1e-15)
        s = np.sin(2 * th) if law == "comer" else np.sin(th)
        return m / (e * t * r**3) * 2 / (2 * np.pi - 2 * th + s)

    val, _ = integrate.quad(lambda x: x * kappa(x), 0, length, epsabs=0, epsrel=1e-12, limit=200)
    return val


# --- the physics, with every mechanism off ----------------------------------------------


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
@pytest.mark.parametrize("w", [0.0, 0.073, 0.3])
def test_the_world_beam_agrees_with_the_forward_model(law, w):
    q = np.array(FRACTIONS) * Q_MAX - w * L / 2  # root moment fractions as listed
    q = q[q >= 0]
    mine = wb.tip_deflection(q, L, P, R, T, E, weight=w, law=law)
    theirs = tip_deflection(q, L, P, R, T, E, law=law, weight_per_length=w)
    np.testing.assert_allclose(mine, theirs, rtol=RTOL)


@pytest.mark.parametrize("law", ["comer", "seed-eq8"])
def test_near_the_hinge_both_agree_to_the_inputs_precision(law):
    q = Q_MAX * np.array([1 - 1e-5, 1 - 1e-8])
    mine = wb.tip_deflection(q, L, P, R, T, E, law=law)
    np.testing.assert_allclose(
        mine, tip_deflection(q, L, P, R, T, E, law=law), rtol=RTOL_NEAR_HINGE
    )
    assert np.isinf(wb.tip_deflection(Q_MAX * (1 + 1e-9), L, P, R, T, E))


@pytest.mark.parametrize(
    ("fraction", "w", "law"),
    [(0.7, 0.0, "comer"), (0.95, 0.0, "comer"), (0.7, 0.2, "comer"), (0.95, 0.0, "seed-eq8")],
)
def test_both_agree_with_a_third_quadrature_written_here(fraction, w, law):
    q = fraction * Q_MAX
    ref = _reference_tip(q, L, P, R, T, E, w, law) - _reference_tip(0.0, L, P, R, T, E, w, law)
    mine = float(wb.tip_deflection(q, L, P, R, T, E, weight=w, law=law))
    theirs = float(tip_deflection(q, L, P, R, T, E, law=law, weight_per_length=w))
    # quad's own relative tolerance is 1e-12; the brentq angle adds ~1e-15 per node
    assert mine == pytest.approx(ref, rel=1e-9)
    assert theirs == pytest.approx(ref, rel=1e-9)


def test_below_wrinkling_the_beam_is_classical():
    # Q L^3 / (3 E I) + w L^4 / (8 E I), I = pi R^3 t: exact where nothing wrinkles
    q, w = 0.3 * Q_MAX, 0.05
    total = wb.tip_deflection(q, L, P, R, T, E, weight=w, relative_to_unloaded=False)
    exact = (q * L**3 / 3 + w * L**4 / 8) / (np.pi * E * T * R**3)
    assert float(total) == pytest.approx(exact, rel=1e-14)


def test_a_wrinkling_scale_is_the_law_at_that_pressure():
    q = 0.97 * Q_MAX
    got = wb.tip_deflection(q, L, P, R, T, E, scale=1.05)
    assert float(got) == pytest.approx(float(tip_deflection(q, L, 1.05 * P, R, T, E)), rel=RTOL)


def test_the_hinge_distance_series_and_direct_forms_meet():
    phi = np.array([wb.SERIES_PHI * (1 - 1e-12), wb.SERIES_PHI * (1 + 1e-12)])
    d = wb.hinge_distance(phi)
    # continuous across the switch, and pi phi^2 / 10 (1 + O(phi^2)) at the hinge
    assert d[0] == pytest.approx(d[1], rel=1e-10)
    assert float(wb.hinge_distance(np.array(1e-4))) == pytest.approx(np.pi * 1e-8 / 10, rel=1e-7)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"load": -1.0}, "load must be finite and >= 0"),
        ({"pressure": 0.0}, "pressure must be finite and > 0"),
        ({"weight": -0.1}, "weight must be finite and >= 0"),
        ({"scale": np.nan}, "scale must be finite and > 0"),
    ],
)
def test_the_world_beam_refuses_invalid_input(kw, match):
    args = {"load": 0.1, "length": L, "pressure": P, "radius": R, "thickness": T, "modulus": E}
    extra = {k: kw.pop(k) for k in ("weight", "scale") if k in kw}
    args.update(kw)
    with pytest.raises(ValueError, match=match):
        wb.tip_deflection(*args.values(), **extra)


def test_the_world_beam_refuses_an_unknown_law():
    with pytest.raises(ValueError, match="law must be one of"):
        wb.tip_deflection(0.1, L, P, R, T, E, law="eq9")
    with pytest.raises(ValueError, match="law must be one of"):
        wb.wrinkle_factor(0.5, law="eq9")


# --- independence ----------------------------------------------------------------------


def test_the_generator_imports_neither_the_forward_model_nor_the_calibration():
    # the package's own __init__ imports the forward layer, so the two modules are loaded
    # under a bare package whose forward and calib subpackages cannot be imported at all
    code = textwrap.dedent(
        f"""
        import importlib, json, sys, types
        for name in ("evertcal.forward", "evertcal.calib", "pymc", "pytensor", "numba"):
            sys.modules[name] = None
        for name, path in (("evertcal", {str(REPO / "src" / "evertcal")!r}),
                           ("evertcal.datasets", {str(REPO / "datasets")!r})):
            pkg = types.ModuleType(name)
            pkg.__path__ = [path]
            sys.modules[name] = pkg
        w = importlib.import_module("evertcal.datasets.worlds")
        frame, truth = w.generate(w.World(mechanisms="all", n_specimens=1), seed=2)
        loaded = sorted(m for m in sys.modules if m.startswith("evertcal") and sys.modules[m])
        print(json.dumps({{"rows": len(frame), "modules": loaded}}))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    got = json.loads(out.stdout)
    assert got["rows"] > 0
    assert got["modules"] == [
        "evertcal",
        "evertcal.datasets",
        "evertcal.datasets.world_beam",
        "evertcal.datasets.worlds",
    ]


# --- the generator -------------------------------------------------------------------------


def _held(frame):
    return frame[frame["collapsed"] == 0]


def _spec(truth, name):
    return truth["specimens"][name]


def _model_tip(frame, truth, *, pressure_offset=True, law="comer", weight=True, exponent=0.0):
    """What :func:`evertcal.forward.tip_deflection` gives for each held row of the table."""
    held = _held(frame)
    out = []
    for _, row in held.iterrows():
        s = _spec(truth, row["specimen"])
        p = row["pressure_Pa"] + (s["pressure_offset"] if pressure_offset else 0.0)
        e = s["modulus"] * (p / worlds.REFERENCE_PRESSURE) ** exponent
        out.append(
            float(
                tip_deflection(
                    row["load_N"],
                    row["length_m"],
                    s["wrinkle_scale"] * p,
                    row["radius_m"],
                    row["thickness_m"],
                    e,
                    law=law,
                    weight_per_length=s["weight_per_length"] if weight else 0.0,
                )
            )
        )
    return np.array(out)


@pytest.fixture(scope="module")
def base():
    return _world()


def test_the_base_world_is_the_model_forward_at_each_tubes_draws(base):
    frame, truth = base
    np.testing.assert_allclose(
        _held(frame)["tip_deflection_m"], _model_tip(frame, truth), rtol=RTOL
    )


def test_the_base_world_collapses_by_the_load_law_at_the_first_step_past_the_factor(base):
    frame, truth = base
    for name, rows in frame.groupby("specimen", sort=False):
        s = _spec(truth, name)
        qmax = collapse_load(rows["length_m"], rows["pressure_Pa"], rows["radius_m"])
        frac = (rows["load_N"] / qmax).to_numpy()
        first = int(np.flatnonzero(frac >= s["collapse_factor"])[0])
        assert rows["collapsed"].to_numpy().tolist() == [0] * first + [1]
        assert s["wrinkle_scale"] == max(1.0, s["collapse_factor"])


def test_the_table_loads_as_measurements(base):
    frame, _ = base
    ds = load(frame)
    assert ds.sizes["obs"] == len(frame)
    assert set(ds["scene"].values.astype(str)) == {"load_sweep", "length_sweep", "pressure_sweep"}
    assert int(ds["collapsed"].values.sum()) == frame["specimen"].nunique() == 36


def _noise(world, n_tubes=600, n_steps=12):
    """The noise of many tubes' sweeps, as each tube draws it."""
    e = np.array(
        [
            worlds._Tube(world, "LDPE", "everted", np.random.default_rng([9, k])).noise(n_steps)
            for k in range(n_tubes)
        ]
    )
    lag = np.corrcoef(e[:, :-1].ravel(), e[:, 1:].ravel())[0, 1]
    return {"sd": float(np.sqrt(np.mean(e**2))), "lag1": float(lag), "n": e.size}


def test_noise_is_iid_with_the_stated_sd_in_the_base_world():
    res = _noise(worlds.World())
    # 7200 values: the sd's relative SE is 1 / sqrt(2 n) ~ 0.008, lag-1's SE 1 / sqrt(n);
    # 4 SE allowed
    assert res["sd"] == pytest.approx(worlds.NOISE_SD, rel=0.035)
    assert abs(res["lag1"]) < 4 / np.sqrt(res["n"])


def test_correlated_noise_has_the_stated_lag_one_correlation_and_sd():
    res = _noise(worlds.World(mechanisms=("correlated_noise",)))
    # AR(1): lag-1's SE about sqrt((1 - rho^2) / n) ~ 0.009; the sd's relative SE
    # sqrt((1 + rho^2) / (1 - rho^2) / (2 n)) ~ 0.014; 4 SE allowed
    assert res["lag1"] == pytest.approx(worlds.NOISE_CORRELATION, abs=0.04)
    assert res["sd"] == pytest.approx(worlds.NOISE_SD, rel=0.06)


def test_the_table_carries_that_noise_on_each_held_step():
    clean, _ = _world()
    noisy, _ = _world(noise=True)
    e = (noisy["tip_deflection_m"] - clean["tip_deflection_m"]).dropna()
    # about 430 held steps: the sd's relative SE is ~0.034; 4 SE allowed
    assert len(e) > 400
    assert float(np.sqrt(np.mean(e**2))) == pytest.approx(worlds.NOISE_SD, rel=0.14)
    assert noisy["collapsed"].equals(clean["collapsed"])  # the collapse sees no noise


@functools.cache
def _world(mechanisms=(), seed=5, noise=False, **kw):
    return worlds.generate(worlds.World(mechanisms=mechanisms, **kw), seed=seed, noise=noise)


def _pair(mechanisms):
    return _world(), _world(mechanisms)


def _joined(a, b):
    left = a[0][["specimen", "step", "load_N", "length_m", "pressure_Pa", "tip_deflection_m"]]
    right = b[0][["specimen", "step", "tip_deflection_m", "collapsed"]]
    return left.merge(right, on=["specimen", "step"], suffixes=("_base", ""))


def test_tubes_draw_the_same_numbers_whatever_the_mechanisms():
    (_, ta), (_, tb) = _pair(worlds.MECHANISMS)
    assert ta["specimens"].keys() == tb["specimens"].keys()
    for name in ta["specimens"]:
        assert ta["specimens"][name]["modulus"] == tb["specimens"][name]["modulus"]


def test_self_weight_changes_nothing_below_wrinkling_and_adds_deflection_above():
    a, b = _pair(("self_weight",))
    j = _joined(a, b)
    j = j[j["collapsed"] == 0]
    # superposition holds while the whole tube is unwrinkled: read from the unloaded sag,
    # the weight cancels exactly (the classical beam is linear)
    truth = b[1]
    w = np.array([_spec(truth, s)["weight_per_length"] for s in j["specimen"]])
    q, length, p = j["load_N"], j["length_m"], j["pressure_Pa"]
    scale = np.array([_spec(truth, s)["wrinkle_scale"] for s in j["specimen"]])
    smooth = (q * length + w * length**2 / 2) / (scale * p * R**3) <= np.pi / 2
    assert smooth.sum() > 50
    np.testing.assert_allclose(j["tip_deflection_m"][smooth], j["tip_deflection_m_base"][smooth])
    assert (j["tip_deflection_m"][~smooth] > j["tip_deflection_m_base"][~smooth]).all()
    # and it is the forward model's self-weight law at every row
    np.testing.assert_allclose(_held(b[0])["tip_deflection_m"], _model_tip(*b), rtol=RTOL)
    # w = rho_A g0 2 pi R n: the schema's 0.073 N/m for everted LDPE
    assert worlds.self_weight("LDPE", "everted") == pytest.approx(0.0731, abs=5e-5)
    assert worlds.self_weight("LDPE", "straight") * 2 == worlds.self_weight("LDPE", "everted")


def test_self_weight_brings_the_collapse_forward_by_its_root_moment():
    a, b = _pair(("self_weight",))
    for name, rows in b[0].groupby("specimen", sort=False):
        s = _spec(b[1], name)
        moment = (
            rows["load_N"] * rows["length_m"] + s["weight_per_length"] * rows["length_m"] ** 2 / 2
        )
        limit = s["collapse_factor"] * np.pi * rows["pressure_Pa"] * R**3
        first = int(np.flatnonzero((moment >= limit).to_numpy())[0])
        assert len(rows) == first + 1
        assert len(rows) <= len(a[0][a[0]["specimen"] == name])


def test_a_gauge_error_is_the_model_at_the_true_pressure_and_within_the_transducers_band():
    a, b = _pair(("gauge_error",))
    offsets = np.array([s["pressure_offset"] for s in b[1]["specimens"].values()])
    assert np.abs(offsets).max() <= worlds.GAUGE_HALF_WIDTH
    assert np.abs(offsets).max() > 0.5 * worlds.GAUGE_HALF_WIDTH  # drawn across the band
    assert (b[0]["pressure_Pa"] == a[0]["pressure_Pa"].iloc[0]).any()  # recorded as planned
    np.testing.assert_allclose(_held(b[0])["tip_deflection_m"], _model_tip(*b), rtol=RTOL)
    # ignoring the offset (what the model does) misses wrinkled steps, never smooth ones
    blind = _model_tip(*b, pressure_offset=False)
    rel = np.abs(blind / _held(b[0])["tip_deflection_m"].to_numpy() - 1)
    assert rel.max() > 1e-3


def test_eq8_curvature_is_the_printed_law_and_stiffer_near_the_hinge():
    a, b = _pair(("eq8_curvature",))
    np.testing.assert_allclose(
        _held(b[0])["tip_deflection_m"], _model_tip(*b, law="seed-eq8"), rtol=RTOL
    )
    j = _joined(a, b)
    j = j[j["collapsed"] == 0]
    qmax = collapse_load(j["length_m"], j["pressure_Pa"], R)
    frac = (j["load_N"] / qmax).to_numpy()
    smooth, near = frac <= 0.5, frac >= 0.9
    np.testing.assert_allclose(j["tip_deflection_m"][smooth], j["tip_deflection_m_base"][smooth])
    # sin theta0 > sin 2 theta0 once theta0 > pi / 3: less curvature near collapse
    assert near.sum() > 5
    assert (j["tip_deflection_m"][near] < j["tip_deflection_m_base"][near]).all()


def test_a_pressure_dependent_modulus_scales_each_deflection_by_p_to_minus_beta():
    a, b = _pair(("modulus_pressure",))
    j = _joined(a, b)
    j = j[j["collapsed"] == 0]
    # E(p) = E_s (p / p_ref)^beta and y ~ 1 / E at fixed conditions: exact
    ratio = (j["pressure_Pa"] / worlds.REFERENCE_PRESSURE) ** -worlds.MODULUS_EXPONENT
    np.testing.assert_allclose(
        j["tip_deflection_m"] / j["tip_deflection_m_base"], ratio, rtol=1e-12
    )
    assert len(a[0]) == len(b[0])  # the load law does not see the modulus


def test_straight_tubes_at_the_hinge_follow_eq1_unscaled_and_collapse_at_pi():
    a, b = _pair(("straight_hinge",))
    straight = b[0][b[0]["construction"] == "straight"]
    for name, rows in straight.groupby("specimen", sort=False):
        s = _spec(b[1], name)
        assert s["wrinkle_scale"] == 1.0 and s["collapse_factor"] == 1.0
        frac = (rows["load_N"] / collapse_load(rows["length_m"], rows["pressure_Pa"], R)).to_numpy()
        assert rows["collapsed"].to_numpy().tolist() == [0] * int(np.argmax(frac >= 1)) + [1]
    np.testing.assert_allclose(_held(b[0])["tip_deflection_m"], _model_tip(*b), rtol=RTOL)
    j = _joined(a, b)
    j = j[(j["collapsed"] == 0) & j["specimen"].str.contains("straight")]
    assert (j["tip_deflection_m"] >= j["tip_deflection_m_base"] * (1 - 1e-12)).all()
    assert (j["tip_deflection_m"] > 1.05 * j["tip_deflection_m_base"]).any()
    everted = b[0][b[0]["construction"] == "everted"]
    before = a[0][a[0]["construction"] == "everted"]
    assert everted.reset_index(drop=True).equals(before.reset_index(drop=True))


def test_every_mechanism_together_is_their_composition():
    world = worlds.World(mechanisms="all")
    assert world.mechanisms == worlds.MECHANISMS
    frame, truth = worlds.generate(world, seed=5, noise=False)
    want = _model_tip(frame, truth, law="seed-eq8", exponent=worlds.MODULUS_EXPONENT)
    np.testing.assert_allclose(_held(frame)["tip_deflection_m"], want, rtol=RTOL)


def test_the_displacement_law_collapses_at_the_first_deflection_past_the_threshold():
    frame, truth = worlds.generate(worlds.World(everted_law="displacement"), seed=5, noise=False)
    ev = frame[frame["construction"] == "everted"]
    true = np.array(truth["true_tip_deflection"])[frame["construction"] == "everted"]
    ev = ev.assign(true=true)
    for name, rows in ev.groupby("specimen", sort=False):
        s = _spec(truth, name)
        assert s["collapse_law"] == "displacement" and s["wrinkle_scale"] == 1.0
        held = rows[rows["collapsed"] == 0]
        assert (held["true"] < s["displacement_threshold"]).all()
        last = rows.iloc[-1]
        y = wb.tip_deflection(
            last["load_N"],
            last["length_m"],
            last["pressure_Pa"],
            R,
            last["thickness_m"],
            s["modulus"],
        )
        assert float(y) >= s["displacement_threshold"]


@pytest.mark.parametrize(
    ("design", "label", "length", "pressure"),
    [("high-pressure", "load-hp", 0.357, 3 * worlds.PSI), ("long", "load-long", 0.508, 10.34e3)],
)
def test_the_designs_add_one_load_sweep_at_higher_pressure_or_longer_length(
    design, label, length, pressure
):
    frame, _ = worlds.generate(worlds.World(design=design, n_specimens=1), seed=1)
    extra = frame[frame["specimen"].str.contains(f"-{label}-")]
    assert extra["specimen"].nunique() == 4
    assert (extra["scene"] == "load_sweep").all()
    assert np.allclose(extra["length_m"], length) and np.allclose(extra["pressure_Pa"], pressure)
    base, _ = worlds.generate(worlds.World(n_specimens=1), seed=1)
    assert len(frame) > len(base)


def test_held_out_streams_draw_other_tubes_and_the_same_seed_is_reproducible():
    a, _ = worlds.generate(worlds.World(n_specimens=1), seed=3)
    b, _ = worlds.generate(worlds.World(n_specimens=1), seed=3)
    h, _ = worlds.generate(worlds.World(n_specimens=1), seed=3, stream=1)
    assert a.equals(b)
    assert h["specimen"].str.endswith("-h1").all()
    assert not np.allclose(a["tip_deflection_m"].iloc[:3], h["tip_deflection_m"].iloc[:3])


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"mechanisms": ("wind",)}, "mechanisms must be among"),
        ({"everted_law": "stress"}, "everted_law must be one of"),
        ({"design": "tall"}, "design must be one of"),
        ({"n_specimens": 0}, "n_specimens must be an integer >= 1"),
    ],
)
def test_a_world_refuses_what_it_does_not_know(kw, match):
    with pytest.raises(ValueError, match=match):
        worlds.World(**kw)


def test_generate_refuses_a_negative_stream():
    with pytest.raises(ValueError, match="stream must be an integer >= 0"):
        worlds.generate(worlds.World(), stream=-1)


def test_a_tuple_seed_keys_replications_and_a_negative_one_is_refused():
    a, ta = worlds.generate(worlds.World(n_specimens=1), seed=(3, 0))
    b, _ = worlds.generate(worlds.World(n_specimens=1), seed=(3, 1))
    assert ta["seed"] == [3, 0]
    assert not np.allclose(a["tip_deflection_m"].iloc[:3], b["tip_deflection_m"].iloc[:3])
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        worlds.generate(worlds.World(), seed=(3, -1))
