"""The one-pass truncation bounds of every leading sub-cascade (designer.export.fixedpoint.truncation_bounds).

Checked against the computation they replace: one :func:`truncation_bound`
per sub-cascade, each filtering the response of ``1/A_j`` through the later
stages with one ``sosfilt`` call. The one-pass form makes the same filter
calls section by section and adds in the same order, so the values are
equal, not merely close.
"""

from __future__ import annotations

import numpy as np
import scipy.signal as sig

from designer.export.fixedpoint import truncation_bound, truncation_bounds
from designer.export.quantize import quantize_all
from designer.export.records import FixedSos
from designer.export.spec import ExportSpec
from test_export_headroom import _filters


def _reference_bound(fixed: FixedSos, n_samples: int) -> float:
    """The per-cascade computation: for each stage, ``1/A_k`` then the later sections in one ``sosfilt``."""
    sec = fixed.float_sections()
    imp = np.zeros(int(n_samples))
    imp[0] = 1.0
    total = 0.0
    for k in range(sec.shape[0]):
        g = sig.lfilter([1.0], sec[k, 3:], imp)
        if k + 1 < sec.shape[0]:
            g = sig.sosfilt(np.array(sec[k + 1:]), g)
        total += float(np.sum(np.abs(g)))
    return total * 2.0 ** -(fixed.word_length_bits - 1)


def _sub_cascade(fixed: FixedSos, k: int) -> FixedSos:
    return FixedSos(coefficients=fixed.coefficients[:k], post_shift=fixed.post_shift[:k],
                    word_length_bits=fixed.word_length_bits, ts_s=fixed.ts_s)


def test_truncation_bounds_equal_the_per_sub_cascade_bounds():
    qfs = quantize_all(_filters(), ExportSpec())
    cascades = [q.fixed for q in qfs.values() if isinstance(q.fixed, FixedSos)]
    assert any(c.n_sections >= 3 for c in cascades)
    for fixed in cascades:
        for n in (1, 257, 4096):
            got = truncation_bounds(fixed, n)
            want = [_reference_bound(_sub_cascade(fixed, k + 1), n) for k in range(fixed.n_sections)]
            assert got == want
            assert truncation_bound(fixed, n) == want[-1]
