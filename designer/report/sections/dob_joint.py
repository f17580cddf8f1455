"""Report section of the ``dob_joint`` stage: the joint structure / Q-filter study in words and tables.

Turns a :class:`~designer.synthesis.dob.joint.study.JointStudy` into the
section's text and tables (the fixed-structure table, the trade-off curves,
the designs side by side, the robust certificate per case, the consequence
study, the best structures of the branch and bound, the global search at a
fixed cutoff per structure), its figures
(:mod:`~designer.report.sections.dob_joint_figures`), the ``summary.json``
keys, the certificates and the published numbers beside this run's. Nothing
is designed again here.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from designer.plants.spec import PlantModel
from designer.report.blocks import Certificate, ReportSection, Table, Text
from designer.report.sections.dob_joint_figures import figures
from designer.synthesis.dob.joint.certify import DesignCertificate
from designer.synthesis.dob.joint.spec import DobJointSpec, JointDesign, SearchResult
from designer.synthesis.dob.joint.study import JointStudy

__all__ = ["summary_dict", "section", "certificates", "published", "headline"]


def _num(x: float) -> float | None:
    """JSON-safe float (None if not finite)."""
    x = float(x)
    return x if np.isfinite(x) else None


def _design_dict(d: JointDesign, cert: DesignCertificate | None = None) -> dict:
    out = {"q_cutoff_hz": d.q_cutoff_hz, "tau_cutoff_hz": d.tau_cutoff_hz, "q_family": d.family,
           "notches_hz": list(d.notches_hz), "notch_x": [n.x for n in d.notches],
           "notch_zeta": [n.zeta for n in d.notches], "delay_steps": d.delay_steps, "objective": d.objective,
           "phase_lag_deg": d.phase_lag_deg, "binding_f_hz": d.binding_f_hz, "design_peak": d.design_peak,
           "n_plants": d.n_plants, "method": d.method, "solver_status": d.solver_status,
           "solver_iterations": d.iterations}
    if cert is not None:
        out.update({"cases_passed": cert.cases_passed, "n_cases": len(cert.cases), "verify_factor": cert.factor,
                    "small_gain_peak_max": cert.max_peak,
                    "small_gain_peak_per_case": {c.case_id: c.peak for c in cert.cases}})
    return out


def _search_dict(r: SearchResult) -> dict:
    return {"n_structures": len(r.records), "n_optimised": r.n_optimised, "n_pruned": r.n_pruned,
            "covered": r.covered, "ipopt_solves": r.n_nlp, "search_time_s": r.time_s, "grid_points": r.grid_points,
            "live_points": r.live_points, "candidates_hz": [c.f_hz for c in r.candidates],
            "per_count": [None if d is None else {"n_notches": k, "q_cutoff_hz": d.q_cutoff_hz,
                                                  "notches_hz": list(d.notches_hz), "delay_steps": d.delay_steps,
                                                  "q_family": d.family, "objective": d.objective}
                          for k, d in enumerate(r.per_count)],
            "reference_q_cutoff_hz": None if r.reference is None else r.reference.q_cutoff_hz,
            "reference_objective": None if r.reference is None else r.reference.objective}


def summary_dict(data: JointStudy, spec: DobJointSpec) -> dict:
    """The ``dob.joint*`` summary keys (JSON-safe).

    Parameters
    ----------
    data : JointStudy
        The study.
    spec : DobJointSpec
        The ``[dob_joint]`` table (the width caps).
    """
    s = data.search
    nom, rob = s.nominal, s.robust
    joint = _design_dict(nom.best, s.nominal_cert) | {"search": _search_dict(nom),
                                                       "all_cases_small_gain_passed": s.nominal_all_cert.cases_passed}
    out = {"joint": joint,
           "joint_table": [{"design": t.label, "reference_q_cutoff_hz": t.reference_q_cutoff_hz,
                            "log_grid_q_cutoff_hz": t.log_grid.q_cutoff_hz,
                            "log_grid_binding_f_hz": t.log_grid.binding_f_hz,
                            "resolved_grid_q_cutoff_hz": t.resolved_grid.q_cutoff_hz,
                            "resolved_grid_binding_f_hz": t.resolved_grid.binding_f_hz,
                            "log_grid_rel_error": t.log_grid.q_cutoff_hz / t.reference_q_cutoff_hz - 1}
                           for t in s.table],
           "joint_tradeoff": {"width_caps": list(spec.width_caps),
                              "nominal_q_cutoff_hz": [d.q_cutoff_hz for d in s.width_nominal],
                              "robust_q_cutoff_hz": [d.q_cutoff_hz for d in s.width_robust]},
           "joint_times_s": dict(data.times_s),
           "joint_returned_designs": {"n": len(s.returned_certs),
                                      "all_certified": all(c.cases_passed == len(c.cases) for c in s.returned_certs),
                                      "max_small_gain_peak": max((c.max_peak for c in s.returned_certs),
                                                                 default=None)}}
    if rob is not None:
        out["joint_robust"] = _design_dict(rob.best, s.robust_cert) | {"search": _search_dict(rob)}
    if data.study:
        out["joint_study"] = {"n_seeds": data.n_seeds, "designs": [
            {"label": r.label, "q_cutoff_hz": r.q_cutoff_hz, "pd_crossover_hz": _num(r.pd_crossover_hz),
             "stable_cases": r.stable_cases, "n_cases": r.n_cases, "max_error_tp": _num(r.max_error_tp),
             "std_error_tp": _num(r.std_error_tp), "max_error_per_seed_tp": list(r.max_error_per_seed_tp),
             "std_error_per_seed_tp": list(r.std_error_per_seed_tp), "s_dob_peak_db": _num(r.s_dob_peak_db),
             "note": r.note} for r in data.study]}
    glob = _global_dict(data)
    return {"dob": out} | ({"dob_joint": {"global": glob}} if glob is not None else {})


def _global_dict(data: JointStudy) -> dict | None:
    """The ``dob_joint.global`` keys: per structure tried, its smallest violation and largest feasible cutoff."""
    g = data.global_search
    if g is None:
        return None
    cands = data.search.nominal.candidates
    full = {r.structure for r in g.searched}

    def row(r, run):
        st = r.structure
        return {"structure": st.describe(cands), "notches_hz": [cands[i].f_hz for i in st.modes],
                "delay_steps": st.delay, "q_family": st.family, "run": run, "violation": r.violation,
                "feasible_q_cutoff_hz": r.feasible_hz, "evaluations": r.evaluations, "time_s": r.time_s}

    b, c = g.best, g.certificate
    return {"target_hz": g.target_hz, "reached": g.reached, "best_violation": _num(g.best_violation),
            "excluded_by_bound": g.excluded, "n_screened": len(g.screened), "n_searched": len(g.searched),
            "time_s": g.time_s, "best_feasible_q_cutoff_hz": None if b is None else b.q_cutoff_hz,
            "best_feasible_structure": None if b is None else b.label.split(": ", 1)[1],
            "best_cases_certified": None if c is None else c.cases_passed,
            "cases_total": None if c is None else len(c.cases),
            "best_s_dob_peak_db": None if g.s_dob_peak_db is None else _num(g.s_dob_peak_db),
            "best_loop_stable_cases": g.loop_stable, "best_loop_cases": g.loop_total,
            "structures": [row(r, "full") for r in g.searched]
            + [row(r, "screen") for r in g.screened if r.structure not in full]}


def headline(data: JointStudy) -> list[str]:
    """Lines of the terminal summary.

    Parameters
    ----------
    data : JointStudy
        The study.
    """
    s = data.search
    n, r = s.nominal.best, s.robust
    out = [f"dob_joint: nominal {n.q_cutoff_hz:.0f} Hz ({', '.join(f'{f:g}' for f in n.notches_hz)} Hz, "
           f"m = {n.delay_steps}, {n.family})"]
    if r is not None:
        out.append(f"dob_joint: robust {r.best.q_cutoff_hz:.0f} Hz over {r.n_plants} plants "
                   f"({s.robust_cert.cases_passed}/{len(s.robust_cert.cases)} certified)")
    g = data.global_search
    if g is not None:
        out.append(f"dob_joint: global search at {g.target_hz:g} Hz: "
                   + ("a design found" if g.reached else f"none found (smallest violation {g.best_violation:+.3f}")
                   + ("" if g.reached or g.best is None else f"; best feasible {g.best.q_cutoff_hz:.0f} Hz)"))
    return out


def certificates(data: JointStudy) -> list[Certificate]:
    """Coverage of the branch and bound, the dense-grid certificates, the table, the robust closed loop (role "study").

    Parameters
    ----------
    data : JointStudy
        The study.
    """
    s = data.search
    nom, rob = s.nominal, s.robust
    certs = []
    for r in (nom, rob):
        if r is None:
            continue
        certs.append(Certificate(f"joint {r.label}: every structure optimised or pruned by its bound", r.covered,
                                 f"{r.n_optimised} optimised, {r.n_pruned} pruned of {len(r.records)}",
                                 "bound <= incumbent of its notch count"))
        if r.reference is not None:
            certs.append(Certificate(f"joint {r.label}: not worse than the report's three-notch design",
                                     r.best.objective >= r.reference.objective - 1e-12,
                                     f"J {r.best.objective:.4f} ({r.best.q_cutoff_hz:.0f} Hz) vs "
                                     f"{r.reference.objective:.4f} ({r.reference.q_cutoff_hz:.0f} Hz)", ">="))
    cn = s.nominal_cert
    certs.append(Certificate(f"joint nominal: small-gain bound on the {cn.factor}x grid (nominal plant)",
                             cn.cases_passed == len(cn.cases), f"max |Q Delta| = {cn.max_peak:.4f}",
                             f"< 1 (designed <= {cn.bound:g})"))
    rc = s.returned_certs
    certs.append(Certificate("every other returned design (per notch count, width curve): bound on the dense grid "
                             "for every plant it claims", all(c.cases_passed == len(c.cases) for c in rc),
                             f"{sum(c.cases_passed == len(c.cases) for c in rc)}/{len(rc)} designs; max |Q Delta| "
                             f"{max((c.max_peak for c in rc), default=float('nan')):.4f}", "all < 1"))
    certs.append(Certificate("joint nominal: cutoff >= 3 kHz (the target)", nom.best.q_cutoff_hz >= 3000.0,
                             f"{nom.best.q_cutoff_hz:.0f} Hz", ">= 3000 Hz"))
    if s.robust_cert is not None:
        cr = s.robust_cert
        certs.append(Certificate(f"joint robust: small-gain bound on the {cr.factor}x grid, every plant",
                                 cr.cases_passed == len(cr.cases), f"{cr.cases_passed}/{len(cr.cases)}; max |Q Delta| "
                                 f"= {cr.max_peak:.4f}", "all < 1"))
    for t in s.table:
        a, iss = t.log_grid, t.reference_q_cutoff_hz
        certs.append(Certificate(f"reference table on the plain log grid: {t.label}", abs(a.q_cutoff_hz / iss - 1) <= 0.05,
                                 f"{a.q_cutoff_hz:.0f} Hz (binds at {a.binding_f_hz:.0f} Hz)", f"{iss:g} Hz +- 5 %"))
    for r in data.study:
        if r.controller is not None and r.label == "joint robust":
            certs.append(Certificate("joint robust: closed loop (with its PD) stable for every plant",
                                     r.stable_cases == r.n_cases, f"{r.stable_cases}/{r.n_cases}", "all"))
    # a side study: nothing here is deployed (the dob stage deploys), so a failed check is a finding
    return [dataclasses.replace(c, role="study") for c in certs]


def published(data: JointStudy, spec: DobJointSpec) -> list[tuple]:
    """The table's reference cutoffs and the targets beside this run's: ``(quantity, reference, run, why)``.

    Parameters
    ----------
    data : JointStudy
        The study.
    spec : DobJointSpec
        The ``[dob_joint]`` table (the table's grid and the margin).
    """
    s = data.search
    rows = []
    ratio = (13199.0 / spec.grid_f_min_hz) ** (1.0 / (spec.table_log_points - 1)) - 1.0
    for t in s.table:
        a, b, iss = t.log_grid, t.resolved_grid, t.reference_q_cutoff_hz
        why = ""
        if abs(b.q_cutoff_hz / a.q_cutoff_hz - 1) > 0.01:
            why = (f": the log grid steps {ratio * b.binding_f_hz:.1f} Hz there and its nearest point is "
                   f"{abs(a.binding_f_hz - b.binding_f_hz):.1f} Hz off the peak, while the zeta = 0.001 mode's peak "
                   f"has a half-power half-width of only 5 Hz, so the log grid sees a lower |Delta| and allows a "
                   f"higher cutoff")
        rows.append((f"Q cutoff [Hz], {t.label} (reference table)", f"about {iss:g} (binds at "
                     f"{t.reference_binds_at})", round(a.q_cutoff_hz, 1),
                     f"plain log grid of {spec.table_log_points} points, bound < 1; binds at {a.binding_f_hz:.0f} "
                     f"Hz. On the resonance-resolving grid: {b.q_cutoff_hz:.1f} Hz (binds at {b.binding_f_hz:.1f} "
                     f"Hz){why}"))
    n = s.nominal.best
    rows.append(("jointly optimised nominal cutoff [Hz]", ">= 3000 (target; the report: 2000)",
                 round(n.q_cutoff_hz, 1), f"{', '.join(f'{f:g}' for f in n.notches_hz)} Hz, m = {n.delay_steps}, "
                                           f"{n.family}, margin {spec.margin:g}"))
    if s.robust is not None:
        r = s.robust.best
        rows.append(("jointly optimised robust cutoff [Hz] (30 cases)", "best certifiable", round(r.q_cutoff_hz, 1),
                     f"{s.robust_cert.cases_passed}/{len(s.robust_cert.cases)} cases certified on the "
                     f"{s.robust_cert.factor}x grid"))
    return rows


def _text(data: JointStudy, spec: DobJointSpec) -> Text:
    """What was searched, how, and what each search found."""
    s = data.search
    nom, rob = s.nominal, s.robust
    return Text(
        f"Structure search. Candidates: the plant modes {', '.join(f'{c.f_hz:g}' for c in nom.candidates)} "
        f"Hz; structures: every subset of at most {spec.max_notches} notches x delays m = "
        f"{spec.delay_steps_range[0]}..{spec.delay_steps_range[1]} x Q families {', '.join(spec.q_families)}. "
        f"Objective J = ln(f_c / 1 kHz) - {spec.notch_cost:g} per notch - {spec.delay_cost:g} per delay step - "
        f"{spec.phase_cost_per_deg:g} per degree of shaping phase lag at {spec.phase_ref_hz:g} Hz, subject to "
        f"|Q Delta_bar| <= {1 - spec.margin:g} (eq. 3.20) at every grid point. f_c is the equivalent cutoff: "
        f"1/(2 pi tau) for the report's (3 tau s + 1)/(tau s + 1)^3, and for the other families the binomial3 cutoff "
        f"with the same 0 dB crossing of |1 - Q| (the same disturbance-rejection bandwidth). Discrete part: branch "
        f"and bound with a bound valid over each structure's whole parameter box (notch-response envelopes give a "
        f"pointwise lower bound of |Delta_bar|), refined by cutting each notch's x range; continuous part: "
        f"starts (eq. 3.25 fit, the report's x, the best nested structure), coordinate search on the exact grid "
        f"cutoff, IPOPT with the exchange method. Every design's cutoff is the closed form on its full grid."
        f"\n\nNominal search: {nom.n_optimised} structures optimised, {nom.n_pruned} pruned of {len(nom.records)} "
        f"({nom.n_nlp} IPOPT solves, {nom.time_s:.1f} s; {nom.live_points} of {nom.grid_points} grid points can "
        f"bind). Best: {nom.best.label}, f_c = {nom.best.q_cutoff_hz:.1f} Hz (binds at {nom.best.binding_f_hz:.0f} "
        f"Hz; the report's three notches on the same grid and margin: "
        f"{nom.reference.q_cutoff_hz if nom.reference else float('nan'):.1f} Hz)."
        + (f"\n\nRobust search (the bound on all {rob.n_plants} plants at once; centres within +-"
           f"{spec.centre_range:.0%} and numerator dampings up to {spec.zeta_max:g} free: wider, shallower notches): "
           f"{rob.n_optimised} optimised, {rob.n_pruned} pruned ({rob.n_nlp} IPOPT solves, {rob.time_s:.1f} s). "
           f"Best: {rob.best.label}, f_c = {rob.best.q_cutoff_hz:.1f} Hz; certified on the "
           f"{s.robust_cert.factor}x grid for {s.robust_cert.cases_passed}/{len(s.robust_cert.cases)} "
           f"cases (max |Q Delta| {s.robust_cert.max_peak:.4f}). The report's design, robustly: "
           f"{rob.reference.q_cutoff_hz if rob.reference else float('nan'):.1f} Hz." if rob is not None else "")
        + _global_text(data)
        + "\n\nStage time: " + ", ".join(f"{k.removesuffix('_s').replace('_', ' ')} {v:.1f} s"
                                          for k, v in data.times_s.items()) + ".")


def _global_text(data: JointStudy) -> str:
    """The global feasibility search in words (empty when not asked)."""
    g = data.global_search
    if g is None:
        return ""
    n_full = len(g.searched)
    head = (f"\n\nGlobal search at f_c = {g.target_hz:g} Hz (the deployed DOB's search grid over every case, both "
            f"limits: |Q Delta_bar| <= 1 - margin and |S_DOB| at most its limit less the guard). For a fixed cutoff "
            f"each structure is a feasibility problem in its notch parameters; the largest normalised violation "
            f"v = max over cases and points of max(|Q Delta_bar| / (1 - margin), |S_DOB| / s_max) - 1 is minimised "
            f"by differential evolution (fixed seed, the population seeded with the deployed design, the other "
            f"notches off), on a growing point set checked on the whole grid. {g.excluded} structures are "
            f"excluded by their whole-box small-gain bound; the other {len(g.screened)} had a short run, the "
            f"{n_full} with the smallest violation a full run and, when it found no design, a bisection of f_c "
            f"below the target ({g.time_s:.0f} s). ")
    if g.reached:
        return head + "A design meeting both limits at the target was found (table)."
    b, c = g.best, g.certificate
    tail = (f"No structure reached it: the smallest violation found is {g.best_violation:+.4f}. This is the "
            f"evidence of a search, not a proof (the branch and bound of the dob stage decides that). ")
    if b is not None:
        tail += (f"The largest feasible cutoff found is {b.q_cutoff_hz:.1f} Hz ({b.label.split(': ', 1)[1]}; "
                 f"small-gain certificate on the {c.factor}x grid: {c.cases_passed}/{len(c.cases)} cases"
                 + ("" if g.s_dob_peak_db is None else f", largest |S_DOB| {g.s_dob_peak_db:.2f} dB")
                 + (f"; its PD under [loop] on every case: {g.loop_stable}/{g.loop_total} closed loops stable, "
                    f"{g.loop_note}" if g.loop_stable is not None else (f"; {g.loop_note}" if g.loop_note else ""))
                 + ").")
    return head + tail


def _global_table(data: JointStudy) -> list[Table]:
    """The full runs of the global search: violation at the target and largest feasible cutoff per structure."""
    g = data.global_search
    if g is None or not g.screened:
        return []
    cands = data.search.nominal.candidates
    full = {r.structure for r in g.searched}
    rest = [r for r in sorted(g.screened, key=lambda r: r.violation) if r.structure not in full][:1]
    rows = tuple((r.structure.describe(cands), run, r.violation, r.feasible_hz, r.evaluations, r.time_s)
                 for run, rs in (("full", g.searched), ("screen", rest)) for r in rs)
    return [Table(("structure", "run", f"violation v at {g.target_hz:g} Hz", "largest feasible f_c found [Hz]",
                   "designs evaluated", "time [s]"), rows,
                  f"Global search at {g.target_hz:g} Hz per structure (v <= 0: a design meets both limits; "
                  f"the last row: the best structure of the screening not searched in full)")]


def _short(d: JointDesign | None) -> str:
    """Structure text of a design, idle notches marked."""
    if d is None:
        return "-"
    txt = d.label.split(": ", 1)[1]
    return txt + (f" (idle: {', '.join(f'{f:g}' for f in d.idle_notches_hz)} Hz)" if d.idle_notches_hz else "")


def _search_tables(data: JointStudy, spec: DobJointSpec) -> list[Table]:
    """The fixed-structure table and the two trade-off tables."""
    s = data.search
    nom, rob = s.nominal, s.robust
    out = [Table(("design", "reference [Hz]", f"plain log grid ({s.table_log_points} pts) [Hz]", "binds at [Hz]",
                  f"resolved grid ({s.table_resolved_points} pts) [Hz]", "binds at [Hz]"),
                 tuple((t.label, t.reference_q_cutoff_hz, t.log_grid.q_cutoff_hz, t.log_grid.binding_f_hz,
                        t.resolved_grid.q_cutoff_hz, t.resolved_grid.binding_f_hz) for t in s.table),
                 "The reference table's fixed structures (bound < 1, binomial3), on its plain log grid and on the "
                 "resonance-resolving grid (the 5 kHz peak is 10 Hz wide: the log grid misses its top)")]
    rows = []
    for k in range(len(nom.per_count)):
        a = nom.per_count[k]
        b = rob.per_count[k] if rob is not None and k < len(rob.per_count) else None
        rows.append((k, _short(a), a.q_cutoff_hz if a else float("nan"), _short(b),
                     b.q_cutoff_hz if b else float("nan")))
    out.append(Table(("notches", "nominal: best structure", "f_c [Hz]", "robust: best structure", "f_c [Hz]"),
                     tuple(rows), "Trade-off: best design per number of notches"))
    out.append(Table(("largest x", "nominal f_c [Hz]", "robust f_c [Hz]"),
                     tuple((cap, a.q_cutoff_hz, b.q_cutoff_hz if b is not None else float("nan"))
                           for cap, a, b in zip(spec.width_caps, s.width_nominal,
                                                s.width_robust or [None] * len(s.width_nominal))),
                     "Trade-off: cutoff against the notch width (the best structure re-optimised with x_i <= cap)"))
    return out


def _design_tables(data: JointStudy) -> list[Table]:
    """The designs side by side, the robust certificate per case, the study, the best structures."""
    s = data.search
    nom, rob = s.nominal, s.robust
    ds = [("the report's three notches", nom.reference, s.reference_cert), ("joint nominal", nom.best,
                                                                           s.nominal_cert)]
    if rob is not None:
        ds.append(("joint robust", rob.best, s.robust_cert))
    srow = {r.label: r for r in data.study}
    out = [Table(("design", "notches: f [Hz] / zeta / x", "m", "Q family", "f_c [Hz]", "1/(2 pi tau) [Hz]",
                  "lag at f_ref [deg]", "peak |Q Delta| (claimed plants, dense grid)", "PD crossover [Hz]",
                  "stable cases", "max |e| [TP]", "sigma e [TP]"),
                 tuple((lab, "; ".join(f"{n.f_hz:.0f}/{n.zeta:.4f}/{n.x:.4f}" for n in d.notches), d.delay_steps,
                        d.family, d.q_cutoff_hz, d.tau_cutoff_hz, d.phase_lag_deg,
                        c.max_peak if c else float("nan"),
                        srow[lab].pd_crossover_hz if lab in srow else float("nan"),
                        f"{srow[lab].stable_cases}/{srow[lab].n_cases}" if lab in srow else "-",
                        srow[lab].max_error_tp if lab in srow else float("nan"),
                        srow[lab].std_error_tp if lab in srow else float("nan")) for lab, d, c in ds if d),
                 "The designs side by side")]
    if s.robust_cert is not None:
        cn = {c.case_id: c for c in s.nominal_all_cert.cases}
        out.append(Table(("case", "robust: peak |Q Delta|", "at [Hz]", "passed", "nominal design: peak", "passed"),
                         tuple((c.case_id, c.peak, c.peak_f_hz, c.passed, cn[c.case_id].peak, cn[c.case_id].passed)
                               for c in s.robust_cert.cases),
                         f"Certificate: peak |Q Delta_bar| per case on the {s.robust_cert.factor}x grid "
                         f"(actual discrete filters)"))
    if data.study:
        out.append(Table(("design", "f_c [Hz]", "peak |S_DOB| [dB]", "PD crossover [Hz]", "stable cases",
                          "max |e| [TP]", "sigma e [TP]", "max |e| per seed", "note"),
                         tuple((r.label, r.q_cutoff_hz, r.s_dob_peak_db, r.pd_crossover_hz,
                                f"{r.stable_cases}/{r.n_cases}", r.max_error_tp, r.std_error_tp,
                                " ".join(f"{x:.4f}" for x in r.max_error_per_seed_tp), r.note[:200])
                               for r in data.study),
                         f"Consequence: single-spiral noisy study, writing region, the same {data.n_seeds} disturbance "
                         f"seeds for every design (nominal plant)"))
    top = sorted((r for r in nom.records if r.status == "optimised"), key=lambda r: -r.objective)[:12]
    out.append(Table(("structure", "bound J_ub", "f_c bound [Hz]", "J", "f_c [Hz]"),
                     tuple((r.structure.describe(nom.candidates), r.bound, r.cutoff_bound_hz, r.objective,
                            r.q_cutoff_hz) for r in top), "Nominal branch and bound: the best optimised structures"))
    return out


def section(data: JointStudy, spec: DobJointSpec, plant: PlantModel, title: str) -> ReportSection:
    """The stage's report section: text, tables and figures.

    Parameters
    ----------
    data : JointStudy
        The study.
    spec : DobJointSpec
        The ``[dob_joint]`` table.
    plant : PlantModel
        The plant (its perturbed set for the figures).
    title : str
        Section title.
    """
    blocks = ([_text(data, spec)] + _search_tables(data, spec) + _design_tables(data) + _global_table(data)
              + figures(data, spec, plant))
    return ReportSection(title, tuple(blocks))
