"""Planar pose of the loaded tip (seed, "Pose Estimation from Environment")."""

from __future__ import annotations

import numpy as np

from .deflection import tip_deflection, tip_slope

__all__ = ["tip_pose"]


def tip_pose(
    load,
    length,
    pressure,
    radius,
    thickness,
    modulus,
    *,
    law="comer",
    weight_per_length=0.0,
    relative_to_unloaded=True,
) -> np.ndarray:
    """Homogeneous transform of the tip frame in the root frame, shape (..., 3, 3).

    The root frame has its origin at the clamped root, x along the unloaded
    tube towards the tip and y in the direction of the load (downward). The
    tip frame sits at (L, y_tip) and is turned by the tip rotation
    theta = arctan(slope) about z, so

        T = [[cos theta, -sin theta, L], [sin theta, cos theta, y_tip], [0, 0, 1]].

    Small-deflection beam theory: the axial shortening of the tube is
    neglected, as in the seed. Arguments as in
    :func:`evertcal.forward.tip_deflection`; the new axis goes last. At and
    beyond collapse the translation is infinite and theta = pi / 2.

    ``weight_per_length`` and ``relative_to_unloaded`` are as in
    :func:`evertcal.forward.tip_deflection`: with w > 0 the pose is by default
    that of the loaded tip relative to the unloaded, sagging tip (the deflection
    and the slope both less their unloaded values, which add in small-rotation
    theory); ``relative_to_unloaded=False`` gives the pose in the root frame.

    Examples
    --------
    >>> T = tip_pose(0.0, 0.3, 1e4, 0.0127, 5e-5, 2e8)
    >>> T.tolist()
    [[1.0, -0.0, 0.3], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    kw = {"law": law, "weight_per_length": weight_per_length}
    kw["relative_to_unloaded"] = relative_to_unloaded
    y = tip_deflection(load, length, pressure, radius, thickness, modulus, **kw)
    theta = np.arctan(tip_slope(load, length, pressure, radius, thickness, modulus, **kw))
    L = np.broadcast_to(np.asarray(length, dtype=np.float64), y.shape)
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros((*y.shape, 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = c, -s, L
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = s, c, y
    out[..., 2, 2] = 1.0
    return out
