"""Small helpers shared by the LTI types: read-only arrays, sample-time checks."""

from __future__ import annotations

import numpy as np

from designer.errors import SampleTimeError, SpecError

__all__ = ["frozen_array", "check_same_ts", "check_f_hz", "ts_label", "conjugate_closed"]


def frozen_array(x, dtype=float, ndim: int | None = None, name: str = "array") -> np.ndarray:
    """Return a read-only copy of ``x`` as an array of ``dtype``.

    Parameters
    ----------
    x : array_like
        Values.
    dtype : numpy dtype
        Target dtype.
    ndim : int, optional
        Required number of dimensions (1-D input is promoted for ``ndim=2``
        only when empty).
    name : str
        Name used in error messages.
    """
    arr = np.array(x, dtype=dtype, copy=True)
    if ndim is not None:
        if ndim == 2 and arr.size == 0 and arr.ndim != 2:
            arr = arr.reshape(0, 0)
        if arr.ndim != ndim:
            raise SpecError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{name} has non-finite entries")
    arr.setflags(write=False)
    return arr


def ts_label(ts_s: float | None) -> str:
    """Human-readable sample time ("continuous" or "Ts = ... s")."""
    return "continuous" if ts_s is None else f"Ts = {ts_s:.12g} s"


def check_same_ts(a: float | None, b: float | None, what: str = "systems") -> float | None:
    """Return the common sample time of ``a`` and ``b`` or raise.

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


def check_f_hz(f_hz, ts_s: float | None) -> np.ndarray:
    """Validate a frequency grid in Hz (non-negative; at most Nyquist if discrete)."""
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


def conjugate_closed(roots: np.ndarray, tol: float = 1e-9) -> bool:
    """True if the multiset of ``roots`` is closed under complex conjugation."""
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
