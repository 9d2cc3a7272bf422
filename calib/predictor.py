"""A loaded run, held in the layout its kernels want: answers fast enough for a control loop.

A vine robot's controller asks for the force on an obstacle, or for the collapse
margin, at 100 Hz or more. :func:`evertcal.calib.contact.contact` and
:func:`evertcal.calib.predict.predict` answer one query in several milliseconds,
most of it spent selecting and flattening the run's draws (xarray) and building
the result's Dataset. :class:`Predictor` does that selection once per group and
keeps the flat draws, the calibrated ranges and the contact set-up (the tube's
draws and the noise scale); each query then runs only the kernels and returns
plain arrays. The numbers are those of the two functions with the same
``max_draws`` and ``seed``, to the last bit (tested).

Depends on :mod:`evertcal.calib.predict`, :mod:`evertcal.calib.contact` and
:mod:`evertcal.calib.draws`; never imports PyMC.
"""

from __future__ import annotations

import numpy as np

from . import contact as _contact
from . import kernels as _kernels
from . import prediction as _prediction
from . import ranges as _ranges
from .draws import posterior, posterior_parameters

__all__ = ["Predictor"]


class Predictor:
    """Fast repeated predictions and contact estimates from one calibration run.

    Parameters
    ----------
    run : xarray.DataTree
        A calibration run (:func:`evertcal.calib.fit.load_run`).
    max_draws : int, optional
        Use at most this many posterior draws per group (a seeded subset, as in
        :func:`evertcal.calib.draws.posterior_parameters`); default all.
    seed : int
        Seed of that subset and, for :meth:`contact`, of the tube and noise draws.
    """

    def __init__(self, run, *, max_draws=None, seed=0):
        self.run = run
        self.max_draws = max_draws
        self.seed = seed
        self._post = posterior(run)
        self._ranges = None
        self._params: dict = {}
        self._setups: dict = {}
        self._spans: dict = {}
        self._checked: set = set()

    # ------------------------------------------------------------------ cached pieces

    def _group(self, material, construction):
        key = (str(material), str(construction))
        if key not in self._checked:
            self._ranges = _ranges.check_pairs(self.run, [key])
            self._checked.add(key)
        return key

    def _params_of(self, key, seed):
        if (key, seed) not in self._params:
            self._params[(key, seed)] = posterior_parameters(
                self.run, *key, max_draws=self.max_draws, seed=seed
            )
        return self._params[(key, seed)]

    # ------------------------------------------------------------------ queries

    def predict(self, material, construction, load, length, pressure, radius, thickness):
        """Collapse probability and typical tip deflection, as :func:`predict.predict`.

        Conditions in SI units broadcast to 1-D. Returns a dict of arrays over the
        conditions: ``collapse_probability`` and ``tip_deflection`` of shape (c, 3)
        (mean, q05, q95 over the draws; the probability is absent for a run without
        collapse observations), ``extrapolation`` (c,) and ``collapse_law`` (str).
        """
        key = self._group(material, construction)
        params = self._params_of(key, 0)  # predict() subsamples with seed 0
        (q, length_, p, r, t), _ = _ranges.condition_arrays(
            load, length, pressure, radius, thickness
        )
        prob, y = _prediction.evaluate(params, q, length_, p, r, t)
        out = {"collapse_law": params["collapse_law"]}
        for name, x in (("collapse_probability", prob), ("tip_deflection", y)):
            if name == "collapse_probability" and params["collapse_law"] == "none":
                continue
            mean, quant = _kernels.summarise(x)
            out[name] = np.column_stack([mean, quant.T])
        values = {"load": q, "length": length_, "pressure": p, "radius": r, "thickness": t}
        out["extrapolation"], _ = _ranges.extrapolation(self._ranges, *key, values)
        return out

    def contact(
        self,
        displacement,
        length,
        pressure,
        *,
        material,
        construction,
        radius,
        thickness,
        positions=None,
        noise=None,
        specimen="new",
        shape=True,
    ) -> dict:
        """Force on an obstacle, buckling and shape, as :func:`contact.contact`.

        Same arguments (``max_draws`` and ``seed`` are the Predictor's). Returns a
        dict of the Dataset's data variables as arrays (``load``, ``buckled_probability``,
        ``profile``, ``tip_slope``, ``tip_x``, ``tip_y``, ``tip_theta`` with a last
        ``stat`` axis of mean, q05, q95, and ``extrapolation``), a leading axis for an
        array of displacements, and ``position``. ``shape=False`` gives the load, the
        buckled probability and the extrapolation flag only (no profile, slope or pose),
        for a controller that needs no more.
        """
        key = self._group(material, construction)
        sigma_user = _contact._noise(noise)
        skey = (key, specimen, sigma_user)
        if skey not in self._setups:
            spec = _contact._check_specimen(self.run, self._post, specimen, *key)
            self._setups[skey] = _contact._setup(
                self.run, self._post, *key, spec, self.max_draws, self.seed, sigma_user
            )
        state = self._setups[skey]
        L = _contact._scalar("length", length, "m")
        p = _contact._scalar("pressure", pressure, "Pa")
        R = _contact._scalar("radius", radius, "m")
        t = _contact._scalar("thickness", thickness, "m")
        d = _contact._displacements(displacement, L)
        scalar = d.ndim == 0
        d = np.atleast_1d(d)
        x = _contact._positions(positions, L)
        out = _contact._compute(state, state["rng"](), d, x, L, p, R, t, shape=shape)
        if key not in self._spans:
            span = None
            if self._ranges:
                span = _contact._displacement_range(self.run, *key)
            self._spans[key] = span
        _, flags = _contact._extrapolation(
            self.run, self._ranges, *key, d, L, p, R, t, span=self._spans[key]
        )
        out["extrapolation"] = flags
        if scalar:
            out = {k: v[0] for k, v in out.items()}
        out["position"] = x
        return out
