"""The global step of the deployed search: differential evolution at a target cutoff, from the local optimum.

The branch and bound of :func:`~designer.synthesis.dob.joint.robust.robust_optimum`
optimises each structure locally (coordinate search), so a structure whose
feasible designs at a high cutoff lie far from its starts can end below a
target that it holds. :func:`global_step` searches a few structures chosen
cheaply and deterministically for a design at ``target_hz``:

1. the structures: the local optimum's notch set and its supersets by one
   candidate, with every delay and Q family whose small-gain bound reaches
   the target (as the branch and bound left it), in increasing violation of
   their seeds at the target (ties: decreasing bound, then the search's
   order), the first
   ``structures`` of them, searched in turn until one reaches the target;
2. for each, the normalised violation ``v`` of both DOB limits at the target
   (:class:`~designer.synthesis.dob.joint.feasibility.ViolationProblem`) is
   minimised by differential evolution (best/1/bin, fixed seed, dithered
   mutation), its population seeded with the local optimum and the best
   designs found for the nested notch sets (the other notches off). The
   population's violation is one numba kernel
   (:func:`~designer.synthesis.dob.joint._de_kernels.population_h2`) that
   stops a trial at the first point where it cannot beat its parent. The
   evolution runs on every fourth point of each plant and its resonance
   peaks; when its best reaches ``v < -delta`` there it is checked on the
   whole search grid: it stops if it holds (``v < -delta`` everywhere), else
   the local maxima it violates join the point set and it resumes;
3. a design found at the target is raised by the coordinate search of the
   local step from it (:func:`~designer.synthesis.dob.joint.local.coordinate_search`,
   on the exact cutoff of the whole grid); both, the design at the target
   (with the slack ``delta``) and the raised one, are returned as candidates.

The caller certifies the candidates and chooses (:func:`designer.synthesis.dob.deployed.deploy_dob`).
Every evolution uses the same seed, so each structure's result is a
deterministic function of the problem and the seeds.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from designer.synthesis.dob.joint._de_kernels import population_h2
from designer.synthesis.dob.joint.feasibility import ViolationProblem, start_points
from designer.synthesis.dob.joint.local import coordinate_search
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import JointDesign, Structure, StructureRecord

__all__ = ["StepRun", "GlobalStep", "PopulationViolation", "global_step", "step_structures"]

_CR = 0.7                # crossover probability (scipy's default)
_MUTATION = (0.5, 1.0)   # dithered differential weight (scipy's default)
_HINTS = 16              # binding points remembered and checked first


@dataclass(frozen=True, kw_only=True)
class StepRun:
    """The evolution of one structure at the target.

    Parameters
    ----------
    structure : Structure
        The structure.
    violation : float
        Best ``v`` at the target on the whole search grid (``<= 0``: both limits hold at every point).
    seed_violation : float
        ``v`` of the best seed on the whole search grid.
    generations : int
        Generations run.
    evaluations : int
        Designs evaluated (trials stopped early included).
    cutoff_hz : float
        Exact equivalent cutoff on the search grid of the raised design (0: nothing found at the target).
    time_s : float
        Wall time [s].
    """

    structure: Structure
    violation: float
    seed_violation: float
    generations: int
    evaluations: int
    cutoff_hz: float
    time_s: float

    @property
    def reached(self) -> bool:
        """A design meeting both limits at the target on the search grid was found."""
        return self.violation <= 0.0


@dataclass(frozen=True, kw_only=True)
class GlobalStep:
    """What the global step found (:func:`global_step`).

    Parameters
    ----------
    target_hz : float
        Equivalent cutoff asked for [Hz].
    runs : tuple of StepRun
        One per structure searched, in the order searched.
    candidates : tuple of JointDesign
        The designs found at the target and raised from it (search grid; not yet certified).
    time_s : float
        Wall time [s].
    slack : float
        The evolutions' stop: ``v < -slack`` on the whole search grid.
    """

    target_hz: float
    runs: tuple[StepRun, ...]
    candidates: tuple[JointDesign, ...] = field(repr=False)
    time_s: float
    slack: float = 0.0


class PopulationViolation:
    """``v`` of a batch of search vectors on a point set by :func:`population_h2` (module doc).

    Parameters
    ----------
    vp : ViolationProblem
        Structure and cutoff.
    idx : numpy.ndarray of int
        Points of the live grid evaluated.
    """

    def __init__(self, vp: ViolationProblem, idx: np.ndarray) -> None:
        self.vp, self.idx = vp, np.asarray(idx, np.int64)
        ev = vp.ev
        self._pts = vp.point_arrays(self.idx)
        self._modes = list(vp.st.modes)
        self._wt0 = 2 * np.pi * ev.f_mode[self._modes] * ev.ts
        self.hint = np.full(_HINTS, -1, np.int64)
        self._n_hint = 0

    def _coef(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Biquad coefficients (B, k, 6) and DC factors (B,) of a parameter batch (B, 3, C)."""
        ii = self._modes
        wt = self._wt0[None, :] * p[:, 2, ii]
        out = np.empty(wt.shape + (6,))
        gain = np.ones(wt.shape[0])
        for j, d in ((0, p[:, 1, ii]), (3, p[:, 0, ii])):
            r = np.exp(-d * wt)
            k = 2 * r * np.cos(wt * np.sqrt(1 - d * d))
            out[..., j], out[..., j + 1], out[..., j + 2] = 1 + r * r, k, 1 - r * r
            dc = np.prod(1 - k + r * r, axis=1)
            gain = gain * (dc if j == 3 else 1.0 / dc)
        return out, gain

    def __call__(self, u: np.ndarray, thr: np.ndarray | None = None) -> np.ndarray:
        """``v`` of the search vectors ``u`` (B, 3k); with ``thr`` (B,), a value ``>= thr`` once it is reached.

        Parameters
        ----------
        u : numpy.ndarray
            Search vectors (:meth:`~designer.synthesis.dob.joint.feasibility.ViolationProblem.params`).
        thr : numpy.ndarray, optional
            Per design, the value above which only "not better" matters (the evolution's parents).
        """
        coef, gain = self._coef(self.vp.params(u))
        b = coef.shape[0]
        t2 = np.full(b, np.inf) if thr is None else np.square(np.maximum(np.asarray(thr, float) + 1.0, 0.0))
        h2, kk = np.empty(b), np.empty(b, np.int64)
        population_h2(coef, gain, *self._pts, self.hint, t2, h2, kk)
        for k in np.unique(kk[h2 >= t2] if thr is not None else kk):
            if k >= 0 and k not in self.hint:
                self.hint[self._n_hint % _HINTS] = k
                self._n_hint += 1
        return np.sqrt(h2) - 1.0


def _latin(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    """Latin-hypercube sample of ``n`` points in the unit cube ``[0, 1]^d``."""
    u = (rng.random((n, d)) + np.arange(n)[:, None]) / n
    for j in range(d):
        u[:, j] = u[rng.permutation(n), j]
    return u


def _pairs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """For each member ``i`` of ``n``, two distinct others ``r1 != r2``, both ``!= i`` (uniform)."""
    i = np.arange(n)
    r1 = rng.integers(0, n - 1, n)
    r1 = r1 + (r1 >= i)
    a, b = np.minimum(i, r1), np.maximum(i, r1)
    r2 = rng.integers(0, n - 2, n)
    r2 = r2 + (r2 >= a)
    r2 = r2 + (r2 >= b)
    return r1, r2


def _evolve(vp: ViolationProblem, seeds: Sequence[np.ndarray], seed: int, maxiter: int, popsize: int,
            delta: float) -> tuple[np.ndarray, float, float, int, int]:
    """Differential evolution of ``v`` with the early stop ``v < -delta`` on the whole grid (module doc).

    Returns ``(best vector, its v on the whole grid, the best seed's v there, generations, evaluations)``.
    """
    ev = vp.ev
    lo, span = vp.lo, vp.hi - vp.lo
    free = span > 0
    d = vp.lo.size
    rng = np.random.default_rng(seed)
    n_pop = max(5, popsize * int(free.sum()))
    unit = _latin(rng, n_pop, d)
    us = np.array([vp.vector(s) for s in seeds]) if seeds else np.empty((0, d))
    full = PopulationViolation(vp, np.arange(ev.grid.size))
    v_seeds = full(us) if len(us) else np.array([np.inf])
    order = np.argsort(v_seeds, kind="stable")[:n_pop] if len(us) else []
    for n, i in enumerate(order):
        unit[n] = np.where(free, (us[i] - lo) / np.where(free, span, 1.0), 0.0)
    pop = lo + np.clip(unit, 0.0, 1.0) * span
    fun = PopulationViolation(vp, start_points(ev))
    fit = fun(pop)
    n_eval, gen = n_pop + len(us), 0
    best_u, best_v = (us[order[0]].copy(), float(v_seeds[order[0]])) if len(us) else (pop[0].copy(), np.inf)
    while True:
        ib = int(np.argmin(fit))
        if fit[ib] < -delta or gen >= maxiter:
            v_full = float(full(pop[ib:ib + 1])[0])
            n_eval += 1
            if v_full < best_v:
                best_u, best_v = pop[ib].copy(), v_full
            if v_full < -delta or gen >= maxiter:
                break
            h = vp.violation(vp.params(pop[ib:ib + 1]), per_point=True)[0]
            grown = np.union1d(fun.idx, ev.peaks(h, positive=False, floor=float(fit[ib])))
            if grown.size == fun.idx.size:
                break
            fun = PopulationViolation(vp, grown)
            fit = fun(pop)
            n_eval += n_pop
            continue
        gen += 1
        f = rng.uniform(*_MUTATION)
        r1, r2 = _pairs(rng, n_pop)
        mutant = pop[ib][None, :] + f * (pop[r1] - pop[r2])
        cross = rng.random((n_pop, d)) < _CR
        cross[np.arange(n_pop), rng.integers(0, d, n_pop)] = True
        trial = np.where(cross, mutant, pop)
        out = (trial < lo) | (trial > lo + span)
        trial = np.where(out, lo + rng.random((n_pop, d)) * span, trial)
        ft = fun(trial, fit)
        n_eval += n_pop
        better = ft < fit
        pop[better], fit[better] = trial[better], ft[better]
    return best_u, best_v, float(np.min(v_seeds)), gen, n_eval


def step_structures(problem: StructureProblem, records: Sequence[StructureRecord], local: Structure,
                    target_hz: float, n: int, seeds: Sequence[np.ndarray]) -> list[tuple[Structure, float]]:
    """The structures of the step with their seeds' violation at the target, best first (module doc).

    Parameters
    ----------
    problem : StructureProblem
        The deployed search.
    records : sequence of StructureRecord
        Every structure of the branch and bound with its cutoff bound (the search's order).
    local : Structure
        The local optimum's structure: its notch set and the supersets by one candidate are taken.
    target_hz : float
        Equivalent cutoff [Hz]: a structure whose cutoff bound is below it is left out.
    n : int
        Structures at most.
    seeds : sequence of numpy.ndarray
        Parameters (3, C) of the local optimum (with the best designs of each structure's nested notch sets,
        :meth:`~designer.synthesis.dob.joint.search.StructureProblem.nested_params`, they seed the evolution);
        their violation is taken on the evolution's first point set (an optimistic value: it orders only).
    """
    base, ev = set(local.modes), problem.ev
    idx = start_points(ev)
    rows = []
    for k, r in enumerate(records):
        st = r.structure
        if not st.modes or not base <= set(st.modes) or len(st.modes) - len(base) > 1 or r.cutoff_bound_hz < target_hz:
            continue
        vp = ViolationProblem(ev, st, target_hz)
        us = np.array([vp.vector(s) for s in list(seeds) + problem.nested_params(st.modes)])
        rows.append((float(np.min(PopulationViolation(vp, idx)(us))), -r.cutoff_bound_hz, k, st))
    return [(st, v) for v, _, _, st in sorted(rows, key=lambda t: t[:3])[:n]]


def global_step(problem: StructureProblem, records: Sequence[StructureRecord], local: JointDesign,
                local_params: np.ndarray, target_hz: float,
                structures: int, seed: int, maxiter: int, popsize: int, delta: float, first: bool = True
                ) -> GlobalStep:
    """Search the step's structures for a design at ``target_hz`` and raise what it finds (module doc).

    Parameters
    ----------
    problem : StructureProblem
        The deployed search (after its branch and bound: its best designs per notch set seed the evolutions).
    records : sequence of StructureRecord
        Every structure of the branch and bound with its cutoff bound.
    local : JointDesign
        The local optimum.
    local_params : numpy.ndarray
        Its parameters (3, C) in the search's form.
    target_hz : float
        Equivalent cutoff asked for [Hz].
    structures : int
        Structures searched at most (:func:`step_structures`).
    seed : int
        Seed of every evolution.
    maxiter : int
        Generations per structure at most.
    popsize : int
        Population per free search dimension.
    delta : float
        The evolution stops once ``v < -delta`` on the whole search grid (slack of the design at the target).
    first : bool
        Stop at the first structure that reaches the target (else search every structure of the step).
    """
    t0 = time.perf_counter()
    ev = problem.ev
    runs, cands = [], []
    for st, _ in step_structures(problem, records, local.structure, target_hz, structures, [local_params]):
        t1 = time.perf_counter()
        seeds = [np.asarray(local_params, float)] + problem.nested_params(st.modes)
        vp = ViolationProblem(ev, st, target_hz)
        u, v, v0, gen, n_eval = _evolve(vp, seeds, seed, maxiter, popsize, delta)
        f_hz = 0.0
        if v <= 0:
            p = vp.params(u)[0]
            name = f"global step: {st.describe(problem.cands)}"
            cands.append(ev.design(st, p, name, f"differential evolution at {target_hz:.0f} Hz"))
            pr, _ = coordinate_search(ev, st, p, problem.spec.x_max)
            d = ev.design(st, pr, name, f"differential evolution at {target_hz:.0f} Hz, then coordinate search")
            cands.append(d)
            f_hz = max(d.q_cutoff_hz, cands[-2].q_cutoff_hz)
        runs.append(StepRun(structure=st, violation=v, seed_violation=v0, generations=gen, evaluations=n_eval,
                            cutoff_hz=f_hz, time_s=time.perf_counter() - t1))
        if v <= 0 and first:
            break
    return GlobalStep(target_hz=float(target_hz), runs=tuple(runs), candidates=tuple(cands),
                      time_s=time.perf_counter() - t0, slack=float(delta))
