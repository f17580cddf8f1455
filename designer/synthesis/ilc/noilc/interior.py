"""Primal-dual interior point of the structured NOILC QP on Riccati recursions (the robust path).

Mehrotra's predictor-corrector method (Nocedal & Wright, *Numerical
Optimization*, 2nd ed., sec. 16.6, Alg. 16.4) on the QP of :mod:`.problem`
(``min 1/2 v'Hv + g'v``, ``lo <= E v <= hi``), with slacks
``s_lo = E v - lo``, ``s_hi = hi - E v`` and multipliers ``l_lo, l_hi >= 0``.
Each Newton system

    (H + E' Sigma E) dv = -r_d - E' rho,   Sigma = l_lo / s_lo + l_hi / s_hi,

is an LQ problem on the augmented state-space system with time-varying
output weights ``Sigma_k`` on the constraint rows: it is factorised once per
iteration by the backward Riccati recursion (:meth:`.modal.ModalRealisation.factor`)
and solved twice (predictor, corrector) and once per centrality corrector
(:meth:`.modal.ModalRealisation.solve`). The dynamics are eliminated exactly
(every ``E v`` is a simulation), so only the inequality residuals and
stationarity are iterated on. Element-wise steps are the numba loops of
:mod:`._ipm_ops`.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError
from designer.synthesis.ilc.noilc import _ipm_ops as ops
from designer.synthesis.ilc.noilc.problem import NoilcProblem

__all__ = ["InteriorPoint"]

_STEP_FRACTION = 0.995
#: Stationarity (x tol) beyond which a degrading interior point stops. Its active set is identified
#: only as mu -> 0, and near the optimum the Newton steps meet their rounding floor first: stopping
#: at tol leaves rows whose barrier weight is still between the active and the inactive scale, and
#: the polish then misses the active set; this margin lets mu fall far enough for the polish.
_FLOOR = 100.0
#: Most steps of iterative refinement per Newton solve (they stop early once the correction stops shrinking).
_REFINEMENTS = 3
#: Complementarity (relative to the cost) at which nothing is left for the interior point to do.
_COMP_FLOOR = 1e-12


class InteriorPoint:
    """One interior-point solve of the QP from the unconstrained update ``(v, w)``; :meth:`run` iterates.

    Parameters
    ----------
    problem : NoilcProblem
        The QP.
    factor : callable
        ``factor(weights)``: Riccati factorisation with the stage weights (N, 1 + n_rows).
    solve : callable
        ``solve(qo, f) -> (dv, [Gp dv, E dv])`` on the current factorisation.
    v, w : ndarray
        Starting point (the unconstrained update) and its solver rows ``[Gp v, E v]``.
    target, u : ndarray (N,)
        ``F e_j`` and ``u_j``.
    lo, hi : ndarray (N, n_rows)
        Scaled bounds (``+-inf`` where absent).
    tol : float
        Relative tolerance on stationarity, primal residual and complementarity.
    max_iterations : int
        Iteration limit.
    polish : bool
        The iterate will be polished: stop once the active set is identified
        (every barrier weight ``l/s`` clearly above or below ``kappa``).
    correctors : int
        Largest number of Gondzio centrality correctors per iteration.
    kappa : float
        Curvature ratio ``|H| / |E|^2`` (the scale of an active row's barrier weight).
    lam0 : float
        Starting multipliers.
    history : list of dict
        Filled with one entry per iteration (``mu``, relative residuals, cost, step).

    Attributes
    ----------
    v, l_lo, l_hi, s_lo, s_hi : ndarray
        The iterate (after :meth:`run`: where it stopped).
    has_lo, has_hi : ndarray of bool (N, n_rows)
        Where the bounds exist.
    g_scale : float
        Scale of the gradient (stationarity test).
    iterations : int
        Newton steps taken.
    """

    def __init__(self, problem: NoilcProblem, factor: Callable[[np.ndarray], None],
                 solve: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]], v: np.ndarray,
                 w: np.ndarray, target: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, tol: float,
                 max_iterations: int, polish: bool, correctors: int, kappa: float, lam0: float,
                 history: list[dict]) -> None:
        self.problem, self._factor, self._solve = problem, factor, solve
        self.tol, self.max_iterations, self.polish, self.correctors = tol, max_iterations, polish, correctors
        self.kappa, self.history = kappa, history
        sp = problem.spec
        n, nr = problem.n_samples, problem.n_rows
        self._target, self._u = target, u
        self._weights = problem.stage_weights()
        qo = np.zeros((n, 1 + nr))
        qo[:, 0] = -sp.error_weight * target
        self._f_lin = sp.input_weight * u
        self.v, self._w = v, w
        m_lo, m_hi = np.isfinite(lo).astype(float), np.isfinite(hi).astype(float)
        self._m_lo, self._m_hi = m_lo, m_hi
        self.has_lo, self.has_hi = m_lo > 0, m_hi > 0
        self._n_c = float(m_lo.sum() + m_hi.sum())
        self._lo0 = np.where(m_lo > 0, lo, 0.0)
        self._hi0 = np.where(m_hi > 0, hi, 0.0)
        g = problem.adjoint(qo, self._f_lin)
        self.g_scale = max(1e-300, np.abs(g).max())
        self._ev = np.ascontiguousarray(w[:, 1:])
        # Start: slacks at least 1 (a full limit), multipliers at lam0 (the law passes its polish
        # penalty, 1e6 kappa: barrier curvature l/s about 1e6 times that of H along each row).
        # Binding limits on a full trial have optimal multipliers of that order; started much lower,
        # the iterate jams at short steps while they grow.
        self.s_lo = np.where(m_lo > 0, np.maximum(self._ev - self._lo0, 1.0), 1.0)
        self.s_hi = np.where(m_hi > 0, np.maximum(self._hi0 - self._ev, 1.0), 1.0)
        self.l_lo, self.l_hi = lam0 * m_lo, lam0 * m_hi
        self._r_lo, self._r_hi = np.zeros((n, nr)), np.zeros((n, nr))
        self._ds_lo, self._ds_hi, self._dl_lo, self._dl_hi = (np.zeros((n, nr)) for _ in range(4))
        self._c_lo, self._c_hi, self._sig = np.zeros((n, nr)), np.zeros((n, nr)), np.zeros((n, nr))
        self._qd = np.zeros((n, 1 + nr))
        self._qn = np.zeros((n, 1 + nr))
        self._mu_min = self._rd_min = np.inf
        self.iterations = 0

    def run(self) -> None:
        """Iterate until the stopping rule holds (then ``self`` holds the iterate to polish).

        Raises
        ------
        SolverError
            Non-finite iterate or iteration limit reached (status quoted).
        InfeasibleDesignError
            The primal residual stalls while the barrier parameter diverges.
        """
        for it in range(1, self.max_iterations + 1):
            r_d, mu, rd_rel, rp_rel, comp_rel = self._measure(it)
            if self._stops(rd_rel, rp_rel, comp_rel):
                self.iterations = it - 1
                return
            self._check(it, mu, rd_rel, rp_rel)
            dv, dw, a_max, sigma, mu_aff = self._predictor_corrector(r_d, mu)
            dv, dw, a_max, n_corr = self._centrality_correctors(r_d, dv, dw, a_max, sigma, mu, mu_aff)
            alpha = min(1.0, _STEP_FRACTION * a_max)
            self.history[-1].update(alpha=float(alpha), correctors=n_corr)
            self._advance(alpha, dv, dw)
        last = self.history[-1]
        raise SolverError(f"structured IPM: status MaxIterations after {self.max_iterations} iterations "
                          f"(stationarity {last['r_d']:.3g}, primal {last['r_p']:.3g}, "
                          f"complementarity {last['comp']:.3g}; tol {self.tol:.3g})")

    # -------------------------------------------------------------- steps
    def _measure(self, it: int) -> tuple[np.ndarray, float, float, float, float]:
        """Residuals of the iterate: ``(r_d, mu, stationarity, primal, complementarity)`` (relative); logged."""
        p, sp = self.problem, self.problem.spec
        we, w, v = sp.error_weight, self._w, self.v
        self._qd[:, 0] = we * (w[:, 0] - self._target)
        self._qd[:, 1:] = self.l_hi - self.l_lo
        r_d = p.adjoint(self._qd, p.rho * v + self._f_lin)
        rmax, csum, cmax = ops.residuals(self._ev, self._lo0, self._hi0, self._m_lo, self._m_hi, self.s_lo,
                                         self.s_hi, self.l_lo, self.l_hi, self._r_lo, self._r_hi)
        mu = csum / self._n_c
        # Trial cost of the iterate (from the outputs: no cancellation against the constant).
        j_cost = we * float(np.sum((self._target - w[:, 0]) ** 2)) + sp.change_weight * float(v @ v) \
            + sp.input_weight * float(np.sum((self._u + v) ** 2))
        rd_rel = np.abs(r_d).max() / self.g_scale
        rp_rel = rmax  # rows are scaled by their limits: a fraction of the limit
        comp_rel = cmax / max(0.5 * j_cost, 1e-300)
        # the certificate's duality-gap bound (sum over the rows, with the stationarity term)
        gap_rel = (2.0 * csum + float(r_d @ r_d) / max(p.rho, 1e-300)) / max(j_cost, 1e-300)
        self.history.append({"iteration": it - 1, "mu": float(mu), "r_d": float(rd_rel),
                             "r_p": float(rp_rel), "comp": float(comp_rel), "cost": j_cost,
                             "gap": float(gap_rel)})
        return r_d, mu, rd_rel, rp_rel, comp_rel

    def _stops(self, rd_rel: float, rp_rel: float, comp_rel: float) -> bool:
        """The stopping rule; the active-set polish takes over in every case.

        Stop when (a) converged (complementarity 1e-3 tol when polishing: the
        active set must be right), (b) the active set is identified: every
        row's barrier weight ``l/s`` is clearly (100x) above or below kappa,
        or (c) the rounding floor of the Newton steps is reached
        (stationarity degrading as mu -> 0, beyond :data:`_FLOOR` tol, or
        stalled above tol with complementarity at rounding).
        """
        tol = self.tol
        self._rd_min = min(self._rd_min, rd_rel)
        feasible = rd_rel <= tol and rp_rel <= tol
        done = feasible and comp_rel <= (1e-3 if self.polish else 1.0) * tol
        floor = rp_rel <= tol and comp_rel <= 1e-2 and (
            rd_rel > max(_FLOOR * tol, 100.0 * self._rd_min) or comp_rel <= _COMP_FLOOR)
        clear = False
        if self.polish and feasible:
            self._barrier()
            ratio = self._sig[(self._m_lo + self._m_hi) > 0] / self.kappa
            clear = not np.any((ratio > 1e-2) & (ratio < 1e2))
        self.history[-1]["identified"] = clear
        return done or floor or clear

    def _check(self, it: int, mu: float, rd_rel: float, rp_rel: float) -> None:
        """Raise on a non-finite iterate or on apparent infeasibility."""
        if not (np.isfinite(mu) and np.isfinite(rd_rel)):
            raise SolverError(f"structured IPM: status NumericalError at iteration {it} (non-finite iterate)")
        self._mu_min = min(self._mu_min, mu)
        if it > 20 and rp_rel > 10 * self.tol and rp_rel > 0.5 * self.history[-11]["r_p"] \
                and mu > 1e3 * self._mu_min:
            raise InfeasibleDesignError(
                f"structured IPM: status PrimalInfeasible (primal residual stalled at {rp_rel:.3g} of the "
                f"limits after {it} iterations while the barrier parameter diverged); relax the limits or "
                f"the error band")

    def _predictor_corrector(self, r_d: np.ndarray, mu: float):
        """Factorise the Newton matrix, then Mehrotra's direction: ``(dv, dw, step, sigma, mu_aff)``."""
        self._barrier()
        self._weights[:, 1:] = self._sig
        self._factor(self._weights)
        # Predictor (affine scaling): c = s l.
        np.multiply(self.s_lo, self.l_lo, out=self._c_lo)
        np.multiply(self.s_hi, self.l_hi, out=self._c_hi)
        dv, dw, a_aff = self._direction(r_d)
        mu_aff = ops.mu_affine(a_aff, self._m_lo, self._m_hi, self.s_lo, self.s_hi, self.l_lo, self.l_hi,
                               self._ds_lo, self._ds_hi, self._dl_lo, self._dl_hi) / self._n_c
        sigma = min(1.0, (mu_aff / mu) ** 3) if mu > 0 else 0.0
        # Corrector: c = s l + ds_aff dl_aff - sigma mu (centring + second-order term).
        self._c_lo[:] = (self.s_lo * self.l_lo + self._ds_lo * self._dl_lo - sigma * mu) * self._m_lo
        self._c_hi[:] = (self.s_hi * self.l_hi + self._ds_hi * self._dl_hi - sigma * mu) * self._m_hi
        dv, dw, a_max = self._direction(r_d)
        return dv, dw, a_max, sigma, mu_aff

    def _centrality_correctors(self, r_d: np.ndarray, dv: np.ndarray, dw: np.ndarray, a_max: float, sigma: float,
                               mu: float, mu_aff: float):
        """Gondzio's multiple centrality correctors (Comput. Optim. Appl. 6, 1996): ``(dv, dw, step, count)``.

        When the step is short, push the complementarity products of the
        trial point of a longer step into [0.1, 10] x the centring target;
        each corrector is one more solve with the same factorisation, kept
        only if it lengthens the step. Same iterates' limit, fewer iterations.
        """
        n_corr = 0
        for _ in range(self.correctors if a_max < 0.9 else 0):
            a_try = min(1.0, 1.5 * a_max + 0.1)
            mu_t = sigma * mu if sigma * mu > 0 else mu_aff
            keep = (dv, dw, self._ds_lo.copy(), self._ds_hi.copy(), self._dl_lo.copy(), self._dl_hi.copy(),
                    self._c_lo.copy(), self._c_hi.copy())
            ops.centrality(a_try, mu_t, self._m_lo, self._m_hi, self.s_lo, self.s_hi, self.l_lo, self.l_hi,
                           self._ds_lo, self._ds_hi, self._dl_lo, self._dl_hi, self._c_lo, self._c_hi)
            dv, dw, a_new = self._direction(r_d)
            if a_new >= a_max + 0.1 * (a_try - a_max):
                a_max = a_new
                n_corr += 1
                continue
            dv, dw = keep[0], keep[1]
            for dst, src in zip((self._ds_lo, self._ds_hi, self._dl_lo, self._dl_hi, self._c_lo, self._c_hi),
                                keep[2:]):
                dst[:] = src
            break
        return dv, dw, a_max, n_corr

    def _advance(self, alpha: float, dv: np.ndarray, dw: np.ndarray) -> None:
        """Take the step ``alpha`` in ``v``, its outputs, the slacks and the multipliers."""
        self.v = self.v + alpha * dv
        self._w = self._w + alpha * dw
        self._ev = np.ascontiguousarray(self._w[:, 1:])
        ops.advance(alpha, self.s_lo, self.s_hi, self.l_lo, self.l_hi, self._ds_lo, self._ds_hi, self._dl_lo,
                    self._dl_hi)

    def _refined(self, r_d: np.ndarray, dv: np.ndarray, dw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Iterative refinement of the Newton solve ``(H + E' Sigma E) dv = -r_d - E' rho``.

        As the barrier weights ``Sigma`` of the active rows grow (``l / s`` up to many decades above
        ``H``), the Riccati solve loses digits and stationarity stalls at that rounding floor, short of
        the certificate's duality gap. The residual of the system is exact from the outputs of ``dv``
        (``H dv + E' Sigma E dv`` is one adjoint simulation), and a solve of it with the same
        factorisation is the correction.
        """
        p = self.problem
        last = np.inf
        for _ in range(_REFINEMENTS):
            q = self._qn.copy()
            q[:, 0] += p.spec.error_weight * dw[:, 0]
            q[:, 1:] += self._sig * dw[:, 1:]
            ddv, ddw = self._solve(q, r_d + p.rho * dv)
            size = float(np.abs(ddv).max())
            if not size < last:  # refinement no longer converging: keep the last iterate
                break
            dv, dw, last = dv + ddv, dw + ddw, size
            if size <= 1e-14 * max(float(np.abs(dv).max()), 1e-300):
                break
        return dv, dw

    # ----------------------------------------------------- element-wise
    def _barrier(self) -> None:
        ops.barrier(self._m_lo, self._m_hi, self.s_lo, self.s_hi, self.l_lo, self.l_hi, self._sig)

    def _direction(self, r_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Solve the Newton system for the complementarity term ``c``: ``(dv, dw, largest step in (0, 1])``."""
        ops.rhs(self._m_lo, self._m_hi, self.s_lo, self.s_hi, self.l_lo, self.l_hi, self._r_lo, self._r_hi,
                self._c_lo, self._c_hi, self._qn[:, 1:])
        dv, dw = self._solve(self._qn, r_d)
        dv, dw = self._refined(r_d, dv, dw)
        step = ops.direction(np.ascontiguousarray(dw[:, 1:]), self._m_lo, self._m_hi, self.s_lo, self.s_hi,
                             self.l_lo, self.l_hi, self._r_lo, self._r_hi, self._c_lo, self._c_hi, self._ds_lo,
                             self._ds_hi, self._dl_lo, self._dl_hi)
        return dv, dw, step
