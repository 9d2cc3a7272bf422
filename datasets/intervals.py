"""Collapse observations of every sweep: interval-censored, binary or censored.

A sweep is the ordered steps of one (material, construction, specimen, scene).
It drives one variable towards collapse (see :data:`.schema.SWEPT`): load and
length up, pressure down, the imposed tip deflection of an obstacle up, and the
length of a profile specimen up. The critical value is then known only to lie
between the last step that held and the first that collapsed: an
interval-censored observation. Three kinds come out of this:

``interval``
    At least one held step, then a collapse: ``held`` < critical <= ``collapsed``
    (in the sweep's direction).
``binary``
    A single step: the tube held, or collapsed, at that one condition.
    ``outcome`` says which; the other end is NaN.
``censored``
    Several steps and no collapse: the critical value lies beyond ``held``.

For the load law of the seed (eq. 7) the collapse factor, the critical root
moment as a fraction of pi p R^3, then lies between ``moment_fraction_held``
and ``moment_fraction_collapsed``, whichever variable was swept.
"""

from __future__ import annotations

import warnings

import numpy as np
import xarray as xr

from ..forward import collapse_load
from .errors import DataWarning
from .schema import IDENTITY_COLUMNS, SWEPT

__all__ = ["KINDS", "collapse_intervals"]

KINDS = ("interval", "binary", "censored")
"""The kinds of collapse observation; see the module docstring."""

_CONDITIONS = ("load", "length", "pressure", "radius", "thickness")


def _moment_fraction(ds: xr.Dataset, obs: np.ndarray) -> np.ndarray:
    """Q L / (pi p R^3) at the given obs (NaN where obs < 0 or the load is unknown)."""
    out = np.full(obs.shape, np.nan)
    ok = obs >= 0
    i = obs[ok]
    q = ds["load"].values[i]
    fine = np.isfinite(q)
    qmax = collapse_load(
        ds["length"].values[i][fine], ds["pressure"].values[i][fine], ds["radius"].values[i][fine]
    )
    vals = np.full(i.shape, np.nan)
    vals[fine] = q[fine] / qmax
    out[ok] = vals
    return out


def collapse_intervals(ds: xr.Dataset) -> xr.Dataset:
    """The collapse observation of every sweep in a loaded dataset.

    Parameters
    ----------
    ds : xarray.Dataset
        A dataset from :func:`evertcal.datasets.load` (dimension ``obs``).

    Returns
    -------
    xarray.Dataset
        Dimension ``sweep``, one entry per (material, construction, specimen,
        scene) in order of first appearance. Coordinates: the four identity
        columns, ``kind`` (``"interval"``, ``"binary"`` or ``"censored"``) and
        ``variable`` (the swept variable's name). Data variables:

        - ``held``, ``collapsed``: the swept variable at the last held step
          and at the collapsed step, in SI (N, m or Pa); NaN where absent.
        - ``outcome``: bool, the sweep ended in a collapse.
        - ``direction``: +1 if the variable grows towards collapse, -1 if it
          falls (pressure).
        - ``n_steps``: number of steps.
        - ``held_obs``, ``collapsed_obs``: the ``obs`` index of the first row
          of those steps, -1 where absent.
        - ``<condition>_held``, ``<condition>_collapsed`` for load, length,
          pressure, radius and thickness, in SI.
        - ``moment_fraction_held``, ``moment_fraction_collapsed``: the root
          moment Q L / (pi p R^3) at those steps (NaN for obstacle sweeps,
          whose load is unknown).
        - ``tip_deflection_held``: the measured tip deflection at the last
          held step, in m (the seed's "buckling displacement").

    Warns
    -----
    DataWarning
        If a sweep's variable moves away from collapse between steps (for
        example a load sweep whose load decreases): the last held step is
        then not the most severe one.
    """
    n = ds.sizes["obs"]
    ident = {c: ds[c].values for c in IDENTITY_COLUMNS}
    step = ds["step"].values
    collapsed = ds["collapsed"].values.astype(bool)
    groups: dict[tuple, list[int]] = {}
    for i in range(n):
        groups.setdefault(tuple(ident[c][i] for c in IDENTITY_COLUMNS), []).append(i)

    keys, kinds, variables, directions, outcomes, nsteps = [], [], [], [], [], []
    held_obs, coll_obs, held, coll = [], [], [], []
    for key, idx in groups.items():
        scene = key[3]
        variable, direction = SWEPT[scene]
        firsts = [idx[0]] + [i for j, i in enumerate(idx[1:], 1) if step[i] != step[idx[j - 1]]]
        flags = [bool(collapsed[i]) for i in firsts]
        c = next((k for k, f in enumerate(flags) if f), None)
        h = c - 1 if c is not None else len(firsts) - 1
        h_obs = firsts[h] if h >= 0 else -1
        c_obs = firsts[c] if c is not None else -1
        swept = ds[variable].values[firsts]
        if len(swept) > 1 and np.any(direction * np.diff(swept) < 0):
            warnings.warn(
                f"{ds.attrs.get('source', '<dataset>')}, row {int(ds['row'].values[idx[0]])}: "
                f"the {variable} of specimen '{key[2]}' ({scene}) does not move steadily "
                "towards collapse; its collapse interval uses the last held step",
                DataWarning,
                stacklevel=2,
            )
        if len(firsts) == 1:
            kind = "binary"
        elif c is not None:
            kind = "interval"
        else:
            kind = "censored"
        keys.append(key)
        kinds.append(kind)
        variables.append(variable)
        directions.append(direction)
        outcomes.append(c is not None)
        nsteps.append(len(firsts))
        held_obs.append(h_obs)
        coll_obs.append(c_obs)
        held.append(ds[variable].values[h_obs] if h_obs >= 0 else np.nan)
        coll.append(ds[variable].values[c_obs] if c_obs >= 0 else np.nan)

    held_obs_a = np.asarray(held_obs, dtype=np.int64)
    coll_obs_a = np.asarray(coll_obs, dtype=np.int64)

    def at(name: str, obs: np.ndarray) -> np.ndarray:
        vals = ds[name].values
        return np.where(obs >= 0, vals[np.maximum(obs, 0)], np.nan)

    data = {
        "held": (
            "sweep",
            np.asarray(held, dtype=np.float64),
            {"long_name": "swept variable at the last held step (SI)"},
        ),
        "collapsed": (
            "sweep",
            np.asarray(coll, dtype=np.float64),
            {"long_name": "swept variable at the collapsed step (SI)"},
        ),
        "outcome": (
            "sweep",
            np.asarray(outcomes, dtype=bool),
            {"long_name": "the sweep ended in a collapse"},
        ),
        "direction": ("sweep", np.asarray(directions, dtype=np.int64)),
        "n_steps": ("sweep", np.asarray(nsteps, dtype=np.int64)),
        "held_obs": ("sweep", held_obs_a),
        "collapsed_obs": ("sweep", coll_obs_a),
    }
    for name in _CONDITIONS:
        unit = ds[name].attrs.get("units", "")
        data[f"{name}_held"] = ("sweep", at(name, held_obs_a), {"units": unit})
        data[f"{name}_collapsed"] = ("sweep", at(name, coll_obs_a), {"units": unit})
    data["moment_fraction_held"] = (
        "sweep",
        _moment_fraction(ds, held_obs_a),
        {"long_name": "Q L / (pi p R^3) at the last held step"},
    )
    data["moment_fraction_collapsed"] = (
        "sweep",
        _moment_fraction(ds, coll_obs_a),
        {"long_name": "Q L / (pi p R^3) at the collapsed step"},
    )
    data["tip_deflection_held"] = ("sweep", at("tip_deflection", held_obs_a), {"units": "m"})
    coords = {
        c: ("sweep", np.asarray([k[j] for k in keys], dtype=str))
        for j, c in enumerate(IDENTITY_COLUMNS)
    }
    coords["kind"] = ("sweep", np.asarray(kinds, dtype=str))
    coords["variable"] = ("sweep", np.asarray(variables, dtype=str))
    return xr.Dataset(data, coords=coords, attrs={"source": ds.attrs.get("source", "")})
