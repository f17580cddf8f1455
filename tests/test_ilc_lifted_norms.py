"""The lifted norms of every case computed together equal the separate computations they replace."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import tol
from designer.synthesis.ilc.certificate import (lifted_convergence_norms, lifted_end_effect, lifted_norms)
from designer.synthesis.ilc.filters import q_ilc
from designer.synthesis.ilc.fir_design import stop_band_betas

TS = 1 / 26400.0
N = 200


def _impulses() -> dict[str, np.ndarray]:
    k = np.arange(N - 2)
    return {"a": np.r_[0.0, 0.0, 0.7 * 0.3 ** k],  # 0.7 z^-2 / (1 - 0.3 z^-1)
            "b": np.r_[0.0, 0.0, 0.9 * 0.5 ** k * np.cos(0.4 * k)],
            "c": np.r_[0.0, 1.1 * 0.2 ** np.arange(N - 1)]}


@pytest.mark.parametrize("trim", [0, 12])
def test_lifted_norms_equal_the_separate_computations(trim):
    q = q_ilc(stop_band_betas(0.6, 2, TS), TS)
    learning = q_ilc(stop_band_betas(0.8, 1, TS), TS)  # a two-sided FIR with preview, as L is
    imps = _impulses()
    got = lifted_norms(q, learning, imps, N, trim)
    full = lifted_convergence_norms(q, learning, imps, N)
    interior = lifted_convergence_norms(q, learning, imps, N, trim=trim)
    assert set(got.full) == set(got.interior) == set(imps) and got.trim_samples == trim
    for cid in imps:
        assert got.full[cid] == pytest.approx(full[cid], rel=tol(1e-9))
        assert got.interior[cid] == pytest.approx(interior[cid], rel=tol(1e-9))
    worst = max(full, key=full.get)
    assert got.end_share == pytest.approx(lifted_end_effect(q, learning, imps[worst], N, trim), rel=tol(1e-9),
                                          abs=tol(1e-10))
    assert lifted_norms(q, learning, {}, N, trim).end_share is None
