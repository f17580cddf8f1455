"""The deployed DOB in the ``dob`` report section: the joint robust optimum, its proof state and certificates.

Reads the :class:`~designer.synthesis.dob.result.JointDeployment` of a
:class:`~designer.synthesis.dob.result.DobDesign` (``deploy = "joint"``): the
words and tables of the search (structure, cutoff, binding limit, how many
structures were optimised, pruned by their bound, left open, the bound of
``J`` over the rest, the global step at a target cutoff, the target-cutoff
question), the per-case margins and
certificates (role ``"deployed"``), and the summary keys.
"""

from __future__ import annotations

import numpy as np

from designer.analysis.instability import DobDiagnoses
from designer.report.blocks import Certificate, Table, Text
from designer.synthesis.dob.pd import LoopSpec
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.dob.result import DobDesign, JointDeployment
from designer.synthesis.dob.roles import CUTOFF_STEP, ConstraintRole, binding_role

__all__ = ["deployed_text", "deployed_tables", "deployed_certificates", "deployed_summary", "deployed_headline",
           "deployed_reach_table"]

_TOL_DB = 1e-6


def _describe(j: JointDeployment) -> str:
    d = j.design
    return d.structure.describe(j.candidates) if d.structure is not None else d.label


def _notches(j: JointDeployment) -> str:
    return "; ".join(f"{n.f_hz:.0f} Hz / zeta {n.zeta:.4f} / x {n.x:.4f}" for n in j.design.notches) or "none"


def _role_dict(r: ConstraintRole) -> dict:
    return {"name": r.name, "key": r.key, "grid": r.grid, "value": r.value, "limit": r.limit,
            "slack": r.slack, "active": r.active, "case_id": r.case_id,
            "f_hz": float(r.f_hz) if np.isfinite(r.f_hz) else None, "violated_above": r.violated_above}


def _binding_text(j: JointDeployment) -> str:
    """Which limit sets the cutoff (computed, with its case and frequency), and the PD's tightest limit."""
    b = binding_role(j.roles)
    head = (f"The cutoff is set by {b.text()} (a cutoff {100 * CUTOFF_STEP:g} % higher violates it)" if b is not None
            else "No DOB limit is active at the cutoff (it is the search's largest cutoff)")
    rest = "; ".join(r.text() for r in j.roles if r is not b)
    lp = min(j.loop_roles, key=lambda r: r.slack) if j.loop_roles else None
    loop = f" Tightest [loop] limit of its PD: {lp.text()}." if lp is not None else ""
    return f"{head}; the others: {rest}.{loop}"


def _open_text(j: JointDeployment) -> str:
    """Exactly what stays open: the structures neither optimised nor pruned, by notch count, with their bounds."""
    opt = j.optimum
    left = [r for r in opt.records if r.status == "open"]
    if not left:
        return ""
    by_k: dict[int, list] = {}
    for r in left:
        by_k.setdefault(len(r.structure.modes), []).append(r)
    parts = ", ".join(f"{len(v)} with {k} notch{'es' if k != 1 else ''} (bounds J <= {max(r.bound for r in v):.4f}, "
                      f"f_c <= {max(r.cutoff_bound_hz for r in v):.0f} Hz)" for k, v in sorted(by_k.items()))
    top = max(left, key=lambda r: r.bound)
    return (f" Open (neither optimised within the budget nor pruned by a bound): {parts}; the highest bound is "
            f"{top.structure.describe(j.candidates)}. Their bounds hold for every parameter value of each box but "
            f"are not tight (the notch envelopes over a box's centre and damping ranges), so the deployed design is "
            f"the best found, proven optimal only against the {opt.n_pruned} pruned structures.")


def _bound_text(d: DobDesign) -> str:
    """Where the highest bound binds (computed): the box's best case for its small-gain bound."""
    bb = _bound_binding(d)
    if bb is None or d.joint.optimum.bound_objective <= d.joint.design.objective + 1e-9:
        return ""
    return (f" The highest bound ({bb['structure']}: f_c <= {bb['cutoff_bound_hz']:.0f} Hz) is set at "
            f"{bb['f_hz']:.0f} Hz on case {bb['case']}, where |Delta_bar| >= {bb['delta_lower_bound']:.3f} for "
            f"every notch setting of the box; everywhere else the box lets each grid point take its own notch "
            f"parameters (a relaxation that no single design need attain).")


def _reach_text(j: JointDeployment) -> str:
    """The target-cutoff question: proved out of reach (by which limit), or the structures left open and bounds."""
    r = j.reach
    if r is None:
        return ""
    head = (f" Target cutoff {r.target_hz:g} Hz (branch and bound in each structure's notch parameters, "
            f"|Q Delta_bar| <= {1 - j.optimum.margin:g} and |S_DOB| <= {r.s_max_db:g} dB on every case; "
            f"{r.max_leaves} sub-boxes per structure pooled over the structures and spent on the highest bound "
            f"first, {r.leaves} evaluated): ")
    if r.proved_impossible:
        return head + (f"proved out of reach for every structure ({r.by_small_gain} by the small-gain bound alone, "
                       f"{r.by_sdob} with the |S_DOB| proof); the sub-boxes are refuted by the {r.binding} limit, "
                       f"so the deployed {j.design.q_cutoff_hz:.0f} Hz stands below a proven bound of "
                       f"{r.target_hz:g} Hz.")
    top = int(np.argmax(r.open_bounds_hz))
    return head + (f"not reached, and not proved out of reach: {r.by_small_gain} structures excluded by the small "
                   f"gain, {r.by_sdob} with the |S_DOB| proof, {len(r.open_structures)} left open when their budget "
                   f"was spent, with cutoff bounds up to {r.max_bound_hz:.0f} Hz "
                   f"({r.open_structures[top].describe(j.candidates)}); the refuted sub-boxes fall to the "
                   f"{r.binding} limit.")


def _reach_summary(j: JointDeployment) -> dict | None:
    """The ``dob.deployed.reach`` keys (JSON-safe; ``None`` when no target cutoff is asked)."""
    r = j.reach
    if r is None:
        return None
    return {"target_hz": r.target_hz, "proved_impossible": r.proved_impossible, "bound_hz": r.max_bound_hz,
            "open": len(r.open_structures), "binding": r.binding, "by_small_gain": r.by_small_gain,
            "by_sdob": r.by_sdob, "leaves": r.leaves, "max_leaves": r.max_leaves, "s_dob_max_db": r.s_max_db,
            "open_structures": [{"structure": st.describe(j.candidates), "cutoff_bound_hz": b}
                                for b, st in sorted(zip(r.open_bounds_hz, r.open_structures),
                                                    key=lambda t: -t[0])]}


def _budget_text(opt) -> str:
    """How the structures beyond the budget of optimisations were treated."""
    closing = sum(1 for r in opt.records if r.status == "optimised" and r.closing)
    if closing:
        return (f" ({closing} of the optimised ones beyond the budget of optimisations, by the closing pass: one "
                f"sweep of the coordinate search on the screening points, value on the whole grid)")
    return " when the budget of optimisations was spent" if opt.n_open else ""


def _global_text(j: JointDeployment) -> str:
    """What the global step after the branch and bound did (empty if it did not run)."""
    g = j.optimum.global_step
    if g is None:
        return ""
    reached = [r for r in g.runs if r.reached]
    how = (f"its design, certified at {j.design.q_cutoff_hz:.1f} Hz, is deployed" if j.optimum.deployed_by ==
           "global step" else "no design it found was certified at the target with a PD meeting [loop] and every "
                              "closed loop stable, so the branch and bound's design stays")
    found = (f"; {reached[0].structure.describe(j.candidates)} reached it in {reached[0].generations} generations "
             f"(v = {reached[0].violation:.4f}), raised by the coordinate search to {reached[0].cutoff_hz:.1f} Hz on "
             f"the search grid" if reached else "; none reached it")
    return (f"\n\nGlobal step (the branch and bound's certified cutoff is below {g.target_hz:g} Hz): differential "
            f"evolution of the normalised violation v of both limits at {g.target_hz:g} Hz (fixed seed, seeded with "
            f"the local optimum and the best designs of nested notch sets, stopped once v < -{g.slack:g} at "
            f"every point of the search grid) on {len(g.runs)} structure(s) chosen from the local optimum's notch "
            f"set and its supersets by one candidate (best seeds first){found}; {how}. Step {g.time_s:.1f} s.")


def _global_table(j: JointDeployment) -> Table | None:
    """The global step per structure searched (``None`` if it did not run)."""
    g = j.optimum.global_step
    if g is None:
        return None
    return Table(("structure", "v of the seeds", "best v", "generations", "designs evaluated", "f_c [Hz]",
                  "time [s]"),
                 tuple((r.structure.describe(j.candidates), r.seed_violation, r.violation, r.generations,
                        r.evaluations, r.cutoff_hz, r.time_s) for r in g.runs),
                 f"Deployed DOB search, global step at {g.target_hz:g} Hz (v <= 0: both limits hold at every point of "
                 f"the search grid; f_c: the design raised from it, search grid)")


def _global_summary(j: JointDeployment) -> dict | None:
    """The ``dob.deployed.global`` keys (``None`` if the step did not run).

    The work is given as generations and designs evaluated, not seconds: ``summary.json`` is the same bytes
    for the same problem (the step's wall time is in the report and the stage's in ``timings.json``).
    """
    g = j.optimum.global_step
    if g is None:
        return None
    by_step = j.optimum.deployed_by == "global step"
    return {"target_hz": g.target_hz, "deployed": by_step, "slack": g.slack,
            "cutoff_reached_hz": (j.design.q_cutoff_hz if by_step else max((r.cutoff_hz for r in g.runs), default=0.0)),
            "structures": [{"structure": r.structure.describe(j.candidates), "violation": r.violation,
                            "seed_violation": r.seed_violation, "generations": r.generations,
                            "evaluations": r.evaluations, "cutoff_hz": r.cutoff_hz}
                           for r in g.runs]}


def deployed_text(d: DobDesign, dspec: DobSpec, lspec: LoopSpec) -> Text:
    """The paragraph on the deployed DOB.

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    dspec : DobSpec
        The ``[dob]`` table.
    lspec : LoopSpec
        The ``[loop]`` limits.
    """
    j = d.joint
    des, opt = j.design, j.optimum
    lc = j.loop
    n_rec = len(opt.records)
    gap = (f"; the structures not pruned have bounds up to J = {opt.bound_objective:.4f}, so a better design may "
           f"exist within them" if opt.bound_objective > des.objective + 1e-9 else "")
    if opt.n_open == 0 and gap:
        gap = (f". Every structure is thus optimised or pruned: the deployed design is the best of the structures' "
               f"continuous optima, each of them local (coordinate search from warm starts; the problem is not "
               f"convex), not a proven global optimum: the optimised structures' box bounds reach J = "
               f"{opt.bound_objective:.4f} (they let every grid point take its own notch parameters within the box, "
               f"so they are valid but not tight)")
    reach = _reach_text(j)
    return Text(
        f"Deployed DOB (dob.deploy = \"joint\"): the joint structure / Q-filter optimum over all {opt.n_plants} "
        f"plant cases, with |Q Delta_bar| <= {1 - opt.margin:g} (eq. 3.20) and |S_DOB| <= {j.s_dob_max_db:g} dB "
        f"(the DOB's own sensitivity) at every point of the pooled grid ({opt.grid_points} points). Structure "
        f"{_describe(j)}; notches {_notches(j)}; equivalent cutoff {des.q_cutoff_hz:.1f} Hz "
        f"(1/(2 pi tau) = {des.tau_cutoff_hz:.1f} Hz), set by the {des.binding} limit; J = {des.objective:.4f}. "
        f"Branch and bound over {n_rec} structures: {opt.n_optimised} optimised, {opt.n_pruned} proved unable to "
        f"beat it by their bound (over each structure's whole box, on every grid point; the notch envelopes "
        f"behind it are sampled, the centre finer than the narrowest dip and x on a log lattice, widened, and "
        f"checked against random designs, not bounded by interval arithmetic), {opt.n_open} left "
        f"open{_budget_text(opt)}{gap}. Search {j.times_s.get('search_s', np.nan):.1f} s."
        f"{_open_text(j)}{_bound_text(d)}{reach} {_binding_text(j)}{_global_text(j)}"
        f"\n\nIts PD, designed with the [loop] limits on every case: crossover {j.pd.crossover_hz:.1f} Hz; "
        f"closed loop stable for {lc.n_stable}/{lc.n_total} cases (poles of closed_loop(plant, controller)); worst "
        f"case phase margin {min(c.margins.phase_margin_all_deg for c in lc.cases):.1f} deg, gain margin "
        f"{min(c.margins.gain_margin_db for c in lc.cases):.1f} dB, |S| "
        f"{max(c.margins.sensitivity_peak_db for c in lc.cases):.2f} dB, |S S_DOB| "
        f"{max(c.margins.output_sensitivity_peak_db for c in lc.cases):.2f} dB (limits "
        f"{lspec.phase_margin_min_deg:g} deg, {lspec.gain_margin_min_db:g} dB, {lspec.sensitivity_peak_max_db:g} "
        f"dB, {lspec.output_sensitivity_peak_max_db} dB). Certified on a grid {dspec.verify_factor}x denser with the "
        f"actual filters: max |Q Delta_bar| {j.small_gain.max_peak:.4f}, max |S_DOB| {max(j.s_dob_peak_db):.2f} dB. "
        f"The report's replica below (the eq. 3.25 fit and the nominal cutoff) is kept for the side-by-side; it is "
        f"not deployed.")


def deployed_tables(d: DobDesign) -> list[Table]:
    """The deployed design per case, and the best structures of the search.

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    """
    j = d.joint
    rows = tuple((c.case_id, f"{c.max_pole_radius:.7f}", c.stable, c.margins.crossover_hz,
                  c.margins.phase_margin_all_deg, c.margins.gain_margin_db, c.margins.sensitivity_peak_db,
                  c.margins.output_sensitivity_peak_db, sg.peak, sd)
                 for c, sg, sd in zip(j.loop.cases, j.small_gain.cases, j.s_dob_peak_db))
    out = [Table(("case", "pole radius", "stable", "crossover [Hz]", "PM [deg]", "GM [dB]", "|S| peak [dB]",
                  "|S S_DOB| peak [dB]", "|Q Delta| (10x grid)", "|S_DOB| (10x grid) [dB]"), rows,
                 "Deployed DOB per plant case (closed-loop poles, margins of its PD loop, dense-grid certificates)")]
    recs = sorted((r for r in j.optimum.records if r.status == "optimised"), key=lambda r: -r.objective)[:8]
    out.append(Table(("structure", "bound J_ub", "f_c bound [Hz]", "J", "f_c [Hz]"),
                     tuple((r.structure.describe(j.candidates), r.bound, r.cutoff_bound_hz, r.objective,
                            r.q_cutoff_hz) for r in recs),
                     "Deployed DOB search: the best optimised structures"))
    glob = _global_table(j)
    reach = deployed_reach_table(d)
    return out + [t for t in (glob, reach) if t is not None]


def deployed_certificates(d: DobDesign, dspec: DobSpec, lspec: LoopSpec, diagnoses: DobDiagnoses | None = None
                          ) -> list[Certificate]:
    """The deployed design's certificates (role ``"deployed"``) and the search's (role ``"study"``).

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    dspec : DobSpec
        The ``[dob]`` table.
    lspec : LoopSpec
        The ``[loop]`` limits.
    diagnoses : DobDiagnoses, optional
        Computed diagnoses of the unstable cases (pole, plant mode, small-gain peak).
    """
    diag = diagnoses if diagnoses is not None else DobDiagnoses()
    j = d.joint
    lc, sg = j.loop, j.small_gain
    cases = lc.cases
    osl = lspec.output_sensitivity_peak_max_db
    worst = {"PM": min(c.margins.phase_margin_all_deg for c in cases),
             "GM": min(c.margins.gain_margin_db for c in cases),
             "S": max(c.margins.sensitivity_peak_db for c in cases),
             "SO": max(c.margins.output_sensitivity_peak_db for c in cases)}
    margins_ok = (worst["PM"] >= lspec.phase_margin_min_deg and worst["GM"] >= lspec.gain_margin_min_db
                  and worst["S"] <= lspec.sensitivity_peak_max_db + 1e-9
                  and (osl is None or worst["SO"] <= osl + 1e-9)
                  and all(c.margins.n_crossovers == 1 or not lspec.single_crossover for c in cases))
    fails = [c.case_id for c in sg.cases if not c.passed]
    s_bad = [c.case_id for c, s in zip(sg.cases, j.s_dob_peak_db) if s > j.s_dob_max_db + _TOL_DB]
    opt = j.optimum
    return [
        Certificate(f"deployed DOB: small-gain bound on the {dspec.verify_factor}x grid, every plant",
                    not fails, f"{sg.cases_passed}/{len(sg.cases)}; max |Q Delta| = {sg.max_peak:.4f}",
                    f"all < 1 (designed <= {sg.bound:g})", ", ".join(fails)),
        Certificate(f"deployed DOB: |S_DOB| on the {dspec.verify_factor}x grid, every plant", not s_bad,
                    f"max {max(j.s_dob_peak_db):.3f} dB", f"<= {j.s_dob_max_db:g} dB", ", ".join(s_bad)),
        Certificate("deployed loop: closed-loop poles inside the unit circle, every plant", lc.n_stable == lc.n_total,
                    f"{lc.n_stable}/{lc.n_total} stable; max radius {max(c.max_pole_radius for c in cases):.7f}",
                    "all < 1", diag.why("deployed", lc)),
        Certificate("deployed loop: [loop] limits on every plant", margins_ok,
                    f"worst PM {worst['PM']:.1f} deg, GM {worst['GM']:.1f} dB, |S| {worst['S']:.2f} dB, "
                    f"|S S_DOB| {worst['SO']:.2f} dB",
                    f">= {lspec.phase_margin_min_deg:g} deg, >= {lspec.gain_margin_min_db:g} dB, <= "
                    f"{lspec.sensitivity_peak_max_db:g} dB, <= {osl} dB"),
        Certificate("deployed DOB search: every structure optimised or proved unable to beat it", opt.covered,
                    f"{opt.n_optimised} optimised, {opt.n_pruned} pruned, {opt.n_open} open of {len(opt.records)}",
                    "no open structure", f"bound of J over the rest: {opt.bound_objective:.4f} (deployed "
                                         f"{j.design.objective:.4f})", role="study"),
    ] + ([Certificate(f"deployed DOB: cutoff >= {j.reach.target_hz:g} Hz, or proved out of reach",
                      j.reach.proved_impossible, f"{j.design.q_cutoff_hz:.0f} Hz; {len(j.reach.open_structures)} "
                      f"structures not excluded (cutoff bound {j.reach.max_bound_hz:.0f} Hz)",
                      "reached, or every structure excluded", role="study")]
         if j.reach is not None else [])


def deployed_reach_table(d: DobDesign) -> Table | None:
    """The target-cutoff question per structure not excluded by its small-gain bound (``None`` if not asked).

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    """
    j = d.joint
    if j.reach is None or not j.reach.refutations:
        return None
    runs = sorted(j.reach.refutations, key=lambda r: (r.refuted, -r.bound_hz))[:12]
    return Table(("structure", "refuted", "cutoff bound [Hz]", "sub-boxes", "by small gain", "with |S_DOB|"),
                 tuple((r.structure.describe(j.candidates), r.refuted, r.bound_hz, r.leaves, r.by_small_gain,
                        r.by_sdob) for r in runs),
                 f"Target cutoff {j.reach.target_hz:g} Hz: branch and bound per structure (open ones first)")


def _bound_binding(d: DobDesign) -> dict | None:
    """Where the highest bound of the structures not pruned binds (structure, case, frequency), JSON-safe."""
    j = d.joint
    bb = j.optimum.bound_binding
    if bb is None:
        return None
    st, plant, f_hz, fc_ub, d_lb = bb
    ids = [c for c, _ in d.cases]
    return {"structure": st.describe(j.candidates), "case": ids[plant] if plant < len(ids) else str(plant),
            "f_hz": f_hz, "cutoff_bound_hz": fc_ub, "delta_lower_bound": d_lb}


def deployed_summary(d: DobDesign) -> dict:
    """The ``dob.deployed`` summary keys of the joint deployment (JSON-safe).

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    """
    j = d.joint
    des, opt = j.design, j.optimum
    return {"design": "joint", "structure": _describe(j), "q_family": des.family, "delay_added_samples":
            des.delay_steps, "notches": [{"f_hz": n.f_hz, "zeta": n.zeta, "x": n.x} for n in des.notches],
            "q_cutoff_hz": des.q_cutoff_hz, "tau_cutoff_hz": des.tau_cutoff_hz, "objective": des.objective,
            "binding": des.binding, "s_dob_max_db": j.s_dob_max_db, "search": {
                "optimised": opt.n_optimised, "pruned": opt.n_pruned, "open": opt.n_open,
                "closing": sum(1 for r in opt.records if r.status == "optimised" and r.closing),
                "bound_objective": opt.bound_objective, "covered": opt.covered,
                "bound_binding": _bound_binding(d),
                "open_structures": [{"structure": r.structure.describe(j.candidates), "bound": r.bound,
                                     "cutoff_bound_hz": r.cutoff_bound_hz}
                                    for r in sorted((r for r in opt.records if r.status == "open"),
                                                    key=lambda r: -r.bound)]},
            "reach": _reach_summary(j), "global": _global_summary(j),
            "pd_crossover_hz": j.pd.crossover_hz, "stable_cases": j.loop.n_stable, "total_cases": j.loop.n_total,
            "constraints": [_role_dict(r) for r in j.roles],
            "binding_constraint": (None if binding_role(j.roles) is None else
                                   _role_dict(binding_role(j.roles))),
            "loop_constraints": [_role_dict(r) for r in j.loop_roles],
            "small_gain_peak_10x": j.small_gain.max_peak, "s_dob_peak_10x_db": max(j.s_dob_peak_db),
            "cases": [{"case_id": c.case_id, "max_pole_radius": c.max_pole_radius,
                       "phase_margin_deg": c.margins.phase_margin_all_deg, "gain_margin_db": c.margins.gain_margin_db,
                       "sensitivity_peak_db": c.margins.sensitivity_peak_db,
                       "output_sensitivity_peak_db": c.margins.output_sensitivity_peak_db}
                      for c in j.loop.cases]}


def deployed_headline(d: DobDesign) -> str:
    """One line of the terminal summary on the deployed DOB.

    Parameters
    ----------
    d : DobDesign
        The design (``d.joint`` set).
    """
    j = d.joint
    return (f"dob: deployed joint optimum {_describe(j)}, f_c {j.design.q_cutoff_hz:.0f} Hz ({j.design.binding}); "
            f"PD crossover {j.pd.crossover_hz:.0f} Hz; stable {j.loop.n_stable}/{j.loop.n_total}")
