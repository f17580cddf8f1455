"""Robust FIR learning filter of ZPET-ILC by convex optimisation over the plant set (report eq. 4.5, 4.9).

For a fixed zero-phase ``Q_ILC`` (real response ``Q(w) >= 0``, eq. 4.12) the
noncausal FIR ``L(z) = z^p sum_k l_k z^-k`` enters the error propagation
``e_{j+1} = (1 - Q L T_u,i) e_j`` of every plant case ``i`` affinely, so the
convergence condition of eq. 4.9 on the filter actually applied,
``|1 - Q L T_u,i| <= 1 + slack`` (``slack`` below the certificate's growth
tolerance), is a second-order cone in the taps at every frequency and case.
Under these cones the program minimises the mean squared per-trial
contraction ``|1 - Q L T_u,i|^2`` over the design grid, of the nominal plant
plus ``w`` times the mean over the other stable cases, plus a small weight on the
tap energy: a strictly convex quadratic objective (the fastest learning in the
mean over frequency). Given a spectral weight (:class:`SpectralWeight`, e.g. the
first trial's error spectrum of the nominal plant), the mean over the grid
points becomes the integral over frequency of that weight times
``|1 - Q L T_u,i|^2``: the energy of the error left after one learning step, for
the error actually to be learnt. Solved by
Clarabel. The contraction in the learning band (``Q >= q_band``) of each case
is reported beside it (``gamma``), and the growth cone with the largest dual
names the case and frequency that limit the learning.

The constraints are semi-infinite; they are enforced by an exchange method on
each case's grid (the certificate's, refined around that loop's resonances):
solve on an active set of points, add each case's worst violated points,
re-solve, until no point is violated; the active cones stay a small share of
the grid. The objective is taken on every ``subsample``-th point. The
certificate of eq. 4.9 is then taken by the caller. ``Q_ILC``'s bandwidth is chosen outside
this module (:func:`designer.synthesis.ilc.design.design_ilc`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.lti._common import frozen_array
from designer.lti.noncausal import Fir, Noncausal
from designer.synthesis.ilc.certificate import BAND_GAIN, CaseResponses

__all__ = ["RobustFirSpec", "RobustFirSolution", "SpectralWeight", "spectral_weight", "robust_fir_learning"]


@dataclass(frozen=True, kw_only=True)
class RobustFirSpec:
    """Size and tolerances of the robust FIR program (from the ``[ilc]`` table).

    Parameters
    ----------
    n_taps : int
        Taps of ``L``.
    preview_samples : int
        Preview ``p`` of ``L`` (taps at advances ``p .. p - n_taps + 1``).
    q_band : float
        ``Q`` from which the contraction is reported (the learning band).
    robust_weight : float
        Weight ``w`` of the perturbed cases' mean contraction in the objective.
    margin : float
        Normalised margin ``m`` the design enforces (at least the certificate's).
    tap_weight : float
        Weight of ``sum l_k^2`` in the objective.
    slack : float
        Growth ``|1 - Q L T_u| - 1`` the design allows on the perturbed cases (below the certificate's
        tolerance); the nominal plant (the first case) is held to ``|1 - Q L T_u| <= 1``.
    subsample : int
        The objective's grid = every ``subsample``-th point of each case's grid.
    initial_stride : int
        First active set = every ``initial_stride``-th grid point.
    add_per_round : int
        Worst violated design points added per case and round.
    max_rounds : int
        Most exchange rounds.
    violation_tol : float
        The exchange stops when no grid point violates its constraint by more (below it, the points added
        only chase the solver's rounding). The nominal plant's cones carry that much margin, so that
        ``|1 - Q L T_u| <= 1`` holds on its whole grid all the same.
    f_min_hz : float
        Lowest design frequency [Hz] (below it every case's ``T_u`` is 1 to the grid's resolution and the
        nearly identical cones only degrade the interior-point solve; the certificate still checks them).
    """

    n_taps: int
    preview_samples: int
    q_band: float = 0.5
    robust_weight: float = 1.0
    margin: float = 0.06
    tap_weight: float = 1e-4
    slack: float = 2e-4
    subsample: int = 10
    initial_stride: int = 400
    add_per_round: int = 3
    max_rounds: int = 20
    violation_tol: float = 1e-6
    f_min_hz: float = 50.0


@dataclass(frozen=True, kw_only=True)
class RobustFirSolution:
    """The learning filter and what the solver said.

    Parameters
    ----------
    learning : Noncausal
        ``L`` (FIR with preview).
    objective : float
        Optimal mean ``|1 - Q L T_u|^2`` (nominal plus weighted perturbed mean) on the design grid.
    gamma_nominal : float
        Largest contraction ``(|1 - Q L T_u| - (1 - Q)) / Q`` of the nominal plant in the learning band
        (``|1 - L T_u|`` where ``Q = 1``), on the design grid.
    gamma_robust : float
        The same, largest over the other stable cases.
    status : str
        Clarabel's status of the last solve.
    duality_gap : float
        ``|primal - dual|`` objective of the last solve.
    iterations : int
        Interior-point iterations over all solves.
    rounds : int
        Exchange rounds (solves).
    n_active : int
        Cones of the last solve.
    n_design_points : int
        Grid points over all cases on which the constraints hold (``Q > 0``, above ``f_min_hz``).
    max_violation : float
        Largest constraint violation left on the grid (the nominal plant's: of ``|1 - Q L T_u| <= 1`` itself,
        without its hair of margin).
    binding_case : str
        Case whose growth constraint (eq. 4.9) carries the largest dual: the one that limits the learning.
    binding_f_hz : float
        Frequency of that constraint [Hz].
    solve_time_s : float
        Wall time of the solves [s].
    """

    learning: Noncausal
    objective: float
    gamma_nominal: float
    gamma_robust: float
    status: str
    duality_gap: float
    iterations: int
    rounds: int
    n_active: int
    n_design_points: int
    max_violation: float
    binding_case: str
    binding_f_hz: float
    solve_time_s: float


@dataclass(frozen=True, kw_only=True)
class SpectralWeight:
    """A weight density over frequency for the objective (linear interpolation between the points).

    Parameters
    ----------
    f_hz : numpy.ndarray
        Increasing frequencies [Hz].
    density : numpy.ndarray
        Non-negative weight per Hz at ``f_hz``.
    """

    f_hz: np.ndarray
    density: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "f_hz", frozen_array(self.f_hz, name="f_hz"))
        object.__setattr__(self, "density", frozen_array(self.density, name="density"))
        if self.f_hz.shape != self.density.shape or np.any(self.density < 0):
            raise SpecError("a spectral weight needs one non-negative density per frequency")

    def __call__(self, f_hz: np.ndarray) -> np.ndarray:
        """The density at ``f_hz``.

        Parameters
        ----------
        f_hz : numpy.ndarray
            Frequencies [Hz].
        """
        return np.interp(f_hz, self.f_hz, self.density)


def spectral_weight(error_tp: np.ndarray, ts_s: float, *, smooth_hz: float = 100.0,
                    floor: float = 1e-3) -> SpectralWeight:
    """The power spectrum of ``error_tp`` smoothed over ``smooth_hz``, with a floor (a fraction of its mean).

    The floor keeps every frequency in the objective (a band the first trial hardly excites is still
    weighed, lightly); the smoothing makes the weight a density the design grid can sample.

    Parameters
    ----------
    error_tp : numpy.ndarray
        A trial's error [TP] (e.g. the first trial of the nominal plant).
    ts_s : float
        Sample time [s].
    smooth_hz : float
        Width of the moving average [Hz].
    floor : float
        Floor over the mean density.
    """
    e = np.asarray(error_tp, float)
    f = np.fft.rfftfreq(e.size, ts_s)
    power = np.abs(np.fft.rfft(e)) ** 2
    width = max(1, int(round(smooth_hz / (f[1] - f[0]))))
    smooth = np.convolve(power, np.ones(width) / width, mode="same")
    return SpectralWeight(f_hz=f, density=smooth + floor * float(np.mean(smooth)))


@dataclass(frozen=True, kw_only=True)
class _Case:
    """Design rows of one case: ``g = C l`` is ``Q L T_u`` on the grid; growth ``slack`` allowed (or one per point)."""

    case_id: str
    slack: float | np.ndarray
    f_hz: np.ndarray
    q: np.ndarray
    rows: np.ndarray
    rows_ri: np.ndarray  # (2, n, taps): real and imaginary part of ``rows``, contiguous (real products)
    offset: np.ndarray | None = None  # ``g = offset + C l``: a fixed filter's share (a correction's base)
    margin: np.ndarray | None = None  # the margin per point (default: :func:`_point_margin`)


def _cases(cases: CaseResponses, q_fn: Callable[[np.ndarray], np.ndarray], spec: RobustFirSpec, ts_s: float) -> list[_Case]:
    k = np.arange(spec.n_taps) - spec.preview_samples
    out = []
    for i, (cid, pair) in enumerate(cases.items()):
        if pair is None:
            continue
        f, tu = pair
        q = np.real(q_fn(f))
        keep = (q > 1e-9) & (f >= spec.f_min_hz)  # Q = 0: nothing learnt, nothing grows; near DC all agree
        f, q, tu = f[keep], q[keep], tu[keep]
        rows = np.exp(-2j * np.pi * ts_s * np.outer(f, k)) * (q * tu)[:, None]
        # the nominal plant (first) is held to the strict eq. 4.9 (no component may grow), with a hair of
        # margin (the exchange's tolerance) that the points between the active ones may use up
        out.append(_Case(case_id=cid, slack=-spec.violation_tol if i == 0 else spec.slack, f_hz=f, q=q, rows=rows,
                         rows_ri=np.ascontiguousarray(np.stack([rows.real, rows.imag]))))
    return out


#: Below this ``Q`` a point's growth cone is taken in the homogeneous form ``m_h |L T_u| <= Re(L T_u)``.
_Q_HOMOGENEOUS = 1e-3


def _cone_rows(c: _Case, idx: np.ndarray, spec: RobustFirSpec, nx: int,
               s0: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """``(A, b)`` of ``|1 - g| <= 1 + slack - m s``, ``|g| <= s`` at points ``idx`` (``b - A x`` in SOC(3)).

    ``g = Q L T_u`` (plus the case's ``offset``, if any); ``s`` are the points' auxiliary variables from column ``s0`` on. Together the two cones
    are eq. 4.9 with the certificate's normalised margin ``m``: ``1 - |1 - g| >= m |g| - slack``. Where ``Q`` is
    nearly 0 that cone lies within ``Q`` of its boundary for every ``L``, which an interior-point method cannot
    resolve; there it is replaced by ``m |z| <= Re z`` with ``z = L T_u`` (homogeneous, well scaled), which
    implies ``|1 - Q z| <= 1`` for ``|z| <= 2 m / Q`` (the certificate checks the outcome).
    """
    q, g = c.q[idx], c.rows[idx]
    m = idx.size
    cols = s0 + np.arange(m)
    a, b = np.zeros((6 * m, spec.n_taps)), np.zeros(6 * m)  # the taps' columns (dense); the auxiliaries' below
    r0, r1 = 6 * np.arange(m), 6 * np.arange(m) + 3
    hom = q < _Q_HOMOGENEOUS
    z = g / q[:, None]
    mp = _point_margin(q, spec) if c.margin is None else c.margin[idx]
    slack = c.slack if np.ndim(c.slack) == 0 else np.asarray(c.slack)[idx]
    b[r0] = np.where(hom, 0.0, 1 + slack)
    a[r0[hom]] = -z[hom].real / spec.margin
    a[r0 + 1] = np.where(hom[:, None], -z.real, g.real)
    b[r0 + 1] = np.where(hom, 0.0, 1.0)
    a[r0 + 2] = np.where(hom[:, None], -z.imag, g.imag)
    a[r1 + 1] = -g.real
    a[r1 + 2] = -g.imag
    if c.offset is not None:  # g = o + C l: the cones' constant parts move by o (Q is not small there)
        o = c.offset[idx]
        b[r0 + 1] -= o.real
        b[r0 + 2] -= o.imag
        b[r1 + 1] += o.real
        b[r1 + 2] += o.imag
    keep = ~hom
    aux = sp.coo_matrix((np.r_[mp[keep], -np.ones(m)], (np.r_[r0[keep], r1], np.r_[cols[keep], cols])),
                        shape=(6 * m, nx))
    taps = sp.hstack([sp.csr_matrix(a), sp.csr_matrix((6 * m, nx - spec.n_taps))], format="csr")
    return taps + aux.tocsr(), b


def _point_margin(q: np.ndarray, spec: RobustFirSpec) -> np.ndarray:
    """The margin enforced per point: ``spec.margin`` where ``Q`` can reach the learning band ``|g| >= BAND_GAIN``
    of the certificate, a token margin elsewhere (it keeps the auxiliary variable bounded)."""
    return np.where(q >= BAND_GAIN, spec.margin, 1e-3)


def _point_weights(f_hz: np.ndarray, weight: SpectralWeight) -> np.ndarray:
    """Quadrature weights of the objective's points, summing to 1: ``weight`` times the points' widths."""
    if f_hz.size < 2:
        return np.full(f_hz.size, 1.0)
    width = np.gradient(f_hz)
    w = weight(f_hz) * width
    return w / w.sum()


def _objective(data: list[_Case], spec: RobustFirSpec,
               weight: SpectralWeight | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """``(P, c, const)`` of the mean ``|1 - Q L T_u|^2`` (nominal, plus ``w`` x the perturbed cases' mean)."""
    n_other = max(1, len(data) - 1)
    p, c, const = np.zeros((spec.n_taps, spec.n_taps)), np.zeros(spec.n_taps), 0.0
    for i, case in enumerate(data):
        g = case.rows[::spec.subsample]
        share = 1.0 if i == 0 else spec.robust_weight / n_other
        if weight is None:  # the plain mean over the points
            w = share / max(1, g.shape[0])
            p += 2 * w * np.real(g.conj().T @ g)
            c -= 2 * w * np.real(g.sum(axis=0))
            const += w * g.shape[0]
            continue
        w = share * _point_weights(case.f_hz[::spec.subsample], weight)
        p += 2 * np.real(g.conj().T @ (w[:, None] * g))
        c -= 2 * np.real(w @ g)
        const += float(w.sum())
    # tap energy: where Q = 0, L is not seen by the objective; this keeps it bounded there (and the problem
    # strictly convex, which the interior-point method needs to converge)
    p += 2 * spec.tap_weight * np.eye(spec.n_taps)
    return p, c, const


def _violation(c: _Case, l: np.ndarray, spec: RobustFirSpec) -> np.ndarray:
    gr, gi = c.rows_ri @ l
    return np.hypot(1 - gr, gi) + _point_margin(c.q, spec) * np.hypot(gr, gi) - (1 + c.slack)


def _solve(data: list[_Case], active: list[np.ndarray], spec: RobustFirSpec, objective):
    import clarabel

    n_pts = sum(idx.size for idx in active)
    nx = spec.n_taps + n_pts
    parts, s0 = [], spec.n_taps
    for c, idx in zip(data, active):
        if idx.size:
            parts.append(_cone_rows(c, idx, spec, nx, s0))
            s0 += idx.size
    n_cones = 2 * n_pts
    a = sp.csc_matrix(sp.vstack([p[0] for p in parts]))
    b = np.concatenate([p[1] for p in parts])
    p_mat, cost = np.zeros((nx, nx)), np.zeros(nx)
    p_mat[:spec.n_taps, :spec.n_taps], cost[:spec.n_taps] = objective[0], objective[1]
    cost[spec.n_taps:] = 1e-6  # keeps the auxiliary variables bounded where their margin cone is homogeneous
    p_csc, cones = sp.csc_matrix(np.triu(p_mat)), [clarabel.SecondOrderConeT(3)] * n_cones
    # if the solve stalls (InsufficientProgress, seen on badly scaled loops such as the replica's), it is
    # repeated with more equilibration passes, then more regularisation; the result is re-checked on the
    # whole grid either way
    for reg, equilibrate in ((1e-6, 10), (1e-6, 50), (1e-5, 50)):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.static_regularization_constant = reg
        settings.equilibrate_max_iter = equilibrate
        sol = clarabel.DefaultSolver(p_csc, cost, a, b, cones, settings).solve()
        status = str(sol.status).split(".")[-1]
        if status in ("Solved", "AlmostSolved", "PrimalInfeasible", "AlmostPrimalInfeasible"):
            break
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        raise InfeasibleDesignError(
            f"no FIR learning filter of {spec.n_taps} taps and preview {spec.preview_samples} keeps "
            f"|1 - Q L T_u| <= 1 on every case (Clarabel: {status}); a loop with delay needs preview "
            f"(ilc.fir_preview_samples) or a narrower Q_ILC")
    if status not in ("Solved", "AlmostSolved"):
        raise SolverError(f"robust FIR learning filter: Clarabel returned {status} after {sol.iterations} "
                          f"iterations ({n_cones} cones)")
    return sol, status, n_cones


def _binding(data: list[_Case], active: list[np.ndarray], z: np.ndarray) -> tuple[str, float]:
    """Case and frequency of the growth cone (eq. 4.9) with the largest dual: what limits the learning."""
    best, where, pos = -1.0, ("", float("nan")), 0
    for c, idx in zip(data, active):
        n = idx.size
        if not n:
            continue
        duals = z[pos:pos + 6 * n:6]  # the growth cone of each point (the first of its two)
        pos += 6 * n
        k = int(np.argmax(duals))
        if duals[k] > best:
            best, where = float(duals[k]), (c.case_id, float(c.f_hz[idx[k]]))
    return where


def _worst_peaks(v: np.ndarray, active: np.ndarray, n: int, tol: float) -> np.ndarray:
    """The ``n`` largest local maxima of the violation ``v`` along the grid that exceed ``tol`` and are not active.

    Neighbouring points of one violated peak carry nearly the same cone; adding the peaks only (one
    point per violated lobe, largest first) cuts the exchange rounds without enlarging the solves.
    """
    left = np.r_[-np.inf, v[:-1]]
    right = np.r_[v[1:], -np.inf]
    peak = (v > tol) & (v >= left) & (v >= right)
    peak[active] = False
    cand = np.flatnonzero(peak)
    if not cand.size:  # a violated point whose peak is active already: the worst violated ones
        cand = np.setdiff1d(np.flatnonzero(v > tol), active)
    return np.sort(cand[np.argsort(-v[cand], kind="stable")[:n]])


def _band_contraction(c: _Case, l: np.ndarray, spec: RobustFirSpec) -> float:
    """Largest ``(|1 - Q L T_u| - (1 - Q)) / Q`` in the learning band (``|1 - L T_u|`` where ``Q = 1``)."""
    band = c.q >= spec.q_band
    if not band.any():
        return float("nan")
    rho = np.abs(1 - c.rows[band] @ l)
    return float(np.max((rho - (1 - c.q[band])) / c.q[band]))


def robust_fir_learning(cases: CaseResponses, q_fn: Callable[[np.ndarray], np.ndarray], ts_s: float,
                        spec: RobustFirSpec, weight: SpectralWeight | None = None) -> RobustFirSolution:
    """The FIR ``L`` of fastest mean learning under eq. 4.9 on every stable case, for a fixed ``Q`` (module doc).

    Parameters
    ----------
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``, the nominal plant first (``None``: unstable, skipped).
    q_fn : callable
        ``f_hz -> real response`` of the ``Q_ILC`` actually applied.
    ts_s : float
        Sample time [s].
    spec : RobustFirSpec
        Size and tolerances.
    weight : SpectralWeight, optional
        Weight density over frequency of the objective (default: the mean over the grid points).

    Raises
    ------
    InfeasibleDesignError
        If no FIR of this size and preview meets eq. 4.9 on every case (e.g. no preview on a delayed loop).
    SolverError
        If Clarabel does not reach an optimal status otherwise.
    """
    data = _cases(cases, q_fn, spec, ts_s)
    objective = _objective(data, spec, weight)
    active = [np.arange(0, c.f_hz.size, spec.initial_stride) for c in data]
    t0, iters, rounds = time.perf_counter(), 0, 0
    while True:
        used = list(active)
        sol, status, n_cones = _solve(data, used, spec, objective)
        x = np.asarray(sol.x)[:spec.n_taps]
        iters, rounds = iters + int(sol.iterations), rounds + 1
        viol, added = 0.0, 0
        for i, c in enumerate(data):
            v = _violation(c, x, spec)
            viol = max(viol, float(v.max()) + min(c.slack, 0.0))  # the nominal's: against eq. 4.9 itself
            pick = _worst_peaks(v, active[i], spec.add_per_round, spec.violation_tol)
            if pick.size:
                active[i] = np.union1d(active[i], pick)
                added += pick.size
        if added == 0 or rounds >= spec.max_rounds:
            break
    case, f_b = _binding(data, used, np.asarray(sol.z))
    learning = Noncausal(Fir(x, ts_s), spec.preview_samples, name="robust FIR L")
    gam = [_band_contraction(c, x, spec) for c in data]
    return RobustFirSolution(
        learning=learning, objective=float(sol.obj_val + objective[2]), gamma_nominal=gam[0],
        gamma_robust=float(np.nanmax(gam[1:])) if len(gam) > 1 else float("nan"), status=status,
        duality_gap=float(abs(sol.obj_val - sol.obj_val_dual)), iterations=iters, rounds=rounds, n_active=n_cones,
        n_design_points=sum(c.f_hz.size for c in data), max_violation=viol, binding_case=case, binding_f_hz=f_b,
        solve_time_s=time.perf_counter() - t0)
