"""Is a target cutoff within reach? The global feasibility search over the structures of the deployed DOB's search.

:func:`global_study` is the side study's measured answer (not a proof) next
to the branch and bound of :mod:`~designer.synthesis.dob.joint.reach`:

1. every structure whose whole-box small-gain bound reaches the target
   (the others are excluded by it) gets a short run of
   :func:`~designer.synthesis.dob.joint.feasibility.global_feasibility` at
   the target (a fifth of the generations, a small population, two
   rounds of the point exchange), seeded with the given starts (the
   deployed design, the other notches off);
2. the ``global_structures`` with the smallest violation get the full run
   (seeded also with their screening point) and, when it finds no design
   at the target, the bisection below it;
3. the design of the largest feasible cutoff found is rebuilt on the
   search grid (:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.design`)
   and certified on the ``verify_factor`` x grid
   (:func:`~designer.synthesis.dob.joint.certify.certify_design`).

Every run uses the same seed, so each structure's result is a deterministic
function of the problem, whatever the others give.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from designer.synthesis.dob.joint.certify import DesignCertificate, certify_design
from designer.synthesis.dob.joint.feasibility import GlobalResult, global_feasibility
from designer.synthesis.dob.joint.refute import structure_items
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import DobJointSpec, JointDesign

__all__ = ["GlobalStudy", "global_study", "design_params"]

_SCREEN_POPSIZE = 6
_SCREEN_ROUNDS = 2
_FULL_POPSIZE = 10
_FULL_ROUNDS = 4


@dataclass(frozen=True, kw_only=True)
class GlobalStudy:
    """What the global search found (:func:`global_study`).

    Parameters
    ----------
    target_hz : float
        Equivalent cutoff asked for [Hz].
    excluded : int
        Structures whose whole-box small-gain bound is below the target (not searched).
    screened : tuple of GlobalResult
        The short run of every other structure (in decreasing bound).
    searched : tuple of GlobalResult
        The full runs (in increasing screening violation).
    best : JointDesign or None
        The design of the largest feasible cutoff found by the full runs (its exact cutoff on the search grid).
    certificate : DesignCertificate or None
        Its small-gain certificate per case on the dense grid.
    time_s : float
        Wall time [s].
    s_dob_peak_db : float or None
        Largest ``|S_DOB|`` of ``best`` over the cases on the dense grid [dB] (set by the caller).
    loop_stable : int or None
        Cases whose closed loop with ``best`` and its PD (``[loop]`` limits on every case) is stable
        (set by the caller; ``None``: no PD meets the limits, or not checked).
    loop_total : int or None
        Cases of that check.
    loop_note : str
        Why the loop was not checked, or the PD's crossover.
    """

    target_hz: float
    excluded: int
    screened: tuple[GlobalResult, ...]
    searched: tuple[GlobalResult, ...]
    best: JointDesign | None
    certificate: DesignCertificate | None
    time_s: float
    s_dob_peak_db: float | None = None
    loop_stable: int | None = None
    loop_total: int | None = None
    loop_note: str = ""

    @property
    def reached(self) -> bool:
        """Some structure has a design meeting both limits at the target on the search grid."""
        return any(r.reached for r in self.screened + self.searched)

    @property
    def best_violation(self) -> float:
        """Smallest violation at the target over every run."""
        return float(min((r.violation for r in self.screened + self.searched), default=np.inf))


def design_params(problem: StructureProblem, design: JointDesign) -> np.ndarray:
    """Parameters (3, C) of ``design`` in the search's form (the candidates it does not notch off).

    Parameters
    ----------
    problem : StructureProblem
        The search (its candidates).
    design : JointDesign
        A design of the same candidates.
    """
    ev = problem.ev
    p = ev.params()[0]
    for i, n in zip(design.structure.modes, design.notches):
        p[0, i], p[1, i], p[2, i] = n.x, n.zeta, n.f_hz / ev.f_mode[i]
    return p


def global_study(problem: StructureProblem, spec: DobJointSpec, target_hz: float, starts: Sequence[np.ndarray],
                 cases: Sequence[tuple[str, object]], k0: float, ts_s: float) -> GlobalStudy:
    """Screen every structure that its bound leaves, search the best in full, certify the best design (module doc).

    Parameters
    ----------
    problem : StructureProblem
        The deployed DOB's search (grid of the plant set, ``|S_DOB|`` limit with its guard).
    spec : DobJointSpec
        ``global_structures``, ``global_seed``, ``global_maxiter``, ``global_bisect_steps`` and the certificate grid.
    target_hz : float
        Equivalent cutoff [Hz].
    starts : sequence of numpy.ndarray
        Parameters (3, C) seeding every population.
    cases : sequence of (str, DiscretePlant)
        The plant set of the certificate.
    k0 : float
        Nominal gain ``K0``.
    ts_s : float
        Sample time [s].
    """
    t0 = time.perf_counter()
    ev = problem.ev
    items = structure_items(problem)
    jobs = [(fub, st) for _, fub, st in items if fub >= target_hz and st.modes]
    jobs = [st for _, st in sorted(jobs, key=lambda t: -t[0])]
    starts = [np.asarray(s, float) for s in starts]
    screen = global_feasibility(ev, jobs, target_hz, spec.global_seed, starts, max(1, spec.global_maxiter // 5),
                                _SCREEN_POPSIZE, _SCREEN_ROUNDS)
    order = sorted(range(len(screen)), key=lambda n: (screen[n].violation, -screen[n].feasible_hz, n))
    full = []
    for n in order[:spec.global_structures]:
        r = screen[n]
        full += global_feasibility(ev, [r.structure], target_hz, spec.global_seed,
                                   starts + [np.asarray(r.params), np.asarray(r.feasible_params)],
                                   spec.global_maxiter, _FULL_POPSIZE, _FULL_ROUNDS, spec.global_bisect_steps)
    best, cert = None, None
    live = [r for r in full if r.feasible_hz > 0]
    if live:
        r = max(live, key=lambda r: r.feasible_hz)
        best = ev.design(r.structure, np.asarray(r.feasible_params),
                         f"global search: {r.structure.describe(problem.cands)}", "differential evolution")
        cert = certify_design(best, cases, k0, ts_s, spec)
    return GlobalStudy(target_hz=float(target_hz), excluded=len(items) - len(jobs), screened=tuple(screen),
                       searched=tuple(full), best=best, certificate=cert, time_s=time.perf_counter() - t0)
