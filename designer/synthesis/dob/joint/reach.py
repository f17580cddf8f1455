"""Can any design of the deployed DOB's search reach a target cutoff? A proof per structure, or its open boxes.

:func:`cutoff_reachable` takes every structure (notch subset, delay, Q family)
of the search with its small-gain bound over its whole box: a bound below the
target excludes it at once; every other one goes to the branch and bound in
its continuous parameters (:meth:`~designer.synthesis.dob.joint.refute.BoxRefuter.refute`),
which proves within a budget of sub-boxes (pooled over the structures and
spent best first across them, so that the largest bound falls first) that
no design of the box meets
both limits (``|Q Delta_bar| <= 1 - margin`` and ``|S_DOB| <= s_max`` on
every plant at every point of the bound grid) at any cutoff at or above the
target, or leaves it open with a valid bound of its cutoff. The limits of
the proof are those of the certificates (the ``|S_DOB|`` limit without the
search's guard): a structure refuted here has no certifiable design at or
above the target.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from designer.synthesis.dob.joint.refute import BoxRefuter, Refutation, structure_items
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import Structure

__all__ = ["Reachability", "cutoff_reachable"]


@dataclass(frozen=True, kw_only=True)
class Reachability:
    """Whether any design reaches a cutoff under both limits (:func:`cutoff_reachable`).

    Parameters
    ----------
    target_hz : float
        The cutoff asked for [Hz] (equivalent cutoff).
    by_small_gain, by_sdob : int
        Structures proved unable to reach it: by the small-gain bound alone
        (their whole box, or every sub-box of the branch and bound), and with
        ``|S_DOB|`` proofs for some sub-box.
    open_structures : tuple of Structure
        Structures not proved unable (the budget of sub-boxes was spent).
    bound_hz : float
        Largest cutoff bound over the structures proved unable (below ``target_hz``).
    open_bounds_hz : tuple of float
        Valid cutoff bound of each open structure [Hz] (over its sub-boxes left open).
    leaves : int
        Sub-boxes evaluated over all structures.
    max_leaves : int
        Budget of sub-boxes per structure (pooled over the structures).
    s_max_db : float or None
        ``|S_DOB|`` limit of the proofs [dB].
    refutations : tuple of Refutation
        The branch and bound of each structure that went to it.
    """

    target_hz: float
    by_small_gain: int
    by_sdob: int
    open_structures: tuple[Structure, ...]
    bound_hz: float
    open_bounds_hz: tuple[float, ...] = ()
    leaves: int = 0
    max_leaves: int = 0
    s_max_db: float | None = None
    refutations: tuple[Refutation, ...] = field(default=(), repr=False)

    @property
    def proved_impossible(self) -> bool:
        """No structure can reach the target."""
        return not self.open_structures

    @property
    def max_bound_hz(self) -> float:
        """Largest valid cutoff bound over every structure [Hz] (the target's when none is open)."""
        return float(max(self.open_bounds_hz)) if self.open_bounds_hz else self.bound_hz

    @property
    def binding(self) -> str:
        """The limit refuting the sub-boxes: ``"S_DOB"`` if any refutation needed its proof, else ``"small-gain"``."""
        return "S_DOB" if self.by_sdob or any(r.by_sdob for r in self.refutations) else "small-gain"


def cutoff_reachable(problem: StructureProblem, target_hz: float,
                     structures: Sequence[tuple[float, float, Structure]] | None = None,
                     s_max_db: float | None = None, max_leaves: int = 200) -> Reachability:
    """Prove, structure by structure, that no design reaches the equivalent cutoff ``target_hz`` (module doc).

    Parameters
    ----------
    problem : StructureProblem
        The search (its bounds and ``|S_DOB|`` limit).
    target_hz : float
        Equivalent cutoff [Hz].
    structures : sequence of (J_ub, f_c,ub, Structure), optional
        Structures with their small-gain bounds (default: all).
    s_max_db : float, optional
        ``|S_DOB|`` limit of the proofs [dB] (default: the search's).
    max_leaves : int
        Budget of sub-boxes per structure, pooled: the structures share ``max_leaves`` times their number,
        spent best first across them (the highest bound is split next).
    """
    items = list(structures) if structures is not None else structure_items(problem)
    sdob = problem.ev.sdob
    s_db = s_max_db if s_max_db is not None else (None if sdob is None else sdob.max_db)
    ref = BoxRefuter(problem.bounds, s_db)
    n_sg = n_sd = 0
    left, bounds, proved, jobs = [], [], [0.0], []
    for _, fub, st in items:
        if fub < target_hz:
            n_sg += 1
            proved.append(fub)
        else:
            jobs.append((st, fub))
    runs = ref.refute_all(jobs, target_hz, max_leaves=max_leaves * max(len(jobs), 1)) if jobs else []
    for r in runs:
        if r.refuted:
            n_sd += r.by_sdob > 0
            n_sg += r.by_sdob == 0
            proved.append(target_hz)
        else:
            left.append(r.structure)
            bounds.append(r.bound_hz)
    return Reachability(target_hz=float(target_hz), by_small_gain=n_sg, by_sdob=n_sd, open_structures=tuple(left),
                        bound_hz=float(max(proved)), open_bounds_hz=tuple(float(b) for b in bounds),
                        leaves=int(sum(r.leaves for r in runs)), max_leaves=int(max_leaves), s_max_db=s_db,
                        refutations=tuple(runs))

