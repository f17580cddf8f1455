"""The bit-exact fixed-point loops (designer.export.fixedpoint.df1_stages, fir_filter_fixed) against the loops they replace.

The references are the per-sample loops with a ``_wrap`` call per sample and
the FIR sum written term by term; the replacements compute the same Python
integers (the wraps written out, the FIR sum as one exact integer sum), so
the outputs are equal, including where the 64-bit accumulator or the 32-bit
output wraps.
"""

from __future__ import annotations

import numpy as np

from designer.export.fixedpoint import df1_stages, fir_filter_fixed
from designer.export.records import FixedFir, FixedSos


def _wrap(v: int, bits: int) -> int:
    m = 1 << bits
    v &= m - 1
    return v - m if v >= m >> 1 else v


def _df1_reference(fixed: FixedSos, x_int: np.ndarray) -> list[np.ndarray]:
    w = fixed.word_length_bits
    x = [int(v) for v in x_int]
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    outs = []
    for (b0, b1, b2, a1, a2), s in zip(fixed.coefficients.tolist(), fixed.post_shift):
        shift = w - 1 - s
        x1 = x2 = y1 = y2 = 0
        y = []
        for xn in x:
            acc = _wrap(b0 * xn + b1 * x1 + b2 * x2 + a1 * y1 + a2 * y2, 64)
            acc >>= shift
            yn = _wrap(acc, 32) if w == 32 else min(max(acc, lo), hi)
            x2, x1 = x1, xn
            y2, y1 = y1, yn
            y.append(yn)
        x = y
        outs.append(np.array(y, dtype=np.int64))
    return outs


def _fir_reference(fixed: FixedFir, x_int: np.ndarray) -> np.ndarray:
    w = fixed.word_length_bits
    h = fixed.taps.tolist()
    x = [int(v) for v in x_int]
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    shift = w - 1 - fixed.shift
    y = []
    for n in range(len(x)):
        acc = 0
        for i, hi_ in enumerate(h[: n + 1]):
            acc += hi_ * x[n - i]
        acc = _wrap(acc, 64) >> shift
        y.append(_wrap(acc, 32) if w == 32 else min(max(acc, lo), hi))
    return np.array(y, dtype=np.int64)


def test_df1_stages_equal_the_reference_loop_including_wraps():
    rng = np.random.default_rng(11)
    for w in (32, 16):
        full = 1 << (w - 1)
        for shifts in ((0, 0, 0), (1, 0, 2)):
            coef = rng.integers(-full, full, size=(3, 5), dtype=np.int64)  # large gains: wraps and saturation
            fixed = FixedSos(coefficients=coef, post_shift=shifts, word_length_bits=w, ts_s=1e-4)
            x = rng.integers(-full, full, size=400, dtype=np.int64)
            got, want = df1_stages(fixed, x), _df1_reference(fixed, x)
            for g, r in zip(got, want):
                np.testing.assert_array_equal(g, r)
            if w == 32:
                assert any(np.max(np.abs(r)) > full // 2 for r in want)


def test_fir_filter_fixed_equals_the_reference_loop_including_wraps():
    rng = np.random.default_rng(12)
    for w in (32, 16):
        full = 1 << (w - 1)
        for shift in (0, 3):
            taps = rng.integers(-full, full, size=37, dtype=np.int64)
            fixed = FixedFir(taps=taps, shift=shift, word_length_bits=w, ts_s=1e-4)
            x = rng.integers(-full, full, size=150, dtype=np.int64)
            np.testing.assert_array_equal(fir_filter_fixed(fixed, x), _fir_reference(fixed, x))
