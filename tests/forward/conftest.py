"""Shared fixtures for the forward-model tests: an independent high-precision reference.

The reference is written here from the model's definition (seed eqs. 1, 2
and 8) and shares no code with ``evertcal.forward``. It works in phi = pi - theta0,
where the wrinkle relation (seed eq. 2) is explicit:

    xi(phi) = pi N / (4 D),  N = 2 phi - sin 2 phi,  D = sin phi - phi cos phi,

so the root wrinkle angle needs one root solve per xi_L and the integrals

    I_k(xi_L) = int_0^xi_L s^k c(s) ds
              = (pi/2)^(k+1) / ((k+1) pi) + int_{phi_L}^{pi} xi(phi)^k c(phi) (-xi'(phi)) dphi

have an integrand analytic on [phi_L, pi]. Under eq. 1 (c = 2 / N) it grows like
a / phi^2 with a = 3 pi^(k+1) / 10 as phi -> 0 (from N ~ 4 phi^3 / 3 and
pi - xi ~ pi phi^2 / 10); that pole is subtracted and integrated exactly. Under the
printed eq. 8 (c = 2 / (2 phi + sin phi)) the integrand is bounded.

N, D and N' D - N D' cancel near phi = 0 (each loses about 2 log10(1/phi) digits),
so every evaluation runs at DPS digits plus an allowance for that cancellation.
h = 3 pi I_2 / xi^3 and g = 2 pi I_1 / xi^2.
"""

from __future__ import annotations

import itertools
from functools import cache

import mpmath as mp
import pytest

import evertcal.forward.universal

LAWS = ("comer", "seed-eq8")

DPS = 50
"""Working digits of the reference; at least 50 because 2 phi - sin 2 phi cancels near collapse."""

# Gauss-Legendre orders. The integrand's nearest complex singularity (a zero of N at
# phi ~ 3.75 +- 1.38i) is far from every sub-interval below, so 48 nodes give far more
# than DPS digits; the 24-node result is kept as an error estimate.
_GL_COARSE, _GL_FINE = 24, 48
_GL_TOL = mp.mpf(10) ** -30
_SPLITS = (mp.mpf(1) / 4, mp.mpf(1), mp.mpf(2))


def _extra_digits(phi) -> int:
    """Digits lost to cancellation in N, D and N' D - N D' at phi (about 6 log10(1/phi))."""
    if phi >= 1:
        return 10
    return int(6 * mp.log10(1 / phi)) + 10


def _pmx_and_slope(phi):
    """(pi - xi(phi), -dxi/dphi), both to DPS digits for phi in (0, pi]."""
    with mp.workdps(DPS + _extra_digits(phi)):
        phi = +phi
        s, c = mp.sin(phi), mp.cos(phi)
        n = 2 * phi - mp.sin(2 * phi)
        d = s - phi * c
        pmx = mp.pi * (4 * d - n) / (4 * d)
        dn, dd = 4 * s * s, phi * s  # N' and D'
        slope = -mp.pi * (dn * d - n * dd) / (4 * d * d)
    return +pmx, +slope


def _curvature(phi, law: str):
    """c at phi (not multiplied by pi): eq. 1 (sin 2 theta0) or the printed eq. 8 (sin theta0)."""
    with mp.workdps(DPS + _extra_digits(phi)):
        phi = +phi
        if law == "comer":
            value = 2 / (2 * phi - mp.sin(2 * phi))
        else:
            value = 2 / (2 * phi + mp.sin(phi))
    return +value


@cache
def _phi_of_pmx(pmx):
    """Phi_L with pi - xi(phi_L) = pmx, for 0 < pmx < pi / 2 (one root solve)."""
    with mp.workdps(DPS):

        def f(phi):
            return _pmx_and_slope(phi)[0] - pmx

        guess = mp.sqrt(10 * pmx / mp.pi)  # pi - xi ~ pi phi^2 / 10 near collapse
        lo, hi = guess / 2, min(2 * guess, +mp.pi)
        if f(lo) > 0:
            lo = guess * mp.mpf(10) ** -3
        if f(hi) < 0:
            hi = +mp.pi
        # a bracketing solve (f is flat at phi = pi, wrinkling onset), then Newton's
        # method to full precision: d(pi - xi)/dphi = -xi'
        phi = mp.findroot(f, (lo, hi), solver="illinois", verify=False)
        for _ in range(6):
            val, slope = _pmx_and_slope(phi)
            phi -= (val - pmx) / slope
        if abs(f(phi)) > mp.mpf(10) ** (10 - DPS) * pmx:
            raise ArithmeticError(f"reference root solve failed for pi - xi = {pmx}")
    return phi


@cache
def _gl_nodes(n: int):
    with mp.workdps(DPS + 20):
        return mp.gauss_quadrature(n, "legendre")


def _gauss_legendre(values_at, a, b, n):
    """Gauss-Legendre sums on [a, b] of every entry of the dict returned by values_at."""
    xs, ws = _gl_nodes(n)
    half, mid = (b - a) / 2, (b + a) / 2
    total = {}
    for x, w in zip(xs, ws, strict=True):
        for key, val in values_at(mid + half * x).items():
            total[key] = total.get(key, 0) + w * half * val
    return total


@cache
def _integrals(pmx):
    """{(law, k): I_k} for both laws and k = 1, 2, at xi_L = pi - pmx (pmx an mpf)."""
    with mp.workdps(DPS):
        xi = mp.pi - pmx
        if xi <= mp.pi / 2:
            return {(law, k): xi ** (k + 1) / ((k + 1) * mp.pi) for law in LAWS for k in (1, 2)}
        phil = mp.mpf(0) if pmx == 0 else _phi_of_pmx(pmx)
        lead = {k: 3 * mp.pi ** (k + 1) / 10 for k in (1, 2)}

        def values_at(phi):
            pmx_, slope = _pmx_and_slope(phi)
            out = {}
            with mp.workdps(DPS + _extra_digits(phi)):
                x = mp.pi - pmx_
                for law in LAWS:
                    c = _curvature(phi, law)
                    for k in (1, 2):
                        val = x**k * c * slope
                        if law == "comer":
                            val -= lead[k] / phi**2
                        out[law, k] = +val
            return out

        pts = [phil, *(p for p in _SPLITS if p > phil), +mp.pi]
        coarse, fine = {}, {}
        for a, b in itertools.pairwise(pts):
            for dst, n in ((coarse, _GL_COARSE), (fine, _GL_FINE)):
                for key, val in _gauss_legendre(values_at, a, b, n).items():
                    dst[key] = dst.get(key, 0) + val
        result = {}
        for (law, k), val in fine.items():
            if abs(val - coarse[law, k]) > _GL_TOL * (1 + abs(val)):
                raise ArithmeticError(f"reference quadrature did not converge at xi = {xi}")
            base = (mp.pi / 2) ** (k + 1) / ((k + 1) * mp.pi)
            if law == "comer":
                if phil == 0:
                    result[law, k] = mp.inf
                    continue
                val += lead[k] * (1 / phil - 1 / mp.pi)
            result[law, k] = base + val
        return result


def rel_error(value, reference) -> float:
    """|value - reference| / |reference| in mpmath, as a float (0 when both are equal)."""
    with mp.workdps(DPS):
        value = value if isinstance(value, mp.mpf) else mp.mpf(float(value))
        reference = mp.mpf(reference)
        if value == reference:
            return 0.0
        return float(abs(value - reference) / abs(reference))


class MpReference:
    """The universal functions of the Comer-Levy cantilever to DPS digits, from mpmath.

    Every method takes the exact double xi (as ``mpmath.mpf(float)``) or, with the
    ``_pmx`` variants, pi - xi itself as an mpf, and returns an mpf.
    """

    dps = DPS
    rel_error = staticmethod(rel_error)

    @staticmethod
    def pmx(xi: float):
        """Pi - xi for the exact double xi, to DPS digits."""
        with mp.workdps(DPS):
            return mp.pi - mp.mpf(float(xi))

    def h_pmx(self, pmx, law: str):
        with mp.workdps(DPS):
            xi = mp.pi - pmx
            if xi <= mp.pi / 2:
                return mp.mpf(1)
            return 3 * mp.pi * _integrals(pmx)[law, 2] / xi**3

    def g_pmx(self, pmx, law: str):
        with mp.workdps(DPS):
            xi = mp.pi - pmx
            if xi <= mp.pi / 2:
                return mp.mpf(1)
            return 2 * mp.pi * _integrals(pmx)[law, 1] / xi**2

    def h(self, xi: float, law: str):
        """H(xi) = 3 pi / xi^3 int_0^xi s^2 c(s) ds."""
        return self.h_pmx(self.pmx(abs(xi)), law)

    def g(self, xi: float, law: str):
        """G(xi) = 2 pi / xi^2 int_0^xi s c(s) ds."""
        return self.g_pmx(self.pmx(abs(xi)), law)

    def h_limit(self, law: str):
        """Lim h(xi) as xi -> pi from below (phi_L = 0): +inf under eq. 1."""
        return self.h_pmx(mp.mpf(0), law)

    def phi(self, xi: float):
        """Pi - theta0 at the exact double xi in (pi/2, pi)."""
        return _phi_of_pmx(self.pmx(xi))

    def theta0(self, xi: float):
        """Wrinkle angle theta0 (seed eq. 2); 0 unwrinkled."""
        with mp.workdps(DPS):
            if abs(xi) <= mp.pi / 2:
                return mp.mpf(0)
            return mp.pi - self.phi(abs(xi))

    def pc(self, xi: float, law: str):
        """Pi c(xi): 1 unwrinkled, 2 pi / (2 phi - sin 2 phi) or 2 pi / (2 phi + sin phi)."""
        with mp.workdps(DPS):
            if abs(xi) <= mp.pi / 2:
                return mp.mpf(1)
            return mp.pi * _curvature(self.phi(abs(xi)), law)


@pytest.fixture(scope="session")
def mpref() -> MpReference:
    """The mpmath reference; values are cached for the whole session."""
    return MpReference()


def _numba():
    kernels = evertcal.forward.universal._numba
    return None if kernels is None else kernels.numba


@pytest.fixture(scope="session", autouse=True)
def _one_numba_thread():
    """Run the compiled kernels on one thread, except where a test asks for all of them.

    Most tests make scalar or small-array calls, where waking the parallel thread pool
    costs far more than the arithmetic and, on a loaded machine, stalls for milliseconds
    per call (it made single tests take 10 s). Every element is computed independently,
    so the thread count cannot change a result; ``all_numba_threads`` restores it.
    """
    numba = _numba()
    if numba is None:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.fixture
def all_numba_threads():
    """The compiled kernels on every configured thread, for the duration of one test."""
    numba = _numba()
    if numba is None:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    yield
    numba.set_num_threads(before)
