"""Zeros/poles/gain systems: the exact storage of designed filters.

A :class:`Zpk` is continuous (``ts_s is None``, variable ``s``) or discrete
(``ts_s`` in seconds, variable ``z``)::

    H(s) = k * prod(s - z_i) / prod(s - p_i)
    H(z) = k * prod(z - z_i) / prod(z - p_i)

A discrete ``Zpk`` with fewer zeros than poles contains the pure delay
``z^-(n_p - n_z)``; it is kept explicitly by :func:`designer.lti.convert.to_sos` (the
``delay_samples`` field of :class:`~designer.lti.sos.Sos`), never dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from designer._arrays import frozen_array
from designer.errors import SpecError
from designer.lti._common import (ResponseMemo, array_key, check_f_hz, check_same_ts, check_ts, conjugate_closed,
                                  ts_label)

if TYPE_CHECKING:
    import control

__all__ = ["Zpk"]

#: Responses :meth:`Zpk.freqresp` keeps (least recently used dropped first) [bytes].
_MEMO_BYTES = 32 << 20
_MEMO = ResponseMemo(_MEMO_BYTES)


def _roots(x: npt.ArrayLike, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.array(x, dtype=complex)).ravel()
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{name} must be finite")
    if not conjugate_closed(arr):
        raise SpecError(f"{name} are not closed under complex conjugation (real-coefficient system required)")
    # Snap conjugate pairs so that products evaluate to exactly real coefficients.
    return frozen_array(_snap_conjugates(arr), dtype=complex, name=name)


def _snap_conjugates(r: np.ndarray) -> np.ndarray:
    r = r.copy()
    used = np.zeros(r.size, dtype=bool)
    for i in range(r.size):
        if used[i]:
            continue
        scale = max(1.0, abs(r[i]))
        if abs(r[i].imag) <= 1e-9 * scale:
            r[i] = r[i].real
            used[i] = True
            continue
        d = np.abs(r - np.conj(r[i]))
        d[used] = np.inf
        d[i] = np.inf
        j = int(np.argmin(d))
        avg = 0.5 * (r[i] + np.conj(r[j]))
        r[i], r[j] = avg, np.conj(avg)
        used[i] = used[j] = True
    return r


@dataclass(frozen=True)
class Zpk:
    """Zeros/poles/gain transfer function, continuous or discrete.

    Parameters
    ----------
    zeros, poles : array_like of complex
        Finite zeros and poles; each set closed under conjugation.
    gain : float
        Real gain ``k``.
    ts_s : float or None
        Sample time in seconds; ``None`` for a continuous system.
    name : str
        Optional label.

    Notes
    -----
    Instances are immutable and validated when built. Combining systems of
    different sample times raises :class:`~designer.errors.SampleTimeError`.
    A discrete ``Zpk`` must be proper (``n_zeros <= n_poles``): noncausal
    filters are :class:`~designer.lti.noncausal.Noncausal` records with an
    explicit preview.
    """

    zeros: np.ndarray
    poles: np.ndarray
    gain: float
    ts_s: float | None = None
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "zeros", _roots(self.zeros, "zeros"))
        object.__setattr__(self, "poles", _roots(self.poles, "poles"))
        g = complex(self.gain)
        if abs(g.imag) > 1e-12 * max(1.0, abs(g)) or not np.isfinite(g):
            raise SpecError(f"gain must be a finite real number, got {self.gain!r}")
        object.__setattr__(self, "gain", float(g.real))
        if self.ts_s is not None:
            object.__setattr__(self, "ts_s", check_ts(self.ts_s))
            if self.zeros.size > self.poles.size:
                raise SpecError(
                    f"discrete Zpk '{self.name}' is improper ({self.zeros.size} zeros > "
                    f"{self.poles.size} poles); store a noncausal filter with an explicit preview"
                )

    # ------------------------------------------------------------------ basics
    @property
    def is_discrete(self) -> bool:
        """True for a discrete-time system."""
        return self.ts_s is not None

    @property
    def order(self) -> int:
        """Number of poles."""
        return int(self.poles.size)

    @property
    def relative_degree(self) -> int:
        """``n_poles - n_zeros`` (the pure delay in samples for a discrete system)."""
        return int(self.poles.size - self.zeros.size)

    def __repr__(self) -> str:
        return (
            f"Zpk({self.name or 'unnamed'}: {self.zeros.size} zeros, {self.poles.size} poles, "
            f"k={self.gain:.6g}, {ts_label(self.ts_s)})"
        )

    # --------------------------------------------------------------- evaluate
    def evaluate(self, x: npt.ArrayLike) -> np.ndarray:
        """Evaluate ``H`` at complex points ``x`` (``s`` or ``z``).

        Parameters
        ----------
        x : array_like of complex
            Points of the ``s`` or ``z`` plane.
        """
        x = np.asarray(x, dtype=complex)
        num = np.ones_like(x) * self.gain
        for zi in self.zeros:
            num = num * (x - zi)
        den = np.ones_like(x)
        for pi in self.poles:
            den = den * (x - pi)
        with np.errstate(divide="ignore", invalid="ignore"):
            return num / den

    def freqresp(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """Complex frequency response on the grid ``f_hz`` [Hz].

        Parameters
        ----------
        f_hz : array_like
            Frequencies in Hz; for a discrete system at most the Nyquist
            frequency ``1 / (2 ts_s)``.

        Returns
        -------
        numpy.ndarray of complex
            ``H(j 2 pi f)`` or ``H(exp(j 2 pi f ts_s))``.
        """
        f = check_f_hz(f_hz, self.ts_s)
        # The same filter is evaluated on the same grid by several designs and checks: a repeated request (the
        # same roots, gain and grid, compared by their bytes) is answered with the numbers computed the first time.
        key = array_key(self.ts_s, np.array(self.gain), self.zeros, self.poles, f)
        return _MEMO.get(key, lambda: self._freqresp(f))

    def _freqresp(self, f: np.ndarray) -> np.ndarray:
        if self.ts_s is None:
            return self.evaluate(2j * np.pi * f)
        return self.evaluate(np.exp(2j * np.pi * f * self.ts_s))

    def dcgain(self) -> float:
        """Gain at ``s = 0`` / ``z = 1`` (``inf`` with an integrator)."""
        x = 0.0 if self.ts_s is None else 1.0
        val = self.evaluate(np.array([x]))[0]
        return float(val.real) if np.isfinite(val) else float("inf")

    # ------------------------------------------------------------ arithmetic
    def __mul__(self, other: Zpk | float) -> Zpk:
        if isinstance(other, (int, float, np.floating)):
            return Zpk(self.zeros, self.poles, self.gain * float(other), self.ts_s, self.name)
        if not isinstance(other, Zpk):
            return NotImplemented
        ts = check_same_ts(self.ts_s, other.ts_s, "Zpk systems in series")
        return Zpk(
            np.concatenate([self.zeros, other.zeros]),
            np.concatenate([self.poles, other.poles]),
            self.gain * other.gain,
            ts,
        )

    __rmul__ = __mul__

    def inv(self) -> Zpk:
        """Inverse system ``1 / H`` (must be proper if discrete)."""
        if self.gain == 0:
            raise SpecError("cannot invert a zero system")
        return Zpk(self.poles, self.zeros, 1.0 / self.gain, self.ts_s, f"inv({self.name})")

    def delay(self, n: int) -> Zpk:
        """Append a pure delay ``z^-n`` (discrete only).

        Parameters
        ----------
        n : int
            Delay [samples] (``>= 0``).
        """
        if self.ts_s is None:
            raise SpecError("delay(n) needs a discrete system")
        if n < 0:
            raise SpecError("use a Noncausal filter for an advance")
        return Zpk(self.zeros, np.concatenate([self.poles, np.zeros(n)]), self.gain, self.ts_s, self.name)

    def cancel(self, tol: float = 1e-8) -> Zpk:
        """Cancel pole/zero pairs closer than ``tol`` (relative to max(1, |root|)).

        Parameters
        ----------
        tol : float
            Largest relative distance of a cancelled pair.
        """
        zeros = list(self.zeros)
        poles = list(self.poles)
        kept_zeros = []
        for zi in zeros:
            if poles:
                d = np.abs(np.array(poles) - zi) / max(1.0, abs(zi))
                j = int(np.argmin(d))
                if d[j] <= tol:
                    poles.pop(j)
                    continue
            kept_zeros.append(zi)
        # Re-pair conjugates after removal by re-validating.
        return Zpk(np.array(kept_zeros, dtype=complex), np.array(poles, dtype=complex), self.gain, self.ts_s, self.name)

    def with_name(self, name: str) -> Zpk:
        """Same system with a new label.

        Parameters
        ----------
        name : str
            The label.
        """
        return Zpk(self.zeros, self.poles, self.gain, self.ts_s, name)

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """Polynomial coefficients (descending powers of ``s`` or ``z``).

        Only for display and low-order interoperability: do not filter with
        high-order polynomials (use :func:`designer.lti.convert.to_sos`).
        """
        num = self.gain * np.real(np.poly(self.zeros)) if self.zeros.size else np.array([self.gain])
        den = np.real(np.poly(self.poles)) if self.poles.size else np.array([1.0])
        return np.atleast_1d(num), np.atleast_1d(den)

    def to_control(self) -> control.TransferFunction:
        """python-control ``TransferFunction`` (dt = ``ts_s`` or 0)."""
        import control

        num, den = self.num_den()
        # Keep the leading zeros of a strictly proper discrete numerator explicit.
        num = np.concatenate([np.zeros(den.size - num.size), num]) if num.size < den.size else num
        return control.tf(num, den, 0 if self.ts_s is None else self.ts_s)

    @staticmethod
    def from_num_den(num: npt.ArrayLike, den: npt.ArrayLike, ts_s: float | None = None, name: str = "") -> Zpk:
        """Build from polynomial coefficients in descending powers.

        Leading zeros of ``num`` are significant for a discrete system: they
        are part of the relative degree (the delay), which is preserved.

        Parameters
        ----------
        num, den : array_like
            Numerator and denominator coefficients (descending powers).
        ts_s : float or None
            Sample time [s] (``None``: continuous).
        name : str
            Label.
        """
        num = np.atleast_1d(np.asarray(num, dtype=float))
        den = np.atleast_1d(np.asarray(den, dtype=float))
        nz = np.flatnonzero(num)
        dz = np.flatnonzero(den)
        if dz.size == 0:
            raise SpecError("denominator is zero")
        if nz.size == 0:
            return Zpk([], np.roots(den[dz[0]:]), 0.0, ts_s, name)
        numt = num[nz[0]:]
        dent = den[dz[0]:]
        gain = numt[0] / dent[0]
        return Zpk(np.roots(numt), np.roots(dent), gain, ts_s, name)

    @staticmethod
    def from_control(sys: control.TransferFunction | control.StateSpace, name: str = "") -> Zpk:
        """From a SISO python-control ``TransferFunction`` or ``StateSpace``.

        Parameters
        ----------
        sys : control.TransferFunction or control.StateSpace
            SISO system (``dt = 0``: continuous).
        name : str
            Label.
        """
        import control

        tf = control.tf(sys)
        if tf.ninputs != 1 or tf.noutputs != 1:
            raise SpecError("from_control expects a SISO system")
        num = np.asarray(tf.num[0][0], dtype=float)
        den = np.asarray(tf.den[0][0], dtype=float)
        ts = None if not tf.dt else float(tf.dt)
        return Zpk.from_num_den(num, den, ts, name)
