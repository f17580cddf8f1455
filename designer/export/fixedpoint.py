"""Bit-exact models of the DSP's fixed-point filters, and their error bounds.

:func:`df1_filter` reproduces the scalar C code of CMSIS-DSP
``arm_biquad_cascade_df1_q31`` and ``_q15`` (the path without Helium/MVE,
whose vector reductions round instead of truncating), one stage at a time with
that stage's ``postShift``::

    acc = b0*x[n] + b1*x[n-1] + b2*x[n-2] + (-a1)*y[n-1] + (-a2)*y[n-2]   (64-bit)
    q31: y[n] = (int32)(acc >> (31 - postShift))      truncation, wraps on overflow
    q15: y[n] = sat16(acc >> (15 - postShift))        truncation, saturates

Signals are integers: ``x = round(v * 2^(W-1))`` for a value ``v`` in [-1, 1).
:func:`truncation_bound` is the worst-case output error of that arithmetic
relative to exact filtering with the quantised coefficients.
"""

from __future__ import annotations

import operator

import numpy as np
import numpy.typing as npt
import scipy.signal as sig

from designer.errors import SpecError
from designer.export.records import FixedFir, FixedSos

__all__ = ["to_fixed", "from_fixed", "df1_stages", "df1_filter", "fir_filter_fixed", "truncation_bound",
           "truncation_bounds", "cascade_outputs"]


def _wrap(v: int, bits: int) -> int:
    """Two's-complement wrap of ``v`` to ``bits`` bits."""
    m = 1 << bits
    v &= m - 1
    return v - m if v >= m >> 1 else v


def to_fixed(x: npt.ArrayLike, word_length_bits: int = 32) -> np.ndarray:
    """Round values in [-1, 1) to ``Q(W-1)`` integers (saturating at the ends).

    Parameters
    ----------
    x : array_like
        Values (signal units scaled to full scale 1).
    word_length_bits : int
        16 or 32.
    """
    w = int(word_length_bits)
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    q = np.rint(np.asarray(x, float) * float(1 << (w - 1)))
    return np.clip(q, lo, hi).astype(np.int64)


def from_fixed(q: npt.ArrayLike, word_length_bits: int = 32) -> np.ndarray:
    """Values of ``Q(W-1)`` integers (exact in float64).

    Parameters
    ----------
    q : array_like of int
        Samples.
    word_length_bits : int
        16 or 32.
    """
    return np.asarray(q, dtype=np.int64).astype(float) / float(1 << (int(word_length_bits) - 1))


def df1_stages(fixed: FixedSos, x_int: npt.ArrayLike) -> list[np.ndarray]:
    """Every stage output of CMSIS DF1 ``q31`` / ``q15`` filtering (zero initial state, no delay line).

    Parameters
    ----------
    fixed : FixedSos
        Quantised cascade.
    x_int : array_like of int
        Input in ``Q(W-1)`` (``W = fixed.word_length_bits``).

    Returns
    -------
    list of numpy.ndarray of int64
        Output of stage 1, 2, ... in ``Q(W-1)``; the last is the cascade's output.
    """
    w = fixed.word_length_bits
    x = [int(v) for v in np.asarray(x_int, dtype=np.int64).ravel()]
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    if x and (min(x) < lo or max(x) > hi):
        raise SpecError(f"input samples must be {w}-bit integers")
    outs = []
    m64, h64, m32, h32 = (1 << 64) - 1, 1 << 63, (1 << 32) - 1, 1 << 31
    for (b0, b1, b2, a1, a2), s in zip(fixed.coefficients.tolist(), fixed.post_shift):
        shift = w - 1 - s
        x1 = x2 = y1 = y2 = 0
        y = []
        for xn in x:
            # _wrap(., 64) and _wrap(., 32) written out (the same integers, without a call per sample)
            acc = (b0 * xn + b1 * x1 + b2 * x2 + a1 * y1 + a2 * y2) & m64
            if acc >= h64:
                acc -= 1 << 64
            acc >>= shift  # arithmetic shift (floor), as the C code on Cortex-M
            if w == 32:
                yn = acc & m32
                if yn >= h32:
                    yn -= 1 << 32
            else:
                yn = min(max(acc, lo), hi)
            x2, x1 = x1, xn
            y2, y1 = y1, yn
            y.append(yn)
        x = y
        outs.append(np.array(y, dtype=np.int64))
    return outs


def df1_filter(fixed: FixedSos, x_int: npt.ArrayLike, apply_delay: bool = True) -> np.ndarray:
    """Filter integer samples exactly as CMSIS DF1 ``q31`` / ``q15`` does (zero initial state).

    Parameters
    ----------
    fixed : FixedSos
        Quantised cascade.
    x_int : array_like of int
        Input in ``Q(W-1)`` (``W = fixed.word_length_bits``).
    apply_delay : bool
        Follow the sections by ``fixed.delay_samples`` samples of delay (as
        the equivalent ``Sos`` does); the CMSIS call itself has none.

    Returns
    -------
    numpy.ndarray of int64
        Output in ``Q(W-1)``.
    """
    x = np.asarray(x_int, dtype=np.int64).ravel()
    out = df1_stages(fixed, x)[-1] if x.size else np.zeros(0, dtype=np.int64)
    d = fixed.delay_samples
    if apply_delay and d:
        out = np.concatenate([np.zeros(min(d, out.size), dtype=np.int64), out[: max(out.size - d, 0)]])
    return out


def fir_filter_fixed(fixed: FixedFir, x_int: npt.ArrayLike) -> np.ndarray:
    """Causal fixed-point FIR: 64-bit sum of products, ``>> (W - 1 - shift)``, wrap (q31) or saturate (q15).

    With ``shift = 0`` this is the arithmetic of CMSIS ``arm_fir_q31`` / ``_q15``
    (which take the taps time-reversed). The preview is not applied (feed the
    input ``preview_samples`` ahead).

    Parameters
    ----------
    fixed : FixedFir
        Quantised taps.
    x_int : array_like of int
        Input in ``Q(W-1)``.

    Returns
    -------
    numpy.ndarray of int64
        Output in ``Q(W-1)``, zero initial state.
    """
    w = fixed.word_length_bits
    h = fixed.taps.tolist()
    x = [int(v) for v in np.asarray(x_int, dtype=np.int64).ravel()]
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    shift = w - 1 - fixed.shift
    y = []
    for n in range(len(x)):
        # sum over i of h[i] x[n - i]: exact integers, so the order of the sum does not matter
        acc = sum(map(operator.mul, h[: n + 1], x[n::-1]))
        acc = _wrap(acc, 64) >> shift
        y.append(_wrap(acc, 32) if w == 32 else min(max(acc, lo), hi))
    return np.array(y, dtype=np.int64)


def truncation_bound(fixed: FixedSos, n_samples: int) -> float:
    """Worst-case |output error| of :func:`df1_filter` vs exact filtering with the quantised coefficients.

    Each stage's ``>>`` floors its output by less than one LSB ``2^-(W-1)``;
    that error enters the stage's own recursion and passes through the later
    stages, so over ``n_samples`` samples from zero state

    ``|e[n]| < 2^-(W-1) * sum_k sum_{i < n_samples} |g_k[i]|``,

    ``g_k`` the impulse response of ``1/A_k(z) * prod_{j > k} S_j(z)``
    (no overflow or saturation assumed).

    Parameters
    ----------
    fixed : FixedSos
        Quantised cascade.
    n_samples : int
        Horizon [samples].

    Returns
    -------
    float
        Bound in full-scale units.
    """
    return truncation_bounds(fixed, n_samples)[-1]


def truncation_bounds(fixed: FixedSos, n_samples: int) -> list[float]:
    """:func:`truncation_bound` of every leading sub-cascade (stages ``1..k``, ``k = 1..N``) in one pass.

    The response of ``1/A_j`` through the stages after ``j`` passes stage
    ``k`` on its way to the last one, so its l1 sum at every ``k`` comes with
    the full cascade's computation: the same filter calls on the same arrays
    (a cascade filtered section by section is bitwise the cascade filtered at
    once), added in the same order, so each entry equals
    :func:`truncation_bound` of that sub-cascade exactly.

    Parameters
    ----------
    fixed : FixedSos
        Quantised cascade.
    n_samples : int
        Horizon [samples].

    Returns
    -------
    list of float
        Bound of the sub-cascade ending at stage ``k`` [full scale], for ``k = 1..N``.
    """
    sec = fixed.float_sections()
    n_sec = sec.shape[0]
    imp = np.zeros(int(n_samples))
    imp[0] = 1.0
    sums = [[0.0] * n_sec for _ in range(n_sec)]  # sums[j][k]: l1 of 1/A_j through stages j+1..k
    # Row j of ``g`` is the response of 1/A_j through the stages after j so far; stage k filters
    # rows 0..k-1 together (:func:`_section_filter`, bitwise sosfilt of each row alone).
    g = np.empty((n_sec, imp.size))
    for k in range(n_sec):
        if k > 0:
            _section_filter()(np.ascontiguousarray(sec[k], dtype=float), g, k)
        g[k] = sig.lfilter([1.0], sec[k, 3:], imp)
        for j in range(k + 1):
            sums[j][k] = float(np.sum(np.abs(g[j])))
    lsb = 2.0 ** -(fixed.word_length_bits - 1)
    out = []
    for k in range(n_sec):
        total = 0.0
        for j in range(k + 1):
            total += sums[j][k]
        out.append(total * lsb)
    return out


_SECTION_FILTER = None


def _section_filter():
    """Compile (once per process; cached on disk) one second-order section run over several signals at once.

    ``kernel(section, g, n_rows)`` filters the signals ``g[:n_rows]`` (time
    along each row) in place from zero state with the section
    ``[b0, b1, b2, 1, a1, a2]``, in the operations and order of scipy's
    ``sosfilt`` (transposed direct form II), so each row is bitwise
    ``sosfilt(section, row)``; the rows' recursions are independent and run
    side by side, sample by sample.
    """
    global _SECTION_FILTER
    if _SECTION_FILTER is not None:
        return _SECTION_FILTER
    from numba import njit

    @njit(cache=True, fastmath=False, nogil=True)
    def kernel(section, g, n_rows):
        b0, b1, b2, a1, a2 = section[0], section[1], section[2], section[4], section[5]
        z0 = np.zeros(n_rows)
        z1 = np.zeros(n_rows)
        for n in range(g.shape[1]):
            for i in range(n_rows):
                x_cur = g[i, n]
                x_new = b0 * x_cur + z0[i]
                z0[i] = b1 * x_cur - a1 * x_new + z1[i]
                z1[i] = b2 * x_cur - a2 * x_new
                g[i, n] = x_new

    _SECTION_FILTER = kernel
    return kernel


def cascade_outputs(sections: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Every stage output of a float64 cascade for the input ``x``, from zero state, shape ``(n_sections, N)``.

    Row ``k`` is bitwise ``sosfilt`` of section ``k`` applied to row ``k - 1``
    (row ``-1`` being ``x``): each stage runs scipy's recursion on its own
    input in order, the stages advanced together sample by sample in one pass.

    Parameters
    ----------
    sections : numpy.ndarray, shape (n, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]``.
    x : numpy.ndarray
        Input record.
    """
    sec = np.ascontiguousarray(sections, dtype=float)
    x = np.ascontiguousarray(x, dtype=float)
    if sec.ndim != 2 or sec.shape[1] != 6 or np.any(sec[:, 3] != 1.0):
        raise SpecError("cascade_outputs needs sections [b0, b1, b2, 1, a1, a2]")
    out = np.empty((sec.shape[0], x.size))
    _cascade_kernel()(sec, x, out)
    return out


_CASCADE_KERNEL = None


def _cascade_kernel():
    """Compile (once per process; cached on disk) the one-pass cascade of :func:`cascade_outputs`."""
    global _CASCADE_KERNEL
    if _CASCADE_KERNEL is not None:
        return _CASCADE_KERNEL
    from numba import njit

    @njit(cache=True, fastmath=False, nogil=True)
    def kernel(sec, x, out):
        n_sec = sec.shape[0]
        z0 = np.zeros(n_sec)
        z1 = np.zeros(n_sec)
        for n in range(x.shape[0]):
            x_cur = x[n]
            for s in range(n_sec):
                x_new = sec[s, 0] * x_cur + z0[s]
                z0[s] = sec[s, 1] * x_cur - sec[s, 4] * x_new + z1[s]
                z1[s] = sec[s, 2] * x_cur - sec[s, 5] * x_new
                out[s, n] = x_new
                x_cur = x_new

    _CASCADE_KERNEL = kernel
    return kernel
