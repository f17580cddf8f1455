"""Structured constrained NOILC update law: active set and interior point on Riccati recursions.

Both paths solve the QP of :mod:`.problem` (``min 1/2 v'Hv + g'v``,
``lo <= E v <= hi``) with O(N n^2) work per factorisation, never forming
``H`` or ``E``:

* active set (:mod:`.polish`, :mod:`.exact`): one Riccati factorisation per round, started
  from the previous trial's active set when it contains most of the rows
  that the unconstrained update violates (noise-free trials), else from
  those violations (noisy data, where the active set moves with the noise);
  fast when it settles, but not globally convergent;
* interior point (:mod:`.interior`), the robust path and the fallback,
  followed by the same active-set solve as a polish: the iterate is refined
  on its active set;
* when the answer fails its KKT certificate (:class:`~.result.KktResiduals`:
  relative residuals and the duality-gap bound on the trial cost, at most
  1e-6), the same QP in sparse state-space form solved by PIQP
  (:mod:`.sparse_qp`, ``NoilcSpec.fallback``), certified the same way.

Cost: the factorisations dominate (O(N n^2 m) each on the block-diagonal
realisation of :func:`.modal.modal_form`); the unconstrained one, which does
not depend on the trial data, is computed once per law and kept.
"""

from __future__ import annotations

import time
from typing import Mapping

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.synthesis.ilc.noilc.interior import InteriorPoint
from designer.synthesis.ilc.noilc.exact import exact_active_set_solve
from designer.synthesis.ilc.noilc.polish import ActiveSetResult, active_set_solve
from designer.synthesis.ilc.noilc.problem import NoilcProblem
from designer.synthesis.ilc.noilc.result import NoilcUpdate
from designer.synthesis.ilc.noilc.sparse_qp import solve_piqp

__all__ = ["StructuredNoilc"]

#: Largest KKT residual (relative, see KktResiduals.worst: with the duality-gap bound on the trial cost) accepted.
CERTIFICATE_TOL = 1e-6
#: PIQP's iteration limit in the fallback over the update's interior-point limit (``[noilc] max_iterations``):
#: a proximal interior point without centrality correctors takes more, shorter steps than the structured one.
FALLBACK_ITERATION_RATIO = 2.5
#: Active samples in a row of an amplitude row from which the exact active-set rounds go first.
_LONG_RUN = 100


def _longest_run(act) -> int:
    """Longest run of consecutive True samples in any column of ``act`` (N, n_rows)."""
    best = 0
    for col in np.asarray(act, bool).T:
        if col.any():
            edges = np.diff(np.concatenate([[0], col.astype(np.int8), [0]]))
            best = max(best, int((np.flatnonzero(edges < 0) - np.flatnonzero(edges > 0)).max()))
    return best


class StructuredNoilc:
    """Constrained NOILC update law for full trials (structured active set / interior point).

    Parameters
    ----------
    problem : NoilcProblem
        Weights, limits and model.
    method : {"auto", "ipm", "active-set"}
        ``"auto"`` (default): primal-dual active-set rounds (:mod:`.polish`)
        started from the previous trial's active set (first update: the
        rows the unconstrained update violates), and the interior point if
        they do not settle within ``max_rounds``; ``"ipm"``: interior
        point, then its active set polished; ``"active-set"``: no fallback
        (raises instead).
    tol : float, optional
        Relative tolerance of the interior point on stationarity, primal
        residual and complementarity (default ``problem.spec.tol``); the
        polish then refines the point on its active set.
    max_iterations : int, optional
        Interior-point iteration limit (default ``problem.spec.max_iterations``).
    polish : bool
        Refine the interior-point solution on its
        active set (default).
    max_rounds : int
        Active-set rounds before the fallback (the rounds also stop early
        when the number of changed rows fails to decrease twice in a row).
    correctors : int
        Largest number of Gondzio centrality correctors per interior-point
        iteration (tried when the step is shorter than 0.9; 0: plain
        Mehrotra predictor-corrector).
    fallback : {"piqp", "none"}, optional
        What to do when an update fails its certificate (default
        ``problem.spec.fallback``): solve it with PIQP (:mod:`.sparse_qp`)
        and certify that, or raise.
    fallback_max_iterations : int, optional
        The fallback's budget: PIQP iterations this law may spend over all its
        updates (one law learns one run of trials; default
        :data:`FALLBACK_ITERATION_RATIO` times ``problem.spec.max_iterations``,
        the ``[noilc]`` table's limit of an update). An update whose fallback
        does not converge within what is left raises
        :class:`~designer.errors.SolverError` with PIQP's status instead of
        running on, and so does every update after the budget is spent: a
        run whose updates keep needing the fallback ends failed, not after
        hours of fallbacks.

    Attributes
    ----------
    last_history : list of dict
        Per-iteration ``mu``, relative residuals and objective of the last
        interior-point run.
    last_active_set : ActiveSetResult or None
        Outcome of the last active-set solve (warm start or polish).
    last_method : str
        ``"active-set"`` or ``"ipm"``: what produced the last update.
    fallback_iterations : int
        PIQP iterations the fallback has spent so far (at most ``fallback_max_iterations``).
    """

    solver_name = "structured"

    def __init__(self, problem: NoilcProblem, method: str = "auto", tol: float | None = None,
                 max_iterations: int | None = None, polish: bool = True, max_rounds: int = 20,
                 correctors: int = 2, fallback: str | None = None,
                 fallback_max_iterations: int | None = None) -> None:
        if method not in ("auto", "ipm", "active-set"):
            raise SpecError(f"method must be 'auto', 'ipm' or 'active-set', got {method!r}")
        self.problem = problem
        self.method = method
        self.max_rounds = int(max_rounds)
        self.correctors = int(correctors)
        self._warm = None
        self.last_method = ""
        self.tol = float(problem.spec.tol if tol is None else tol)
        self.max_iterations = int(problem.spec.max_iterations if max_iterations is None else max_iterations)
        self.polish = bool(polish)
        self.fallback = problem.spec.fallback if fallback is None else fallback
        if self.fallback not in ("piqp", "none"):
            raise SpecError(f"fallback must be 'piqp' or 'none', got {self.fallback!r}")
        self.fallback_max_iterations = int(FALLBACK_ITERATION_RATIO * problem.spec.max_iterations
                                           if fallback_max_iterations is None else fallback_max_iterations)
        if self.fallback_max_iterations < 1:
            raise SpecError(f"fallback_max_iterations must be >= 1, got {self.fallback_max_iterations}")
        self.fallback_iterations = 0
        n, s = problem.n_samples, problem.sys
        self._k = np.empty((n, s.n_states))
        self._hvv = np.empty(n)
        self._free = None
        self.last_history: list[dict] = []
        self.last_active_set: ActiveSetResult | None = None
        # Curvature ratio kappa = |H| / |E|^2: a row counts as active when its barrier weight
        # l / s exceeds it (it then dominates H along that row); the polish penalty is 1e6 kappa.
        h = problem.impulse_response
        h_scale = problem.spec.error_weight * float(h[:, 0] @ h[:, 0]) + problem.rho
        e_scale = max([float(h[:, 1 + r] @ h[:, 1 + r]) for r in range(problem.n_rows)] + [1e-300])
        self._kappa = h_scale / e_scale
        self._sigma = 1e6 * self._kappa

    # ------------------------------------------------------------ kernels
    def _factor(self, weights):
        p = self.problem
        p.sys.factor(p.co, p.do, weights, p.rho, self._k, self._hvv)

    def _solve(self, qo, f):
        """``(dv, [Gp dv, E dv])`` of the current factorisation."""
        p = self.problem
        return p.sys.solve(p.co, p.do, self._k, self._hvv, qo, f)

    def _free_solve(self, qo, f):
        """``(v, [Gp v, E v])`` of the unconstrained problem (weights without barrier or penalty).

        Its factorisation does not depend on the trial data: it is computed on
        the first update and kept (``N n`` floats), one factorisation less per update.
        """
        p = self.problem
        if self._free is None:
            k, hvv = np.empty_like(self._k), np.empty_like(self._hvv)
            p.sys.factor(p.co, p.do, p.stage_weights(), p.rho, k, hvv)
            self._free = (k, hvv)
        return p.sys.solve(p.co, p.do, self._free[0], self._free[1], qo, f)

    def _gradient(self, v, lam, target, u, w=None):
        """``H v + g + E' lam`` (``w = [Gp v, E v]`` if known)."""
        p = self.problem
        w = p.apply(v) if w is None else w
        q = np.empty_like(w)
        q[:, 0] = p.spec.error_weight * (w[:, 0] - target)
        q[:, 1:] = lam
        return p.adjoint(q, p.rho * v + p.spec.input_weight * u)

    # ------------------------------------------------------------- update
    def update(self, e_j: np.ndarray, u_j: np.ndarray,
               z_j: Mapping[str, np.ndarray] | np.ndarray | None = None) -> NoilcUpdate:
        """One trial update ``u_j -> u_{j+1}`` (:class:`~.result.NoilcUpdate`).

        Parameters
        ----------
        e_j : array_like (N,)
            Error of trial ``j`` [track].
        u_j : array_like (N,)
            Learning input of trial ``j`` [track].
        z_j : mapping or array
            Constraint outputs of trial ``j`` (needed when outputs are limited).

        Raises
        ------
        SolverError
            If the iteration limit is reached or the iteration breaks down
            (status quoted), or if the final KKT certificate exceeds 1e-6
            and the PIQP fallback (if on) fails too (its status, e.g. its
            iteration limit ``fallback_max_iterations`` reached, or its answer
            fails the same certificate).
        InfeasibleDesignError
            If the constraints appear infeasible (the primal residual stalls
            while the multipliers diverge), e.g. an error band that the
            next trial cannot reach.
        """
        p = self.problem
        t0 = time.perf_counter()
        target = p.target(e_j)
        u = p._vec(u_j, "u_j")
        lo, hi = self._drop_fixed_rows(*p.bounds(e_j, z_j))
        self.last_history, self.last_active_set = [], None
        res = None
        if self.method != "ipm" and p.rows:
            res = self._warm_active_set(target, u, lo, hi)
            if not res.success and self.method == "active-set":
                raise SolverError(f"structured active set: status NotConverged after {res.rounds} rounds "
                                  f"({res.refinements} refinements); use method='auto' or 'ipm'")
        if res is not None and res.success:
            du, lam, it, polished, self.last_method = res.v, res.lam, res.rounds, True, "active-set"
        else:
            du, lam, it, polished = self._ipm(target, u, lo, hi)
            self.last_method = "ipm"
        if lam is not None:
            if polished:  # exact zeros off the active set
                self._warm = (lam > 0, lam < 0)
            else:
                ev = p.apply(du)[:, 1:]
                with np.errstate(invalid="ignore"):
                    self._warm = (hi - ev <= 1e-9, ev - lo <= 1e-9)
        dt = time.perf_counter() - t0
        up = p.make_update(e_j, u, z_j, du, lam, solver=f"structured-{self.last_method}", status="optimal",
                           iterations=it, solve_time_s=dt, target=target, bounds=(lo, hi), polished=polished)
        if up.kkt.worst > CERTIFICATE_TOL:
            why = (f"structured NOILC: status InaccurateSolution after {it} iterations (KKT stationarity "
                   f"{up.kkt.stationarity:.3g}, primal {up.kkt.primal_violation:.3g}, complementarity "
                   f"{up.kkt.complementarity:.3g}, relative gap {up.kkt.relative_gap:.3g} > {CERTIFICATE_TOL:g})")
            if self.fallback != "piqp" or not p.rows:
                raise SolverError(why)
            up = self._piqp(e_j, u, z_j, target, lo, hi, t0, why)
        return up

    def _piqp(self, e_j, u, z_j, target, lo, hi, t0: float, why: str) -> NoilcUpdate:
        """The fallback: PIQP on the sparse state-space QP (:mod:`.sparse_qp`), certified like the others."""
        p = self.problem
        structured = why.removeprefix("structured NOILC: ")
        left = self.fallback_max_iterations - self.fallback_iterations
        if left < 1:
            raise SolverError(f"structured NOILC and its PIQP fallback failed: the fallback's budget of "
                              f"{self.fallback_max_iterations} PIQP iterations is spent by this law's earlier "
                              f"updates; the structured answer: {structured}")
        try:
            sol = solve_piqp(p, target, u, lo, hi, {"max_iter": left})
        except SolverError as exc:  # both failed: the structured answer's certificate and PIQP within its budget
            self.fallback_iterations = self.fallback_max_iterations
            raise SolverError(f"structured NOILC and its PIQP fallback failed: {exc}; the structured answer: "
                              f"{structured}") from None
        self.fallback_iterations += sol.iterations
        self.last_method = "piqp"
        up = p.make_update(e_j, u, z_j, sol.du, sol.lam, solver="structured-piqp", status="optimal",
                           iterations=sol.iterations, solve_time_s=time.perf_counter() - t0, target=target,
                           bounds=(lo, hi))
        if up.kkt.worst > CERTIFICATE_TOL:
            raise SolverError(f"{why}; PIQP fallback ({sol.status}, {sol.iterations} iterations) fails it too "
                              f"(relative gap {up.kkt.relative_gap:.3g}, primal {up.kkt.primal_violation:.3g}, "
                              f"stationarity {up.kkt.stationarity:.3g})")
        ev = p.apply(sol.du)[:, 1:]
        with np.errstate(invalid="ignore"):
            self._warm = (hi - ev <= 1e-9, ev - lo <= 1e-9)
        return up

    def _drop_fixed_rows(self, lo, hi):
        """Check and remove the rows the input cannot move (``E`` row zero: sample k < relative degree)."""
        for r, d in enumerate(self.problem.relative_degrees):
            if d == 0:
                continue
            bad = np.flatnonzero((lo[:d, r] > 0) | (hi[:d, r] < 0))
            if bad.size:
                row = self.problem.rows[r]
                raise InfeasibleDesignError(
                    f"structured NOILC: status PrimalInfeasible: {row.label} at sample {int(bad[0])} cannot be "
                    f"changed by the learning input (relative degree {d}) and is outside its limit {row.limit:g}")
            lo, hi = lo.copy(), hi.copy()
            lo[:d, r], hi[:d, r] = -np.inf, np.inf
        return lo, hi

    def _active_set(self, v, lam, act_lo, act_hi, lo, hi, target, u, g_scale, max_rounds, fallback=True):
        """Active-set rounds from the guess ``act_lo | act_hi``: penalised (:func:`.polish.active_set_solve`)
        and exact (:func:`.exact.exact_active_set_solve`), the exact ones first when the guess holds a
        long run of active amplitude rows, where the penalised refinement stalls; otherwise the exact
        ones only as the ``fallback`` (a good guess: the interior point's active set)."""
        p = self.problem
        q = np.zeros((p.n_samples, 1 + p.n_rows))

        def make_solver(pen):
            self._factor(p.stage_weights(pen))

            def solve(f, qc):
                q[:, 1:] = qc
                return self._solve(q, f)
            return solve

        def penalised():
            return active_set_solve(lambda vv, ww, ll: self._gradient(vv, ll, target, u, ww), p.apply, make_solver,
                                    lo, hi, v, lam, act_lo, act_hi, sigma=self._sigma, g_scale=g_scale,
                                    max_rounds=max_rounds)

        def exact():
            qo = np.zeros((p.n_samples, 1 + p.n_rows))
            qo[:, 0] = -p.spec.error_weight * target
            zero = np.zeros((p.n_samples, p.n_rows))
            return exact_active_set_solve(p, lambda vv, ww: self._gradient(vv, zero, target, u, ww), lo, hi,
                                          act_lo, act_hi, qo=qo, f=p.spec.input_weight * u, g_scale=g_scale,
                                          sigma=self._sigma)

        amp = [r for r, row in enumerate(p.rows) if row.kind == "amplitude"]
        long_run = _longest_run((act_lo | act_hi)[:, amp]) >= _LONG_RUN if amp else False
        first, second = (exact, penalised) if long_run else (penalised, exact)
        res = first()
        # After failed exact rounds on a long plateau the penalised ones stall there as well (a long
        # run of active rows is what makes their refinement stall); only an exact solve that does not
        # apply (None) hands over to them.
        if (res is None or (not res.success and not long_run)) and (long_run or fallback):
            alt = second()
            if alt is not None and (alt.success or res is None):
                res = alt
        self.last_active_set = res
        return res

    def _warm_active_set(self, target, u, lo, hi):
        """Active-set rounds from the previous trial's active set, or the unconstrained update's violations."""
        p = self.problem
        n, nr = p.n_samples, p.n_rows
        qo = np.zeros((n, 1 + nr))
        qo[:, 0] = -p.spec.error_weight * target
        f_lin = p.spec.input_weight * u
        v, w = self._free_solve(qo, f_lin)
        g_scale = max(1e-300, np.abs(p.adjoint(qo, f_lin)).max())
        ev = w[:, 1:]
        with np.errstate(invalid="ignore"):
            act_hi = np.isfinite(hi) & (ev > hi)
            act_lo = np.isfinite(lo) & (ev < lo)
        warm = False
        if self._warm is not None and self._warm[0].shape == act_hi.shape:
            # Later trials: the previous trial's active set is the better guess when the data changed
            # little, i.e. when it contains most of the rows the unconstrained update violates now
            # (deterministic trials: fewer rounds). With noisy data the active set moves with the
            # noise and overlaps little with the previous one; the violations are the better guess then.
            w_hi = self._warm[0] & np.isfinite(hi)
            w_lo = self._warm[1] & np.isfinite(lo) & ~w_hi
            n_viol = int(act_hi.sum() + act_lo.sum())
            overlap = int((act_hi & w_hi).sum() + (act_lo & w_lo).sum())
            warm = 2 * overlap >= n_viol
            if warm:
                act_hi, act_lo = w_hi, w_lo
        # The exact rounds as a fallback only from the previous trial's active set (a good guess).
        return self._active_set(v, np.zeros((n, nr)), act_lo, act_hi, lo, hi, target, u, g_scale,
                                self.max_rounds, fallback=warm)

    def _ipm(self, target, u, lo, hi):
        """Interior point from the unconstrained update, then its active set polished: ``(du, lam, it, polished)``."""
        p = self.problem
        qo = np.zeros((p.n_samples, 1 + p.n_rows))
        qo[:, 0] = -p.spec.error_weight * target
        v, w = self._free_solve(qo, p.spec.input_weight * u)
        if p.n_rows == 0:
            return v, None, 0, False
        ip = InteriorPoint(p, self._factor, self._solve, v, w, target, u, lo, hi, tol=self.tol,
                           max_iterations=self.max_iterations, polish=self.polish, correctors=self.correctors,
                           kappa=self._kappa, lam0=self._sigma, history=self.last_history)
        ip.run()
        return self._finish(ip, lo, hi, target, u)

    def _finish(self, ip: InteriorPoint, lo, hi, target, u):
        """Polish the interior point's iterate on its active set (rows whose barrier weight exceeds kappa)."""
        lam = ip.l_hi - ip.l_lo
        if not self.polish:
            return ip.v, lam, ip.iterations, False
        res = self._active_set(ip.v, lam, ip.has_lo & (ip.l_lo > self._kappa * ip.s_lo),
                               ip.has_hi & (ip.l_hi > self._kappa * ip.s_hi), lo, hi, target, u, ip.g_scale, 6)
        if res.success:
            return res.v, res.lam, ip.iterations, True
        return ip.v, lam, ip.iterations, False
