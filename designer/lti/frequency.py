"""Frequency grids in Hz, grids that resolve lightly damped resonances, and fast responses.

The small-gain bound (report eq. 3.14, 3.20) and the loop margins are checked
on a grid; a log grid alone misses the peak of a mode with ``zeta = 0.001``
(half-power width 10 Hz at 5 kHz) by several dB. :func:`resonance_grid` adds
points around every lightly damped pole of the systems involved, so the grid
contains each resonance peak; the verification grid is the same construction
with ten times as many points in every part.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import numpy.typing as npt
import scipy.linalg as sla

from designer.errors import SpecError
from designer.lti._common import ResponseMemo, array_key, check_f_hz
from designer.lti.statespace import StateSpace

__all__ = ["log_grid", "densify", "resonance_grid", "pole_frequencies", "ss_freqresp", "SchurResponse",
           "CachedResponse"]


def log_grid(f_min_hz: float, f_max_hz: float, n: int) -> np.ndarray:
    """Logarithmic grid of ``n`` points from ``f_min_hz`` to ``f_max_hz`` inclusive [Hz].

    Parameters
    ----------
    f_min_hz, f_max_hz : float
        Ends of the grid [Hz].
    n : int
        Number of points.
    """
    if not (0 < f_min_hz < f_max_hz):
        raise SpecError(f"need 0 < f_min_hz < f_max_hz, got {f_min_hz}, {f_max_hz}")
    if n < 2:
        raise SpecError("a grid needs at least 2 points")
    return np.geomspace(f_min_hz, f_max_hz, int(n))


def densify(f_hz: npt.ArrayLike, factor: int) -> np.ndarray:
    """Grid with ``factor`` times as many points, log-spaced between the same ends.

    Used to re-check every design bound on a grid ten times denser than the
    one it was designed on.

    Parameters
    ----------
    f_hz : array_like
        Increasing grid [Hz].
    factor : int
        Ratio of the new number of intervals to the old.
    """
    f = np.asarray(f_hz, float)
    if f.size < 2 or factor < 1:
        raise SpecError("densify needs >= 2 points and factor >= 1")
    return np.geomspace(f[0], f[-1], (f.size - 1) * int(factor) + 1)


def pole_frequencies(poles_z: npt.ArrayLike, ts_s: float, r_min: float = 0.5) -> list[tuple[float, float]]:
    """``(f_hz, half_width_hz)`` of the discrete poles with ``|z| >= r_min`` and ``Im z > 0``.

    Parameters
    ----------
    poles_z : array_like of complex
        Discrete poles.
    ts_s : float
        Sample time [s].
    r_min : float
        Poles closer to the origin are too damped to need refinement.

    Returns
    -------
    list of (float, float)
        Pole frequency ``angle(z) / (2 pi Ts)`` [Hz] and decay rate
        ``-ln|z| / (2 pi Ts)`` [Hz] (the half-power half-width of the peak).
    """
    out = []
    for p in np.atleast_1d(np.asarray(poles_z, complex)):
        r = abs(p)
        if r < r_min or p.imag <= 0:
            continue
        f = float(np.angle(p) / (2 * np.pi * ts_s))
        sigma = float(max(-np.log(min(r, 1.0)), 1e-9) / (2 * np.pi * ts_s))
        out.append((f, sigma))
    return out


def resonance_grid(f_min_hz: float, f_max_hz: float, n_log: int, poles_z: npt.ArrayLike = (),
                   ts_s: float | None = None, per_pole: int = 25, span: float = 6.0) -> np.ndarray:
    """Log grid plus ``per_pole`` points within ``+- span`` half-widths of each resonant pole.

    Parameters
    ----------
    f_min_hz, f_max_hz : float
        Grid ends [Hz] (``f_max_hz`` at most the Nyquist frequency).
    n_log : int
        Points of the log-spaced part.
    poles_z : array_like of complex
        Discrete poles whose peaks must be resolved.
    ts_s : float, optional
        Sample time [s] (needed with ``poles_z``).
    per_pole : int
        Points per resonance (uniform in frequency).
    span : float
        Half-range around each pole in half-widths.

    Returns
    -------
    numpy.ndarray
        Sorted unique frequencies [Hz].
    """
    if not 0 < f_min_hz < f_max_hz:
        raise SpecError(f"need 0 < f_min_hz < f_max_hz, got {f_min_hz}, {f_max_hz}")
    parts = [np.geomspace(f_min_hz, f_max_hz, int(n_log))]
    poles = np.atleast_1d(np.asarray(poles_z, complex))
    if poles.size:
        if ts_s is None:
            raise SpecError("resonance_grid needs ts_s with poles_z")
        for f, sig in pole_frequencies(poles, ts_s):
            if f_min_hz <= f <= f_max_hz:
                pts = f + sig * np.linspace(-span, span, int(per_pole))
                parts.append(pts[(pts >= f_min_hz) & (pts <= f_max_hz)])
                parts.append(np.array([f]))
    return np.unique(np.concatenate(parts))


_KERNEL: Callable | None = None


def _kernel() -> Callable:
    """Compile (once per process; cached on disk) the per-frequency back substitution."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    from numba import njit

    @njit(cache=True, fastmath=False, nogil=True)
    def back_substitution(t, bt, ct, d, x, out):
        n = t.shape[0]
        w = np.empty(n, np.complex128)
        for k in range(x.shape[0]):
            xk = x[k]
            for i in range(n - 1, -1, -1):
                acc = bt[i]
                for j in range(i + 1, n):
                    acc += t[i, j] * w[j]
                w[i] = acc / (xk - t[i, i])
            y = d
            for i in range(n):
                y += ct[i] * w[i]
            out[k] = y

    _KERNEL = back_substitution
    return _KERNEL


class SchurResponse:
    """Frequency response of a SISO state space through its complex Schur form ``A = Z T Z^H``.

    Built once per system (the factorisation), then evaluated on any grid by a
    triangular back substitution per frequency (``O(n^2)`` per point, in a
    numba kernel); equal to
    :meth:`~designer.lti.statespace.StateSpace.siso_freqresp` (a dense solve
    per frequency) to rounding.

    Each frequency is computed by the same scalar operations in the same
    order whatever grid it belongs to, so the value at ``f`` is bitwise the
    same on any grid, alone or in a vector, and with any number of BLAS
    threads: responses on a sub-grid can be taken from a super-grid
    (:class:`CachedResponse`) without changing a digit. (A BLAS product over
    the whole grid would not be: its tail elements and its thread split
    change the last bit, and small products on a loaded machine spend most of
    their time in BLAS thread hand-over.)

    Parameters
    ----------
    ss : StateSpace
        SISO system (continuous or discrete).
    """

    def __init__(self, ss: StateSpace):
        self.ts_s = ss.ts_s
        self.n = ss.n_states
        self.d = complex(ss.d[0, 0])
        if self.n:
            self.t, z = sla.schur(ss.a.astype(complex), output="complex")
            self.t = np.ascontiguousarray(self.t)
            self.bt = np.ascontiguousarray(z.conj().T @ ss.b[:, 0].astype(complex))
            self.ct = np.ascontiguousarray(ss.c[0, :].astype(complex) @ z)

    def __call__(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """Complex response on ``f_hz`` [Hz] (at most Nyquist for a discrete system).

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz].
        """
        f = check_f_hz(f_hz, self.ts_s)
        if self.n == 0:
            return np.full(f.shape, self.d, complex)
        x = 2j * np.pi * f if self.ts_s is None else np.exp(2j * np.pi * f * self.ts_s)
        out = np.empty(f.shape, complex)
        _kernel()(self.t, self.bt, self.ct, self.d, np.ascontiguousarray(x), out)
        return out


class CachedResponse:
    """A :class:`SchurResponse` that remembers every grid point it has evaluated.

    Design and verification evaluate the same plant on nested grids (the
    standard DOB's grid is a subset of the shaped DOB's, which adds the poles
    of ``G_s``; the nominal case is evaluated by several designs). Since a
    :class:`SchurResponse` value does not depend on the grid it is computed
    in, answering from the stored points gives bitwise the same numbers as a
    new evaluation; only the missing points are computed. Queries of at most
    ``small`` points (single-frequency look-ups in loops) are answered from
    the store when present and otherwise computed without being stored.

    This object is a cache, hence mutable; it is meant to live for one
    design (e.g. :func:`~designer.synthesis.dob.design.design_dob`).

    Parameters
    ----------
    ss : StateSpace
        SISO system.
    small : int
        Queries up to this size are not stored.
    """

    def __init__(self, ss: StateSpace, small: int = 16):
        self._resp = SchurResponse(ss)
        self.ts_s = ss.ts_s
        self._small = int(small)
        self._f = np.empty(0)
        self._h = np.empty(0, complex)
        self.evaluated = 0  # points computed (statistics)

    def __call__(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """Complex response on ``f_hz`` [Hz] (any order; repeated points allowed).

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz].
        """
        f = check_f_hz(f_hz, self.ts_s)
        out = np.empty(f.shape, complex)
        if self._f.size:
            idx = np.minimum(np.searchsorted(self._f, f), self._f.size - 1)
            hit = self._f[idx] == f
        else:
            idx = np.zeros(f.shape, int)
            hit = np.zeros(f.shape, bool)
        out[hit] = self._h[idx[hit]]
        if np.all(hit):
            return out
        miss = ~hit
        fm, inv = np.unique(f[miss], return_inverse=True)
        hm = self._resp(fm)
        self.evaluated += fm.size
        out[miss] = hm[inv]
        if f.size > self._small:
            fa = np.concatenate([self._f, fm])
            order = np.argsort(fa, kind="stable")
            self._f = fa[order]
            self._h = np.concatenate([self._h, hm])[order]
        return out


#: Responses :func:`ss_freqresp` keeps (least recently used dropped first) [bytes].
_MEMO_BYTES = 64 << 20
_MEMO = ResponseMemo(_MEMO_BYTES)


def ss_freqresp(ss: StateSpace, f_hz: npt.ArrayLike) -> np.ndarray:
    """SISO response ``C (zI - A)^-1 B + D`` on ``f_hz`` (see :class:`SchurResponse`).

    The certificates evaluate the same plant cases on the same grid more than
    once; a repeated request (the same matrices and grid, compared by their
    bytes) is answered from the responses kept (:data:`_MEMO_BYTES`) with the
    numbers computed the first time.

    Parameters
    ----------
    ss : StateSpace
        Discrete SISO system.
    f_hz : array_like
        Frequencies [Hz] (at most Nyquist).
    """
    f = check_f_hz(f_hz, ss.ts_s)
    return _MEMO.get(array_key(ss.ts_s, ss.a, ss.b, ss.c, ss.d, f), lambda: SchurResponse(ss)(f))
