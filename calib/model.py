"""The calibration model, assembled from the data: only the terms a dataset can inform.

Terms, each built only when its observables are present:

``tip``
    Tip deflections of the sweep scenes (load, length, pressure): Normal
    around y = Q L^3 / (3 pi E_s t R^3) h(xi_L / s_s) with noise
    ``sigma[material, construction]`` (``Settings.noise_groups = "group"``, the default:
    one group's misfit then inflates its own noise scale, not its neighbours', so it
    does not move the weight the other group's data carry), or ``sigma[material]``
    (``noise_groups = "material"``).
``slope``
    Tip slopes, where a ``tip_slope`` column gives them: Normal around
    Q L^2 / (2 pi E_s t R^3) g(xi_L / s_s) with noise ``sigma_slope`` (with
    ``self_weight = "data"``, slope(Q, w) - slope(0, w) at pressure p s_s).
``marker``
    Marker deflections of the profile scene (known load) and of the obstacle
    scene (unknown load: one latent root variable per imposed displacement,
    tied to the imposed tip displacement), Normal with noise ``sigma_marker``.
    With ``self_weight = "data"`` both are read from the sagging tube,
    y(x; Q, w) - y(x; 0, w) at pressure p s_s (:mod:`evertcal.calib.physics`).
``collapse``
    One censored observation per sweep (load, length, pressure and profile
    scenes): the critical condition lies between the last step that held and
    the first that collapsed. Under ``collapse_law="load"`` the critical root
    moment of specimen s is ``collapse_factor_s * pi p R^3``; under
    ``"displacement"`` a tube of the threshold constructions (``Settings.
    threshold_constructions``, everted by default) collapses when its tip
    deflection reaches a threshold drawn around
    ``displacement_threshold[material, threshold_construction]``; the other
    constructions keep the load law. Straight tubes collapse at the model's hinge
    (their deflection grows without bound there), so a threshold would never be
    reached first and could not be identified; and both runs then treat them
    alike, so the comparison is about the tubes the seed's claim concerns.
    The two laws share everything else, and their ``collapse`` log-likelihood
    (one value per sweep: the probability of the observed bracket under the
    population law) is what PSIS-LOO compares.

Each bracket enters the posterior once. Under the displacement law a threshold
specimen's collapse is explained by the threshold alone: it has no collapse
factor, and ``collapse_factor`` and ``collapse_scatter`` exist only for the
constructions that keep the load law (over the dimension
``factor_construction``; none at all when every construction is a threshold
construction). A table without collapse observations (no ``collapsed``
column) builds no collapse parameter.

Model discrepancy
-----------------
``Settings.discrepancy = "hsgp"`` multiplies the tip, slope and marker means, and the
displacement law's bracket-end deflections, by exp(delta_g(xi_L)): a smooth function
per (material, construction) with zero mean over the group's tip data, so that it
leaves the modulus its constant (:mod:`evertcal.calib.discrepancy`, which gives the
choices and the priors). ``"none"``, the default, builds none of it.

Specimens
---------
Each specimen has its own modulus, log E_s ~ Normal(log modulus[material], sigma_E).
Each specimen whose collapse the load law explains has its own collapse factor,
log f_s = log collapse_factor[m, c] + collapse_scatter z'_s (over ``specimen``, or
``factor_specimen`` when only some specimens have one).

Obstacle specimens
------------------
An obstacle tube's load is latent (``obstacle_u``), so its markers fix xi_L / s_s (the
shape) and Q / E_s (the amplitude), and with Q = xi_L p R^3 / L only E_s / s_s: along
log E_s - log s_s = const the data are flat. Under the scaled near-hinge law
s_s = smoothmax(1, f_s) bends that ridge at f_s = 1 over a width of ``SMOOTH``, a kink
that NUTS crosses only with tiny steps (5 times the bundled tubes: every draw at the
tree-depth limit, 15 divergences). For the specimens with no known-load rows the model
therefore samples v_s = log E_s - log s_s (``specimen_log_modulus_free``,
v_s ~ Normal(log modulus[m] - log s_s, sigma_E), the same density as the centred one:
the change of variables (log E_s, f_s) -> (v_s, f_s) has Jacobian 1) and keeps
``specimen_log_modulus`` as a Deterministic. The posterior is the same; only its
geometry changes.

Deflection beyond the theoretical collapse
------------------------------------------
Straight tubes in the seed held loads up to about 107 % of Q_max, where eq. 1
has no finite deflection. ``Settings.straight_near_hinge`` names how the model
treats the deflection there (it acts on every specimen with a collapse factor
f_s > 1, which in the seed's data are the straight tubes):

``"scaled"`` (default, the model as it has always been)
    The deflection law is scaled by the specimen's collapse factor when it
    exceeds 1: xi_eff = xi_L / s_s with s_s = smoothmax(1, f_s) (a tube stronger
    than the theory wrinkles later, and its hinge forms where it collapses),
    while a tube that collapses early (f_s < 1, eversion creases) deflects as the
    plain law until it does. Such rows are thus modelled, never dropped. The
    scaling has no mechanical basis of its own: it is a device that keeps the
    held steps beyond Q_max finite.
``"hinge"``
    The plain law, s_s = 1 for every specimen: eq. 1 as printed. A held step at or
    beyond the hinge (xi_L >= pi) is evaluated at xi = XI_CAP, where the deflection
    is finite but huge, so such data weigh against the option; it is the baseline
    that the other two are compared with (by cross-validation), and it is the
    right model for data that never pass Q_max.

``"elastica"``
    Large rotation (:mod:`evertcal.forward.elastica`): the moment arm is the
    deformed horizontal distance to the load, and under eq. 1 the deflection is
    finite beyond Q_max without any scaling (the root moment stays below
    pi p R^3). It replaces the tip deflections of the sweep scenes for every
    construction, and so also the ends of the displacement law's brackets, with
    s_s = 1: y = L Y(Q L / (p R^3), p L / (E_s t)), through the compiled Op of
    :mod:`evertcal.calib.elastica_op` and its closed-form gradient. The collapse
    factors stay nominal (Q L / (pi p R^3) at the bracket, as in the data), and
    the tip-slope, profile-marker and obstacle terms keep the scaled small-rotation
    law (their large-rotation forms are not modelled here).

Physics options
---------------
``Settings.self_weight`` ("off" | "data"), ``Settings.pressure_accuracy`` and
``Settings.radius_accuracy`` (errors in variables) are described, with their
equations and the reasons for them, in :mod:`evertcal.calib.physics`. Their
defaults build exactly the model above.

What is left out
----------------
Rows that inform no term are counted with their reason in
``ModelData.excluded``: collapsed rows (the tube is on the floor; they enter
only through the collapse term), obstacle steps where the tube buckled (their
markers lie on the straight root-to-tip line, which no parameter changes), and
the obstacle collapse brackets (their load is unknown, so the two collapse laws
would not see the same observations; LOO compares them on the rest).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import xarray as xr

from ..datasets.intervals import collapse_intervals
from . import physics
from .discrepancy import DISCREPANCIES
from .likelihood import interval_logp
from .priors import PRIORS

__all__ = [
    "COLLAPSE_LAWS",
    "NEAR_HINGE",
    "ModelData",
    "Settings",
    "build_model",
    "factor_constructions",
    "prepare",
]

COLLAPSE_LAWS = ("load", "displacement")
NOISE_GROUPS = ("group", "material")  # tip noise per material x construction, or per material
CONSTRUCTIONS = ("everted", "straight")
SWEEP_SCENES = ("load_sweep", "length_sweep", "pressure_sweep")
COLLAPSE_SCENES = (*SWEEP_SCENES, "profile")
SMOOTH = 0.005  # width of smoothmax(1, f): s = 1 + SMOOTH softplus((f - 1) / SMOOTH)
XI_CAP = np.pi * (1.0 - 1e-9)  # predictions are evaluated at most here: finite, huge
UNBOUNDED_STEP = 0.05  # scale of f_s - a for specimens with no upper bound on f_s
THRESHOLD_RESOLUTION = 0.05  # log-scale resolution of a collapse displacement (2 mm in 40)
SELF_WEIGHT = ("off", "data")  # w = 0 in the model, or the dataset's weight_per_length
NEAR_HINGE = ("scaled", "hinge", "elastica")  # Settings.straight_near_hinge (docstring)


@dataclass(frozen=True)
class Settings:
    """Model settings; saved with every calibration run."""

    collapse_law: str = "load"
    law: str = "comer"
    specimen_modulus: bool = True
    threshold_resolution: float = THRESHOLD_RESOLUTION
    threshold_constructions: tuple[str, ...] = ("everted",)
    noise_groups: str = "group"
    self_weight: str = "off"
    pressure_accuracy: float = 0.0
    radius_accuracy: float = 0.0
    straight_near_hinge: str = "scaled"
    discrepancy: str = "none"  # or "hsgp": exp(delta(xi_L)) on deflections (.discrepancy)

    def __post_init__(self):
        cons = self.threshold_constructions
        cons = (cons,) if isinstance(cons, str) else tuple(cons)
        bad = [k for k in cons if k not in CONSTRUCTIONS]
        if bad or not cons:
            raise ValueError(
                f"threshold_constructions must be a non-empty subset of {CONSTRUCTIONS}, "
                f"got {self.threshold_constructions!r}"
            )
        object.__setattr__(self, "threshold_constructions", cons)
        r = self.threshold_resolution
        if not (isinstance(r, int | float) and 0.0 <= r <= 1.0):
            raise ValueError(f"threshold_resolution must be in [0, 1] (log scale), got {r!r}")
        if self.collapse_law not in COLLAPSE_LAWS:
            raise ValueError(
                f"collapse_law must be one of {COLLAPSE_LAWS}, got {self.collapse_law!r}"
            )
        if self.noise_groups not in NOISE_GROUPS:
            raise ValueError(
                f"noise_groups must be one of {NOISE_GROUPS}, got {self.noise_groups!r}"
            )
        if self.law not in ("comer", "seed-eq8"):
            raise ValueError(f"law must be 'comer' or 'seed-eq8', got {self.law!r}")
        # physics options (self-weight, errors in variables): see calib/physics.py
        if self.self_weight not in SELF_WEIGHT:
            raise ValueError(f"self_weight must be one of {SELF_WEIGHT}, got {self.self_weight!r}")
        for name, unit in (("pressure_accuracy", "Pa"), ("radius_accuracy", "m")):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0 {unit}, got {v!r}")
        # the deflection beyond the small-rotation hinge (module docstring)
        if self.straight_near_hinge not in NEAR_HINGE:
            raise ValueError(
                f"straight_near_hinge must be one of {NEAR_HINGE}, got {self.straight_near_hinge!r}"
            )
        if self.straight_near_hinge == "elastica" and self.self_weight != "off":
            raise ValueError(
                "straight_near_hinge 'elastica' needs self_weight 'off', got "
                f"{self.self_weight!r}: self-weight is not modelled at large rotation"
            )
        # the model-discrepancy term (calib/discrepancy.py)
        if self.discrepancy not in DISCREPANCIES:
            raise ValueError(
                f"discrepancy must be one of {DISCREPANCIES}, got {self.discrepancy!r}"
            )

    def to_dict(self) -> dict:
        """The settings as a plain dict."""
        return asdict(self)


@dataclass
class ModelData:
    """The arrays each term needs, in SI units, with index maps into the coordinates."""

    materials: list[str]
    constructions: list[str]
    specimens: list[str]
    spec_material: np.ndarray
    spec_construction: np.ndarray
    tensile: np.ndarray  # per material, NaN where unknown
    tip: dict = field(default_factory=dict)
    slope: dict = field(default_factory=dict)
    profile: dict = field(default_factory=dict)
    obstacle: dict = field(default_factory=dict)
    collapse: dict = field(default_factory=dict)
    excluded: dict = field(default_factory=dict)
    sweeps: list = field(default_factory=list)  # "specimen/scene", indexed by each term's "sweep"
    accuracy: dict = field(default_factory=dict)  # the data's, per sweep / specimen (NaN: none)

    def coords(self) -> dict:
        """Coordinates for the PyMC model."""
        out = {
            "material": self.materials,
            "construction": self.constructions,
            "specimen": self.specimens,
        }
        for name, term in (
            ("tip", self.tip),
            ("slope", self.slope),
            ("marker", self.profile),
            ("collapse", self.collapse),
        ):
            if term:
                out[f"{name}_obs"] = np.arange(term["n"])
        if self.obstacle:
            out["obstacle_step"] = np.arange(self.obstacle["n_steps"])
            out["obstacle_marker_obs"] = np.arange(self.obstacle["n"])
        return out


def _weight(ds: xr.Dataset) -> np.ndarray:
    """The rows' self-weight w in N/m (0 where the dataset has no such variable)."""
    if "weight_per_length" in ds:
        return np.nan_to_num(ds["weight_per_length"].values.astype(float), nan=0.0)
    return np.zeros(ds.sizes["obs"])


def _sweep_keys(ds: xr.Dataset) -> np.ndarray:
    """Each row's sweep, ``"specimen/scene"`` (the errors-in-variables pressure groups)."""
    spec = ds["specimen"].values.astype(str).astype(object)
    return (spec + "/" + ds["scene"].values.astype(str).astype(object)).astype(str)


def _largest(ds: xr.Dataset, name: str, keys: np.ndarray, names: list) -> np.ndarray:
    """The largest given value of ``name`` over each group's rows (NaN where none is given)."""
    out = np.full(len(names), np.nan)
    if name not in ds:
        return out
    vals = ds[name].values.astype(float)
    pos = {k: i for i, k in enumerate(names)}
    for k, v in zip(keys, vals, strict=True):
        if np.isfinite(v):
            i = pos[k]
            out[i] = v if np.isnan(out[i]) else max(out[i], v)
    return out


def _conditions(ds: xr.Dataset, idx: np.ndarray) -> dict:
    out = {
        k: ds[k].values[idx].astype(float)
        for k in ("load", "length", "pressure", "radius", "thickness")
    }
    out["weight"] = _weight(ds)[idx]
    keys = _sweep_keys(ds)
    names = list(dict.fromkeys(keys))
    pos = {k: i for i, k in enumerate(names)}
    out["sweep"] = np.array([pos[k] for k in keys[idx]], dtype=int)
    return out


def prepare(ds: xr.Dataset) -> ModelData:
    """Split a loaded dataset into the model's terms, counting every row left out."""
    scene = ds["scene"].values.astype(str)
    collapsed = ds["collapsed"].values.astype(bool)
    spec_names = list(dict.fromkeys(ds["specimen"].values.astype(str)))
    spec_index = {s: i for i, s in enumerate(spec_names)}
    materials = sorted(set(ds["material"].values.astype(str)))
    constructions = sorted(set(ds["construction"].values.astype(str)))
    obs_spec = np.array([spec_index[s] for s in ds["specimen"].values.astype(str)])
    first = {s: int(np.flatnonzero(obs_spec == i)[0]) for i, s in enumerate(spec_names)}
    spec_material = np.array(
        [materials.index(str(ds["material"].values[first[s]])) for s in spec_names]
    )
    spec_construction = np.array(
        [constructions.index(str(ds["construction"].values[first[s]])) for s in spec_names]
    )
    tensile = np.full(len(materials), np.nan)
    if "tensile_modulus" in ds:
        for i, m in enumerate(materials):
            vals = ds["tensile_modulus"].values[ds["material"].values.astype(str) == m]
            vals = vals[np.isfinite(vals)]
            if vals.size:
                tensile[i] = float(vals[0])
    data = ModelData(
        materials, constructions, spec_names, spec_material, spec_construction, tensile
    )
    data.sweeps = list(dict.fromkeys(_sweep_keys(ds)))
    data.accuracy = {
        "pressure": _largest(ds, "pressure_accuracy", _sweep_keys(ds), data.sweeps),
        "radius": _largest(ds, "radius_accuracy", ds["specimen"].values.astype(str), spec_names),
    }
    used = np.zeros(ds.sizes["obs"], dtype=bool)
    excluded: dict[str, int] = {}

    def exclude(mask, reason):
        n = int(np.count_nonzero(mask & ~used))
        if n:
            excluded[reason] = excluded.get(reason, 0) + n
        used[mask] = True

    y = ds["tip_deflection"].values
    # a table without a ``collapsed`` column observed no collapse: no collapse term, so no
    # collapse factor scales the hinge, and the plain law has no finite deflection at or
    # beyond it (Q L >= pi p R^3): such steps are left out, and counted
    observed = bool(ds.attrs.get("collapse_observed", 1))
    if not observed:
        with np.errstate(invalid="ignore"):
            xi = ds["load"].values * ds["length"].values
            xi = xi / (ds["pressure"].values * ds["radius"].values ** 3)
        exclude(
            xi >= XI_CAP,
            "held steps at or beyond the plain law's hinge (no collapse observations)",
        )
    tip = np.flatnonzero(np.isin(scene, SWEEP_SCENES) & ~collapsed & np.isfinite(y) & ~used)
    if tip.size:
        data.tip = {
            "n": tip.size,
            "obs": tip,
            "spec": obs_spec[tip],
            "y": y[tip],
            **_conditions(ds, tip),
        }
        used[tip] = True

    if "tip_slope" in ds:
        slope = ds["tip_slope"].values
        rows = np.flatnonzero(~collapsed & np.isfinite(slope) & np.isfinite(ds["load"].values))
        if rows.size:
            data.slope = {
                "n": rows.size,
                "obs": rows,
                "spec": obs_spec[rows],
                "y": slope[rows],
                **_conditions(ds, rows),
            }
            used[rows] = True

    pos, defl = ds["position"].values, ds["deflection"].values
    markers = np.isfinite(pos) & np.isfinite(defl) & ~collapsed
    prof = np.flatnonzero(markers & (scene == "profile") & np.isfinite(ds["load"].values))
    if prof.size:
        keys = list(zip(obs_spec[prof], ds["step"].values[prof], strict=True))
        steps = list(dict.fromkeys(keys))
        step_of = np.array([steps.index(k) for k in keys])
        data.profile = {
            "step": step_of,
            "head": np.array([keys.index(k) for k in steps]),
            "n": prof.size,
            "obs": prof,
            "spec": obs_spec[prof],
            "x": pos[prof],
            "y": defl[prof],
            **_conditions(ds, prof),
        }
        used[prof] = True

    obst = np.flatnonzero(markers & (scene == "obstacle") & np.isfinite(y))
    if obst.size:
        keys = list(zip(obs_spec[obst], ds["step"].values[obst], strict=True))
        steps = list(dict.fromkeys(keys))
        step_of = np.array([steps.index(k) for k in keys])
        head = np.array([obst[keys.index(k)] for k in steps])
        data.obstacle = {
            "n": obst.size,
            "n_steps": len(steps),
            "obs": obst,
            "step": step_of,
            "x": pos[obst],
            "y": defl[obst],
            "step_spec": obs_spec[head],
            "imposed": y[head],
            **{k: v for k, v in _conditions(ds, head).items() if k != "load"},
        }
        used[obst] = True

    ci = collapse_intervals(ds)
    keep = np.isin(ci["scene"].values.astype(str), COLLAPSE_SCENES) & observed
    if keep.any():
        c = ci.isel(sweep=np.flatnonzero(keep))
        lo = np.nan_to_num(c["moment_fraction_held"].values, nan=0.0)
        hi = np.where(c["outcome"].values, c["moment_fraction_collapsed"].values, np.inf)
        term = {
            "n": int(keep.sum()),
            "spec": np.array([spec_index[s] for s in c["specimen"].values.astype(str)]),
            "lo": lo,
            "hi": hi,
            "scene": c["scene"].values.astype(str),
            "kind": c["kind"].values.astype(str),
            "has_lo": c["held_obs"].values >= 0,
            "has_hi": c["outcome"].values.astype(bool),
        }
        swept = [f"{a}/{b}" for a, b in zip(c["specimen"].values, c["scene"].values, strict=True)]
        term["sweep"] = np.array([data.sweeps.index(k) for k in swept], dtype=int)
        for end in ("held", "collapsed"):
            for k in ("load", "length", "pressure", "radius", "thickness"):
                term[f"{k}_{end}"] = np.nan_to_num(c[f"{k}_{end}"].values, nan=1.0)
            rows = c[f"{end}_obs"].values.astype(int)
            term[f"weight_{end}"] = np.where(rows >= 0, _weight(ds)[np.maximum(rows, 0)], 0.0)
        # the root moment Q L + w L^2 / 2 as a fraction of pi p R^3 (Settings.self_weight)
        for end, key, present, absent in (
            ("held", "lo", term["has_lo"], 0.0),
            ("collapsed", "hi", term["has_hi"], np.inf),
        ):
            sag = term[f"weight_{end}"] * term[f"length_{end}"] ** 2 / 2.0
            sag = sag / (np.pi * term[f"pressure_{end}"] * term[f"radius_{end}"] ** 3)
            term[f"{key}_weighted"] = np.where(present, term[key] + sag, absent)
        data.collapse = term
        step = ds["step"].values
        for i in range(term["n"]):
            sp = spec_index[str(c["specimen"].values[i])]
            sweep = (obs_spec == sp) & (scene == str(c["scene"].values[i]))
            if c["outcome"].values[i]:
                used |= sweep & collapsed
            h = int(c["held_obs"].values[i])
            if h >= 0:  # the last held step is the bracket's lower end, read or not
                used |= sweep & (step == step[h])
        exclude(
            np.isin(scene, COLLAPSE_SCENES) & ~collapsed & observed,
            "held steps without a reading below the last held one (its bound implies them)",
        )
    exclude(
        collapsed & (scene == "obstacle"),
        "obstacle markers of a buckled tube (straight-line model)",
    )
    exclude(collapsed & (scene != "obstacle"), "collapsed rows with no collapse bracket")
    exclude(np.ones_like(used), "rows with no observable for any term")
    if observed and ci.sizes["sweep"] and (~keep).any():
        excluded["obstacle collapse brackets (sweeps, load unknown)"] = int((~keep).sum())
    data.excluded = excluded
    return data


def factor_constructions(data: ModelData, settings: Settings) -> list[str]:
    """The constructions whose collapse the load law explains (they get ``collapse_factor``).

    Under the load law, every construction; under the displacement law, those that are
    not threshold constructions. None at all when the data hold no collapse observation
    (a table of deflections only): then no collapse parameter exists.
    """
    if not data.collapse:
        return []
    if settings.collapse_law == "load":
        return list(data.constructions)
    return [c for c in data.constructions if c not in settings.threshold_constructions]


def _specimen_collapse_factors(
    data: ModelData, cf, scatter, members, spec_factor, dim: str, keep=None
):
    """Per-specimen collapse factors f_s of the load-law specimens, inside their own brackets.

    ``members`` indexes the specimens whose collapse the load law explains (all of them
    under the load law; under the displacement law those outside the threshold
    constructions); ``cf`` is indexed by (material, ``spec_factor``), the position of
    each specimen's construction among the factor constructions. A specimen that held
    at moment fraction a and collapsed at b has a < f_s <= b
    (f_s = a + (b - a) sigmoid(w)); without a collapse only f_s > a is known
    (f_s = a + 0.05 exp(w)), a = 0 without a held step. f_s is also
    part of the deflection model, in which smoothmax(1, f_s) scales wrinkling and the
    hinge when f_s exceeds 1 (straight tubes). The population law
    log f_s ~ Normal(log collapse_factor[m, c], collapse_scatter) enters as a potential
    with the transform's Jacobian. Sampling f_s inside its bracket is exact interval
    censoring, and keeps every held step's deflection finite. A threshold specimen has
    no f_s: its bracket enters the posterior once, through the threshold.

    ``keep`` (refit models, :mod:`evertcal.calib.refit`): the brackets' 0/1 weights; a
    bracket of weight 0 bounds nothing (a = 0, b = infinity), so that specimen's f_s
    follows the population law alone.
    """
    import pymc as pm
    import pytensor.tensor as pt

    n_all = len(data.specimens)
    c = data.collapse
    if c and keep is not None:  # bracket ends are data (calib/refit.py)
        on = keep > 0
        lo = pt.set_subtensor(pt.zeros(n_all)[c["spec"]], pt.switch(on, c["lo"], 0.0))
        hi = pt.set_subtensor(pt.full((n_all,), np.inf)[c["spec"]], pt.switch(on, c["hi"], np.inf))
        lo, hi = lo[members], hi[members]
        bounded = pt.isfinite(hi)
        width = pt.switch(bounded, hi - lo, 1.0)
        log_width = pt.log(width)
    elif c and not isinstance(c["lo"], np.ndarray):  # latent conditions (calib/physics.py)
        lo, hi, bounded = physics.member_brackets(c, n_all, members)
        width = pt.switch(bounded, hi - lo, 1.0)
        log_width = pt.log(width)
    else:
        lo, hi = np.zeros(n_all), np.full(n_all, np.inf)
        if c:
            lo[c["spec"]] = c["lo"]
            hi[c["spec"]] = c["hi"]
        lo, hi = lo[members], hi[members]
        bounded = np.isfinite(hi)
        width = np.where(bounded, hi - lo, 1.0)
        log_width = np.log(width)
    n = members.size
    # w = 0 is mid-bracket, or 5 % above the last held step where there is no upper bound
    w = pm.Flat("specimen_collapse_w", dims=dim)
    f_b = lo + width * pm.math.sigmoid(w)
    f_u = lo + UNBOUNDED_STEP * pt.exp(w)
    f_s = pt.switch(bounded, f_b, f_u)
    log_jac = pt.switch(
        bounded,
        log_width + pt.log(pm.math.sigmoid(w)) + pt.log(pm.math.sigmoid(-w)),
        np.log(UNBOUNDED_STEP) + w,
    )
    group = cf[data.spec_material[members], spec_factor[members]]
    logpdf = -pt.log(f_s * scatter) - 0.5 * ((pt.log(f_s) - pt.log(group)) / scatter) ** 2
    pm.Potential("specimen_collapse_prior", (logpdf + log_jac).sum() - 0.5 * n * np.log(2 * np.pi))
    return pm.Deterministic("specimen_collapse_factor", f_s, dims=dim)


def _ratio_only(data: ModelData) -> np.ndarray:
    """The specimens whose data fix E_s / s_s alone: obstacle tubes without a known load.

    An obstacle step's load is latent (``obstacle_u``): its markers fix xi_L / s_s and their
    amplitude Q L^3 / (E_s ...) h, hence Q / E_s, so with Q = xi s_s p R^3 / L only
    E_s / s_s is known. A specimen with known-load rows (tip, slope, profile) is not one.
    """
    if not data.obstacle:
        return np.zeros(0, dtype=int)
    known = [getattr(data, k)["spec"] for k in ("tip", "slope", "profile") if getattr(data, k)]
    known = np.concatenate(known) if known else np.zeros(0, dtype=int)
    return np.setdiff1d(np.unique(data.obstacle["step_spec"]), known)


def _smoothmax1(f):
    import pytensor.tensor as pt

    return 1.0 + SMOOTH * pt.softplus((f - 1.0) / SMOOTH)


def _discrepancy(data: ModelData, settings: Settings, model):
    """``apply(y, Q, L, p, R, spec)``: y exp(delta_g(xi_L)) at constant conditions, or y itself.

    Builds the discrepancy's variables (:mod:`evertcal.calib.discrepancy`) over the
    tip deflections' xi_L when ``settings.discrepancy == "hsgp"``.
    """
    if settings.discrepancy == "none":
        return lambda y, q, length, p, r, sp: y  # today's model, graph for graph
    import pytensor.tensor as pt

    from .discrepancy import add_to_model, build_basis

    if not data.tip:
        raise ValueError(
            f"discrepancy={settings.discrepancy!r} needs sweep tip deflections "
            "(load, length or pressure sweeps) to be informed; the data have none"
        )
    d = data.tip
    xi = d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3)
    sp = d["spec"]
    # orthogonal to the constants the moduli give log y: the group's, and with a modulus
    # per specimen each specimen's (its level is its modulus's, only its shape is delta's)
    by_specimen = settings.specimen_modulus
    basis = build_basis(
        xi,
        data.spec_material[sp],
        data.spec_construction[sp],
        len(data.materials),
        len(data.constructions),
        specimen=sp if by_specimen else None,
        n_specimen=len(data.specimens),
    )
    delta = add_to_model(basis, model)

    def apply(y, q, length, p, r, spec):
        x = np.asarray(q * length / (p * r**3), dtype=np.float64)
        g = (data.spec_material[spec], data.spec_construction[spec])
        return y * pt.exp(delta(x, *g, spec if by_specimen else None))

    return apply


def build_model(data: ModelData, settings: Settings, functions=None, *, refit: bool = False):
    """The PyMC model for ``data`` under ``settings``; only terms with data are built.

    ``refit=True`` builds the same model with every observation and condition as
    ``pm.Data`` and 0/1 weights per observation, the observed terms as weighted
    Potentials (:mod:`evertcal.calib.refit`, which states the choices); by default the
    data are constants and the terms observed variables.

    ``functions`` may replace the universal functions, as a pair
    ``(deflection_factor, slope_factor)`` of callables ``f(xi, law) -> tensor``
    (the benchmark's naive baseline does); by default the compiled Ops of
    :mod:`evertcal.calib.ops`.
    """
    import pymc as pm
    import pytensor.tensor as pt

    if functions is None:
        from .ops import deflection_factor, slope_factor
    else:
        deflection_factor, slope_factor = functions

    law = settings.law
    data = physics.weighted_data(data, settings)
    weighted = settings.self_weight == "data"
    with pm.Model(coords=data.coords()) as model:
        data = physics.latent_conditions(data, settings, model)  # errors in variables
        keep = None
        if refit:  # observations and conditions as pm.Data, with their weights
            from .refit import shared_data

            data, keep = shared_data(data, settings)

        def observe(name, mu, sigma, y, dims, term):
            if keep is None:
                return pm.Normal(name, mu=mu, sigma=sigma, observed=y, dims=dims)
            # sum_i w_i log Normal(y_i | mu_i, sigma_i): at w = 1 the observed variable's
            # value (a left-out row adds 0, even where its logp would be -inf)
            lp = pm.logp(pm.Normal.dist(mu=mu, sigma=sigma), y)
            return pm.Potential(name, pt.switch(keep[term] > 0, keep[term] * lp, 0.0).sum())

        if np.isfinite(data.tensile).all():
            ratio = PRIORS["modulus_ratio"].pymc("modulus_ratio", dims="material")
            modulus = pm.Deterministic("modulus", ratio * data.tensile, dims="material")
        else:
            modulus = PRIORS["modulus"].pymc("modulus", dims="material")
        factor_cons = factor_constructions(data, settings)
        cf = cf_scatter = None
        scaled = False
        scale_s = pt.ones(len(data.specimens))
        if factor_cons:
            # the load law's groups; under the load law they are all of ``construction``
            every = factor_cons == list(data.constructions)
            cdim = "construction" if every else "factor_construction"
            if not every:
                model.add_coord(cdim, factor_cons)
            pos = {k: i for i, k in enumerate(factor_cons)}
            names = np.asarray(data.constructions)[data.spec_construction]
            members = np.flatnonzero(np.isin(names, factor_cons))
            spec_factor = np.array([pos.get(k, -1) for k in names], dtype=int)
            sdim = "specimen"
            if members.size != len(data.specimens):
                sdim = "factor_specimen"
                model.add_coord(sdim, [data.specimens[i] for i in members])
            cf = PRIORS["collapse_factor"].pymc("collapse_factor", dims=("material", cdim))
            cf_scatter = PRIORS["collapse_scatter"].pymc("collapse_scatter")
            f_s = _specimen_collapse_factors(
                data,
                cf,
                cf_scatter,
                members,
                spec_factor,
                sdim,
                None if keep is None else keep["collapse"],
            )
            # "hinge": s_s = 1, the plain law; "elastica" scales only the other terms
            scaled = settings.straight_near_hinge != "hinge"
            if scaled and sdim == "specimen":  # every specimen has a factor (the load law)
                scale_s = _smoothmax1(f_s)
            elif scaled:
                scale_s = pt.set_subtensor(scale_s[members], _smoothmax1(f_s))
        if settings.specimen_modulus:
            # centred: every specimen's deflections pin its own modulus, so the
            # non-centred form mixes worse (bundled data, 4 x 1000 draws: minimum bulk
            # ESS 228 non-centred, 747 centred, at the same wall time)
            sigma_e = pm.HalfNormal("specimen_modulus_scatter", 0.15)
            mu_e = pt.log(modulus[data.spec_material])
            ratio_only = _ratio_only(data)
            if ratio_only.size and factor_cons and scaled:
                # these specimens' data fix E_s / s_s alone (module docstring, "Obstacle
                # specimens"): sample v_s = log E_s - log s_s, where the posterior is smooth
                shift = pt.set_subtensor(
                    pt.zeros(len(data.specimens))[ratio_only], pt.log(scale_s[ratio_only])
                )
                free = pm.Normal(
                    "specimen_log_modulus_free", mu_e - shift, sigma_e, dims="specimen"
                )
                log_e = pm.Deterministic("specimen_log_modulus", free + shift, dims="specimen")
            else:
                log_e = pm.Normal("specimen_log_modulus", mu_e, sigma_e, dims="specimen")
            e_s = pt.exp(log_e)
        else:
            e_s = modulus[data.spec_material]
        by_group = settings.noise_groups == "group"
        sigma = PRIORS["sigma"].pymc(
            "sigma", dims=("material", "construction") if by_group else "material"
        )

        # the discrepancy factor exp(delta_g(xi_L)) of the deflection-type terms; 1 without
        discrepancy = _discrepancy(data, settings, model)

        def sigma_of(sp):
            if by_group:
                return sigma[data.spec_material[sp], data.spec_construction[sp]]
            return sigma[data.spec_material[sp]]

        def plain_tip_mean(sp, q, length, p, r, t, w):
            if weighted:  # y(Q, w) - y(0, w) at pressure p s (calib/physics.py)
                return physics.weighted_tip_mean(q, length, p, r, t, w, e_s[sp], scale_s[sp], law)
            if settings.straight_near_hinge == "elastica":
                from .elastica_op import elastica_deflection

                a = q * length / (p * r**3)  # unscaled: the elastica is finite beyond Q_max
                return length * elastica_deflection(a, p * length / (e_s[sp] * t), law), a
            zeta = pt.minimum(q * length / (p * r**3) / scale_s[sp], XI_CAP)
            pref = q * length**3 / (3 * np.pi * e_s[sp] * t * r**3)
            return pref * deflection_factor(zeta, law), zeta

        def tip_mean(sp, q, length, p, r, t, w):
            # whichever loads and geometry, times the group's exp(delta(xi_L)) (1 without)
            mu, zeta = plain_tip_mean(sp, q, length, p, r, t, w)
            return discrepancy(mu, q, length, p, r, sp), zeta

        if data.tip:
            d = data.tip
            mu, _ = tip_mean(
                d["spec"],
                d["load"],
                d["length"],
                d["pressure"],
                d["radius"],
                d["thickness"],
                d["weight"],
            )
            observe("tip", mu, sigma_of(d["spec"]), d["y"], "tip_obs", "tip")

        if data.slope:
            d = data.slope
            zeta = pt.minimum(
                d["load"] * d["length"] / (d["pressure"] * d["radius"] ** 3) / scale_s[d["spec"]],
                XI_CAP,
            )
            pref = (
                d["load"]
                * d["length"] ** 2
                / (2 * np.pi * e_s[d["spec"]] * d["thickness"] * d["radius"] ** 3)
            )
            sigma_t = PRIORS["sigma_slope"].pymc("sigma_slope")
            if weighted:  # slope(Q, w) - slope(0, w) at pressure p s (calib/physics.py)
                sp = d["spec"]
                cond = (d[k] for k in ("load", "length", "pressure", "radius", "thickness"))
                mu = physics.weighted_slope_mean(*cond, d["weight"], e_s[sp], scale_s[sp], law)
            else:
                mu = pref * slope_factor(zeta, law)
            mu = discrepancy(mu, d["load"], d["length"], d["pressure"], d["radius"], d["spec"])
            observe("slope", mu, sigma_t, d["y"], "slope_obs", "slope")

        if data.profile or data.obstacle:
            sigma_m = PRIORS["sigma_marker"].pymc("sigma_marker")

        def shape(zeta_step, step, r):
            # y(x) / (Q L^3 / (3 pi E t R^3)) = h_L - r^3 h_x - 3/2 r (g_L - r^2 g_x);
            # h_L and g_L once per step, h_x and g_x once per marker
            hl, gl = deflection_factor(zeta_step, law), slope_factor(zeta_step, law)
            zx = r * zeta_step[step]
            hx, gx = deflection_factor(zx, law), slope_factor(zx, law)
            return hl[step] - r**3 * hx - 1.5 * r * (gl[step] - r * r * gx), hl

        if data.profile and weighted:  # y(x; Q, w) - y(x; 0, w) at p s (calib/physics.py)
            d = data.profile
            sp = d["spec"]
            cond = (d[k] for k in ("load", "length", "pressure", "radius", "thickness"))
            mu = physics.weighted_profile_mean(
                d["x"], *cond, d["weight"], e_s[sp], scale_s[sp], law
            )
            mu = discrepancy(mu, d["load"], d["length"], d["pressure"], d["radius"], sp)
            observe("marker", mu, sigma_m, d["y"], "marker_obs", "profile")
        elif data.profile:
            d = data.profile
            h = d["head"]  # the first marker row of each step
            zeta = pt.minimum(
                d["load"][h]
                * d["length"][h]
                / (d["pressure"][h] * d["radius"][h] ** 3)
                / scale_s[d["spec"][h]],
                XI_CAP,
            )
            pref = (
                d["load"]
                * d["length"] ** 3
                / (3 * np.pi * e_s[d["spec"]] * d["thickness"] * d["radius"] ** 3)
            )
            s, _ = shape(zeta, d["step"], d["x"] / d["length"])
            s = discrepancy(s, d["load"], d["length"], d["pressure"], d["radius"], d["spec"])
            observe("marker", pref * s, sigma_m, d["y"], "marker_obs", "profile")

        if data.obstacle:
            d = data.obstacle
            u = pm.Normal("obstacle_u", 0.0, 1.5, dims="obstacle_step")
            sp = d["step_spec"]
            if weighted:  # the load's share of what the sag leaves standing (calib/physics.py)
                room = pt.maximum(np.pi - physics.obstacle_sag(d, scale_s[sp]), 0.0)
                zeta_step = pm.Deterministic(
                    "obstacle_xi", room * pm.math.sigmoid(u), dims="obstacle_step"
                )
            else:
                zeta_step = pm.Deterministic(
                    "obstacle_xi", np.pi * pm.math.sigmoid(u), dims="obstacle_step"
                )
            load = pm.Deterministic(
                "obstacle_load",
                zeta_step * scale_s[sp] * d["pressure"] * d["radius"] ** 3 / d["length"],
                dims="obstacle_step",
            )
            pref_step = (
                load * d["length"] ** 3 / (3 * np.pi * e_s[sp] * d["thickness"] * d["radius"] ** 3)
            )
            st = d["step"]
            if weighted:  # markers and tip from the sagging tube at p s (calib/physics.py)
                mu, tip_pred = physics.weighted_obstacle_means(
                    d, zeta_step, e_s[sp], scale_s[sp], law
                )
            else:
                s, h_step = shape(zeta_step, st, d["x"] / d["length"][st])
                mu = pref_step[st] * s
                tip_pred = pref_step * h_step
            observe("obstacle_marker", mu, sigma_m, d["y"], "obstacle_marker_obs", "obstacle")
            observe(
                "obstacle_tip", tip_pred, sigma_m, d["imposed"], "obstacle_step", "obstacle_step"
            )

        if data.collapse:
            c = data.collapse
            sp = c["spec"]
            group = (data.spec_material[sp], data.spec_construction[sp])
            # which sweeps the threshold governs: under the displacement law, those of the
            # threshold constructions; every other sweep keeps the load law (the hinge)
            thr_cons = [
                k
                for k, name in enumerate(data.constructions)
                if settings.collapse_law == "displacement"
                and name in settings.threshold_constructions
            ]
            by_thr = np.isin(data.spec_construction[sp], thr_cons)
            n = c["n"]
            loglik, cdf_lo, cdf_hi = pt.zeros(n), pt.zeros(n), pt.zeros(n)

            def put(idx, ll, lo, hi):
                nonlocal loglik, cdf_lo, cdf_hi
                loglik = pt.set_subtensor(loglik[idx], ll)
                cdf_lo = pt.set_subtensor(cdf_lo[idx], lo)
                cdf_hi = pt.set_subtensor(cdf_hi[idx], hi)

            def cdfs(a, b, median, scatter):
                # the population law's CDF at the bracket's ends: a randomised PIT of each
                # collapse lies uniformly between them, and is uniform if the law is calibrated
                return (
                    interval_logp(a, b, median, scatter),
                    pt.exp(interval_logp(0.0, a, median, scatter)),
                    pt.exp(interval_logp(0.0, b, median, scatter)),
                )

            idx = np.flatnonzero(~by_thr)
            if idx.size:
                # the bracket itself constrains f_s (above); its marginal probability under
                # the population law is what a new specimen's collapse is predicted with
                g = (group[0][idx], spec_factor[sp[idx]])
                put(idx, *cdfs(c["lo"][idx], c["hi"][idx], cf[g], cf_scatter))
            idx = np.flatnonzero(by_thr)
            if idx.size:
                model.add_coord("threshold_construction", [data.constructions[k] for k in thr_cons])
                thr = PRIORS["displacement_threshold"].pymc(
                    "displacement_threshold", dims=("material", "threshold_construction")
                )
                thr_scatter = PRIORS["collapse_scatter"].pymc("threshold_scatter")
                ends = []
                for end, present in (("held", c["has_lo"]), ("collapsed", c["has_hi"])):
                    cond = (
                        c[f"{k}_{end}"][idx]
                        for k in ("load", "length", "pressure", "radius", "thickness", "weight")
                    )
                    # capped at XI_CAP the deflection is huge but finite, so a collapse at the
                    # model's own hinge is certain without a jump in the log-density
                    y, _ = tip_mean(sp[idx], *cond)
                    # absent ends: far outside any threshold, and finite so no 0 * inf gradient
                    ends.append(pt.switch(present[idx], y, 1e-12 if end == "held" else 1e3))
                # The deflection at which a tube collapses is resolved only to about
                # threshold_resolution (log scale): two steps below wrinkling deflect alike (a
                # pressure sweep), and the bracket's ends are model deflections. A threshold
                # log-normal with scatter s, seen through a log-normal resolution r, is
                # log-normal with sqrt(s^2 + r^2). With hard ends (r = 0) the walls of the
                # bracket probability steepen like 1 / s^2 as s shrinks below what the steps
                # resolve, where the data cannot hold it up: NUTS diverged there (40-94 of 1000
                # draws on the bundled data, all at s < 0.015). With r they stay at 1 / r^2.
                pos = {k: i for i, k in enumerate(thr_cons)}
                g = (group[0][idx], np.array([pos[k] for k in group[1][idx]], dtype=int))
                spread = pt.sqrt(thr_scatter**2 + settings.threshold_resolution**2)
                ll, lo, hi = cdfs(ends[0], ends[1], thr[g], spread)
                term = ll
                if keep is not None:  # refit weights (calib/refit.py); collapse_loglik keeps ll
                    w = keep["collapse"][idx]
                    term = pt.switch(w > 0, w * ll, 0.0)
                pm.Potential("collapse", term.sum())
                put(idx, ll, lo, hi)
            pm.Deterministic("collapse_loglik", loglik, dims="collapse_obs")
            pm.Deterministic("collapse_cdf_lo", cdf_lo, dims="collapse_obs")
            pm.Deterministic("collapse_cdf_hi", cdf_hi, dims="collapse_obs")
    return model
