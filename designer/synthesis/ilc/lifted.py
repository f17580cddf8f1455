"""Lifted-matrix norms of ``I - Q L T_u`` for a finite trial (report eq. 4.6 on the trial's samples).

The frequency-domain certificate of eq. 4.9 (:mod:`designer.synthesis.ilc.certificate`) bounds the
Toeplitz operator of ``1 - Q L T_u``; the update acts on a finite record, whose map is the lifted matrix
built here, column by column as the update applies the filters (zero padding).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike

from designer.lti.noncausal import Noncausal

__all__ = ["lifted_convergence_norm", "lifted_convergence_norms", "lifted_end_effect", "LiftedNorms", "lifted_norms"]


def lifted_convergence_norm(q: Noncausal, l: Noncausal, tu_impulse: ArrayLike, n: int) -> float:
    """Spectral norm of ``I - Q L T_u`` for a trial of ``n`` samples (lifted matrices).

    ``T_u`` is lower-triangular Toeplitz from its impulse response; ``Q`` and
    ``L`` are applied column by column exactly as the update applies them to
    a finite record (zero padding), so the matrix is the true finite-trial map.

    Parameters
    ----------
    q, l : Noncausal
        ``Q_ILC`` and the learning filter, applied as in the update.
    tu_impulse : array_like
        Impulse response of ``T_u``.
    n : int
        Trial length [samples].
    """
    h = np.asarray(tu_impulse, float)[:n]
    t = sla.toeplitz(np.r_[h, np.zeros(max(0, n - h.size))][:n], np.zeros(n))
    eye = np.eye(n)
    ql = np.column_stack([q.apply(l.apply(eye[:, k], pad="zero"), pad="zero") for k in range(n)])
    return float(np.linalg.norm(eye - ql @ t, 2))


def lifted_convergence_norms(q: Noncausal, l: Noncausal, tu_impulses: Mapping[str, ArrayLike],
                             n: int, trim: int = 0) -> dict[str, float]:
    """:func:`lifted_convergence_norm` of every case, the lifted ``Q L`` built once.

    The largest singular value of ``I - Q L T_u`` is found by a Lanczos
    iteration on matrix-vector products (``T_u x`` a truncated convolution),
    from a fixed start vector, so the result is reproducible.

    With ``trim > 0`` it is the norm of the interior block, rows and columns
    ``trim .. n - trim - 1``. The full finite-trial map is not a section of
    the Toeplitz operator of ``1 - Q L T_u``: at the trial's end the learning
    filter's preview reads the error after the trial, which the update does
    not have (zero padding), and the input learnt in the last samples acts on
    the error after the trial. That end block has a norm of its own that does
    not shrink as the trial grows (:func:`lifted_end_effect`); the interior
    block is a section of the Toeplitz operator up to ``T_u``'s tail, and its
    norm tends to the frequency-domain bound ``max |1 - Q L T_u|`` of eq. 4.9.

    Parameters
    ----------
    q, l : Noncausal
        ``Q_ILC`` and the learning filter, applied as in the update.
    tu_impulses : Mapping
        ``{case_id: impulse response of T_u}``.
    n : int
        Trial length [samples].
    trim : int
        Samples left out at each end (0: the full trial).
    """
    ql = _lifted_ql(q, l, n)
    out = {}
    for cid, imp in tu_impulses.items():
        out[cid] = _interior_norm(ql, imp, n, trim) if trim > 0 else _top_singular(_lifted_operator(ql, imp, n, 0))[0]
    return out


def _interior_norm(ql: np.ndarray, imp: ArrayLike, n: int, trim: int) -> float:
    """Norm of the interior block of ``I - Q L T_u``, dense: its singular values cluster near 1, where a Lanczos
    iteration converges slowly; the largest eigenvalue of the block's Gram matrix is one LAPACK call."""
    h = np.r_[np.asarray(imp, float)[:n], np.zeros(max(0, n - np.size(imp)))]
    sl = slice(trim, n - trim)
    t_cols = sla.toeplitz(h, np.zeros(n))[:, sl]
    block = -(ql[sl] @ t_cols)
    block[np.diag_indices_from(block)] += 1.0
    m = block.shape[0]
    lam = sla.eigh(block.T @ block, eigvals_only=True, subset_by_index=[m - 1, m - 1])
    return float(np.sqrt(max(lam[0], 0.0)))


def _top_singular(op: spla.LinearOperator) -> tuple[float, np.ndarray]:
    """Largest singular value and its right singular vector: Lanczos from a fixed start vector (reproducible),
    the dense SVD of the operator's matrix when Lanczos does not converge (nearly equal leading values)."""
    m = op.shape[0]
    try:
        _, sv, vt = spla.svds(op, k=1, v0=np.ones(m) / np.sqrt(m), tol=1e-10, maxiter=300)
        return float(sv[0]), vt[0]
    except spla.ArpackNoConvergence:
        _, sv, vt = np.linalg.svd(op @ np.eye(m))
        return float(sv[0]), vt[0]


def _lifted_ql(q: Noncausal, l: Noncausal, n: int) -> np.ndarray:
    """The lifted ``Q L`` of an ``n``-sample trial, column by column as the update applies it (zero padding)."""
    eye = np.eye(n)
    return np.column_stack([q.apply(l.apply(eye[:, k], pad="zero"), pad="zero") for k in range(n)])


def _lifted_operator(ql: np.ndarray, imp: ArrayLike, n: int, trim: int) -> spla.LinearOperator:
    """``I - Q L T_u`` on rows and columns ``trim .. n - trim - 1`` as a linear operator."""
    h = np.r_[np.asarray(imp, float)[:n], np.zeros(max(0, n - np.size(imp)))]
    sl = slice(trim, n - trim)
    m = n - 2 * trim

    def mv(x):
        full = np.zeros(n)
        full[sl] = np.ravel(x)
        return (full - ql @ np.convolve(h, full)[:n])[sl]

    def rmv(y):
        full = np.zeros(n)
        full[sl] = np.ravel(y)
        return (full - np.convolve(h[::-1], ql.T @ full)[n - 1:2 * n - 1])[sl]

    return spla.LinearOperator((m, m), matvec=mv, rmatvec=rmv, dtype=float)


def lifted_end_effect(q: Noncausal, l: Noncausal, tu_impulse: ArrayLike, n: int, end: int) -> float:
    """Share of the top right singular vector of the lifted ``I - Q L T_u`` in the last ``end`` samples.

    Near 1 when the full-trial norm is set by the trial's end (module doc of
    :func:`lifted_convergence_norms`): the input components it amplifies sit
    where the learning filter's preview runs past the recorded error.

    Parameters
    ----------
    q, l : Noncausal
        ``Q_ILC`` and the learning filter, applied as in the update.
    tu_impulse : array_like
        Impulse response of ``T_u``.
    n : int
        Trial length [samples].
    end : int
        Samples at the trial's end.
    """
    _, v = _top_singular(_lifted_operator(_lifted_ql(q, l, n), tu_impulse, n, 0))
    return _end_share(v, n, end)


def _end_share(v: np.ndarray, n: int, end: int) -> float:
    return float(np.sum(v[n - end:] ** 2) / np.sum(v ** 2))


@dataclass(frozen=True, kw_only=True)
class LiftedNorms:
    """Lifted-matrix norms of ``I - Q L T_u`` of every case (:func:`lifted_norms`).

    Parameters
    ----------
    full : Mapping
        ``{case_id: norm of the full-trial map}``.
    interior : Mapping
        ``{case_id: norm of the interior block}`` (``trim_samples`` left out at each end).
    trim_samples : int
        Samples left out at each end for the interior block.
    end_share : float or None
        :func:`lifted_end_effect` of the case with the largest full norm over its last ``trim_samples``
        samples (``None`` without cases).
    """

    full: Mapping[str, float]
    interior: Mapping[str, float]
    trim_samples: int
    end_share: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "full", MappingProxyType(dict(self.full)))
        object.__setattr__(self, "interior", MappingProxyType(dict(self.interior)))


def lifted_norms(q: Noncausal, l: Noncausal, tu_impulses: Mapping[str, ArrayLike], n: int,
                 trim: int) -> LiftedNorms:
    """:func:`lifted_convergence_norms` of the full trial and of the interior block, and the end share of the
    worst case (:func:`lifted_end_effect`), the lifted ``Q L`` built once and each case's Lanczos run once (the
    worst case's top singular vector gives its end share).

    Parameters
    ----------
    q, l : Noncausal
        ``Q_ILC`` and the learning filter, applied as in the update.
    tu_impulses : Mapping
        ``{case_id: impulse response of T_u}``.
    n : int
        Trial length [samples].
    trim : int
        Samples left out at each end of the interior block (0: the full trial), and the end whose share is
        measured.
    """
    ql = _lifted_ql(q, l, n)
    full, vectors = {}, {}
    for cid, imp in tu_impulses.items():
        full[cid], vectors[cid] = _top_singular(_lifted_operator(ql, imp, n, 0))
    interior = {cid: _interior_norm(ql, imp, n, trim) if trim > 0 else full[cid] for cid, imp in tu_impulses.items()}
    worst = max(full, key=full.get) if full else None
    share = _end_share(vectors[worst], n, trim) if worst is not None else None
    return LiftedNorms(full=full, interior=interior, trim_samples=trim, end_share=share)
