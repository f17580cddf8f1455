"""Small helpers shared by the LTI types: sample-time, sample-count and frequency-grid checks, conjugate pairs.

:func:`frozen_array` (read-only array copies) lives in :mod:`designer._arrays`,
below every layer; it is re-exported here for the modules that import it
from this place.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable

import numpy as np
import numpy.typing as npt

from designer._arrays import frozen_array
from designer.errors import SampleTimeError, SpecError

__all__ = ["frozen_array", "check_ts", "check_samples", "check_same_ts", "check_f_hz", "ts_label", "conjugate_closed",
           "ResponseMemo", "array_key"]


def array_key(*parts: object) -> tuple:
    """A hashable key of arrays and scalars: each array by its dtype, shape and bytes (its exact values).

    Parameters
    ----------
    *parts : object
        Arrays (or array-likes) and hashable scalars.
    """
    out: list[Hashable] = []
    for x in parts:
        if isinstance(x, np.ndarray):
            out.append((x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes()))
        else:
            out.append(x)
    return tuple(out)


class ResponseMemo:
    """The last computed arrays of a pure function, by exact key, up to ``max_bytes`` (least recent dropped).

    For responses computed by the same operations whatever else was computed
    before: a repeated request is answered with the same numbers, as a fresh
    writable copy. Thread-safe.

    Parameters
    ----------
    max_bytes : int
        Total size of the stored arrays.
    """

    def __init__(self, max_bytes: int):
        self._max = int(max_bytes)
        self._store: OrderedDict[Hashable, np.ndarray] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    def get(self, key: Hashable, compute: Callable[[], np.ndarray]) -> np.ndarray:
        """A copy of the array stored under ``key``, computed by ``compute()`` when missing.

        Parameters
        ----------
        key : hashable
            Exact description of the request (:func:`array_key`).
        compute : callable
            Computes the array.
        """
        with self._lock:
            hit = self._store.get(key)
            if hit is not None:
                self._store.move_to_end(key)
        if hit is None:
            hit = np.array(compute())
            hit.setflags(write=False)
            with self._lock:
                if key not in self._store and hit.nbytes <= self._max:
                    self._store[key] = hit
                    self._bytes += hit.nbytes
                    while self._bytes > self._max:
                        _, old = self._store.popitem(last=False)
                        self._bytes -= old.nbytes
        return hit.copy()


def ts_label(ts_s: float | None) -> str:
    """Human-readable sample time ("continuous" or "Ts = ... s").

    Parameters
    ----------
    ts_s : float or None
        Sample time [s] (``None``: continuous).
    """
    return "continuous" if ts_s is None else f"Ts = {ts_s:.12g} s"


def check_ts(ts_s: float) -> float:
    """A discrete sample time as a float, checked positive and finite.

    Parameters
    ----------
    ts_s : float
        Sample time [s].

    Raises
    ------
    SpecError
        If it is not a positive finite number.
    """
    ts = float(ts_s)
    if not (ts > 0 and np.isfinite(ts)):
        raise SpecError(f"ts_s must be positive, got {ts_s!r}")
    return ts


def check_samples(n: int, name: str) -> int:
    """A number of samples (a delay or a preview) as an int, checked a non-negative integer.

    Parameters
    ----------
    n : int
        Number of samples.
    name : str
        Its name in the message.

    Raises
    ------
    SpecError
        If it is negative or not an integer.
    """
    k = int(n)
    if k != n or k < 0:
        raise SpecError(f"{name} must be a non-negative integer, got {n!r}")
    return k


def check_same_ts(a: float | None, b: float | None, what: str = "systems") -> float | None:
    """Return the common sample time of ``a`` and ``b`` or raise.

    Parameters
    ----------
    a, b : float or None
        Sample times [s] (``None``: continuous).
    what : str
        What is combined (for the message).

    Raises
    ------
    SampleTimeError
        If one is continuous and the other discrete, or the sample times differ
        by more than 1e-12 relative.
    """
    if a is None and b is None:
        return None
    if a is None or b is None or abs(a - b) > 1e-12 * max(abs(a), abs(b)):
        raise SampleTimeError(f"cannot combine {what} with {ts_label(a)} and {ts_label(b)}")
    return a


def check_f_hz(f_hz: npt.ArrayLike, ts_s: float | None) -> np.ndarray:
    """Validate a frequency grid in Hz (non-negative; at most Nyquist if discrete).

    Parameters
    ----------
    f_hz : array_like
        Frequencies [Hz].
    ts_s : float or None
        Sample time of the system [s] (``None``: continuous, no upper bound).
    """
    f = np.atleast_1d(np.asarray(f_hz, dtype=float))
    if f.ndim != 1:
        raise SpecError(f"f_hz must be 1-D, got shape {f.shape}")
    if np.any(f < 0) or not np.all(np.isfinite(f)):
        raise SpecError("f_hz must be finite and non-negative")
    if ts_s is not None:
        nyq = 0.5 / ts_s
        if np.any(f > nyq * (1 + 1e-12)):
            raise SpecError(
                f"frequency {f.max():.6g} Hz is above the Nyquist frequency {nyq:.6g} Hz "
                f"of the discrete system ({ts_label(ts_s)})"
            )
    return f


def conjugate_closed(roots: npt.ArrayLike, tol: float = 1e-9) -> bool:
    """True if the multiset of ``roots`` is closed under complex conjugation.

    Parameters
    ----------
    roots : array_like of complex
        Roots.
    tol : float
        Imaginary parts at most ``tol * max(1, |r|)`` count as real.
    """
    r = np.asarray(roots, dtype=complex)
    if r.size == 0:
        return True
    scale = np.maximum(1.0, np.abs(r))
    used = np.zeros(r.size, dtype=bool)
    for i, x in enumerate(r):
        if used[i]:
            continue
        if abs(x.imag) <= tol * scale[i]:
            used[i] = True
            continue
        d = np.abs(r - np.conj(x)) / scale
        d[used] = np.inf
        d[i] = np.inf
        j = int(np.argmin(d))
        if d[j] > 1e-6:
            return False
        used[i] = used[j] = True
    return True
