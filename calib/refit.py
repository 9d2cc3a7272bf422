"""Compile a model once, fit it many times: the refit path of CV, SBC and design.

:func:`evertcal.calib.model.build_model` writes the data into the graph as
constants, so every fit compiles its own graph (about 9 s on the bundled data
against about 6 s of sampling). A :class:`Refitter` builds the model once with
``build_model(..., refit=True)``, compiles it once with
``nutpie.compile_pymc_model``, and fits other data of the same *structure* by
swapping the data with nutpie's ``CompiledPyMCModel.with_data(name=value)``
before each ``nutpie.sample``: no compilation after the first.

Structure and data
------------------
Structure (constant, compiled into the graph; :func:`structure`): the settings,
the groups (materials, constructions, each specimen's material and
construction), the specimen count, the tensile moduli, each term's size, and the
index arrays that say which specimen, sweep or step a row belongs to. Data
(``pm.Data``, swapped per fit; :func:`data_values`): every observation (tip
deflections, slopes, marker deflections, imposed displacements) and every per-row
condition (load, length, pressure, radius, thickness, weight per length, marker
position), and the collapse brackets (their ends, whether each end exists, and
the conditions at the held and collapsed steps). A dataset of another structure
raises ``ValueError`` naming what differs.

Weights
-------
Each observation, and each collapse bracket, has a weight w in {0, 1}
(``pm.Data`` ``<term>_keep``). In a refit model an observed term is the
Potential sum_i w_i log Normal(y_i | mu_i, sigma_i) instead of an observed
variable (at w = 1 the same log-density: the tests compare them at fixed points);
the displacement law's collapse Potential is weighted alike. A load-law bracket
constrains its specimen's collapse factor through the factor's transform
(a < f_s <= b): a bracket of weight 0 becomes (0, infinity), where the transform
f_s = 0.05 exp(w) with its Jacobian maps the population law exactly. Refits need
only posterior draws and the Deterministics (``collapse_loglik`` and the rest):
the held-out scoring of :mod:`evertcal.calib.crossval` is numpy, so the loss of
observed variables (no ``pm.compute_log_likelihood``, no posterior predictive
from this model) costs nothing there.

Left-out specimens
------------------
A specimen whose rows all have weight 0 keeps its latent terms (log modulus,
collapse factor, obstacle loads), which then follow the population prior given
the shared parameters. That is the exact posterior of everything else: the
specimens' latents are conditionally independent given the shared parameters,
so p(shared, latents_in, latents_out | data_in) = p(shared, latents_in | data_in)
x p(latents_out | shared), and the second factor integrates to 1 over the
left-out latents. The shared parameters' posterior is that of a model built
without those specimens (the tests check the log-density and its gradient).

What it does not cover
----------------------
``Settings.discrepancy = "hsgp"`` (its basis is built from the data's xi, so it is
structure that moves with the data), and errors in variables (pressure or radius
accuracy > 0, from Settings or a data column: their latents per sweep are built
from the data). :func:`supported` says why; callers fall back to
:func:`evertcal.calib.fit.calibrate`.

Padding to a step plan
----------------------
A sweep ends at its collapse, so datasets of one experiment (SBC's replications, a
design tube's outcomes) differ in how many steps each sweep holds, hence in
structure. :func:`pad` puts such a dataset into the structure of a *template*: the
same specimens and sweeps, every sweep held through its whole plan and the
collapse brackets present. Each sweep's rows fill the template's first rows of
that sweep (their conditions must be the template's: the same plan), the rest get
weight 0, and each bracket's values (ends, whether each exists, conditions) are
copied in; a sweep without a bracket gets bracket weight 0. At those weights the
log-density is that of the model built on the dataset itself (tested at fixed
points), so one compiled model serves every replication.

Compile cache
-------------
nutpie compiles the logp through PyTensor's numba backend; whether a second
process building the same structure finds the compiled code in the on-disk cache
is measured by ``evertcal bench refit`` (see :mod:`evertcal.bench.refit`).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import xarray as xr

from . import physics
from .model import ModelData, Settings, build_model, prepare

__all__ = [
    "Refitter",
    "check_structure",
    "data_values",
    "keep_weights",
    "pad",
    "shared_data",
    "structure",
    "supported",
]

CONDITIONS = ("load", "length", "pressure", "radius", "thickness", "weight")
#: the float arrays of each term that are data (``pm.Data`` named ``<term>_<key>``)
DATA_KEYS = {
    "tip": ("y", *CONDITIONS),
    "slope": ("y", *CONDITIONS),
    "profile": ("x", "y", *CONDITIONS),
    "obstacle": ("x", "y", "imposed", *CONDITIONS[1:]),
    "collapse": (
        "lo",
        "hi",
        "has_lo",
        "has_hi",
        *(f"{k}_{end}" for end in ("held", "collapsed") for k in CONDITIONS),
    ),
}
#: the index arrays and sizes of each term: structure
INDEX_KEYS = ("n", "n_steps", "spec", "sweep", "step", "head", "step_spec")
#: the weights: name -> (term, size key)
WEIGHTS = {
    "tip": ("tip", "n"),
    "slope": ("slope", "n"),
    "profile": ("profile", "n"),
    "obstacle": ("obstacle", "n"),
    "obstacle_step": ("obstacle", "n_steps"),
    "collapse": ("collapse", "n"),
}
NUTPIE_OPTIONS = {"adaptation": "low_rank"}  # as calibrate's (calib/fit.py)


def supported(data: ModelData, settings: Settings) -> str | None:
    """Why the refit path cannot build this model (None: it can)."""
    if settings.discrepancy != "none":
        return (
            f"discrepancy={settings.discrepancy!r} builds its basis from the data's xi, "
            "which is not constant across refits"
        )
    for which in ("pressure", "radius"):
        if physics.accuracies(data, settings, which).any():
            return (
                f"errors in variables ({which} accuracy > 0) build latents from the data, "
                "which are not constant across refits"
            )
    return None


def _term(data: ModelData, name: str) -> dict:
    return getattr(data, name)


def data_values(data: ModelData, settings: Settings) -> dict[str, np.ndarray]:
    """The data arrays of a refit model by ``pm.Data`` name (after the self-weight option)."""
    return _values(physics.weighted_data(data, settings))


def _values(data: ModelData) -> dict[str, np.ndarray]:
    out = {}
    for name, keys in DATA_KEYS.items():
        term = _term(data, name)
        if term:
            for k in keys:
                out[f"{name}_{k}"] = np.asarray(term[k], dtype=np.float64)
    return out


def structure(data: ModelData, settings: Settings) -> dict:
    """What a refit model compiles in: two datasets fit one model iff these are equal."""
    out = {
        "settings": settings.to_dict(),
        "materials": list(data.materials),
        "constructions": list(data.constructions),
        "specimen count": len(data.specimens),
        "specimen groups": np.stack([data.spec_material, data.spec_construction]),
        "tensile modulus": np.asarray(data.tensile, dtype=float),
        "sweep count": len(data.sweeps),
    }
    for name in DATA_KEYS:
        term = _term(data, name)
        out[f"{name} term"] = bool(term)
        for k in INDEX_KEYS:
            if term and k in term:
                out[f"{name} {k}"] = np.asarray(term[k])
    return out


def _differences(a: dict, b: dict) -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            out.append(k)
            continue
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            same = x.shape == y.shape and bool(np.array_equal(x, y, equal_nan=x.dtype.kind == "f"))
        else:
            same = x == y
        if not same:
            if k == "settings":
                keys = [s for s in x if x[s] != y.get(s)]
                out.append(
                    "settings (" + ", ".join(f"{s}: {x[s]!r} vs {y[s]!r}" for s in keys) + ")"
                )
            elif np.ndim(x) == 0 and np.ndim(y) == 0:
                out.append(f"{k} ({x!r} vs {y!r})")
            else:
                out.append(k)
    return out


def check_structure(reference: dict, data: ModelData, settings: Settings) -> None:
    """Raise ValueError naming what differs when ``data`` is not of ``reference``'s structure."""
    diff = _differences(reference, structure(data, settings))
    if diff:
        raise ValueError(
            "the data are not of the refit model's structure; they differ in: " + "; ".join(diff)
        )


def shared_data(data: ModelData, settings: Settings):
    """``data`` with its data arrays as ``pm.Data``, and the weights; inside a model context.

    Returns (data, keep): ``keep`` maps each weight name of :data:`WEIGHTS` whose term
    exists to its ``pm.Data`` tensor (ones at build time).
    """
    import dataclasses

    import pymc as pm

    reason = supported(data, settings)
    if reason:
        raise ValueError(f"the refit path cannot build this model: {reason}")
    values = _values(data)  # build_model applied the self-weight option already
    changes = {}
    for name, keys in DATA_KEYS.items():
        term = _term(data, name)
        if not term:
            continue
        new = dict(term)
        for k in keys:
            new[k] = pm.Data(f"{name}_{k}", values[f"{name}_{k}"])
        if name == "collapse":  # whether each bracket end exists, as a condition
            new["has_lo"], new["has_hi"] = new["has_lo"] > 0.5, new["has_hi"] > 0.5
        changes[name] = new
    keep = {}
    for w, (name, size) in WEIGHTS.items():
        term = _term(data, name)
        if term:
            keep[w] = pm.Data(f"{w}_keep", np.ones(int(term[size])))
    return dataclasses.replace(data, **changes), keep


def keep_weights(data: ModelData, leave_out=(), weights: dict | None = None) -> dict:
    """The 0/1 weights by ``<name>_keep``: 0 on every row of the specimens in ``leave_out``.

    ``leave_out`` holds specimen names or indices; ``weights`` (optional) maps a weight
    name of :data:`WEIGHTS` to an array multiplied in (for example 0 beyond a step).
    """
    out_idx = []
    for s in leave_out:
        if isinstance(s, int | np.integer) and not isinstance(s, bool):
            if not 0 <= int(s) < len(data.specimens):
                raise ValueError(
                    f"leave_out index must be in [0, {len(data.specimens)}), got {s!r}"
                )
            out_idx.append(int(s))
        elif str(s) in data.specimens:
            out_idx.append(data.specimens.index(str(s)))
        else:
            raise ValueError(f"leave_out: specimen {s!r} is not in the data")
    weights = dict(weights or {})
    unknown = sorted(set(weights) - set(WEIGHTS))
    if unknown:
        raise ValueError(f"weights: unknown names {unknown}; allowed {sorted(WEIGHTS)}")
    out = {}
    for w, (name, size) in WEIGHTS.items():
        term = _term(data, name)
        if not term:
            if w in weights:
                raise ValueError(f"weights: the data have no {name!r} term")
            continue
        n = int(term[size])
        if w == "obstacle":  # per marker: its step's specimen
            spec = term["step_spec"][term["step"]]
        else:
            spec = term["step_spec" if w == "obstacle_step" else "spec"]
        k = (~np.isin(spec, out_idx)).astype(np.float64)
        if w in weights:
            given = np.asarray(weights[w], dtype=np.float64)
            if given.shape != (n,) or not np.isin(given, (0.0, 1.0)).all():
                raise ValueError(
                    f"weights[{w!r}] must be {n} values in {{0, 1}}, got shape {given.shape}"
                )
            k = k * given
        out[f"{w}_keep"] = k
    return out


def _groups(term: dict) -> dict:
    """Row indices of a term by sweep, in row order."""
    out: dict = {}
    for i, g in enumerate(np.asarray(term["sweep"])):
        out.setdefault(int(g), []).append(i)
    return {g: np.asarray(v) for g, v in out.items()}


def _same_term(a: dict, b: dict) -> bool:
    if set(a) != set(b):
        return False
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        if x.shape != y.shape or not np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            return False
    return True


def pad(template: ModelData, data: ModelData) -> tuple[ModelData, dict]:
    """``data`` in ``template``'s structure, and the weights (module docstring, "Padding").

    Returns ``(padded, weights)``: ``padded`` has the template's index arrays and the
    data's values; ``weights`` maps ``"tip"`` and ``"collapse"`` to 0/1 arrays for
    :func:`keep_weights`. Raises ValueError when ``data`` is not of the template's
    experiment: other specimens, groups or sweeps, a term other than the tip
    deflections and the collapse brackets that is not the template's own, more held
    steps than the template's plan, or conditions that differ from the template's at
    a step.
    """
    import dataclasses

    for what in ("materials", "constructions", "specimens", "sweeps"):
        if list(getattr(template, what)) != list(getattr(data, what)):
            raise ValueError(f"pad: the data's {what} are not the template's")
    for name in ("slope", "profile", "obstacle"):  # filled only where they are the same
        a, b = _term(template, name), _term(data, name)
        if (a or b) and not (a and b and _same_term(a, b)):
            raise ValueError(
                f"pad fills the tip and collapse terms only; the {name} term differs from "
                "the template's"
            )
    if not template.tip:
        raise ValueError("pad: the template has no tip deflections")
    t, d = template.tip, data.tip or {"n": 0, "sweep": np.zeros(0, int)}
    tip = dict(t)
    keep = np.zeros(int(t["n"]))
    floats = list(DATA_KEYS["tip"])
    for key in floats:
        tip[key] = np.array(t[key], dtype=np.float64, copy=True)
    t_rows = _groups(t)
    for g, rows in _groups(d).items():
        slots = t_rows.get(g, np.zeros(0, int))
        if rows.size > slots.size:
            raise ValueError(
                f"pad: sweep {data.sweeps[g]!r} holds {rows.size} steps, the template's plan "
                f"{slots.size}"
            )
        slots = slots[: rows.size]
        for key in CONDITIONS:
            if not np.allclose(d[key][rows], t[key][slots], rtol=1e-12, atol=0.0):
                raise ValueError(
                    f"pad: sweep {data.sweeps[g]!r}'s {key} at its steps is not the template's plan"
                )
        for key in floats:
            tip[key][slots] = d[key][rows]
        keep[slots] = 1.0
    weights = {"tip": keep}
    padded = {"tip": tip}
    if template.collapse:
        tc, dc = template.collapse, data.collapse or {"n": 0, "sweep": np.zeros(0, int)}
        n = int(tc["n"])
        # the values per bracket (not the index arrays), as lists: a copy of each
        values = {
            key: list(v)
            for key, v in tc.items()
            if key not in INDEX_KEYS and isinstance(v, np.ndarray) and v.shape == (n,)
        }
        where = {int(g): i for i, g in enumerate(tc["sweep"])}
        c_keep = np.zeros(n)
        for j, g in enumerate(np.asarray(dc["sweep"])):
            if int(g) not in where:
                raise ValueError(f"pad: the template has no bracket for sweep {data.sweeps[g]!r}")
            i = where[int(g)]
            for key in values:
                values[key][i] = dc[key][j]
            c_keep[i] = 1.0
        collapse = dict(tc)
        for key, v in values.items():
            collapse[key] = np.asarray(
                v, dtype=tc[key].dtype if tc[key].dtype.kind != "U" else None
            )
        weights["collapse"] = c_keep
        padded["collapse"] = collapse
    elif data.collapse:
        raise ValueError("pad: the data have collapse brackets, the template none")
    return dataclasses.replace(template, **padded), weights


class Refitter:
    """One compiled model of a structure, fitted to many datasets of that structure.

    Parameters
    ----------
    data : xarray.Dataset or ModelData
        A dataset of the structure (:func:`structure`); its values are the default data.
    settings : Settings, optional
        The model settings (default ``Settings()``).

    Raises
    ------
    ValueError
        If the settings or data are outside the refit path (:func:`supported`).
    """

    def __init__(self, data, settings: Settings | None = None):
        self.settings = settings or Settings()
        self.ds = data if isinstance(data, xr.Dataset) else None
        self.data = prepare(data) if isinstance(data, xr.Dataset) else data
        reason = supported(self.data, self.settings)
        if reason:
            raise ValueError(f"the refit path cannot build this model: {reason}")
        self.structure = structure(self.data, self.settings)
        start = time.perf_counter()
        self.model = build_model(self.data, self.settings, refit=True)
        self.build_s = time.perf_counter() - start
        self.compile_s = None
        self._compiled = None

    @property
    def compiled(self):
        """The compiled model (nutpie), compiled on first use; ``compile_s`` records how long."""
        if self._compiled is None:
            import nutpie

            start = time.perf_counter()
            self._compiled = nutpie.compile_pymc_model(self.model)
            self.compile_s = time.perf_counter() - start
        return self._compiled

    def check(self, data) -> ModelData:
        """``data`` prepared, if of this model's structure; else ValueError naming what differs."""
        md = prepare(data) if isinstance(data, xr.Dataset) else data
        check_structure(self.structure, md, self.settings)
        return md

    def values(self, data=None, *, leave_out=(), weights=None) -> dict[str, np.ndarray]:
        """The ``pm.Data`` values of a fit: of ``data`` (default: the build data) and weights."""
        md = self.data if data is None else self.check(data)
        return {**data_values(md, self.settings), **keep_weights(md, leave_out, weights)}

    def fit(
        self,
        data=None,
        *,
        leave_out=(),
        weights=None,
        draws: int = 500,
        tune: int = 500,
        chains: int = 2,
        seed: int = 0,
        cores: int | None = None,
        progress: bool = False,
    ) -> xr.DataTree:
        """Sample the compiled model on ``data`` (default: the build data), no compilation.

        Returns nutpie's DataTree (``posterior`` with the Deterministics, and
        ``sample_stats``), with ``attrs["settings"]`` as a run has it, and
        ``evertcal_data`` (the rows that were fitted) when ``data`` is a Dataset, or the
        Refitter was made from one and ``data`` is None, with ``leave_out``'s rows
        dropped.
        """
        import nutpie

        for name, value, low in (("draws", draws, 1), ("tune", tune, 1), ("chains", chains, 1)):
            if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        vals = self.values(data, leave_out=leave_out, weights=weights)
        known = {v.name for v in self.compiled.shared_var_keys}  # those the graphs use
        compiled = self.compiled.with_data(**{k: v for k, v in vals.items() if k in known})
        start = time.perf_counter()
        tree = nutpie.sample(
            compiled,
            draws=int(draws),
            tune=int(tune),
            chains=int(chains),
            seed=int(seed),
            cores=int(cores or os.cpu_count() or 1),
            progress_bar=progress,
            **NUTPIE_OPTIONS,
        )
        got = tree["posterior"].sizes.get("draw", 0)
        if got != draws:  # nutpie returns the draws made so far on a Ctrl-C
            raise KeyboardInterrupt(f"the sampler returned {got} of {draws} draws")
        tree.attrs["settings"] = json.dumps(self.settings.to_dict())
        tree.attrs["sampling_s"] = time.perf_counter() - start
        ds = data if isinstance(data, xr.Dataset) else (self.ds if data is None else None)
        if ds is not None:
            spec = ds["specimen"].values.astype(str)
            names = {self.data.specimens[s] if not isinstance(s, str) else s for s in leave_out}
            rows = np.flatnonzero(~np.isin(spec, sorted(names)))
            plain = ds.isel(obs=rows)
            for name in list(plain.coords) + list(plain.data_vars):
                if plain[name].dtype.kind in "OU":
                    plain[name] = plain[name].astype(str)
            tree["evertcal_data"] = xr.DataTree(plain)
        return tree
