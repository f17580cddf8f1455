"""Is there a design at a given cutoff? A global search of each structure's notch parameters.

For a fixed equivalent cutoff ``f_c`` the joint problem of one structure
(notch subset, added delay ``m``, Q family) is a feasibility problem in its
continuous parameters (per notch: ``x``, the numerator damping ``zeta`` and
the centre factor). Its measure is the largest normalised violation over the
plants ``p`` and the grid points ``f``

    v(theta) = max_p,f max( |Q Delta_bar_p| / (1 - margin), |S_DOB,p| / s_max ) - 1

(``v <= 0``: both limits hold at every point). :func:`global_violation`
minimises ``v`` by differential evolution (:func:`scipy.optimize.differential_evolution`,
fixed seed, vectorised over the population with the search's notch responses)
on a growing point set: it starts from every fourth point of each plant and
its resonance peaks, the best point found is checked on the whole grid, the
local maxima it violates there join the set and the evolution resumes from
it, so the value returned is that of the whole grid. The parameters are
``ln x`` in ``[ln zeta_mode, ln x_max]``, the numerator damping as a share
``t`` of ``[ln zeta_mode, ln min(zeta_max, x)]`` (so ``zeta <= x`` always)
and the centre factor in ``1 +- centre_range``.

:func:`global_feasibility` runs it per structure at the target cutoff and,
when no feasible point is found there, bisects ``f_c`` between the largest
exact cutoff of any point found (the search's ladder cutoff,
:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.evaluate`,
both limits met at every point) and the target. It is a search, not a proof:
a violation above zero says that this search found no design, and the
largest feasible cutoff is a lower bound of the structure's optimum.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution

from designer.lti._common import frozen_array
from designer.synthesis.dob.joint.evaluate import notch_response
from designer.synthesis.dob.joint.evaluator import StructureEvaluator
from designer.synthesis.dob.joint.qfamily import q_family
from designer.synthesis.dob.joint.spec import Structure

__all__ = ["GlobalResult", "ViolationProblem", "global_violation", "global_feasibility", "start_points"]


class ViolationProblem:
    """The normalised violation ``v`` of one structure at one equivalent cutoff (module doc).

    Parameters
    ----------
    ev : StructureEvaluator
        Grid, candidates, box and limits of the search (with an ``|S_DOB|`` limit).
    st : Structure
        The structure (at least one notch).
    f_c_hz : float
        Equivalent cutoff [Hz].
    """

    def __init__(self, ev: StructureEvaluator, st: Structure, f_c_hz: float) -> None:
        if ev.sdob is None:
            raise ValueError("ViolationProblem needs a search with an |S_DOB| limit")
        self.ev, self.st, self.f_c_hz = ev, st, float(f_c_hz)
        fam = q_family(st.family)
        self.f_tau_hz = self.f_c_hz / fam.kappa
        g = ev.grid
        x = 1j * g.w_rad_s / (2 * np.pi * self.f_tau_hz)
        q = np.polyval(np.asarray(fam.num, float), x) / np.polyval(np.asarray(fam.den, float), x)
        self._qabs = np.abs(q) / ev.bound
        self._qz = q * np.exp(-1j * (1 + st.delay) * g.theta)
        self._rot = g.ratio * np.exp(1j * st.delay * g.theta)
        self._s = ev.sdob.s
        modes = list(st.modes)
        sp = ev.spec
        zi = ev.zeta[modes]
        self.k = len(modes)
        self.lo = np.concatenate([np.log(zi), np.zeros(self.k), np.full(self.k, 1 - sp.centre_range)])
        self.hi = np.concatenate([np.log(np.maximum(zi, sp.x_max)), np.ones(self.k),
                                  np.full(self.k, 1 + sp.centre_range)])
        self._zi, self._zmax = zi, sp.zeta_max
        self._unique: dict = {}
        if not ev.tune_zeta:
            self.hi[self.k:2 * self.k] = 0.0
        if not ev.tune_centre:
            self.lo[2 * self.k:] = self.hi[2 * self.k:] = 1.0

    def point_arrays(self, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per-point data of the points ``idx`` for :func:`~designer.synthesis.dob.joint._de_kernels.population_h2`.

        ``(index of each point's distinct frequency, cos theta and sin theta of the distinct frequencies,
        Re and Im of R e^{j m theta}, Re and Im of Q e^{-j M theta}, |Q|^2 / b^2, |1 - Q e^{-j M theta}|^2 / s^2)``.

        Parameters
        ----------
        idx : numpy.ndarray of int
            Points of the live grid.
        """
        uth, inv = np.unique(self.ev.grid.theta[idx], return_inverse=True)
        rot, qz = self._rot[idx], self._qz[idx]
        return (inv.astype(np.int64).ravel(), np.cos(uth), np.sin(uth), np.ascontiguousarray(rot.real), np.ascontiguousarray(rot.imag),
                np.ascontiguousarray(qz.real), np.ascontiguousarray(qz.imag), self._qabs[idx] ** 2,
                np.abs(1.0 - qz) ** 2 / self._s ** 2)

    def params(self, u: np.ndarray) -> np.ndarray:
        """Parameter batch ``(B, 3, C)`` of search vectors ``u`` ``(B, 3k)`` (the other candidates off).

        Parameters
        ----------
        u : numpy.ndarray
            ``[ln x, t, centre factor]`` per notch, one row per design.
        """
        u = np.atleast_2d(u)
        k, modes = self.k, list(self.st.modes)
        x = np.exp(u[:, :k])
        lz0 = np.log(self._zi)[None, :]
        lz1 = np.log(np.maximum(self._zi[None, :], np.minimum(self._zmax, x)))
        z = np.exp(lz0 + np.clip(u[:, k:2 * k], 0, 1) * (lz1 - lz0))
        p = self.ev.params(b=u.shape[0])
        p[:, 0, modes], p[:, 1, modes], p[:, 2, modes] = x, np.minimum(z, x), u[:, 2 * k:]
        return p

    def vector(self, p: np.ndarray) -> np.ndarray:
        """The search vector ``u`` (3k,) of parameters ``p`` (3, C) (inverse of :meth:`params`, clipped to the box).

        Parameters
        ----------
        p : numpy.ndarray
            Parameters (3, C).
        """
        modes = list(self.st.modes)
        x, z, c = p[0, modes], p[1, modes], p[2, modes]
        lz0 = np.log(self._zi)
        span = np.log(np.maximum(self._zi, np.minimum(self._zmax, x))) - lz0
        t = np.where(span > 0, (np.log(np.maximum(z, self._zi)) - lz0) / np.where(span > 0, span, 1.0), 0.0)
        return np.clip(np.concatenate([np.log(x), t, c]), self.lo, self.hi)

    def _response(self, p: np.ndarray, idx: np.ndarray | None) -> np.ndarray:
        """``G_s`` of the batch at the points ``idx``, evaluated once per distinct frequency (the plants share most)."""
        key = None if idx is None else idx.tobytes()
        if key not in self._unique:
            th = self.ev.grid.theta if idx is None else self.ev.grid.theta[idx]
            uth, inv = np.unique(th, return_inverse=True)
            self._unique = {key: (uth, inv, (np.cos(uth), np.sin(uth)))}
        uth, inv, trig = self._unique[key]
        ev, ii = self.ev, list(self.st.modes)
        g = notch_response(uth, ev.f_mode[ii] * p[:, 2, ii], p[:, 1, ii], p[:, 0, ii], ev.ts, trig)
        return g[:, inv]

    def violation(self, p: np.ndarray, idx: np.ndarray | None = None, per_point: bool = False) -> np.ndarray:
        """``v`` of a batch ``p`` (B, 3, C) on the points ``idx`` (default all): ``(B,)``, or ``(B, n)`` per point.

        Parameters
        ----------
        p : numpy.ndarray
            Parameter batch.
        idx : numpy.ndarray of int, optional
            Points of the live grid.
        per_point : bool
            Return the normalised violation at every point instead of its maximum.
        """
        sel = slice(None) if idx is None else idx
        gs = self._response(p, idx)
        dc = self._rot[sel][None, :] * gs - 1.0
        qz = self._qz[sel][None, :]
        sg = self._qabs[sel][None, :] * np.abs(dc)
        sd = np.abs(1.0 - qz) / (np.abs(1.0 + qz * dc) * self._s)
        h = np.maximum(sg, sd) - 1.0
        return h if per_point else np.max(h, axis=1)


@dataclass(frozen=True, kw_only=True)
class GlobalResult:
    """The global search of one structure (:func:`global_feasibility`).

    Parameters
    ----------
    structure : Structure
        The structure.
    target_hz : float
        The equivalent cutoff asked for [Hz].
    violation : float
        Smallest ``v`` found at the target on the whole search grid (``<= 0``: a design meets both limits).
    params : numpy.ndarray
        Parameters (3, C) of that point (read-only).
    feasible_hz : float
        Largest equivalent cutoff at which a point with ``v <= 0`` was found [Hz] (0: none): the
        largest ladder cutoff of any point found, or the bisection's.
    feasible_params : numpy.ndarray
        Parameters (3, C) of that point (read-only).
    evaluations : int
        Designs evaluated (all runs of the structure).
    time_s : float
        Wall time [s].
    """

    structure: Structure
    target_hz: float
    violation: float
    params: np.ndarray = field(repr=False)
    feasible_hz: float
    feasible_params: np.ndarray = field(repr=False)
    evaluations: int
    time_s: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", frozen_array(self.params, name="params"))
        object.__setattr__(self, "feasible_params", frozen_array(self.feasible_params, name="feasible_params"))

    @property
    def reached(self) -> bool:
        """A design meeting both limits at the target was found."""
        return self.violation <= 0.0


def start_points(ev: StructureEvaluator, stride: int = 4) -> np.ndarray:
    """Every ``stride``-th point of each plant's live grid plus its resonance peaks and their neighbours.

    Parameters
    ----------
    ev : StructureEvaluator
        The search's evaluator (its live grid and plant segments).
    stride : int
        Point stride per plant.
    """
    keep = np.zeros(ev.grid.size, bool)
    for a, b in zip(ev.seg_start, ev.seg_end):
        keep[a:b:stride] = True
        mag = np.abs(ev.grid.ratio[a:b])
        loc = np.flatnonzero((mag[1:-1] >= mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1 + a
        for d in (-1, 0, 1):
            keep[np.clip(loc + d, a, b - 1)] = True
    return np.flatnonzero(keep)


def global_violation(vp: ViolationProblem, seed: int, maxiter: int = 120, popsize: int = 10,
                     starts: Sequence[np.ndarray] = (), rounds: int = 4) -> tuple[float, np.ndarray, int]:
    """Smallest ``v`` found by differential evolution on a growing point set (module doc).

    Parameters
    ----------
    vp : ViolationProblem
        Structure and cutoff.
    seed : int
        Seed of the evolution (the result is a deterministic function of it).
    maxiter : int
        Generations per round.
    popsize : int
        Population per search dimension.
    starts : sequence of numpy.ndarray
        Parameters (3, C) to seed the population with (the best of them replaces its first member).
    rounds : int
        Rounds of the point exchange at most.

    Returns
    -------
    (float, numpy.ndarray, int)
        ``v`` on the whole grid, its parameters (3, C), designs evaluated.
    """
    ev = vp.ev
    active = start_points(ev)
    bounds = list(zip(vp.lo, vp.hi))
    fixed = vp.hi <= vp.lo
    bounds = [(lo, hi if hi > lo else lo + 1e-12) for lo, hi in bounds]
    x0 = None
    if starts:
        us = np.array([vp.vector(s) for s in starts])
        x0 = us[int(np.argmin(vp.violation(vp.params(us))))]
        span = np.array([hi - lo for lo, hi in bounds])
        x0 = np.clip(x0, vp.lo + 1e-9 * span, vp.lo + (1 - 1e-9) * span)  # inside the unit cube after scaling
    n_eval, best_u, best_v = 0, x0, np.inf
    for r in range(rounds):
        def fun(u, _idx=active):
            return vp.violation(vp.params(np.where(fixed[None, :], vp.lo[None, :], u.T)), _idx)
        res = differential_evolution(fun, bounds, seed=seed + r, maxiter=maxiter, popsize=popsize, tol=0.0,
                                     atol=1e-6, polish=False, vectorized=True, updating="deferred", x0=best_u,
                                     init="latinhypercube")
        n_eval += int(res.nfev) * popsize * len(bounds)  # vectorised: nfev counts population calls
        u = np.where(fixed, vp.lo, res.x)
        h = vp.violation(vp.params(u), per_point=True)[0]
        v_full = float(np.max(h))
        if v_full < best_v:
            best_v, best_u = v_full, u
        if v_full <= float(res.fun) + 1e-9 * max(1.0, abs(v_full)):
            break
        new = ev.peaks(h, positive=False, floor=float(res.fun))
        grown = np.union1d(active, new)
        if grown.size == active.size:
            break
        active = grown
    return best_v, vp.params(best_u)[0], n_eval


def _ladder_hz(ev: StructureEvaluator, st: Structure, p: np.ndarray) -> float:
    """Exact equivalent cutoff of parameters ``p`` (3, C) under both limits on the whole grid (0: none)."""
    return float(ev.evaluate(st, p[None])[1][0])


def global_feasibility(ev: StructureEvaluator, structures: Sequence[Structure], target_hz: float, seed: int,
                       starts: Sequence[np.ndarray] = (), maxiter: int = 120, popsize: int = 10, rounds: int = 4,
                       bisect_steps: int = 0) -> tuple[GlobalResult, ...]:
    """:func:`global_violation` of every structure at ``target_hz`` and, if not reached, a bisection below it.

    Parameters
    ----------
    ev : StructureEvaluator
        The search's evaluator (with its ``|S_DOB|`` limit).
    structures : sequence of Structure
        Structures to search (each with at least one notch).
    target_hz : float
        Equivalent cutoff asked for [Hz].
    seed : int
        Seed of every evolution (the same for each structure: the result of one does not depend on the others).
    starts : sequence of numpy.ndarray
        Parameters (3, C) seeding every population (e.g. the deployed design; other candidates off).
    maxiter, popsize, rounds : int
        Settings of :func:`global_violation`.
    bisect_steps : int
        Bisection steps in ``ln f_c`` between the largest feasible cutoff found and the target (0: none).
    """
    out = []
    for st in structures:
        t0 = time.perf_counter()
        vp = ViolationProblem(ev, st, target_hz)
        v, p, n = global_violation(vp, seed, maxiter, popsize, starts, rounds)
        cands = [(_ladder_hz(ev, st, p), p)] + [(_ladder_hz(ev, st, np.asarray(s)), np.asarray(s)) for s in starts]
        f_ok, p_ok = max(cands, key=lambda c: c[0])
        if v <= 0:
            f_ok, p_ok = max(f_ok, float(target_hz)), p
        lo, hi = f_ok, float(target_hz)
        for _ in range(bisect_steps if v > 0 and 0 < lo < hi else 0):
            mid = float(np.sqrt(lo * hi))
            vm, pm, nm = global_violation(ViolationProblem(ev, st, mid), seed, maxiter, popsize, [p_ok, p], rounds)
            n += nm
            if vm <= 0:
                f_m = max(mid, _ladder_hz(ev, st, pm))
                lo, f_ok, p_ok = f_m, f_m, pm
            else:
                hi = mid
            if lo >= hi:
                break
        out.append(GlobalResult(structure=st, target_hz=float(target_hz), violation=float(v), params=p,
                                feasible_hz=float(f_ok), feasible_params=p_ok, evaluations=int(n),
                                time_s=time.perf_counter() - t0))
    return tuple(out)
