"""The physics options of the calibration model, and the record of which were on.

Self-weight (``Settings.self_weight``)
--------------------------------------
``"off"`` (the default) is the seed's weightless tube: the model is exactly the
one without this option, whatever the data say. ``"data"`` uses each row's
``weight_per_length`` w (N/m) from the dataset (given per row, or from the
material's areal density and the construction's layers: see
:mod:`evertcal.datasets.schema`, "Self-weight"). The choice is a switch, not a
number, because w is a property of each tube that the data table records; a
single option value would be wrong for a table of two materials.

With self-weight on (M(x) = Q x + w x^2 / 2, :mod:`evertcal.forward.weight`):

- a tip deflection is read from the unloaded, already sagging tube, the
  forward model's default: y(Q, w) - y(0, w) = s p L^2 / (E t) F(A / s, B / s)
  with A = Q L / (p R^3), B = w L^2 / (2 p R^3), F of
  :mod:`evertcal.calib.weight_ops`, and s the specimen's wrinkle scale
  smoothmax(1, f_s) (it enters as the pressure p s, as in the weightless model,
  where h(xi / s) is the deflection at pressure p s);
- the collapse bracket of a sweep is in the root moment Q L + w L^2 / 2 as a
  fraction of pi p R^3 (collapse when it reaches the collapse moment f pi p R^3);
- the displacement law's threshold ends are the weighted deflections.

The slope, profile-marker and obstacle terms are weightless only: a dataset
with w > 0 on their rows raises ``ValueError`` under ``"data"`` rather than
fitting them with the wrong physics.

Beyond the hinge the deflection is capped as the weightless model's is: where the
root moment reaches XI_CAP pi p R^3 / pi (of the scaled law) it is evaluated at the
pressure that brings the root back to the cap, y = s p L^2 / (E t k) F(k A / s, k B / s)
with k = XI_CAP / ((A + B) / s); at w = 0 this is today's pref h(XI_CAP) exactly.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["weighted_data", "weighted_tip_mean"]


def weighted_data(data, settings):
    """``data`` with the collapse brackets of ``settings.self_weight``; checks the terms.

    Under ``"off"`` the data are returned unchanged. Under ``"data"`` the collapse
    term's bracket ends ``lo``, ``hi`` become the weighted root-moment fractions
    (Q L + w L^2 / 2) / (pi p R^3) recorded by :func:`evertcal.calib.model.prepare`.
    """
    if settings.self_weight == "off":
        return data
    for name, term in (("slope", data.slope), ("profile", data.profile)):
        if term and np.any(term["weight"] > 0):
            raise ValueError(
                f"self_weight='data' covers the sweep tip deflections and the collapse "
                f"brackets; the {name} term's rows have weight_per_length > 0 "
                f"(up to {float(term['weight'].max())!r} N/m), which that term does not "
                "model: leave those rows out, or use self_weight='off'"
            )
    if data.obstacle and np.any(data.obstacle["weight"] > 0):
        raise ValueError(
            "self_weight='data' covers the sweep tip deflections and the collapse "
            "brackets; the obstacle term's rows have weight_per_length > 0, which that "
            "term does not model: leave those rows out, or use self_weight='off'"
        )
    if not data.collapse:
        return data
    c = dict(data.collapse)
    c["lo"], c["hi"] = c["lo_weighted"], c["hi_weighted"]
    return dataclasses.replace(data, collapse=c)


def weighted_tip_mean(q, length, p, r, t, w, e, scale, law):
    """(y(Q, w) - y(0, w), capped scaled root moment) as PyTensor tensors (module docstring)."""
    import pytensor.tensor as pt

    from .model import XI_CAP
    from .weight_ops import weighted_deflection

    pr3 = p * r**3
    a = q * length / pr3 / scale
    b = w * length**2 / (2.0 * pr3) / scale
    tot = a + b
    k = pt.switch(tot > XI_CAP, XI_CAP / tot, 1.0)
    f = weighted_deflection(a * k, b * k, law)
    return scale * p * length**2 / (e * t * k) * f, tot * k
