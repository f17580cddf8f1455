"""Convergence certificate of ZPET-ILC (report eq. 4.6, 4.9), per plant case.

The repeatable error propagates as ``e_{j+1} = (1 - Q L T_u) e_j`` (eq. 4.6);
with ``rho(w) = |1 - Q(w) L(w) T_u(w)|`` the certificate of a plant case
requires

* ``rho(w) <= 1 + eps`` at every frequency of a dense grid (``eps = 0``: no
  error component grows, the report's eq. 4.9; ``rho = 1`` only where
  ``Q = 0``, where learning stops), and
* a normalised margin ``min (1 - rho(w)) / g(w) >= margin`` over the learning
  band ``g(w) = |Q L T_u| >= BAND_GAIN``. For ``Q L T_u = g e^{j phi}`` this is
  ``cos(phi) - g/2`` to first order: the phase error the learning tolerates
  (1 - g/2 for an exact inverse). Frequencies where ``Q L T_u`` is nearly 0
  (learning off, e.g. at the zeros ZPET cannot cancel) only need ``rho <= 1 + eps``.

Under the report's law ``u_{j+1} = u_j + Q L e_j``, ``rho > 1`` wherever
``Re(L T_u) < 0`` and ``Q > 0``. On a perturbed plant whose resonances moved
away from the notches, ``Re(L T_u) < 0`` on whole bands, which no FIR
``Q`` (finitely many zeros) can null: there a strict ``rho <= 1`` is impossible,
and the certificate is stated with a growth tolerance ``eps`` per trial
(``(1 + eps)^J`` bounds the growth of any component over ``J`` trials).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla
from numpy.typing import ArrayLike

from designer.lti.noncausal import Noncausal

__all__ = ["BAND_GAIN", "CaseResponses", "ConvergenceCertificate", "rho_and_margin", "convergence_certificate",
           "lifted_convergence_norm", "lifted_convergence_norms", "lifted_end_effect", "LiftedNorms", "lifted_norms",
           "phase_reversal"]

#: The learning band: ``|Q L T_u| >= BAND_GAIN``.
BAND_GAIN = 0.05

#: ``{case_id: (f_hz, T_u response)}``, ``None`` for an unstable closed loop.
CaseResponses = Mapping[str, "tuple[np.ndarray, np.ndarray] | None"]


@dataclass(frozen=True, kw_only=True)
class ConvergenceCertificate:
    """Frequency-domain convergence certificate of eq. 4.9, per plant case.

    Parameters
    ----------
    passed : bool
        Every case passes.
    margin : float
        Smallest normalised margin over the stable cases (see module doc).
    required_margin : float
        The margin asked for.
    growth_tolerance : float
        ``eps``: ``rho <= 1 + eps`` is required everywhere.
    rho_max : Mapping
        ``{case_id: max_w rho(w)}`` (``inf`` for an unstable closed loop).
    case_margin : Mapping
        ``{case_id: normalised margin in the learning band}`` (``-inf`` if unstable).
    worst_case : str
        Case with the largest ``rho`` excess, or the smallest margin.
    worst_f_hz : float
        Frequency where it is attained [Hz].
    n_freq : int
        Grid points checked over all cases.
    lifted_norm : float or None
        ``||I - Q L T_u||_2`` of the lifted matrices for a short trial (nominal).
    """

    passed: bool
    margin: float
    required_margin: float
    growth_tolerance: float
    rho_max: Mapping[str, float]
    case_margin: Mapping[str, float]
    worst_case: str
    worst_f_hz: float
    n_freq: int
    lifted_norm: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "rho_max", MappingProxyType(dict(self.rho_max)))
        object.__setattr__(self, "case_margin", MappingProxyType(dict(self.case_margin)))

    def case_passed(self, case_id: str) -> bool:
        """Whether one case meets both conditions.

        Parameters
        ----------
        case_id : str
            A case of the certificate.
        """
        return (self.case_margin[case_id] >= self.required_margin
                and self.rho_max[case_id] <= 1 + self.growth_tolerance + 1e-12)

    @property
    def cases_passed(self) -> int:
        """Cases meeting the condition."""
        return sum(1 for k in self.case_margin if self.case_passed(k))

    @property
    def cases_total(self) -> int:
        """Cases checked."""
        return len(self.case_margin)


def rho_and_margin(q: np.ndarray, lt: np.ndarray) -> tuple[float, float, int, int]:
    """``(max rho, band margin, argmax rho, argmin margin)`` of one case on its grid (module doc).

    Parameters
    ----------
    q : numpy.ndarray
        Real response of ``Q`` on the grid.
    lt : numpy.ndarray
        ``L T_u`` on the same grid.
    """
    g = q * lt
    rho = np.abs(1 - g)
    mag = np.abs(g)
    band = mag >= BAND_GAIN
    norm = np.where(band, (1 - rho) / np.where(band, mag, 1.0), np.inf)
    return float(np.max(rho)), float(np.min(norm)), int(np.argmax(rho)), int(np.argmin(norm))


def convergence_certificate(q_fn: Callable[[np.ndarray], np.ndarray], l_fn: Callable[[np.ndarray], np.ndarray],
                            cases: CaseResponses, margin: float, growth_tolerance: float = 0.0,
                            lifted_norm: float | None = None) -> ConvergenceCertificate:
    """Check ``rho <= 1 + eps`` everywhere and the margin in the learning band, case by case.

    Parameters
    ----------
    q_fn : callable
        ``f_hz -> response`` of the filter actually applied (``Q_ILC``).
    l_fn : callable
        ``f_hz -> response`` of the learning filter (preview included).
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``: each true closed loop on its own
        grid (a log grid refined around that loop's resonances); ``None``
        instead of the pair marks an unstable closed loop, which fails.
    margin : float
        Required normalised margin in the learning band.
    growth_tolerance : float
        ``eps`` (0 for the strict eq. 4.9).
    lifted_norm : float, optional
        Lifted-matrix norm to record.
    """
    rho_max, case_margin = {}, {}
    worst, worst_f, worst_score = "", 0.0, np.inf
    n_freq = 0
    for cid, pair in cases.items():
        if pair is None:  # unstable closed loop: no frequency-domain statement holds
            rho_max[cid], case_margin[cid] = float("inf"), float("-inf")
            if worst_score > -np.inf:
                worst, worst_f, worst_score = cid, float("nan"), -np.inf
            continue
        f, tu = pair
        r, m, kr, km = rho_and_margin(np.real(q_fn(f)), l_fn(f) * tu)
        rho_max[cid], case_margin[cid] = r, m
        n_freq += int(np.size(f))
        excess = 1 + growth_tolerance - r
        score, k = (excess, kr) if excess < m - margin else (m - margin, km)
        if score < worst_score:
            worst, worst_f, worst_score = cid, float(f[k]), score
    passed = all(case_margin[c] >= margin and rho_max[c] <= 1 + growth_tolerance + 1e-12 for c in case_margin)
    finite = [m for m in case_margin.values() if np.isfinite(m)]
    return ConvergenceCertificate(passed=bool(passed), margin=float(min(finite)) if finite else float("nan"),
                                  required_margin=margin, growth_tolerance=growth_tolerance, rho_max=rho_max,
                                  case_margin=case_margin, worst_case=worst, worst_f_hz=worst_f, n_freq=n_freq,
                                  lifted_norm=lifted_norm)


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


def phase_reversal(l_fn: Callable[[np.ndarray], np.ndarray], f_hz: ArrayLike, tu: ArrayLike,
                   above_hz: float) -> tuple[float | None, float]:
    """Where ``Re(L T_u) < 0``, so that ``rho > 1`` for every ``Q > 0`` (module doc), on one case's grid.

    Parameters
    ----------
    l_fn : callable
        ``f_hz -> response`` of the learning filter.
    f_hz : array_like
        The case's grid [Hz].
    tu : array_like
        ``T_u`` on that grid.
    above_hz : float
        Frequency above which the share of the grid is counted [Hz].

    Returns
    -------
    tuple
        ``(lowest frequency with Re(L T_u) < 0 [Hz] or None, share of the grid points above above_hz where it is)``.
    """
    f = np.asarray(f_hz, float)
    neg = np.real(l_fn(f) * np.asarray(tu)) < 0
    above = f > above_hz
    return (float(f[neg].min()) if neg.any() else None), (float(np.mean(neg[above])) if above.any() else 0.0)
