"""The deployed DOB: the joint structure / Q-filter optimum over the whole plant set, under both DOB limits.

The problem is that of :mod:`~designer.synthesis.dob.joint.search` with the
bound imposed on every plant at once and a second constraint at every grid
point of every plant, the DOB's own sensitivity
(:mod:`~designer.synthesis.dob.joint.sensitivity`):

    max  J = ln(f_c / 1 kHz) - c_notch |S| - c_delay m - c_phase lag_deg
    s.t. |Q Delta_bar_p| <= 1 - margin,   |S_DOB,p| <= s_max        (every point, every plant p)

Branch and bound over **all** structures at once (:func:`robust_optimum`):
every structure has an upper bound of ``J`` valid over its whole box and on
every point of the grid (the small-gain bound of
:meth:`~designer.synthesis.dob.joint.bounds.StructureBounds.structure_bound`,
tightened by the ``|S_DOB|`` proof over cutoff intervals,
:meth:`~designer.synthesis.dob.joint.bounds.StructureBounds.tightened`).
Structures are taken in decreasing value of their first start (a heuristic
order only); each is pruned if its bound is at or below the best design
found, else optimised (starts warm from the best design of the same notches
or of a nested set, coordinate search on the exact cutoff,
:meth:`~designer.synthesis.dob.joint.search.StructureProblem.optimise`),
within a budget of optimisations; a structure left when the budget is spent
is recorded as ``"open"`` with its bound. The best structures are then
re-optimised with more starts. With ``close`` a closing pass (:func:`_close`)
optimises every structure still open (in decreasing bound, warm-started,
pruning whatever the rising best design's value overtakes), so that every
structure ends optimised or pruned. So the result states exactly what is
known: the best design, and an upper bound of ``J`` over everything not
pruned (each structure's optimum is local: the bound of an optimised
structure stays on record).

:func:`~designer.synthesis.dob.joint.reach.cutoff_reachable` (re-exported
here) answers a second question by branch and bound in each structure's
continuous parameters (:mod:`~designer.synthesis.dob.joint.refute`): can any
design of any structure reach a given cutoff under both limits?
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from designer.plants.spec import PlantModel
from designer.synthesis.dob.joint.evaluate import design_grid, subset_grid
from designer.synthesis.dob.joint.evaluator import StructureEvaluator
from designer.synthesis.dob.joint.global_step import GlobalStep
from designer.synthesis.dob.joint.local import coordinate_search
from designer.synthesis.dob.joint.nlp import F_REF_HZ
from designer.synthesis.dob.joint.reach import Reachability, cutoff_reachable
from designer.synthesis.dob.joint.refute import structure_items
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import (DobJointSpec, JointDesign, Structure, StructureCounts, StructureRecord,
                                               candidate_modes)
from designer.synthesis.dob.joint.study import fit_start
from designer.synthesis.dob.shaping import ShapingSpec

__all__ = ["RobustOptimum", "Reachability", "joint_problem", "robust_optimum", "cutoff_reachable"]


@dataclass(frozen=True, kw_only=True)
class RobustOptimum(StructureCounts):
    """Result of :func:`robust_optimum`.

    Parameters
    ----------
    best : JointDesign or None
        Largest ``J`` found (``None``: no structure has a design meeting both limits).
    records : tuple of StructureRecord
        Every structure with its bound: ``"optimised"``, ``"pruned"`` (bound at or
        below the best ``J``) or ``"open"`` (the budget of optimisations was spent).
    bound_objective : float
        Largest bound of ``J`` over the structures not pruned (optimised or
        open): the optimum of the whole problem lies in
        ``[best.objective, bound_objective]`` (the optimisation of one
        structure is local, so an optimised structure keeps its bound).
    n_plants : int
        Plants of the bound.
    grid_points : int
        Design-grid points (all plants).
    s_dob_max_db : float or None
        The ``|S_DOB|`` limit [dB].
    margin : float
        ``|Q Delta| <= 1 - margin``.
    time_s : float
        Wall time [s].
    bound_binding : tuple or None
        Where the small-gain bound of the structure with the highest bound not pruned binds:
        ``(structure, plant index, f_hz, f_c,ub [Hz], |Delta|_lb)``
        (:meth:`~designer.synthesis.dob.joint.bounds.StructureBounds.binding_point`).
    global_step : GlobalStep or None
        The global step after the branch and bound (set by the deployment; ``None``: not run).
    deployed_by : str
        Which step found the deployed design: ``"branch and bound"`` or ``"global step"``.
    """

    best: JointDesign | None
    records: tuple[StructureRecord, ...] = field(repr=False)
    bound_objective: float
    n_plants: int
    grid_points: int
    s_dob_max_db: float | None
    margin: float
    time_s: float
    bound_binding: tuple[Structure, int, float, float, float] | None = None
    global_step: GlobalStep | None = None
    deployed_by: str = "branch and bound"

    @property
    def covered(self) -> bool:
        """Every structure optimised or pruned with a bound at or below the best design's ``J``."""
        inc = self.best.objective if self.best is not None else -np.inf
        return all(r.status == "optimised" or r.bound <= inc + 1e-9 for r in self.records)


def joint_problem(plant: PlantModel, joint_spec: DobJointSpec, shaping_spec: ShapingSpec, s_dob_max_db: float,
                  cases: Sequence[tuple[str, object]] | None = None) -> StructureProblem:
    """The search of the deployed DOB: every case of the plant set on one pooled grid, both limits.

    The grid is ``deploy_grid_points`` log points from ``deploy_grid_f_min_hz``
    plus ``resonance_points`` across every plant pole, per case.

    Parameters
    ----------
    plant : PlantModel
        Plant with a modal model and its perturbed set.
    joint_spec : DobJointSpec
        Candidates, families, delays, costs, box and the robust grid.
    shaping_spec : ShapingSpec
        The eq. 3.25 fit that starts the search.
    s_dob_max_db : float
        ``|S_DOB|`` limit [dB].
    cases : sequence of (str, DiscretePlant), optional
        The discretised plant set (default: discretised here).
    """
    cases = list(cases) if cases is not None else (plant.case_models() or [(plant.name, plant.discrete)])
    cands = candidate_modes(plant, joint_spec)
    x0 = fit_start(plant, shaping_spec, cands) if cands else None
    grid = design_grid([c for _, c in cases], plant.nominal_gain, plant.ts_s, joint_spec.deploy_grid_f_min_hz,
                       joint_spec.deploy_grid_points, joint_spec.resonance_points)
    return StructureProblem(grid, cands, joint_spec, joint_spec.robust_tune_centre, joint_spec.robust_tune_zeta,
                            joint_spec.robust_working_points, x0, "deployed", 1, s_dob_max_db=s_dob_max_db)


def _stop_hz(problem: StructureProblem, st: Structure, objective: float) -> float:
    """Equivalent cutoff at or below which every design of ``st`` has ``J <= objective``."""
    sp = problem.spec
    cost = (sp.notch_cost * len(st.modes) + sp.delay_cost * st.delay
            + sp.phase_cost_per_deg * problem.bounds.lag_lower_bound(st.modes))
    return float(F_REF_HZ * np.exp(objective + cost))


def _start_values(problem: StructureProblem, items: Sequence[tuple[float, float, Structure]]) -> list[float]:
    """Best ``J`` of each structure at two starts (the eq. 3.25 fit; wide, shallow notches): the search order.

    Evaluated on every fourth point of each plant and its resonance peaks (an optimistic value: it only
    orders the structures). The start depends on the notched modes only, so the structures of one notch
    set share its shaping response (:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.evaluate_set`).
    """
    ev = problem.ev
    idx = problem.bounds.points(4)
    groups: dict[tuple[int, ...], list[int]] = {}
    for n, (_, _, st) in enumerate(items):
        groups.setdefault(tuple(st.modes), []).append(n)
    out = [0.0] * len(items)
    for modes, members in groups.items():
        p = _start_params(problem, modes)
        js = ev.evaluate_set([items[n][2] for n in members], p, idx=idx)
        for n, j in zip(members, js):
            out[n] = float(np.max(j))
    return out


def _start_params(problem: StructureProblem, modes: tuple[int, ...]) -> np.ndarray:
    """The two ordering starts of a notch set (2, 3, C): the fit start, and wide, shallow notches."""
    ev, sp = problem.ev, problem.spec
    p = ev.params(x=np.minimum(ev.x_start, sp.x_max), b=2)
    if modes:
        z = np.minimum(4 * ev.zeta, sp.zeta_max) if ev.tune_zeta else ev.zeta
        x = ev.zeta.copy()
        x[list(modes)] = min(0.6, sp.x_max)
        p[1, 0], p[1, 1] = np.maximum(x, z), z
    return p


def robust_optimum(problem: StructureProblem, max_optimised: int = 60, floor_hz: float = 10.0,
                   splits: Sequence[int] = (1,), sweeps: int = 1, polish: int = 4, polish_starts: int = 3,
                   close: bool = False) -> RobustOptimum:
    """Branch and bound over every structure with a budget of optimisations (module doc).

    Parameters
    ----------
    problem : StructureProblem
        The search on the pooled grid of the plant set (with its ``|S_DOB|`` limit).
    max_optimised : int
        Structures optimised at most; the rest are pruned by their bound or left open with it.
    floor_hz : float
        Cutoff below which a design counts as none [Hz] (the bound scans stop there without an incumbent).
    splits : sequence of int
        The tightening levels: log intervals of each notch's ``x`` range (1: the whole range).
    sweeps : int
        Coordinate-search sweeps of each optimised structure (warm-started from the best design of the
        same notches, or of a nested set, found so far).
    polish : int
        The best structures re-optimised at the end with ``polish_starts`` starts and two sweeps.
    polish_starts : int
        Starts of the re-optimisation (from 3 on with the generic wide starts).
    close : bool
        Optimise every structure left open when the budget is spent
        (:func:`_close`): then no structure stays open.
    """
    t0 = time.perf_counter()
    items = structure_items(problem)
    j0 = _start_values(problem, items)
    order = sorted(range(len(items)), key=lambda i: (-j0[i], i))
    best, records, n_opt = None, [], 0
    for i in order:
        jub, fub, st = items[i]
        stop = _stop_hz(problem, st, best.objective) if best is not None else floor_hz
        for s in (splits if st.modes else splits[:1]):
            if best is not None and jub <= best.objective + 1e-9:
                break
            j2, f2 = problem.bounds.tightened(st, s, stop, fub)
            jub, fub = min(jub, j2), min(fub, f2)
        if best is not None and jub <= best.objective + 1e-9:
            records.append(StructureRecord(structure=st, bound=jub, cutoff_bound_hz=fub, status="pruned"))
            continue
        if n_opt >= max_optimised:
            records.append(StructureRecord(structure=st, bound=jub, cutoff_bound_hz=fub, status="open"))
            continue
        d = problem.optimise(st, ipopt=False, n_starts=1, sweeps=sweeps)
        n_opt += 1
        records.append(StructureRecord(structure=st, bound=jub, cutoff_bound_hz=fub, status="optimised",
                                       objective=d.objective, q_cutoff_hz=d.q_cutoff_hz))
        if d.q_cutoff_hz >= floor_hz and (best is None or d.objective > best.objective):
            best = d
    records, best = _polish(problem, records, best, polish, polish_starts, floor_hz)
    if close:
        records, best = _close(problem, records, best, floor_hz, polish_starts)
    inc = best.objective if best is not None else -np.inf
    records = [replace(r, status="pruned") if r.status == "open" and r.bound <= inc + 1e-9 else r for r in records]
    top = max([r.bound for r in records if r.status != "pruned"] + [inc])
    rest = [r for r in records if r.status != "pruned" and r.structure.modes]
    where = None
    if rest:
        st = max(rest, key=lambda r: r.bound).structure
        where = (st, *problem.bounds.binding_point(st))
    return RobustOptimum(best=best, records=tuple(records), bound_objective=float(top), bound_binding=where,
                         n_plants=problem.grid.n_plants, grid_points=problem.full_grid.size,
                         s_dob_max_db=None if problem.ev.sdob is None else problem.ev.sdob.max_db,
                         margin=problem.spec.margin, time_s=time.perf_counter() - t0)


def _polish(problem: StructureProblem, records: list[StructureRecord], best: JointDesign | None, polish: int,
            n_starts: int, floor_hz: float) -> tuple[list[StructureRecord], JointDesign | None]:
    """Re-optimise the ``polish`` best optimised structures (stable order: by value, then search order)."""
    opt = sorted((r for r in records if r.status == "optimised" and np.isfinite(r.objective)),
                 key=lambda r: -r.objective)[:polish]
    done = {}
    for r in opt:
        d = problem.optimise(r.structure, ipopt=False, n_starts=n_starts, sweeps=2)
        done[r.structure] = d
        if d.q_cutoff_hz >= floor_hz and (best is None or d.objective > best.objective):
            best = d
    out = [replace(r, objective=max(r.objective, done[r.structure].objective),
                   q_cutoff_hz=done[r.structure].q_cutoff_hz if done[r.structure].objective > r.objective
                   else r.q_cutoff_hz) if r.structure in done else r for r in records]
    return out, best


def _close(problem: StructureProblem, records: list[StructureRecord], best: JointDesign | None, floor_hz: float,
           polish_starts: int) -> tuple[list[StructureRecord], JointDesign | None]:
    """Optimise every open structure whose bound exceeds the best ``J`` (in decreasing bound; the closing pass).

    Each one is warm-started from the best parameters found for its notch set (or the eq. 3.25 fit), improved
    by one sweep of the coordinate search on the screening points (every fourth point of each plant and its
    resonance peaks, :func:`_screen`), and its value is the exact ladder cutoff on the whole grid (a cutoff
    meeting both limits at every point). A structure that beats the best design is re-optimised with
    ``polish_starts`` starts on the whole grid and its design refined
    (:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.design`). Structures whose bound falls
    to the best ``J`` meanwhile are pruned.
    """
    todo = sorted((n for n, r in enumerate(records) if r.status == "open"), key=lambda n: (-records[n].bound, n))
    if not todo:
        return records, best
    ev, screen = problem.ev, _screen(problem)
    sp = problem.spec
    warm: dict[tuple[int, ...], tuple[float, np.ndarray]] = {}
    out = list(records)
    for n in todo:
        r = out[n]
        st = r.structure
        inc = best.objective if best is not None else -np.inf
        if r.bound <= inc + 1e-9:
            out[n] = replace(r, status="pruned")
            continue
        known = problem.result_params(st)
        if known is None:
            known = warm.get(tuple(st.modes), (0.0, None))[1]
        p0 = known.copy() if known is not None else ev.params(x=np.minimum(ev.x_start, sp.x_max))[0]
        p = coordinate_search(screen, st, p0, sp.x_max, 1)[0] if st.modes else p0
        _, fc, j, _, _ = ev.evaluate(st, p[None])
        if tuple(st.modes) not in warm or j[0] > warm[tuple(st.modes)][0]:
            warm[tuple(st.modes)] = (float(j[0]), p.copy())
        if fc[0] >= floor_hz and (best is None or j[0] > best.objective):
            d = ev.design(st, p, f"{problem.label}: {st.describe(problem.cands)}",
                          "coordinate search on the screening points, value on the whole grid")
            d2 = problem.optimise(st, ipopt=False, n_starts=polish_starts, sweeps=2)
            best = d2 if d2.objective > d.objective else d
            j, fc = [best.objective], [best.q_cutoff_hz]
        out[n] = replace(r, status="optimised", objective=float(j[0]), q_cutoff_hz=float(fc[0]), closing=True)
    return out, best


def _screen(problem: StructureProblem) -> StructureEvaluator:
    """The search's evaluator on its screening points (every fourth point per plant and its resonance peaks)."""
    ev = problem.ev
    grid = subset_grid(ev.grid, problem.bounds.points(4), " (screening points)")
    return StructureEvaluator(grid, ev.cands, ev.spec, ev.tune_centre, ev.tune_zeta, ev.x_start, ev.label,
                              None if ev.sdob is None else ev.sdob.max_db)
