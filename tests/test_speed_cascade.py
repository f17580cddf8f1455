"""Every stage output of a float64 cascade in one pass (designer.export.fixedpoint.cascade_outputs).

Checked against the computation it replaces: one ``sosfilt`` call per
section on the previous section's output. Each stage runs the same
recursion on the same input, so the outputs are equal, not merely close.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal as sig

from designer.errors import SpecError
from designer.export.fixedpoint import cascade_outputs


def _sections(n: int) -> np.ndarray:
    rng = np.random.default_rng(n)
    rows = []
    for _ in range(n):
        r, th = rng.uniform(0.3, 0.995), rng.uniform(0.0, np.pi)
        rows.append([*rng.standard_normal(3), 1.0, -2 * r * np.cos(th), r * r])
    return np.array(rows)


@pytest.mark.parametrize("n_sec", [1, 4, 19])
def test_stage_outputs_equal_chained_sosfilt(n_sec):
    sec = _sections(n_sec)
    x = np.zeros(5000)
    x[0] = 1.0
    x[1200:1300] = np.random.default_rng(0).standard_normal(100)
    got = cascade_outputs(sec, x)
    h = x
    for k in range(n_sec):
        h = sig.sosfilt(sec[k:k + 1], h)
        assert got[k].tobytes() == h.tobytes()


def test_sections_must_be_normalised():
    sec = _sections(2)
    sec[1, 3] = 2.0
    with pytest.raises(SpecError):
        cascade_outputs(sec, np.ones(10))
