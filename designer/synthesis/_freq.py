"""Frequency grids that resolve lightly damped resonances, and fast responses.

The small-gain bound (report eq. 3.14, 3.20) and the loop margins are checked
on a grid; a log grid alone misses the peak of a mode with ``zeta = 0.001``
(half-power width 10 Hz at 5 kHz) by several dB. :func:`resonance_grid` adds
points around every lightly damped pole of the systems involved, so the grid
contains each resonance peak; the verification grid is the same construction
with ten times as many points in every part.
"""

from __future__ import annotations

import numpy as np

from designer.errors import SpecError

__all__ = ["resonance_grid", "pole_frequencies", "ss_freqresp", "SchurResponse"]


def pole_frequencies(poles_z, ts_s: float, r_min: float = 0.5) -> list[tuple[float, float]]:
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


def resonance_grid(f_min_hz: float, f_max_hz: float, n_log: int, poles_z=(), ts_s: float | None = None,
                   per_pole: int = 25, span: float = 6.0) -> np.ndarray:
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


class SchurResponse:
    """Frequency response of a SISO state space through its complex Schur form ``A = Z T Z^H``.

    Built once per system (the factorisation), then evaluated on any grid by a
    triangular back substitution vectorised over frequency (``O(n^2)`` per
    point); equal to :meth:`~designer.lti.statespace.StateSpace.siso_freqresp`
    (a dense solve per frequency) to rounding.

    Parameters
    ----------
    ss : StateSpace
        SISO system (continuous or discrete).
    """

    def __init__(self, ss):
        import scipy.linalg as sla

        self.ts_s = ss.ts_s
        self.n = ss.n_states
        self.d = complex(ss.d[0, 0])
        if self.n:
            self.t, z = sla.schur(ss.a.astype(complex), output="complex")
            self.bt = z.conj().T @ ss.b[:, 0].astype(complex)
            self.ct = ss.c[0, :].astype(complex) @ z

    def __call__(self, f_hz) -> np.ndarray:
        """Complex response on ``f_hz`` [Hz] (at most Nyquist for a discrete system)."""
        from designer.lti._common import check_f_hz

        f = check_f_hz(f_hz, self.ts_s)
        if self.n == 0:
            return np.full(f.shape, self.d, complex)
        x = 2j * np.pi * f if self.ts_s is None else np.exp(2j * np.pi * f * self.ts_s)
        n, t = self.n, self.t
        w = np.empty((n, f.size), complex)
        for i in range(n - 1, -1, -1):
            acc = self.bt[i] + (t[i, i + 1:] @ w[i + 1:] if i < n - 1 else 0.0)
            w[i] = acc / (x - t[i, i])
        return self.ct @ w + self.d


def ss_freqresp(ss, f_hz) -> np.ndarray:
    """SISO response ``C (zI - A)^-1 B + D`` on ``f_hz`` (see :class:`SchurResponse`)."""
    return SchurResponse(ss)(f_hz)
