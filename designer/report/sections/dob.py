"""Report section of the ``dob`` stage: words, tables, summary keys and certificates (report 3.2-3.3).

Turns a :class:`~designer.synthesis.dob.result.DobDesign` into the section's
text (the certificates of every optimisation), its tables and figures
(:mod:`~designer.report.sections.dob_figures`: Fig. 3.8, 3.10-3.12 analogues
and the loop), the ``summary.json`` keys, the certificates and the report's
published numbers beside this run's. For an FRD-only design the same keys and
figures come from the measured data; what needs a model is reported as
``"n/a (FRD only)"`` (closed-loop pole radii, robust cutoffs), the identified
modes get their own table, and stability is the data-based statement
(small-gain certificates and the Nyquist count with its assumptions). Nothing
is designed or evaluated again here beyond the figures' frequency responses.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from designer.plants.spec import PlantModel
from designer.report.blocks import Certificate, ReportSection, Table, Text
from designer.analysis.instability import DobDiagnoses
from designer.report.sections.dob_deployed import (
    deployed_certificates,
    deployed_headline,
    deployed_tables,
    deployed_text,
)
from designer.report.sections.dob_figures import fig_filter, fig_loop, fig_q, fig_shaping
from designer.report.sections.dob_loop_figures import (CaseResponse, case_responses, fig_gang_of_four, fig_nyquist,
                                                       plant_side_margins)
from designer.report.sections.dob_summary import NA_POLES, summary_dict
from designer.report.sections.dob_text import text_frd, text_model
from designer.synthesis.dob.margins import loop_margins
from designer.synthesis.dob.pd import LoopSpec
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.dob.result import DobDesign
from designer.synthesis.dob.shaping import ShapingSpec

__all__ = ["summary_dict", "section", "certificates", "published", "headline"]

_REPORT_X = (0.403, 0.316, 0.364)
_REPORT_MODES_HZ = (4100.0, 8200.0, 12300.0)


def _identified_table(d: DobDesign) -> Table:
    """Resonances identified from the measured FRD (FRD-only designs)."""
    sh = d.shaping
    return Table(("mode", "f [Hz] (fit)", "zeta (fit)", "peak at [Hz]", "peak over K0/w^2 [dB]",
                  "mode peak [dB]", "zeta (half-power)", "fit points", "fit residual", "notched"),
                 tuple((i + 1, m.f_hz, m.zeta, m.peak_f_hz, m.peak_db, m.dominance_db,
                        m.zeta_half_power if np.isfinite(m.zeta_half_power) else "-", m.fit_points,
                        m.fit_residual, any(abs(n.f_hz - m.f_hz) < 1e-9 for n in sh.notches))
                       for i, m in enumerate(sh.identified)),
                 "Resonances identified from the measured FRD (local one-pole fit; half-power damping "
                 "as a cross-check where the peak rises 6 dB above its surroundings)")


def _design_tables(d: DobDesign) -> list[Table]:
    """Notches, Q cutoffs and phase matching."""
    sh = d.shaping
    frd = d.basis == "frd"
    rep = {f: x for f, x in zip(_REPORT_MODES_HZ, _REPORT_X)}
    repx = {n.f_hz: next((x for fr, x in rep.items() if abs(fr - n.f_hz) <= 0.01 * fr), "-") for n in sh.notches}
    out = [Table(("notch", "f [Hz]", "zeta", "peak over K0/s^2 [dB]", "x (this run)", "x (report)"),
                 tuple((i + 1, n.f_hz, n.zeta, dom, n.x, repx[n.f_hz] if frd else rep.get(n.f_hz, "-"))
                       for i, (n, dom) in enumerate(zip(sh.notches, sh.dominance_db))),
                 "Notch filters of the shaping filter")]
    qs = tuple(q for q in (d.q_standard, d.q_shaped, d.q_robust, d.q_standard_robust) if q is not None)
    out.append(Table(("design", "plants", "f_c [Hz]", "closed form [Hz]", "scan [Hz]", "binds at [Hz]",
                      "IPOPT iterations", "peak |Q Delta| (design grid)",
                      "peak |Q Delta| (measured grid)" if frd else "peak |Q Delta| (10x grid)"),
                     tuple((q.label, q.n_plants, q.f_c_hz, q.exact_f_c_hz, q.scan_f_c_hz, q.binding_f_hz,
                            q.iterations, q.design_peak, q.verify_peak) for q in qs),
                     "Largest Q cutoffs under the small-gain bound" + (" (from the measured FRD; no robust "
                                                                       "cutoffs without a plant set)" if frd
                                                                       else "")))
    out.append(Table(("m added", "rms phase error, shaped [deg]", "rms phase error, standard [deg]"),
                     tuple((m, a, b) for m, (a, b) in enumerate(zip(d.delay.rms_phase_error_deg,
                                                                    d.delay_standard.rms_phase_error_deg))),
                     f"Phase matching up to {d.delay.band_hz[1]:g} Hz (eq. 3.27)"))
    return out


def _loop_table(d: DobDesign) -> Table:
    """Closed loop per plant case (model) or from the measured data (FRD only)."""
    lc, ls = d.loop_shaped, d.loop_standard
    if d.basis == "frd":
        return Table(("controller", "data", "Nyquist: unstable poles Z", "phase rise of F [deg]",
                      "A2: delta allowed / at first point", "A3: gain of G_s G_p allowed / at last point",
                      "largest phase step [deg]", "stable (data)", "crossover [Hz]", "PM [deg]", "GM [dB]",
                      "|S| peak [dB]", "|Q Delta| peak", "closed-loop poles"),
                     tuple((c.label, a.case_id, a.nyquist.unstable_poles, a.nyquist.phase_change_deg,
                            f"{a.nyquist.delta_allowed:.3g} / {a.nyquist.delta_measured:.3g}",
                            f"{a.nyquist.gain_allowed:.3g} / {a.nyquist.gain_measured:.3g}",
                            a.nyquist.max_phase_step_deg, a.stable, a.margins.crossover_hz,
                            a.margins.phase_margin_deg, a.margins.gain_margin_db, a.margins.sensitivity_peak_db,
                            a.small_gain_peak, NA_POLES)
                           for c in (lc, ls) for a in c.cases),
                     "Closed loop from the measured data: Nyquist count (designer.synthesis.dob.nyquist) and the "
                     "margins of L on the measured points")
    return Table(("case", "shaped: pole radius", "stable", "crossover [Hz]", "PM [deg]", "GM [dB]",
                  "|S| peak [dB]", "|S S_DOB| peak [dB] (plant output)", "|Q Delta| peak", "standard: pole radius",
                  "stable", "PM [deg]"),
                 tuple((a.case_id, f"{a.max_pole_radius:.7f}", a.stable, a.margins.crossover_hz,
                        a.margins.phase_margin_deg, a.margins.gain_margin_db, a.margins.sensitivity_peak_db,
                        a.margins.output_sensitivity_peak_db, a.small_gain_peak, f"{b.max_pole_radius:.7f}", b.stable,
                        b.margins.phase_margin_deg)
                       for a, b in zip(lc.cases, ls.cases)),
                 "Closed loop per plant case (poles of closed_loop(plant, controller); margins of L)")


def section(d: DobDesign, plant: PlantModel, sspec: ShapingSpec, dspec: DobSpec, lspec: LoopSpec, title: str,
            diagnoses: DobDiagnoses | None = None) -> ReportSection:
    """The stage's report section: text, tables and the four figures.

    Parameters
    ----------
    d : DobDesign
        The design.
    plant : PlantModel
        The plant.
    sspec : ShapingSpec
        The ``[shaping]`` table.
    dspec : DobSpec
        The ``[dob]`` table.
    lspec : LoopSpec
        The ``[loop]`` table.
    title : str
        Section title.
    diagnoses : DobDiagnoses, optional
        Computed diagnoses of the unstable cases (:func:`~designer.analysis.instability.diagnose_dob`).
    """
    ts = plant.ts_s
    frd = d.basis == "frd"
    blocks = [deployed_text(d, dspec, lspec), *deployed_tables(d)] if d.joint is not None else []
    blocks.append(Text(text_frd(d, plant, sspec, dspec, lspec) if frd else text_model(d, plant, sspec, dspec,
                                                                                       lspec, diagnoses)))
    if frd:
        blocks.append(_identified_table(d))
    blocks += _design_tables(d)
    blocks.append(fig_shaping(d, plant, ts))
    blocks.append(fig_filter(d, ts))
    sg_keys = ("standard, data", "shaped, data") if frd else (d.q_standard_robust.label, d.q_robust.label)
    blocks.append(fig_q(d, plant, ts, dspec, d.small_gain_data[sg_keys[0]], d.small_gain_data[sg_keys[1]]))
    blocks.append(fig_loop(d, plant, ts, lspec, dspec))
    blocks.append(_loop_table(d))
    cases = case_responses(d, plant, lspec, dspec)
    if cases:
        blocks += [fig_nyquist(cases, lspec), fig_gang_of_four(cases, lspec, (plant.input_unit, plant.output_unit)),
                   _plant_side_table(cases)]
    replica = case_responses(d, plant, lspec, dspec, "replica")
    if replica:
        blocks.append(fig_nyquist(replica, lspec, "replica"))
    return ReportSection(title, tuple(blocks))


def _plant_side_table(cases: list[CaseResponse]) -> Table:
    """Per case: the deployed loop's margins at the PD output beside those at the plant input or output."""
    rows = []
    for c, m in zip(cases, plant_side_margins(cases)):
        mp = loop_margins(c.f_hz, c.loop_pd)
        rows.append((c.case_id, c.stable, mp.phase_margin_all_deg, mp.gain_margin_db, mp.sensitivity_peak_db,
                     m.phase_margin_deg, m.gain_margin_db, m.sensitivity_peak_db, m.sensitivity_peak_f_hz))
    return Table(("case", "stable", "PD output: PM [deg]", "GM [dB]", "|S| peak [dB]", "plant in/out: PM [deg]",
                  "GM [dB]", "|S S_DOB| peak [dB]", "at [Hz]"), tuple(rows),
                 "The deployed loop broken at the PD output (L = G_PD P) and at the plant input or output "
                 "(L_p = G_s B G_p, 1/(1 + L_p) = S S_DOB; margins as distances from -1: phase from -180 deg at "
                 "each crossover, gain from 0 dB at each -180 deg crossing), per plant case, on the loop check's "
                 "grid")


def headline(d: DobDesign) -> list[str]:
    """Lines of the terminal summary.

    Parameters
    ----------
    d : DobDesign
        The design.
    """
    sh = d.shaping
    lc, ls = d.loop_shaped, d.loop_standard
    frd = d.basis == "frd"
    rob = (f"robust {d.q_robust.f_c_hz:.0f} Hz" if d.q_robust is not None else "robust n/a (FRD only)")
    head = [deployed_headline(d)] if d.joint is not None else []
    return head + [f"dob{' replica' if d.joint is not None else ''}: notches x = {[round(x, 3) for x in sh.x]}, m = {d.delay.delay_added}; Q cutoff standard "
            f"{d.q_standard.f_c_hz:.0f} Hz, shaped {d.q_shaped.f_c_hz:.0f} Hz, {rob}",
            f"dob{' replica' if d.joint is not None else ''}: PD crossover {d.pd.crossover_hz:.0f} Hz, PM {d.pd.margins.phase_margin_deg:.1f} deg; stable "
            f"{lc.n_stable}/{lc.n_total} (shaped), {ls.n_stable}/{ls.n_total} (standard)"
            + (" by the Nyquist count on the measured data" if frd else "")]


def certificates(d: DobDesign, dspec: DobSpec, lspec: LoopSpec, diagnoses: DobDiagnoses | None = None
                 ) -> list[Certificate]:
    """Pass/fail checks of every optimisation and of the closed loops, each with its role.

    The deployed design's checks have role ``"deployed"``; the replica's
    (the eq. 3.25 fit, its cutoffs and loops) ``"replica"`` when the joint
    optimum is deployed, and the standard-DOB baseline's always
    ``"replica"`` (a failed one is a finding, not a failed deployment).

    Parameters
    ----------
    d : DobDesign
        The design.
    dspec : DobSpec
        The ``[dob]`` table (verification grid).
    lspec : LoopSpec
        The ``[loop]`` limits.
    diagnoses : DobDiagnoses, optional
        Computed diagnoses of the unstable cases (their notes name the pole, the mode and the peak).
    """
    diag = diagnoses if diagnoses is not None else DobDiagnoses()
    fit = d.shaping.fit
    role = "replica" if d.joint is not None else "deployed"
    certs = [
        Certificate("notch fit (eq. 3.25): IPOPT status", fit.status == "Solve_Succeeded",
                    f"{fit.status}, {fit.iterations} iterations", "Solve_Succeeded"),
        Certificate("notch fit: grid search over the box finds no better point", fit.grid_ok,
                    f"solver {np.sqrt(fit.objective):.6f} dB rms, grid best {np.sqrt(fit.grid.best_objective):.6f}",
                    "solver <= grid", f"{fit.grid.n_evaluations} evaluations; restarts {fit.restarts}"),
        Certificate("notch fit: KKT residual (bound-projected, relative)", fit.kkt_residual < 1e-6,
                    f"{fit.kkt_residual:.2e}", "< 1e-6"),
    ]
    frd = d.basis == "frd"
    grid = "measured grid (FRD: no denser data)" if frd else f"{dspec.verify_factor}x grid"
    for q in (d.q_standard, d.q_shaped, d.q_robust, d.q_standard_robust):
        if q is None:
            continue
        certs.append(Certificate(f"Q cutoff {q.label}: small-gain bound on the {grid}",
                                 q.verified, f"max |Q Delta| = {q.verify_peak:.4f} at {q.verify_peak_f_hz:.0f} Hz",
                                 f"< 1 (designed <= {1 - q.margin:g})",
                                 f"{q.verify_points} points, {q.n_plants} plant(s)"))
        certs.append(Certificate(f"Q cutoff {q.label}: IPOPT = closed form, within the dense scan", q.agrees,
                                 f"{q.f_c_hz:.4f} / {q.exact_f_c_hz:.4f} / {q.scan_f_c_hz:.4f} Hz",
                                 "rel. 1e-6; scan step"))
    certs.append(Certificate("G_n zeros (eq. 3.14)", d.zero_check.passed, f"{d.zero_check.inside} inside, "
                             f"{d.zero_check.on_circle_cancelled} on the circle cancelled by Q", "none outside",
                             d.zero_check.note))
    m = d.pd.margins
    certs.append(Certificate("shaped loop: nominal margins", m.phase_margin_all_deg >= lspec.phase_margin_min_deg
                             and m.gain_margin_db >= lspec.gain_margin_min_db
                             and m.sensitivity_peak_db <= lspec.sensitivity_peak_max_db + 1e-9,
                             f"PM {m.phase_margin_deg:.1f} deg, GM {m.gain_margin_db:.1f} dB, |S| "
                             f"{m.sensitivity_peak_db:.2f} dB", f">= {lspec.phase_margin_min_deg:g} deg, >= "
                             f"{lspec.gain_margin_min_db:g} dB, <= {lspec.sensitivity_peak_max_db:g} dB"))
    for lc in (d.loop_shaped, d.loop_standard):
        if frd:
            c = lc.cases[0]
            certs.append(Certificate(f"{lc.label} loop: no closed-loop pole outside the unit circle, Nyquist count on "
                                     f"the measured data", c.stable, c.nyquist.note(),
                                     "Z = 0, A2/A3 met at the band edges, phase steps < 90 deg",
                                     "assumes A1: the plant's only poles on or outside the unit circle are the "
                                     "rigid-body double pole at z = 1; closed-loop poles need a model"))
            continue
        certs.append(Certificate(f"{lc.label} loop: closed-loop poles inside the unit circle, every plant",
                                 lc.n_stable == lc.n_total, f"{lc.n_stable}/{lc.n_total} stable; max radius "
                                 f"{max(c.max_pole_radius for c in lc.cases):.7f}", "all < 1",
                                 diag.why("standard" if lc is d.loop_standard else "replica", lc)))
    # the standard-DOB baseline is the report's side-by-side, never deployed
    certs = [dataclasses.replace(c, role="replica" if c.name.startswith("standard") or "standard" in c.name.split(
        ":")[0] else role) for c in certs]
    if d.joint is not None:
        certs = deployed_certificates(d, dspec, lspec, diag) + certs
    return certs



def published(d: DobDesign, plant: PlantModel) -> list[tuple]:
    """The report's published numbers beside this run's: ``(quantity, report, this run, explanation)``.

    Parameters
    ----------
    d : DobDesign
        The design.
    plant : PlantModel
        The plant (the report's values are for NSS Ver.1).
    """
    sh = d.shaping
    src = ("" if plant.name.startswith("nss_v1")
           else f" (the report's values are for NSS Ver.1; this plant: {plant.name})")
    if d.basis == "frd":
        src += " (designed from the measured FRD alone)"
        # identified centres are estimates: match the report's modes within 1 %
        xmap = {next((fr for fr in _REPORT_MODES_HZ if abs(fr - n.f_hz) <= 0.01 * fr), n.f_hz): n.x
                for n in sh.notches}
    else:
        xmap = {n.f_hz: n.x for n in sh.notches}
    if all(f in xmap for f in _REPORT_MODES_HZ):
        x_run = [round(xmap[f], 3) for f in _REPORT_MODES_HZ]
        extra = [n for n in sh.notches if not any(abs(fr - n.f_hz) <= 0.01 * fr for fr in _REPORT_MODES_HZ)]
        why = (f"notch coefficients at 4.1, 8.2, 12.3 kHz; eq. 3.25 with {sh.response} magnitudes on the stated grid. "
               "The report does not give its grid or weighting, and the fit is sensitive to both (the lightly damped "
               "5 kHz mode makes the target spiky)")
        if extra:
            why += ("; this run also notches " + ", ".join(f"{n.f_hz:g} Hz (x = {n.x:.4f})" for n in extra)
                    + ", which raises the Q cutoff, see the shaped cutoff row")
    else:
        x_run, why = [round(x, 3) for x in sh.x], "notch coefficients of this run's modes"
    rows = [("notch coefficients x", list(_REPORT_X), x_run, why + src),
            ("standard DOB Q cutoff [Hz]", 320.0, round(d.q_standard.f_c_hz, 1),
             f"largest cutoff with |Q Delta| <= {1 - d.q_standard.margin:g} on the grid; binds at the "
             f"{d.q_standard.binding_f_hz:.0f} Hz resonance. The report does not state its margin or grid" + src),
            ("shaped DOB Q cutoff [Hz]", 2000.0, round(d.q_shaped.f_c_hz, 1),
             f"binds at {d.q_shaped.binding_f_hz:.0f} Hz; {d.q_shaped.f_c_hz / d.q_standard.f_c_hz:.2f}x the "
             f"standard DOB's (report: 6.25x)" + src),
            ("added delay m (eq. 3.27)", 2, d.delay.delay_added,
             f"argmin of the rms phase mismatch up to {d.delay.band_hz[1]:g} Hz" + src)]
    return rows
