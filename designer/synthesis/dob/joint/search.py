"""Joint optimisation of the DOB shaping structure and the Q filter (report 3.3.2, eq. 3.19-3.27).

The report fixes the structure by hand (three notches, one Q family, two
delay steps) and fits coefficients. Here the structure is a decision variable
too. A **structure** is ``(S, m, family)``: the subset ``S`` of candidate
plant modes that get a notch (eq. 3.22), the delay ``m`` added to the nominal
model (eq. 3.27) and the Q family (:data:`~designer.synthesis.dob.controller.Q_FAMILIES`).
For each structure the continuous parameters (every notch's coefficient
``x_i`` and optionally its centre and numerator damping) and the cutoff solve

    max  J = ln(f_c / 1 kHz) - c_notch |S| - c_delay m - c_phase lag_deg(G_s, f_ref)
    s.t. |Q(f_c, e^{j w_k})| |Delta_bar_k| <= 1 - margin  at every grid point k of every plant   (eq. 3.20)

(``f_c`` is the equivalent cutoff of :mod:`~designer.synthesis.dob.joint.qfamily`,
``1/(2 pi tau)`` for the report's family). The costs price what a notch
brings besides a higher cutoff: its order and its phase lag below the cutoff
(which the delay ``m`` has to absorb).

Discrete part, by branch and bound over every structure with ``|S| <=
max_notches``: for each structure an upper bound ``J_ub`` holds for **every**
parameter value in the box (:mod:`~designer.synthesis.dob.joint.bounds`:
the notches' response envelope gives a pointwise lower bound on
``|Delta_bar|``, hence an upper bound on the cutoff by the closed form; the
envelope is exact at the box corners in ``x`` and ``zeta`` by monotonicity
and sampled finely enough in the centre, with a safety widening, see
:func:`~designer.synthesis.dob.joint.evaluate.notch_range`).
For each number of notches the structures are taken in decreasing ``J_ub``
and optimised until the next bound is below the best value found; the rest
are pruned, with their bound on record. So every structure is either
optimised or proved not to beat the incumbent of its notch count (which also
gives the trade-off curve of cutoff against the number of notches).

Continuous part, per structure: starts (the eq. 3.25 magnitude fit, the
report's coefficients where the structure contains the report's modes, the
best nested structure, generic wide starts when polishing), a coordinate
search on the exact closed-form cutoff (vectorised over a batch, evaluated
on a growing set of points and re-checked on the whole grid), then IPOPT
(:class:`~designer.synthesis.dob.joint.nlp.StructureNlp`) with the exchange
method (both in :mod:`~designer.synthesis.dob.joint.local`): solve on a
working set of local maxima of ``|Q Delta|``, add the points the full grid
finds violated, re-solve. In the robust search the
structures are screened by the coordinate search alone and the best ones
(with the best of each notch count) are then re-optimised with every start
and IPOPT. The design's cutoff is always the closed form on the full grid,
so every returned design meets its bound on the whole design grid; it is
re-checked with the actual discrete filters on a grid ten times denser by
:func:`~designer.synthesis.dob.joint.certify.certify_design`. The continuous
problem is not convex (the robust one is strongly multimodal), so the
per-structure optimum is local; the result of a structure is the best of its
starts and solves, hence never worse than a start (in particular never worse
than the report's three-notch design, which is also kept as a fallback:
:meth:`StructureProblem.reference_design`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike

from designer.synthesis.dob.joint.bounds import StructureBounds
from designer.synthesis.dob.joint.evaluate import DesignGrid, delta_abs, notch_response
from designer.synthesis.dob.joint.evaluator import StructureEvaluator
from designer.synthesis.dob.joint.local import ExchangeMethod, coordinate_search
from designer.synthesis.dob.joint.nlp import F_REF_HZ
from designer.synthesis.dob.joint.qfamily import max_tau_cutoff, q_family
from designer.synthesis.dob.joint.spec import (
    Candidate,
    DobJointSpec,
    JointDesign,
    SearchResult,
    Structure,
    StructureRecord,
)
from designer.synthesis.dob.notch import Notch

__all__ = ["StructureProblem", "fixed_design"]


class StructureProblem:
    """One structure search on one pooled grid (nominal: one plant; robust: the plant set).

    Holds the design-independent data (:class:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator`),
    the bounds of the branch and bound (:class:`~designer.synthesis.dob.joint.bounds.StructureBounds`)
    and the IPOPT problem (:class:`~designer.synthesis.dob.joint.local.ExchangeMethod`, built once,
    re-solved with new bounds and parameters for every structure), and remembers
    the best parameters found per structure (starts of later optimisations).

    Parameters
    ----------
    grid : DesignGrid
        Pooled design grid (:func:`~designer.synthesis.dob.joint.evaluate.design_grid`).
    candidates : sequence of Candidate
        Candidate modes.
    spec : DobJointSpec
        Search settings.
    tune_centre, tune_zeta : bool
        Which notch parameters besides ``x_i`` are variables.
    n_working : int
        Working-set size of the NLP.
    x_start : array_like, optional
        Start ``x_i`` per candidate (e.g. the eq. 3.25 fit); default 0.1.
    label : str
        ``"nominal"`` or ``"robust"``.
    bound_stride : int, optional
        Point stride of the bounds (default ``spec.bound_point_stride``).
    s_dob_max_db : float, optional
        Limit on the DOB's own sensitivity at every grid point [dB]
        (:class:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator`); none: the small-gain bound alone.
    """

    def __init__(self, grid: DesignGrid, candidates: Sequence[Candidate], spec: DobJointSpec,
                 tune_centre: bool = False, tune_zeta: bool = False, n_working: int = 160,
                 x_start: ArrayLike | None = None, label: str = "nominal", bound_stride: int | None = None,
                 s_dob_max_db: float | None = None) -> None:
        self.ev = StructureEvaluator(grid, candidates, spec, tune_centre, tune_zeta, x_start, label, s_dob_max_db)
        self.bounds = StructureBounds(self.ev, spec.bound_point_stride if bound_stride is None else bound_stride)
        self.exchange = ExchangeMethod(self.ev, n_working)
        self.spec, self.label, self.cands = spec, label, self.ev.cands
        self._found: dict[tuple, tuple[float, np.ndarray]] = {}
        self._seen: dict[tuple, np.ndarray] = {}

    @property
    def full_grid(self) -> DesignGrid:
        """The design grid as given (every point)."""
        return self.ev.full_grid

    @property
    def grid(self) -> DesignGrid:
        """The live points of the design grid (those some design of the box can make binding)."""
        return self.ev.grid

    @property
    def n_nlp(self) -> int:
        """IPOPT solves so far."""
        return self.exchange.n_solves

    def _starts(self, st: Structure, cap: float, n_starts: int) -> tuple[list[tuple[np.ndarray, str]], bool]:
        """Start parameters of one structure and whether it is the report's structure."""
        ev = self.ev
        starts = [(ev.params(x=np.minimum(ev.x_start, cap))[0], "start (eq. 3.25 fit)")]
        ref = self.reference_params()
        is_ref = ref is not None and tuple(ref[1]) == tuple(st.modes)
        if ref is not None and set(ref[1]) <= set(st.modes):
            pr = starts[0][0].copy()
            pr[0, list(ref[1])] = np.minimum(ref[0][0, 0, list(ref[1])], cap)
            starts.append((pr, "start (the report's x)"))
        same = self._found.get((tuple(st.modes), cap))
        if same is not None and (st, cap) not in self._seen:
            starts.append((same[1].copy(), "start (best of these notches, another delay or family)"))
        nested = [(j, pp) for (modes, c), (j, pp) in self._found.items()
                  if c == cap and set(modes) < set(st.modes)]
        if nested:
            starts.append((max(nested, key=lambda t: t[0])[1].copy(), "start (best nested structure)"))
        if (st, cap) in self._seen:
            starts.append((self._seen[(st, cap)].copy(), "start (earlier result of this structure)"))
        if n_starts >= 3:
            x = ev.zeta.copy()
            x[list(st.modes)] = min(0.3, cap)
            starts.append((ev.params(x=np.maximum(x, ev.zeta))[0], "start (x = 0.3)"))
            z = np.minimum(4 * ev.zeta, self.spec.zeta_max) if ev.tune_zeta else ev.zeta
            x = ev.zeta.copy()
            x[list(st.modes)] = min(0.6, cap)
            starts.append((ev.params(x=np.maximum(x, z), z=z)[0], "start (wide, shallow)"))
        return starts, is_ref

    def optimise(self, st: Structure, cap: float | None = None, label: str | None = None, ipopt: bool = True,
                 n_starts: int | None = None, sweeps: int | None = None) -> JointDesign:
        """Best parameters and cutoff of one structure (starts, coordinate search, IPOPT; module doc).

        Parameters
        ----------
        st : Structure
            The structure.
        cap : float, optional
            Largest notch coefficient (trade-off curve); default ``x_max``.
        label : str, optional
            Name of the design.
        ipopt : bool
            Refine the coordinate-search results by IPOPT (``False``: the
            coordinate search only, the screening of the robust search).
        n_starts : int, optional
            Starts refined by the coordinate search (default ``spec.starts``,
            1 without IPOPT); from 3 on, two generic starts (``x = 0.3`` and
            wide, shallow notches) join the list.
        sweeps : int, optional
            Sweeps of the coordinate search (default ``spec.coord_sweeps``).
        """
        ev = self.ev
        cap = self.spec.x_max if cap is None else float(cap)
        label = label or f"{self.label}: {st.describe(self.cands)}"
        n_starts = (self.spec.starts if ipopt else 1) if n_starts is None else int(n_starts)
        starts, is_ref = self._starts(st, cap, n_starts)
        if not st.modes:
            return ev.design(st, starts[0][0], label, "closed form (no continuous variable)")
        cand = [(ev.evaluate(st, s[None])[2][0], s, how) for s, how in starts]
        # the best start, then the fit start (a different basin), then the rest by value
        ranked = sorted(cand[1:], key=lambda c: -c[0])
        if ranked and ranked[0][0] > cand[0][0]:
            ranked = [ranked[0], cand[0]] + ranked[1:]
        else:
            ranked = [cand[0]] + ranked
        coords = []
        for j0, s0, _ in ranked[:n_starts]:
            pc, jc = coordinate_search(ev, st, s0, cap, sweeps)
            coords.append((jc, pc, "coordinate search"))
        cand += coords
        nlp_starts = [c[1] for c in sorted(coords, key=lambda c: -c[0])][:3] + ([starts[1][0]] if is_ref else [])
        if not ipopt:
            nlp_starts = []
        total_it, info = 0, {}
        for s in nlp_starts:
            r = self.exchange.solve(st, s, cap)
            total_it += r.iterations
            how = f"IPOPT, exchange method ({r.rounds} round{'s' if r.rounds != 1 else ''})"
            cand.append((r.objective, r.params, how))
            if how not in info or r.objective > info[how][0]:
                info[how] = (r.objective, r.status, r.rounds, r.working_points)
        j, p, how = max(cand, key=lambda c: c[0])
        _, status, rounds, nws = info.get(how, (0, "-", 0, 0))
        key = (tuple(st.modes), cap)
        if key not in self._found or j > self._found[key][0]:
            self._found[key] = (j, p.copy())
        self._seen[(st, cap)] = p.copy()
        return ev.design(st, p, label, how, status, total_it, rounds, nws)

    def result_params(self, st: Structure, cap: float | None = None) -> np.ndarray | None:
        """Parameters (3, C) of the latest optimisation of ``st`` (None if it was never optimised).

        Parameters
        ----------
        st : Structure
            The structure.
        cap : float, optional
            Largest notch coefficient of that optimisation (default ``x_max``).
        """
        p = self._seen.get((st, self.spec.x_max if cap is None else float(cap)))
        return None if p is None else p.copy()

    def nested_params(self, modes: Sequence[int], cap: float | None = None) -> list[np.ndarray]:
        """Best parameters (3, C) found so far for ``modes`` and for each notch set nested in it (best first).

        Parameters
        ----------
        modes : sequence of int
            The notch set.
        cap : float, optional
            Largest notch coefficient of those optimisations (default ``x_max``).
        """
        cap = self.spec.x_max if cap is None else float(cap)
        found = [(j, k, p) for k, ((m, c), (j, p)) in enumerate(self._found.items())
                 if c == cap and set(m) <= set(modes)]
        return [p.copy() for _, _, p in sorted(found, key=lambda t: (-t[0], t[1]))]

    def reference_params(self) -> tuple[np.ndarray, tuple[int, ...]] | None:
        """The report's fixed design on the candidates: ``(params (1, 3, C), modes)`` or ``None``."""
        ev, sp = self.ev, self.spec
        idx = []
        for f in sp.reference_modes_hz:
            k = np.flatnonzero(np.abs(ev.f_mode - f) <= 1e-6 * f)
            if k.size == 0:
                return None
            idx.append(int(k[0]))
        x = ev.zeta.copy()
        x[idx] = sp.reference_x
        return ev.params(x=x), tuple(sorted(idx))

    def reference_design(self) -> JointDesign | None:
        """The report's design (reference modes and ``x``, ``reference_delay_steps``, binomial3) on the full grid."""
        ref = self.reference_params()
        if ref is None:
            return None
        st = Structure(ref[1], self.spec.reference_delay_steps, "binomial3")
        p = ref[0][0]
        f_mode = self.ev.f_mode
        notches = tuple(Notch(float(f_mode[i]), float(p[1, i]), float(p[0, i])) for i in st.modes)
        d = fixed_design(self.full_grid, notches, st.delay, st.family, self.spec,
                         f"{self.label}: the report's three notches")
        return replace(d, structure=st, method="fixed (the report's x)")

    def _bound(self, st: Structure, jub: float, fub: float, incumbent: JointDesign | None) -> tuple[float, float]:
        """The bound of ``st``, refined by cutting each notch's ``x`` range while it exceeds the incumbent."""
        if incumbent is not None and jub > incumbent.objective + 1e-9 and st.modes:
            for splits in self.spec.bound_splits:
                jr, fr = self.bounds.refined(st, splits)
                jub, fub = min(jub, jr), min(fub, fr)
                if jub <= incumbent.objective + 1e-9:
                    break
        return jub, fub

    def _polish(self, records: list[StructureRecord], per_count: list[JointDesign | None], polish: int
                ) -> tuple[list[StructureRecord], list[JointDesign | None]]:
        """Re-optimise the ``polish`` best structures and the best of each notch count with every start and IPOPT."""
        opt = sorted((r for r in records if r.status == "optimised"), key=lambda r: -r.objective)
        # in order of first appearance (a set's order would follow the hash seed)
        again = list(dict.fromkeys([r.structure for r in opt[:polish]]
                                   + [d.structure for d in per_count if d is not None]))
        done = {}
        for st in again:
            if st.modes:
                done[st] = self.optimise(st, ipopt=True, n_starts=self.spec.polish_starts)
        records = [replace(r, objective=done[r.structure].objective, q_cutoff_hz=done[r.structure].q_cutoff_hz)
                   if r.structure in done else r for r in records]
        per_count = list(per_count)
        for k, d in enumerate(per_count):
            better = [e for st, e in done.items() if len(st.modes) == k]
            if d is not None and better:
                per_count[k] = max(better + [d], key=lambda e: e.objective)
        return records, per_count

    def search(self, ipopt: bool = True, polish: int = 0) -> SearchResult:
        """Branch and bound over every structure (module doc).

        Parameters
        ----------
        ipopt : bool
            Optimise every structure with IPOPT (``False``: coordinate search
            only, then IPOPT for the best structures, see ``polish``).
        polish : int
            After the search, this many best structures (and the best of each
            notch count) are re-optimised with every start and IPOPT.
        """
        t0 = time.perf_counter()
        sp = self.spec
        n = len(self.cands)
        per_count, records = [], []
        for k in range(min(sp.max_notches, n) + 1):
            items = []
            for modes in combinations(range(n), k):
                jub, fub = self.bounds.structure_bound(modes, sp.q_families, sp.delays)
                items += [(float(jub[a, i]), float(fub[a, i]), Structure(modes, m, fam))
                          for a, fam in enumerate(sp.q_families) for i, m in enumerate(sp.delays)]
            items.sort(key=lambda t: -t[0])
            best_k = None
            for jub, fub, st in items:
                jub, fub = self._bound(st, jub, fub, best_k)
                if best_k is not None and jub <= best_k.objective + 1e-9:
                    records.append(StructureRecord(structure=st, bound=jub, cutoff_bound_hz=fub, status="pruned"))
                    continue
                d = self.optimise(st, ipopt=ipopt)
                records.append(StructureRecord(structure=st, bound=jub, cutoff_bound_hz=fub, status="optimised",
                                               objective=d.objective, q_cutoff_hz=d.q_cutoff_hz))
                if best_k is None or d.objective > best_k.objective:
                    best_k = d
            per_count.append(best_k)
        if polish or not ipopt:
            records, per_count = self._polish(records, per_count, polish)
        ref = self.reference_design()
        pool = [d for d in per_count if d is not None] + ([ref] if ref is not None else [])
        best = max(pool, key=lambda d: d.objective)
        return SearchResult(label=self.label, best=best, per_count=tuple(per_count), records=tuple(records),
                            reference=ref, candidates=self.cands, n_plants=self.grid.n_plants,
                            grid_points=self.full_grid.size, live_points=self.grid.size, margin=sp.margin,
                            n_nlp=self.n_nlp, time_s=time.perf_counter() - t0)

    def width_curve(self, st: Structure, caps: Sequence[float], ipopt: bool = True) -> tuple[JointDesign, ...]:
        """The structure re-optimised with ``x_i <= cap`` for each cap (trade-off against notch width).

        Parameters
        ----------
        st : Structure
            The structure.
        caps : sequence of float
            Largest notch coefficients.
        ipopt : bool
            Refine by IPOPT (``False``: the coordinate search only).
        """
        return tuple(self.optimise(st, cap, f"{self.label}: x <= {cap:g}", ipopt=ipopt) for cap in caps)


def fixed_design(grid: DesignGrid, notches: Sequence[Notch], delay: int, family: str, spec: DobJointSpec,
                 label: str, margin: float | None = None) -> JointDesign:
    """Largest cutoff of a fixed structure and fixed notches on ``grid`` (closed form; the table reproduction).

    Parameters
    ----------
    grid : DesignGrid
        Grid (resolving every resonance, or a plain log grid).
    notches : sequence of Notch
        Fixed notches (any centres).
    delay : int
        Added delay ``m``.
    family : str
        Q family.
    spec : DobJointSpec
        Costs and search range.
    label : str
        Name.
    margin : float, optional
        Margin (default ``spec.margin``).
    """
    fam = q_family(family)
    bound = 1.0 - (spec.margin if margin is None else margin)
    f_max = spec.cutoff_max_hz or 0.9 * 0.5 / grid.ts_s
    notches = tuple(notches)
    if notches:
        gs = notch_response(grid.theta, [n.f_hz for n in notches], [n.zeta for n in notches], [n.x for n in notches],
                            grid.ts_s)
        lag = -np.degrees(np.angle(notch_response(np.array([2 * np.pi * spec.phase_ref_hz * grid.ts_s]),
                                                  [n.f_hz for n in notches], [n.zeta for n in notches],
                                                  [n.x for n in notches], grid.ts_s)[0, 0]))
    else:
        gs, lag = np.ones((1, grid.size), complex), 0.0
    d = delta_abs(grid, gs, delay)[0]
    ft = float(max_tau_cutoff(grid.w_rad_s, d, fam, bound, f_max / fam.kappa)[0])
    qd = np.sqrt(fam.mag2((grid.w_rad_s / (2 * np.pi * ft)) ** 2)) * d
    k = int(np.argmax(qd))
    fc = fam.kappa * ft
    j = (np.log(fc / F_REF_HZ) - spec.notch_cost * len(notches) - spec.delay_cost * delay
         - spec.phase_cost_per_deg * lag)
    return JointDesign(label=label, structure=None, notches=notches, family=family, delay_steps=int(delay),
                       tau_cutoff_hz=ft, q_cutoff_hz=fc, objective=float(j), phase_lag_deg=float(lag),
                       binding_f_hz=float(grid.f_hz[k]), design_peak=float(qd[k]), n_plants=grid.n_plants,
                       method="fixed (closed form on the grid)")
