"""NOILC on the REAL loop: the shaped DOB + PD loop of the main problem.

``closed_loop(plant.discrete.ss, dob.shaped.ss())`` after the ``plant`` and
``dob`` stages of ``problems/nss_spiral.toml`` (34 states; the DOB's delay
states give a double pole at z = 0, a defective eigenvalue, and there are
nearly repeated poles). Kinds: equivalence of the block Schur realisation
with the loop's own realisation (impulse responses to 1e-12), equivalence of
the structured constrained updates (default path and interior point) with the
dense lifted QP on noisy data (a fresh noise realisation every trial), certificates.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from benchmarks._standin import loop_case, noisy_trial, real_loop
from conftest import tol
from designer.synthesis.ilc.noilc import DenseNoilc, StructuredNoilc, modal_form, noilc_problem

N = 400


@pytest.fixture(scope="module")
def loop():
    return real_loop()  # the plant and dob stages of the main problem


def _impulse_error(sel, mf, n=3000):
    h_ref = sel.impulse(n)
    v = np.zeros(n)
    v[0] = 1.0
    return float(np.abs(mf.simulate(v) - h_ref).max() / np.abs(h_ref).max())


def test_real_loop_block_schur_realisation(loop):
    sel = loop.select("r", ["y", "i"])
    assert 20 <= sel.n_states <= 40
    lam = np.linalg.eigvals(sel.a)
    assert np.sum(np.abs(lam) < tol(1e-6)) >= 2  # the DOB's double pole at z = 0
    mf = modal_form(sel.a, sel.b[:, 0], sel.c, sel.d[:, 0])
    assert mf.form in ("modal", "block")
    assert mf.n_removed > 0 and mf.n_states + mf.n_removed == sel.n_states  # modes r does not excite
    # against the loop's own impulse response: rounding through the block-diagonalising basis plus the
    # dropped blocks' share (below MINIMAL_RTOL of each output)
    assert _impulse_error(sel, mf) <= tol(2e-11)
    assert mf.cond < 1e8 and np.all(mf.couplings <= mf.coupling_max)
    # Keeping every state: still block diagonal (no dense fallback), the z = 0 pair in one block.
    full = modal_form(sel.a, sel.b[:, 0], sel.c, sel.d[:, 0], minimal=False)
    assert full.form != "dense" and full.n_states == sel.n_states
    assert _impulse_error(sel, full) <= tol(2e-11)  # the same comparison, every state kept
    zero = [q for q, (i0, i1) in enumerate(zip(full.blocks[:-1], full.blocks[1:]))
            if np.abs(np.linalg.eigvals(full.a[i0:i1, i0:i1])).min() < 1e-6]
    assert len(zero) == 1 and full.block_sizes[zero[0]] <= 3


@pytest.fixture(scope="module")
def noisy(loop):
    c = loop_case(N, loop)
    # The comparison stage's constrained variant: current amplitude and step limits, no error band.
    p = noilc_problem(c["model"], replace(c["spec"], error_band_track=None))
    return c, p


def test_real_loop_noisy_constrained_updates_match_the_dense_qp(noisy):
    c, p = noisy
    auto, ipm, dense = StructuredNoilc(p), StructuredNoilc(p, method="ipm"), DenseNoilc(p, polish=True)
    data = noisy_trial(c, c["u0"], seed=1)
    for trial in range(2):
        a, b, ref = auto.update(*data), ipm.update(*data), dense.update(*data)
        assert ref.polished and sum(ref.kkt.n_active.values()) > 0
        for up in (a, b):
            assert up.status == "optimal" and up.polished
            assert np.linalg.norm(up.du - ref.du) <= tol(1e-6) * np.linalg.norm(ref.du)
            assert up.objective == pytest.approx(ref.objective, rel=tol(1e-9))
            assert up.kkt.worst <= tol(1e-10)
        data = noisy_trial(c, a.u_next, seed=2 + trial)
