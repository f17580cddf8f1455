"""Block-diagonal (block Schur) realisation of the NOILC trial model: defective and nearly repeated poles.

Kinds: equivalences (impulse response of the realisation against the original
realisation to 1e-12 relative; structured update on a block form against the
generic dense-block kernels and the dense lifted QP), properties (block
structure, conditioning bound, dropped non-minimal modes), fallbacks (merging
ill-conditioned clusters, the dense form).

The examples mimic the real shaped-DOB loop (a double pole at z = 0 from the
DOB's delay states, nearly repeated poles): the stand-in loop with a delay
chain on the learning input (a controllable and observable Jordan block at
z = 0, kept as one upper-triangular block) and with an unexcited Jordan pair
(dropped as non-minimal).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import ortho_group

from benchmarks._standin import loop_case, standin_loop
from conftest import tol
from designer.lti import StateSpace
from designer.synthesis.ilc.noilc import DenseNoilc, StructuredNoilc, modal_form, noilc_problem
from designer.synthesis.ilc.noilc.schur import block_diagonal_schur

TS = 1.0 / 26400


def _delayed(loop: StateSpace, k: int) -> StateSpace:
    """``loop`` with the input ``r`` delayed by ``k`` samples (a nilpotent Jordan block of size ``k``)."""
    n = loop.n_states
    a = np.zeros((n + k, n + k))
    a[:n, :n] = loop.a
    a[n + 1:, n:-1] = np.eye(k - 1)
    b = np.zeros((n + k, loop.n_inputs))
    b[:n] = loop.b
    ir = loop.input_names.index("r")
    b[:n, ir] = 0.0
    b[n, ir] = 1.0
    a[:n, -1] = loop.b[:, ir]
    c = np.hstack([loop.c, np.outer(loop.d[:, ir], np.eye(k)[-1])])
    d = loop.d.copy()
    d[:, ir] = 0.0
    return StateSpace(a, b, c, d, loop.ts_s, loop.input_names, loop.output_names, "delayed loop")


def _impulse_error(sel: StateSpace, mf, n: int = 3000) -> float:
    h_ref = sel.impulse(n)
    v = np.zeros(n)
    v[0] = 1.0
    return float(np.abs(mf.simulate(v) - h_ref).max() / np.abs(h_ref).max())


def _is_block_diagonal(mf) -> bool:
    mask = np.zeros_like(mf.a, dtype=bool)
    for i0, i1 in zip(mf.blocks[:-1], mf.blocks[1:]):
        mask[i0:i1, i0:i1] = True
    return bool(np.all(mf.a[~mask] == 0.0))


@pytest.fixture(scope="module")
def delayed_loop():
    return _delayed(standin_loop(), 3)


def test_jordan_block_is_kept_as_one_block():
    # Double pole at 0.5 with one eigenvector: no modal basis, one 2x2 upper-triangular block.
    a = np.array([[0.5, 1.0], [0.0, 0.5]])
    mf = modal_form(a, [0.0, 1.0], [[1.0, 0.0]], [0.0])
    assert mf.form != "dense" and list(mf.block_sizes) == [2]
    assert mf.cond < 10.0
    ref = StateSpace(a, [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]], TS)
    assert _impulse_error(ref, mf, 200) <= tol(1e-12)


def test_defective_cluster_of_a_loop_is_one_small_block(delayed_loop):
    # A 3-sample delay on r: a Jordan block of size 3 at z = 0 (controllable and observable), the
    # rest of the stand-in loop in 1x1/2x2 blocks.
    sel = delayed_loop.select("r", ["y", "i"])
    assert np.abs(np.linalg.eigvals(sel.a)).min() < tol(1e-4)  # rounding scatters the triple zero
    mf = modal_form(sel.a, sel.b[:, 0], sel.c, sel.d[:, 0])
    assert mf.form == "block" and mf.n_removed == 0
    sizes = mf.block_sizes
    assert sizes.max() == 3 and np.sum(sizes == 3) == 1 and np.all(sizes[sizes != 3] <= 2)
    big = int(np.flatnonzero(sizes == 3)[0])
    i0 = mf.blocks[big]
    blk = mf.a[i0:i0 + 3, i0:i0 + 3]
    assert (np.allclose(np.tril(blk, -1), 0.0, rtol=tol(1e-5), atol=tol(1e-8))
            and np.abs(np.diag(blk)).max() < tol(1e-4))  # upper triangular, z = 0
    assert _is_block_diagonal(mf)
    assert _impulse_error(sel, mf) <= tol(1e-12)
    assert mf.impulse_error <= tol(1e-12)
    assert 1.0 <= mf.cond < 1e8  # bounded although the z = 0 block is split from a nearby pole
    assert np.all(mf.couplings <= mf.coupling_max)


def test_unexcited_modes_are_dropped():
    # The DOB-like case: a Jordan pair at z = 0 that feeds the loop but that the input never excites.
    sel = standin_loop().select("r", ["y", "i"])
    n = sel.n_states
    rng = np.random.default_rng(3)
    a = np.zeros((n + 2, n + 2))
    a[:n, :n] = sel.a
    a[:n, n:] = 0.1 * rng.standard_normal((n, 2))
    a[n, n + 1] = 1.0
    b = np.concatenate([sel.b[:, 0], [0.0, 0.0]])
    c = np.hstack([sel.c, rng.standard_normal((2, 2))])
    full = StateSpace(a, b[:, None], c, sel.d, TS)
    mf = modal_form(a, b, c, sel.d[:, 0])
    assert mf.n_removed == 2 and mf.n_states == n
    assert mf.t.shape == (n + 2, n)
    assert _impulse_error(full, mf) <= tol(1e-12)
    kept = modal_form(a, b, c, sel.d[:, 0], minimal=False)
    assert kept.n_removed == 0 and kept.n_states == n + 2
    assert _impulse_error(full, kept) <= tol(1e-12)


def _clustered_matrix():
    """6x6: a nearly repeated, strongly coupled pair (0.5, 0.5 + 1e-7) and well-separated poles, rotated."""
    t = np.zeros((6, 6))
    t[0, 0], t[0, 1], t[1, 1] = 0.5, 1.0, 0.5 + 1e-7
    t[2:4, 2:4] = [[0.3, 0.6], [-0.6, 0.3]]
    t[4, 4], t[5, 5] = -0.7, 0.9
    t[np.triu_indices(6, 1)] += np.where(t[np.triu_indices(6, 1)] == 0.0, 0.2, 0.0)
    t[3, 2] = -0.6
    q = ortho_group.rvs(6, random_state=5)
    return q @ t @ q.T


def test_ill_conditioned_splits_are_merged():
    a = _clustered_matrix()
    bs = block_diagonal_schur(a, 1e3)
    assert bs.merges >= 1 and np.all(bs.couplings <= 1e3)
    lam = np.linalg.eigvals(a)
    sizes = list(bs.sizes)
    assert sorted(sizes) == [1, 1, 2, 2]
    # The nearly repeated pair shares one block.
    for i0, i1 in zip(bs.blocks[:-1], bs.blocks[1:]):
        ev = np.linalg.eigvals(bs.a[i0:i1, i0:i1])
        if np.any(np.abs(ev - 0.5) < 1e-3):
            assert i1 - i0 == 2 and np.all(np.abs(ev - 0.5) < 1e-3)
    assert np.abs(bs.t @ bs.a @ bs.t_inv - a).max() <= tol(1e-12) * np.abs(a).max()
    assert np.abs(bs.t @ bs.t_inv - np.eye(6)).max() <= tol(1e-12)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(bs.a)), np.sort_complex(lam), atol=tol(1e-6))
    # Without the bound the pair is split, at the price of a huge coupling (~1 / separation).
    loose = block_diagonal_schur(a, 1e12)
    assert loose.sizes.max() == 2 and loose.couplings.max() > 1e5


def test_modal_form_merges_further_to_meet_the_condition_bound():
    a = _clustered_matrix()
    b, c, d = np.ones(6), np.ones((1, 6)), np.zeros(1)
    ref = StateSpace(a, b[:, None], c, d[:, None], TS)
    free = modal_form(a, b, c, d)
    assert free.cond > 3.0
    tight = modal_form(a, b, c, d, cond_max=3.0)
    assert tight.form != "dense" and tight.cond <= 3.0 and tight.coupling_max < free.coupling_max
    assert tight.block_sizes.max() > free.block_sizes.max()
    for mf in (free, tight):
        assert _impulse_error(ref, mf, 500) <= tol(1e-12)
    dense = modal_form(a, b, c, d, cond_max=0.0)
    assert dense.form == "dense" and _impulse_error(ref, dense, 500) <= tol(1e-12)


@pytest.fixture(scope="module")
def delayed_case(delayed_loop):
    n = 400
    c = loop_case(n, delayed_loop, current_frac=0.95, step_frac=0.3, band_frac=0.5)
    c["problem"] = noilc_problem(c["model"], c["spec"], band_mask=c["mask"])
    return c


def test_block_form_update_matches_the_generic_kernels_and_the_dense_qp(delayed_case, monkeypatch):
    import designer.synthesis.ilc.noilc.modal as model_mod

    c, p = delayed_case, delayed_case["problem"]
    assert p.sys.form == "block"  # small-block (ELL) kernels
    assert c["model"].modal.form == "block"
    args = (c["e0"], c["u0"], c["z0"])
    auto = StructuredNoilc(p).update(*args)
    ipm = StructuredNoilc(p, method="ipm").update(*args)
    ref = DenseNoilc(p, polish=True).update(*args)
    assert sum(auto.kkt.n_active.values()) > 0
    monkeypatch.setattr(model_mod, "MODAL_COND_MAX", 0.0)
    pd = noilc_problem(c["model"], c["spec"], band_mask=c["mask"])
    assert pd.sys.form == "dense"  # generic kernels, all states
    gen = StructuredNoilc(pd).update(*args)
    for up in (auto, ipm, gen):
        assert up.status == "optimal" and up.kkt.worst <= tol(1e-10)
        assert np.linalg.norm(up.du - ref.du) <= tol(1e-9) * np.linalg.norm(ref.du)


def test_a_block_whose_powers_grow_is_never_negligible_and_does_not_overflow():
    """An unstable block with tiny input and output couplings (what an ill-conditioned basis can produce) stays
    in the realisation; its powers over the horizon would overflow, so the bound is not attempted."""
    import warnings

    from designer.synthesis.ilc.noilc import modal

    am = np.diag([1.2234, 0.5])
    bm = np.array([1e-10, 1.0])
    cm = np.array([[1e-9, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        drop = modal._negligible_blocks(am, bm, cm, np.array([0, 1, 2]), np.array([1.0]), 1e-12, 5000)
    assert not drop[0]
    assert modal._spectral_radius(am) == pytest.approx(1.2234, rel=1e-12)
