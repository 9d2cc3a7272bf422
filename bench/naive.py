"""The naive baseline of the calibration benchmark: quadrature Ops with finite differences.

This is what a first attempt at putting the forward model into PyMC looks
like, and what :mod:`evertcal.calib.ops` is measured against
(:mod:`evertcal.bench.calibrate`):

- :class:`NaiveUniversalOp` is a black-box Op whose ``perform`` calls the
  reference solver :func:`evertcal.forward.solvers.universal` with
  ``method="quad"`` (adaptive Gauss–Kronrod, one scipy ``quad`` per element,
  a fraction of a millisecond each);
- its gradient is a central finite difference, evaluated by a second
  black-box Op, :class:`NaiveDerivativeOp`, also by quadrature (two more
  ``quad`` calls per element).

Neither Op has a numba implementation. Under PyTensor's default numba linker
they would run in numba's object mode, with a warning; the benchmark compiles
the naive model with the C linker instead (:data:`NAIVE_MODE`, passed as
``pm.sample(compile_kwargs={"mode": NAIVE_MODE})`` and
``model.compile_dlogp(mode=NAIVE_MODE)``), where ``perform`` is called
directly. The one warning of that linker on this install (no BLAS found,
though nothing here uses BLAS) is silenced by :func:`quiet_c_backend`.

Finite-difference step
----------------------
The step is relative, ``s = REL_STEP * |xi|`` (1e-6), and shrunk to
``NEAR_COLLAPSE_STEP * (pi - |xi|)`` (1e-4) near collapse, where h grows like
(pi - xi)^(-1/2). So ``xi + s`` never crosses pi (where h = inf), and the
truncation error, about (s / (pi - xi))^2, stays near 1e-8 instead of growing
to 1e-3 within 1e-4 of pi; at the model's cap pi (1 - 1e-9) the step nears
float64's resolution of xi and the error is again ~1e-3. Below the wrinkling
onset both ends are 1 and the difference is 0, as is the exact derivative.
Elsewhere the error is mostly the quadrature's own (~1e-14 relative) divided
by the relative step: 1e-11 to 1e-8, up to ~1e-7 just above pi/2 (measured
against the closed form). That is what a finite difference of a numerical
integral costs.

NaN in gives NaN out, and |xi| >= pi gives +inf (value) and +-inf
(derivative), like the fast Ops.
"""

from __future__ import annotations

import contextlib
import math
import warnings

import numpy as np
from pytensor.compile.mode import Mode
from pytensor.gradient import DisconnectedType, disconnected_type, grad_not_implemented

from ..calib.ops import QUANTITIES, UniversalBase
from ..forward import solvers
from ..forward._validate import check_law

__all__ = [
    "NAIVE_MODE",
    "NEAR_COLLAPSE_STEP",
    "REL_STEP",
    "NaiveDerivativeOp",
    "NaiveUniversalOp",
    "functions",
    "naive_derivative",
    "naive_value",
    "quiet_c_backend",
]

REL_STEP = 1e-6
"""Relative step of the central finite difference."""

NEAR_COLLAPSE_STEP = 1e-4
"""Largest step as a fraction of the distance to collapse, pi - |xi|."""

NAIVE_MODE = Mode(linker="cvm")
"""The compile mode for graphs with the naive Ops: C virtual machine, no numba object mode."""

_HALF_PI = 0.5 * math.pi


def naive_value(xi, law: str = "comer", quantity: str = "h") -> np.ndarray:
    """H or g elementwise by scipy quadrature (one ``quad`` per wrinkled element)."""
    x = np.asarray(xi, dtype=np.float64)
    out = np.full(x.shape, np.nan)
    ok = ~np.isnan(x)
    if ok.any():
        out[ok] = solvers.universal(x[ok], law=law, method="quad", quantity=quantity)
    return out


def naive_derivative(xi, law: str = "comer", quantity: str = "h", rel_step: float = REL_STEP):
    """d(h or g)/dxi elementwise by a central difference of :func:`naive_value`."""
    x = np.asarray(xi, dtype=np.float64)
    a = np.abs(x)
    out = np.full(x.shape, np.nan)
    out[a >= math.pi] = np.inf
    out[a <= _HALF_PI] = 0.0  # both ends are 1 there (the quad solver returns 1 too)
    mid = (a > _HALF_PI) & (a < math.pi)
    if mid.any():
        am = a[mid]
        h = np.minimum(rel_step * am, NEAR_COLLAPSE_STEP * (math.pi - am))
        hi = naive_value(am + h, law, quantity)
        lo = naive_value(np.maximum(am - h, 0.0), law, quantity)
        out[mid] = (hi - lo) / (2.0 * h)
    return np.copysign(out, x)  # odd in xi; NaN stays NaN


# the same elementwise float64 Op skeleton as the compiled Ops (law and quantity as
# props); none of the numba registrations applies to these subclasses
_NaiveBase = UniversalBase


class NaiveUniversalOp(_NaiveBase):
    """h(xi) or g(xi) by quadrature, with a finite-difference gradient (the baseline)."""

    def perform(self, node, inputs, output_storage):
        """Evaluate by :func:`evertcal.forward.solvers.universal` (``method="quad"``)."""
        output_storage[0][0] = naive_value(inputs[0], self.law, self.quantity)

    def pullback(self, inputs, outputs, cotangents):
        """``output_grad * (central difference)``, from :class:`NaiveDerivativeOp`."""
        (xi,) = inputs
        (gz,) = cotangents
        if isinstance(gz.type, DisconnectedType):
            return [disconnected_type()]
        return [gz * NaiveDerivativeOp(self.law, self.quantity)(xi)]


class NaiveDerivativeOp(_NaiveBase):
    """d(h or g)/dxi by a central difference of two quadratures; no gradient of its own."""

    def perform(self, node, inputs, output_storage):
        """Evaluate by :func:`naive_derivative`."""
        output_storage[0][0] = naive_derivative(inputs[0], self.law, self.quantity)

    def pullback(self, inputs, outputs, cotangents):
        """Not implemented (a ``NullType``): no second derivatives."""
        return [grad_not_implemented(self, 0, inputs[0], "no second derivative")]


def functions(law: str = "comer"):
    """The ``(deflection_factor, slope_factor)`` pair of naive Ops for ``build_model``.

    Each is a callable ``f(xi, law) -> tensor``, as
    :func:`evertcal.calib.model.build_model` expects; ``law`` must match the
    one given here (the model passes its own).
    """
    law = check_law(law)

    def make(quantity):
        def f(xi, model_law=law):
            if model_law != law:
                raise ValueError(f"naive functions were made for law {law!r}, not {model_law!r}")
            return NaiveUniversalOp(law, quantity)(xi)

        f.__name__ = {"h": "deflection_factor", "g": "slope_factor"}[quantity]
        return f

    return tuple(make(q) for q in QUANTITIES)


@contextlib.contextmanager
def quiet_c_backend():
    """Ignore PyTensor's "could not link to a BLAS installation" warning (C linker only).

    Compiling a model graph for the C linker makes a BLAS rewrite look up the
    BLAS flags, which warns on a pip-installed PyTensor; nothing here uses BLAS.
    Only that warning is silenced, and only inside the ``with`` block.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", "PyTensor could not link to a BLAS installation", UserWarning
        )
        yield
