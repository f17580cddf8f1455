"""Noncausal filters as a causal part plus an explicit preview.

ZPET feedforward (report eq. 3.30, Fig. 3.17), the E-filter (eq. 3.32) and
the zero-phase FIR Q filter of ILC (eq. 4.10-4.12) need future samples. They
are stored as ``H(z) = z^preview * C(z)`` with ``C`` causal, the form a DSP
implements by feeding the ``preview``-step-advanced reference (Fig. 3.17).

A learning filter works between trials on a whole recorded trial, so it may
also have a stable *anticausal* IIR part ``A(z^-1)`` (``A`` causal, applied to
the time-reversed record): ``H(z) = z^preview * C(z) * A(z^-1)``. The stable
inverse of a non-minimum-phase loop needs it (its unstable zeros become
anticausal poles); such a filter is offline only and says so
(:attr:`Noncausal.is_offline`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
import numpy.typing as npt
import scipy.signal as sig

from designer._arrays import frozen_array
from designer.errors import SpecError
from designer.lti._common import check_f_hz, check_same_ts, check_samples, check_ts
from designer.lti.convert import to_sos
from designer.lti.sos import Sos
from designer.lti.zpk import Zpk

if TYPE_CHECKING:
    import control

__all__ = ["Fir", "Noncausal", "apply_with_preview", "fir_freqresp", "CausalFilter"]

#: Grids whose response one :class:`Fir` keeps (:meth:`Fir.freqresp`); the memo starts over beyond it.
_RESPONSE_MEMO_MAX = 64


class CausalFilter(Protocol):
    """A causal filter that runs over a record from zero state (:class:`~designer.lti.sos.Sos`, :class:`Fir`)."""

    def filter(self, x: npt.ArrayLike, axis: int = -1) -> np.ndarray:
        """Output of the filter for the input record ``x``.

        Parameters
        ----------
        x : array_like
            Input samples.
        axis : int
            Time axis.
        """


def fir_freqresp(taps: npt.ArrayLike, preview_samples: int, f_hz: npt.ArrayLike, ts_s: float) -> np.ndarray:
    """``sum_k h_k e^{-j w (k - p)}`` on ``f_hz`` by Horner's rule in ``e^{-j w}``.

    One complex exponential per frequency instead of one per frequency and
    tap; on the unit circle the recursion does not amplify rounding (its
    error stays at a few ``eps * sum |h_k|``).

    Parameters
    ----------
    taps : array_like, 1-D
        ``h_k``.
    preview_samples : int
        Preview ``p`` [samples].
    f_hz : array_like
        Frequencies [Hz].
    ts_s : float
        Sample time [s].
    """
    w = 2 * np.pi * np.asarray(f_hz, float) * ts_s
    return np.polyval(np.asarray(taps, float)[::-1], np.exp(-1j * w)) * np.exp(1j * w * preview_samples)


@dataclass(frozen=True)
class Fir:
    """FIR filter ``H(z) = z^preview * sum_i taps[i] z^-i``.

    Parameters
    ----------
    taps : array_like
        Coefficients ``h[0..n-1]``.
    ts_s : float
        Sample time in seconds.
    preview_samples : int
        Advance in samples (``>= 0``); a symmetric (zero-phase) FIR of length
        ``2p + 1`` has ``preview_samples = p``.
    name : str
        Optional label.
    """

    taps: np.ndarray
    ts_s: float
    preview_samples: int = 0
    name: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        taps = frozen_array(np.atleast_1d(self.taps), ndim=1, name="taps")
        if taps.size == 0:
            raise SpecError("an FIR filter needs at least one tap")
        object.__setattr__(self, "taps", taps)
        object.__setattr__(self, "ts_s", check_ts(self.ts_s))
        object.__setattr__(self, "preview_samples", check_samples(self.preview_samples, "preview_samples"))

    def freqresp(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """Complex response on ``f_hz`` [Hz], preview included.

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz] (at most Nyquist).
        """
        f = check_f_hz(f_hz, self.ts_s)
        # The taps are read-only, so a response found once holds for the filter's lifetime: a design
        # certified, plotted and re-certified on the same case grids evaluates each grid once.
        memo = self.__dict__.get("_responses")
        if memo is None:
            memo = {}
            object.__setattr__(self, "_responses", memo)
        key = f.tobytes()
        h = memo.get(key)
        if h is None:
            h = fir_freqresp(self.taps, self.preview_samples, f, self.ts_s)
            if len(memo) >= _RESPONSE_MEMO_MAX:
                memo.clear()
            memo[key] = h
        return h.copy()

    def __getstate__(self) -> dict:
        """Pickled without the memo of responses (:meth:`freqresp`): a copy starts with an empty one."""
        state = dict(self.__dict__)
        state.pop("_responses", None)
        return state

    def dcgain(self) -> float:
        """Sum of the taps."""
        return float(self.taps.sum())

    def is_symmetric(self, tol: float = 1e-12) -> bool:
        """True for a zero-phase FIR (symmetric taps centred on the preview).

        Parameters
        ----------
        tol : float
            Tolerance relative to the largest tap.
        """
        n = self.taps.size
        return n == 2 * self.preview_samples + 1 and bool(
            np.allclose(self.taps, self.taps[::-1], atol=tol * np.max(np.abs(self.taps)))
        )

    def causal(self) -> Fir:
        """The causal part (preview dropped)."""
        return Fir(self.taps, self.ts_s, 0, self.name)

    def filter(self, x: npt.ArrayLike, axis: int = -1) -> np.ndarray:
        """Causal filtering (no preview) of ``x`` from zero state.

        Parameters
        ----------
        x : array_like
            Input samples (at ``ts_s``).
        axis : int
            Time axis.
        """
        return sig.lfilter(np.array(self.taps), [1.0], np.asarray(x, float), axis=axis)

    def __mul__(self, other: Fir) -> Fir:
        if not isinstance(other, Fir):
            return NotImplemented
        ts = check_same_ts(self.ts_s, other.ts_s, "FIR filters")
        return Fir(np.convolve(self.taps, other.taps), ts, self.preview_samples + other.preview_samples)

    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """``z^preview sum_i h[i] z^-i`` as numerator and denominator in descending powers of ``z``.

        Improper (numerator degree above the denominator's) when the preview
        exceeds ``len(taps) - 1``.
        """
        n, p = self.taps.size, self.preview_samples
        d = max(n - 1 - p, 0)
        num = np.concatenate([np.asarray(self.taps, float), np.zeros(p + d - (n - 1))])
        return num, np.concatenate([[1.0], np.zeros(d)])

    def to_control(self) -> control.TransferFunction:
        """python-control ``TransferFunction`` (``dt = ts_s``), the preview included as ``z^preview``."""
        import control

        num, den = self.num_den()
        return control.tf(num, den, self.ts_s)


@dataclass(frozen=True)
class Noncausal:
    """``H(z) = z^preview_samples * C(z) * A(z^-1)``: causal ``C``, optional anticausal ``A``.

    Parameters
    ----------
    causal : Sos, Zpk or Fir
        Causal part (a ``Fir`` given here must have ``preview_samples = 0``).
    preview_samples : int
        Advance in samples (``>= 0``).
    name : str
        Optional label.
    anticausal : Sos or Zpk, optional
        Stable causal ``A(z)`` applied backwards in time (to the reversed
        record), i.e. the factor ``A(z^-1)``; ``None`` (default) for the usual
        finite-preview filter. Its poles must lie inside the unit circle.
    """

    causal: Sos | Zpk | Fir
    preview_samples: int
    name: str = field(default="", compare=False)
    anticausal: Sos | Zpk | None = None

    def __post_init__(self) -> None:
        c = self.causal
        if isinstance(c, Zpk):
            if c.ts_s is None:
                raise SpecError("the causal part of a Noncausal filter must be discrete")
            c = to_sos(c)
        if isinstance(c, Fir) and c.preview_samples:
            raise SpecError("give the FIR's preview in Noncausal.preview_samples, not in the FIR")
        if not isinstance(c, (Sos, Fir)):
            raise SpecError(f"causal part must be Sos, Zpk or Fir, got {type(c).__name__}")
        object.__setattr__(self, "causal", c)
        object.__setattr__(self, "preview_samples", check_samples(self.preview_samples, "preview_samples"))
        a = self.anticausal
        if a is not None:
            if isinstance(a, Zpk):
                if a.ts_s is None:
                    raise SpecError("the anticausal part of a Noncausal filter must be discrete")
                a = to_sos(a)
            if not isinstance(a, Sos):
                raise SpecError(f"anticausal part must be Sos or Zpk, got {type(a).__name__}")
            check_same_ts(c.ts_s, a.ts_s, "causal and anticausal parts")
            if a.delay_samples:
                raise SpecError("the anticausal part carries no delay (give the advance in preview_samples)")
            if a.max_pole_radius() >= 1.0:
                raise SpecError(f"the anticausal part must be stable (pole radius {a.max_pole_radius():.6g} >= 1): "
                                f"run backwards, it would still grow")
            object.__setattr__(self, "anticausal", a)

    @property
    def ts_s(self) -> float:
        """Sample time in seconds."""
        return self.causal.ts_s

    @property
    def is_offline(self) -> bool:
        """True if the filter has an anticausal IIR part (needs the whole record, not a preview)."""
        return self.anticausal is not None

    def freqresp(self, f_hz: npt.ArrayLike) -> np.ndarray:
        """Complex response on ``f_hz`` [Hz], preview and anticausal part included.

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz] (at most Nyquist).
        """
        f = check_f_hz(f_hz, self.ts_s)
        h = self.causal.freqresp(f) * np.exp(2j * np.pi * f * self.ts_s * self.preview_samples)
        if self.anticausal is not None:
            h = h * np.conj(self.anticausal.freqresp(f))  # A(z^-1) on the unit circle; real coefficients
        return h

    def dcgain(self) -> float:
        """Gain at ``z = 1``."""
        g = self.causal.dcgain()
        return g * self.anticausal.dcgain() if self.anticausal is not None else g

    def apply(self, x: npt.ArrayLike, pad: Literal["edge", "zero"] = "edge") -> np.ndarray:
        """Filter a finite record with the preview (see :func:`apply_with_preview`).

        An anticausal part then runs over the reversed record from zero state
        at the record's end (``pad`` is "zero" for it: nothing after the trial).

        Parameters
        ----------
        x : array_like, 1-D
            Record at the filter's sample time.
        pad : {"edge", "zero"}
            End extension of the causal part (see :func:`apply_with_preview`).
        """
        y = apply_with_preview(self.causal, self.preview_samples, x, pad)
        if self.anticausal is not None:
            y = self.anticausal.filter(y[::-1])[::-1]
        return y

    def then(self, other: Noncausal) -> Noncausal:
        """Cascade with another noncausal filter (previews add).

        Parameters
        ----------
        other : Noncausal
            The filter applied after this one.
        """
        check_same_ts(self.ts_s, other.ts_s, "noncausal filters")
        c = _cascade(self.causal, other.causal)
        anti = [x for x in (self.anticausal, other.anticausal) if x is not None]
        return Noncausal(c, self.preview_samples + other.preview_samples,
                         anticausal=_cascade(*anti) if len(anti) == 2 else (anti[0] if anti else None))


    def num_den(self) -> tuple[np.ndarray, np.ndarray]:
        """``z^preview C(z)`` as numerator and denominator in descending powers of ``z`` (often improper).

        Raises
        ------
        SpecError
            For a two-sided filter (an anticausal part: not a rational function of ``z`` alone).
        """
        if self.anticausal is not None:
            raise SpecError(f"'{self.name or 'filter'}' has an anticausal part: it has no transfer function in z "
                            f"alone; use its causal and anticausal parts separately")
        c = self.causal
        if isinstance(c, Fir):
            num, den = Fir(c.taps, c.ts_s, 0).num_den()
        else:
            num, den = c.num_den()
            num = np.concatenate([np.zeros(max(den.size - num.size, 0)), num])
        return np.concatenate([num, np.zeros(self.preview_samples)]), den

    def to_control(self) -> control.TransferFunction:
        """python-control ``TransferFunction`` (``dt = ts_s``) of ``z^preview C(z)``; improper for a preview."""
        import control

        num, den = self.num_den()
        return control.tf(num, den, self.ts_s)


def _cascade(a: Sos | Fir, b: Sos | Fir) -> Sos | Fir:
    """Product of two causal parts (FIR * FIR stays FIR, otherwise SOS)."""
    if isinstance(a, Fir) and isinstance(b, Fir):
        return a * b
    sa = a if isinstance(a, Sos) else _fir_to_sos(a)
    sb = b if isinstance(b, Sos) else _fir_to_sos(b)
    return Sos(np.vstack([sa.sections, sb.sections]), sa.ts_s, sa.delay_samples + sb.delay_samples)


def _fir_to_sos(fir: Fir) -> Sos:
    """Exact SOS form of a causal FIR (roots of its polynomial; moderate lengths only)."""
    den = np.zeros(fir.taps.size)
    den[0] = 1.0
    return to_sos(Zpk.from_num_den(fir.taps, den, fir.ts_s, fir.name))


def apply_with_preview(causal: CausalFilter, preview: int, x: npt.ArrayLike,
                       pad: Literal["edge", "zero"] = "edge") -> np.ndarray:
    """Apply ``z^preview C(z)`` to a finite record ``x[0..N-1]``.

    The record is extended by ``preview`` samples at its end (``pad="edge"``
    repeats the last value, as for a reference at rest; ``"zero"`` appends
    zeros, as for an error signal), filtered causally from zero state, and the
    first ``preview`` output samples are dropped, so ``y[k]`` uses
    ``x[k + preview]``.

    Parameters
    ----------
    causal : CausalFilter
        Causal part (Sos or Fir, anything with ``filter(x)``).
    preview : int
        Advance in samples.
    x : array_like, 1-D
        Record at the filter's sample time.
    pad : {"edge", "zero"}
        End extension.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise SpecError("apply_with_preview expects a 1-D record")
    if preview == 0:
        return causal.filter(x)
    if pad == "edge":
        ext = np.full(preview, x[-1])
    elif pad == "zero":
        ext = np.zeros(preview)
    else:
        raise SpecError(f"pad must be 'edge' or 'zero', got {pad!r}")
    y = causal.filter(np.concatenate([x, ext]))
    return y[preview:]
