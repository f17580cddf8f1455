"""The NOILC QP in sparse state-space form, solved by PIQP (the structured law's fallback and the tests' reference).

The QP of :mod:`.problem` (``min 1/2 v'Hv + g'v``, ``lo <= E v <= hi``) is
written over the trajectory of its augmented realisation (``problem.sys``,
block diagonal) instead of ``v`` alone: per sample ``k`` the state ``x_k``,
the input change ``v_k`` and the solver-row outputs ``y_k = Co x_k + Do v_k``
(``[perf, scaled constraint rows]``), taken relative to offsets ``c_k``,
are variables, with

    min  sum_k 1/2 We s_k0^2 + 1/2 rho v_k^2 + Wr u_k v_k
    s.t. x_0 = 0,  x_{k+1} = A x_k + B v_k,  s_k + c_k = Co x_k + Do v_k,
         lo_k - c_k <= s_k[1:] <= hi_k - c_k   (variable bounds),

(``t = F e_j``, ``rho = Ws + Wr``; ``c_k0 = t_k`` and, per constraint row,
the middle of its bounds where both exist: every bound is then ``+-1`` and
the trial data sit in the right-hand side, which keeps the interior point
well scaled when ``e_j`` is many band widths large): a sparse QP with ``N (n + 2 + n_rows)``
variables whose KKT matrix is banded (variables ordered sample by sample).
PIQP (proximal interior point, sparse LDL' with iterative refinement)
solves it; the signed multipliers of the constraint rows are those of the
variable bounds, ``lam = z_bu - z_bl``, and the answer is certified by
:meth:`.problem.NoilcProblem.certificate` like every other update.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.synthesis.ilc.noilc.problem import NoilcProblem

__all__ = ["PiqpSolution", "solve_piqp", "PIQP_SETTINGS"]

#: PIQP settings of the fallback (tighter than PIQP's defaults; iterative refinement on every step). The structured
#: law passes its own ``max_iter`` (its ``fallback_max_iterations``): the fallback's budget.
PIQP_SETTINGS = {"eps_abs": 1e-10, "eps_rel": 1e-11, "eps_duality_gap_abs": 1e-10, "eps_duality_gap_rel": 1e-11,
                 "iterative_refinement_always_enabled": True, "max_iter": 250}


@dataclass(frozen=True, kw_only=True)
class PiqpSolution:
    """What PIQP returned for one update.

    Parameters
    ----------
    du : ndarray (N,)
        Input change.
    lam : ndarray (N, n_rows)
        Signed multipliers of the scaled constraint rows.
    status : str
        PIQP's status.
    iterations : int
        PIQP iterations.
    solve_time_s : float
        Wall time of the setup and solve [s].
    """

    du: np.ndarray
    lam: np.ndarray
    status: str
    iterations: int
    solve_time_s: float


def _layout(problem: NoilcProblem):
    """Variable offsets per sample: ``(width, ix, iv, iy)`` with ``x_k`` at ``k w + ix`` etc."""
    n, m = problem.sys.n_states, 1 + problem.n_rows
    return n + 1 + m, 0, n, n + 1


def _equalities(problem: NoilcProblem):
    """``A_eq z = 0``: ``x_0 = 0``, the dynamics and the output definitions (COO triplets)."""
    s, co, do = problem.sys, problem.co, problem.do
    n, nn = s.n_states, problem.n_samples
    w, ix, iv, iy = _layout(problem)
    m = co.shape[0]
    base = np.arange(nn) * w
    rows, cols, vals = [], [], []
    # x_0 = 0
    rows.append(np.arange(n))
    cols.append(ix + np.arange(n))
    vals.append(np.ones(n))
    # x_{k+1} - A x_k - B v_k = 0, k = 0 .. N-2 (rows n + k n + i)
    ai, aj = np.nonzero(s.a)
    k = np.arange(nn - 1)
    r0 = n + k[:, None] * n
    rows += [(r0 + np.arange(n)[None, :]).ravel(), (r0 + ai[None, :]).ravel(), (r0 + np.arange(n)[None, :]).ravel()]
    cols += [(base[k + 1][:, None] + ix + np.arange(n)[None, :]).ravel(), (base[k][:, None] + ix + aj[None, :]).ravel(),
             np.repeat(base[k] + iv, n)]
    vals += [np.ones((nn - 1) * n), np.tile(-s.a[ai, aj], nn - 1), np.tile(-s.b, nn - 1)]
    # y_k - Co x_k - Do v_k = 0 (rows n + (N-1) n + k m + o)
    r1 = n + (nn - 1) * n + np.arange(nn)[:, None] * m
    oi, oj = np.nonzero(co)
    rows += [(r1 + np.arange(m)[None, :]).ravel(), (r1 + oi[None, :]).ravel(), (r1 + np.arange(m)[None, :]).ravel()]
    cols += [(base[:, None] + iy + np.arange(m)[None, :]).ravel(), (base[:, None] + ix + oj[None, :]).ravel(),
             np.repeat(base + iv, m)]
    vals += [np.ones(nn * m), np.tile(-co[oi, oj], nn), np.tile(-do, nn)]
    n_eq = n + (nn - 1) * n + nn * m
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), n_eq


def solve_piqp(problem: NoilcProblem, target: np.ndarray, u_j: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               settings: dict | None = None, *, change_weight: float | None = None) -> PiqpSolution:
    """Solve one update's QP with PIQP on the sparse state-space form (module doc).

    Parameters
    ----------
    problem : NoilcProblem
        Weights, limits and the augmented realisation.
    target : ndarray (N,)
        ``F e_j``.
    u_j : ndarray (N,)
        Input of trial ``j`` (its ``Wr`` term).
    lo, hi : ndarray (N, n_rows)
        Scaled bounds (``+-inf`` where absent).
    settings : dict, optional
        PIQP settings over :data:`PIQP_SETTINGS` (e.g. ``max_iter``, the budget; checked >= 1).
    change_weight : float, optional
        Solve with this ``Ws`` and ``Wr = 0`` instead of the spec's weights
        (the smallest-error problem of :mod:`.feasibility`).

    Raises
    ------
    InfeasibleDesignError
        If PIQP reports the constraints infeasible.
    SolverError
        For any other status than solved (status quoted).
    """
    import piqp
    import scipy.sparse as sp

    t0 = time.perf_counter()
    nn, nr = problem.n_samples, problem.n_rows
    w, ix, iv, iy = _layout(problem)
    nz = nn * w
    spec = problem.spec
    base = np.arange(nn) * w
    p_diag = np.zeros(nz)
    p_diag[base + iy] = spec.error_weight
    p_diag[base + iv] = problem.rho if change_weight is None else change_weight
    c = np.zeros(nz)
    if change_weight is None:
        c[base + iv] = spec.input_weight * np.asarray(u_j, float)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    both = np.isfinite(lo) & np.isfinite(hi)
    mid = np.where(both, 0.5 * (np.where(both, lo, 0.0) + np.where(both, hi, 0.0)), 0.0)
    x_l, x_u = np.full(nz, -np.inf), np.full(nz, np.inf)
    cols = (base[:, None] + iy + 1 + np.arange(nr)[None, :]).ravel()
    x_l[cols], x_u[cols] = (lo - mid).ravel(), (hi - mid).ravel()
    r, cc, v, n_eq = _equalities(problem)
    a_eq = sp.csc_matrix((v, (r, cc)), shape=(n_eq, nz))
    b_eq = np.zeros(n_eq)
    n_dyn = problem.sys.n_states * nn
    b_eq[n_dyn:] = -np.column_stack([np.asarray(target, float), mid]).ravel()
    merged = {**PIQP_SETTINGS, **(settings or {})}
    if not (isinstance(merged["max_iter"], int) and merged["max_iter"] >= 1):
        raise SpecError(f"PIQP max_iter must be an integer >= 1, got {merged['max_iter']!r}")
    solver = piqp.SparseSolver()
    for key, val in merged.items():
        setattr(solver.settings, key, val)
    solver.setup(sp.diags(p_diag, format="csc"), c, a_eq, b_eq, None, None, None, x_l, x_u)
    status = solver.solve()
    info = solver.result.info
    name = str(status).rsplit(".", 1)[-1]
    if status == piqp.PIQP_PRIMAL_INFEASIBLE:
        raise InfeasibleDesignError(f"PIQP: status {name} (sparse NOILC QP); relax the limits or the error band")
    if status != piqp.PIQP_SOLVED:
        raise SolverError(f"PIQP: status {name} after {info.iter} iterations (limit {merged['max_iter']}) in "
                          f"{time.perf_counter() - t0:.1f} s on the sparse NOILC QP (N = {nn}, {nz} variables)")
    z = np.asarray(solver.result.x)
    lam = (np.asarray(solver.result.z_bu) - np.asarray(solver.result.z_bl))[cols].reshape(nn, nr)
    return PiqpSolution(du=z[base + iv].copy(), lam=np.ascontiguousarray(lam), status=name,
                        iterations=int(info.iter), solve_time_s=time.perf_counter() - t0)
