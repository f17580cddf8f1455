"""Second-order sections with an explicit pure delay.

:class:`Sos` is the filtering form of a discrete design: numerically safe
(pitfall 3 of ``numerics.md``: high-order polynomials with poles near ``z = 1``
drift) and with the delay kept as an integer number of samples so that a
strictly proper filter never loses its leading zeros (pitfall 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from designer.errors import SpecError
from designer.lti._common import check_f_hz, frozen_array

__all__ = ["Sos"]


@dataclass(frozen=True)
class Sos:
    """Discrete filter ``z^-delay_samples * prod(sections)``.

    Parameters
    ----------
    sections : array_like, shape (n, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]`` in powers of ``z^-1`` (scipy.signal
        convention). ``n`` may be 0 (a pure gain/delay needs one section).
    ts_s : float
        Sample time in seconds.
    delay_samples : int
        Extra pure delay in samples (``>= 0``).
    name : str
        Optional label.
    """

    sections: np.ndarray
    ts_s: float
    delay_samples: int = 0
    name: str = field(default="", compare=False)

    def __post_init__(self):
        sec = np.array(self.sections, dtype=float)
        if sec.ndim == 1 and sec.size == 6:
            sec = sec.reshape(1, 6)
        if sec.ndim != 2 or sec.shape[1] != 6 or sec.shape[0] == 0:
            raise SpecError(f"sections must have shape (n>=1, 6), got {sec.shape}")
        if np.any(np.abs(sec[:, 3] - 1.0) > 1e-12):
            # Normalise a0 to 1 rather than reject: it is a pure scaling.
            if np.any(sec[:, 3] == 0):
                raise SpecError("a0 of every section must be non-zero")
            sec = sec / sec[:, 3:4]
        object.__setattr__(self, "sections", frozen_array(sec, name="sections"))
        ts = float(self.ts_s)
        if not (ts > 0 and np.isfinite(ts)):
            raise SpecError(f"ts_s must be positive, got {self.ts_s!r}")
        object.__setattr__(self, "ts_s", ts)
        d = int(self.delay_samples)
        if d != self.delay_samples or d < 0:
            raise SpecError(f"delay_samples must be a non-negative integer, got {self.delay_samples!r}")
        object.__setattr__(self, "delay_samples", d)

    @property
    def n_sections(self) -> int:
        """Number of second-order sections."""
        return int(self.sections.shape[0])

    @staticmethod
    def from_zpk(zpk) -> "Sos":
        """Exact conversion from a discrete :class:`~designer.lti.zpk.Zpk`.

        ``scipy.signal.zpk2sos`` pads missing zeros at ``z = 0``, which would
        drop the delay; here the padding is undone by ``delay_samples``.
        """
        from designer.lti.realization import pair_roots

        if zpk.ts_s is None:
            raise SpecError("Sos.from_zpk needs a discrete Zpk")
        # Each section is (zero group)/(pole group) in z with deg(num) <= deg(den);
        # written in z^-1 its numerator starts with deg(den) - deg(num) zeros,
        # which is how the delay (relative degree) is kept: sosfilt never drops
        # them, and the cascade has exactly n_poles states (no padding states).
        rows = []
        for zg, pg in pair_roots(zpk.zeros, zpk.poles):
            g, k = len(pg), len(zg)
            num = np.real(np.poly(zg)) if k else np.array([1.0])
            den = np.real(np.poly(pg))
            b = np.zeros(3)
            b[g - k:g - k + k + 1] = num
            a = np.zeros(3)
            a[: g + 1] = den
            rows.append((max(abs(p) for p in pg), np.concatenate([b, a])))
        if not rows:
            return Sos(np.array([[zpk.gain, 0, 0, 1, 0, 0]]), zpk.ts_s, 0, zpk.name)
        # Poles nearest the unit circle last (as scipy); ties (e.g. all poles at z = 0) are broken by the
        # coefficients so the order, and the exported integers, do not depend on the order roots arrived in.
        rows.sort(key=lambda t: (round(t[0], 12), *np.round(t[1], 12)))
        sec = np.array([r for _, r in rows])
        sec[0, :3] *= zpk.gain
        return Sos(sec, zpk.ts_s, 0, zpk.name)

    def to_zpk(self):
        """Exact :class:`~designer.lti.zpk.Zpk` (delay included as poles at 0)."""
        from designer.lti.zpk import Zpk

        zeros, poles, k = [], [], 1.0
        for b0, b1, b2, _, a1, a2 in self.sections:
            bz, bp, bk = _section_roots(b0, b1, b2, 1.0, a1, a2)
            zeros += bz
            poles += bp
            k *= bk
        # A section (b0 + b1 z^-1 + b2 z^-2)/(1 + a1 z^-1 + a2 z^-2) =
        # (b0 z^2 + b1 z + b2)/(z^2 + a1 z + a2): degrees are equal, so roots at
        # z = 0 were returned explicitly above; the delay adds poles at 0.
        poles += [0.0] * self.delay_samples
        zpk = Zpk(np.array(zeros, complex), np.array(poles, complex), k, self.ts_s, self.name)
        return zpk.cancel(tol=0.0)

    def freqresp(self, f_hz) -> np.ndarray:
        """Complex frequency response on ``f_hz`` [Hz] (at most Nyquist)."""
        f = check_f_hz(f_hz, self.ts_s)
        zi = np.exp(-2j * np.pi * f * self.ts_s)  # z^-1
        h = np.ones_like(zi)
        for b0, b1, b2, _, a1, a2 in self.sections:
            h = h * (b0 + b1 * zi + b2 * zi**2) / (1.0 + a1 * zi + a2 * zi**2)
        return h * zi**self.delay_samples

    def filter(self, x, axis: int = -1) -> np.ndarray:
        """Filter ``x`` from zero initial state, delay included.

        Parameters
        ----------
        x : array_like
            Input samples (at ``ts_s``).
        axis : int
            Time axis.

        Returns
        -------
        numpy.ndarray
            Output of the same shape.
        """
        import scipy.signal as sig

        x = np.asarray(x, dtype=float)
        y = sig.sosfilt(np.array(self.sections), x, axis=axis)  # scipy needs a writable buffer
        d = self.delay_samples
        if d:
            y = np.moveaxis(y, axis, -1)
            out = np.zeros_like(y)
            if d < y.shape[-1]:
                out[..., d:] = y[..., : y.shape[-1] - d]
            y = np.moveaxis(out, -1, axis)
        return y

    def dcgain(self) -> float:
        """Gain at ``z = 1``."""
        b = self.sections[:, :3].sum(axis=1)
        a = self.sections[:, 3:].sum(axis=1)
        if np.any(a == 0):
            return float("inf")
        return float(np.prod(b / a))

    def to_ss(self):
        """Well-scaled state-space realisation (cascade of the sections)."""
        from designer.lti.realization import sos_to_ss

        return sos_to_ss(self)

    def max_pole_radius(self) -> float:
        """Largest pole modulus over all sections (stability if < 1)."""
        r = 0.0
        for _, _, _, _, a1, a2 in self.sections:
            roots = np.roots([1.0, a1, a2]) if (a1 or a2) else np.array([0.0])
            r = max(r, float(np.max(np.abs(roots))) if roots.size else 0.0)
        return r


def _section_roots(b0, b1, b2, a0, a1, a2):
    """Zeros, poles and gain in z of one section, ``(b0 z^2 + b1 z + b2) / (a0 z^2 + a1 z + a2)``.

    Leading zero numerator coefficients lower the numerator degree (the delay
    inside the section); roots at the origin of both polynomials are returned
    and cancelled by the caller.
    """
    num = np.array([b0, b1, b2], dtype=float)
    den = np.array([a0, a1, a2], dtype=float)
    nz = np.flatnonzero(num)
    if nz.size == 0:
        return [], list(np.roots(den)), 0.0
    zeros = list(np.roots(num[nz[0]:]))
    poles = list(np.roots(den))
    return zeros, poles, num[nz[0]] / den[0]
