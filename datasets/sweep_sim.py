"""One tube swept towards collapse: the simulator shared by the generator and SBC.

A sweep is the ordered steps of one tube (one specimen) in one scene: load or
length up, or pressure down. :func:`simulate_sweep` runs it on a tube whose
modulus, collapse law and noise are given, and records what an experiment
records: the noisy tip deflection of every step that held, then the step at
which the tube collapsed, which ends the sweep. The synthetic scenes of
:mod:`.synthetic` (drawn from the seed's truth) and the simulation-based
calibration of :mod:`evertcal.calib.sbc` (drawn from the model's priors) both
call it; each draws its own tube parameters and writes its own table.

Modelling choices
-----------------
- Deflection (eq. 1 of the seed, Comer and Levy): the held step's noise-free
  tip deflection is ``tip_deflection(Q, L, s p, R, t, E)``, that is
  Q L^3 / (3 pi E t R^3) h(xi_L / s) with xi_L = Q L / (p R^3). The wrinkle
  scale s (>= 1 for both callers) stretches the whole wrinkling law (onset at s pi p R^3 / 2,
  the hinge at s pi p R^3), so that a tube whose collapse factor exceeds 1
  still has a finite deflection at every step it holds. The caller says what
  s is: the generator's straight tubes use their collapse factor f (that is
  max(1, f)), SBC uses the model's smooth maximum of 1 and f.
- Collapse, load law: the tube collapses at the first step whose moment
  fraction Q L / (pi p R^3) reaches its collapse factor f. The fraction is
  computed as Q / Q_max with :func:`evertcal.forward.collapse_load`, exactly as
  :func:`evertcal.datasets.collapse_intervals` computes the brackets from the
  recorded data, so f lies in (last held, collapsed] of its own bracket.
- Collapse, displacement law: the tube collapses at the first step whose
  noise-free deflection reaches its threshold d_c (the seed's everted LDPE
  tubes "collapsed at a consistent displacement rather than load"), so d_c
  lies between the modelled deflections of the bracket's ends.
- The collapsed step has no deflection (the tube is on the floor). A sweep
  whose every step holds is recorded whole: a right-censored observation,
  which the caller may keep (SBC) or refuse (the generator's step plans are
  meant to reach collapse).
- Noise: independent Gaussian, sd ``noise_sd``, on each held step's tip
  deflection, drawn in step order after the collapse step is known, one draw
  per held step (``rng.normal(0, sd, size=held)``, the same stream as one
  scalar draw per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..forward import collapse_load, deflection_profile, tip_deflection

__all__ = ["SweepRecord", "Tube", "moment_fraction", "simulate_sweep"]


def moment_fraction(load, length, pressure, radius) -> np.ndarray:
    """Root moment as a fraction of the collapse moment, Q L / (pi p R^3) (eq. 7 of the seed).

    Computed as Q / Q_max with Q_max = pi p R^3 / L, as the collapse brackets of
    :func:`evertcal.datasets.collapse_intervals` are. Arguments in SI units
    (N, m, Pa, m); broadcasts.
    """
    return np.asarray(load, dtype=np.float64) / collapse_load(length, pressure, radius)


def _positive(name: str, value, unit: str = "") -> None:
    if not (isinstance(value, int | float | np.floating) and np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0{unit}, got {value!r}")


@dataclass(frozen=True)
class Tube:
    """One tube: its geometry, modulus, collapse law and deflection law.

    Attributes
    ----------
    radius, thickness : float
        R and the wall t, in m (> 0).
    modulus : float
        Effective Young's modulus E in Pa (> 0).
    collapse_factor : float, optional
        Load law: collapse where Q L / (pi p R^3) >= collapse_factor (> 0).
    threshold : float, optional
        Displacement law: collapse where the noise-free tip deflection >=
        threshold (> 0, m). Give exactly one of the two.
    wrinkle_scale : float, default 1
        s in the deflection law Q L^3 / (3 pi E t R^3) h(xi_L / s) (> 0).
    """

    radius: float
    thickness: float
    modulus: float
    collapse_factor: float | None = None
    threshold: float | None = None
    wrinkle_scale: float = 1.0

    def __post_init__(self):
        if (self.collapse_factor is None) == (self.threshold is None):
            raise ValueError(
                "give exactly one of collapse_factor (load law) and threshold (displacement "
                f"law), got collapse_factor={self.collapse_factor!r}, "
                f"threshold={self.threshold!r}"
            )
        _positive("radius", self.radius, " m")
        _positive("thickness", self.thickness, " m")
        _positive("modulus", self.modulus, " Pa")
        if self.collapse_factor is not None:
            _positive("collapse_factor", self.collapse_factor)
        else:
            _positive("threshold", self.threshold, " m")
        _positive("wrinkle_scale", self.wrinkle_scale)

    @property
    def law(self) -> str:
        """``"load"`` or ``"displacement"``."""
        return "load" if self.threshold is None else "displacement"

    def tip(self, load, length, pressure) -> np.ndarray:
        """Noise-free tip deflection in m: eq. 1 at the pressure s p (SI inputs, broadcast)."""
        return tip_deflection(
            load, length, self.wrinkle_scale * np.asarray(pressure, dtype=np.float64),
            self.radius, self.thickness, self.modulus,
        )  # fmt: skip

    def profile(self, x, load, length, pressure) -> np.ndarray:
        """Noise-free deflection at distance x from the tip, in m, under the same law."""
        return deflection_profile(
            x, load, length, self.wrinkle_scale * np.asarray(pressure, dtype=np.float64),
            self.radius, self.thickness, self.modulus,
        )  # fmt: skip

    def collapses(self, load, length, pressure, deflection=None) -> np.ndarray:
        """Whether the tube collapses at each condition (elementwise, SI inputs).

        ``deflection``: the tip deflection there, in m (default: :meth:`tip`);
        the displacement law compares it with the threshold, and an obstacle
        passes the imposed one.
        """
        if self.law == "load":
            return moment_fraction(load, length, pressure, self.radius) >= self.collapse_factor
        y = self.tip(load, length, pressure) if deflection is None else deflection
        return np.asarray(y, dtype=np.float64) >= self.threshold


@dataclass(frozen=True)
class SweepRecord:
    """What a simulated sweep records.

    Attributes
    ----------
    held : int
        Steps that held: steps ``0 .. held - 1``.
    collapsed : bool
        Whether step ``held`` collapsed; False when every step held (then
        ``held`` is the number of steps).
    deflection : numpy.ndarray of float, shape (held,)
        Noise-free tip deflection of the held steps, in m.
    measured : numpy.ndarray of float, shape (held,)
        ``deflection`` plus the measurement noise, in m.
    """

    held: int
    collapsed: bool
    deflection: np.ndarray
    measured: np.ndarray


def simulate_sweep(
    tube: Tube, load, length, pressure, *, noise_sd: float, rng: np.random.Generator
) -> SweepRecord:
    """Sweep one tube through its steps until it collapses (see the module docstring).

    Parameters
    ----------
    tube : Tube
        The tube: geometry, modulus, collapse law, wrinkle scale.
    load, length, pressure : array_like of float
        Q in N, L in m and p in Pa of each step, in step order; they broadcast
        to one 1-d array of at least one step (a sweep varies one of them).
    noise_sd : float
        Sd of the Gaussian noise on each held step's tip deflection, in m (>= 0).
    rng : numpy.random.Generator
        Source of the noise; exactly ``held`` normal draws are taken from it.

    Returns
    -------
    SweepRecord

    Raises
    ------
    ValueError
        For a bad noise sd or step shape; the forward model itself rejects bad
        conditions.

    Examples
    --------
    >>> tube = Tube(0.0127, 50.8e-6, 227e6, collapse_factor=0.87)  # the seed's LDPE tube
    >>> g = 9.80665e-3  # N per gram of weight
    >>> rec = simulate_sweep(tube, np.arange(4.0, 31.0) * g, 0.357, 10.34e3,
    ...                      noise_sd=2e-3, rng=np.random.default_rng(0))
    >>> rec.held, rec.collapsed  # Q_max = 19.0 g, 0.87 of it is 16.5 g: 17 g collapses
    (13, True)
    """
    if not isinstance(tube, Tube):
        raise TypeError(f"tube must be a Tube, got {type(tube).__name__}")
    if not (np.isfinite(noise_sd) and noise_sd >= 0):
        raise ValueError(f"noise_sd must be finite and >= 0 m, got {noise_sd!r}")
    q, ell, p = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (load, length, pressure))
    )
    if q.ndim != 1 or q.size < 1:
        raise ValueError(
            f"load, length and pressure must broadcast to one 1-d sweep of >= 1 step, "
            f"got shape {q.shape}"
        )
    y = np.asarray(tube.tip(q, ell, p))
    hit = tube.collapses(q, ell, p, y)
    held = int(np.argmax(hit)) if hit.any() else q.size
    noise = rng.normal(0.0, noise_sd, size=held)
    return SweepRecord(held, held < q.size, y[:held], y[:held] + noise)
