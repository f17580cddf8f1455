"""Report section of the ZPET-ILC design and its chapter-4 study (report 4.2-4.3, Fig. 4.8-4.13).

Reads a :class:`~designer.synthesis.ilc.design.IlcDesign`, its
:class:`~designer.synthesis.ilc.loops.IlcLoops` and the
:class:`~designer.simulation.ilc_study.IlcStudy`; prints only numbers of this run.
"""

from __future__ import annotations

import numpy as np
import scipy.signal as sig

from designer.report.blocks import Table, Text
from designer.report.figures import figure, to_block
from designer.report.sections.ilc_bound import (bound_figure, bound_summary, bound_tables, bound_text, fit_summary,
                                                 fit_text, tradeoff_table)
from designer.report.sections.ilc_certificates import certificates
from designer.report.sections.ilc_figures import q_figure
from designer.report.sections.ilc_report import IlcReport, max_error_note, monotone_run, residual, stable_cases_passed
from designer.simulation.trial_run import TrialRun
from designer.synthesis.ilc.certificate import ConvergenceCertificate, phase_reversal
from designer.synthesis.ilc.design import IlcFilters
from designer.synthesis.ilc.filters import REPORT_Q_BETAS

__all__ = ["IlcReport", "blocks", "certificates", "summary", "published", "headline", "LEARNING_LABEL",
           "max_error_note"]

#: Short names of the learning filters (table rows).
LEARNING_LABEL = {"full": "ZPET of the full loop", "nominal": "ZPET of eq. 3.28",
                  "inverse": "stable inverse of the full loop", "robust_fir": "robust FIR (cone program)",
                  "robust_fit": "fitted FIR (least squares)"}
#: Rows of the learning-filter table beyond the deployed design: learning model -> label.
_ALTERNATIVE_LABEL = {"full": "ZPET of the full loop", "nominal": "ZPET of eq. 3.28 (report)",
                      "robust_fir": "robust FIR with Q_ILC (cone program)"}
#: The share of frequencies with ``Re(L T_u) < 0`` is counted above this [Hz].
_REVERSAL_ABOVE_HZ = 6000.0


def _bandwidth_hz(f: IlcFilters) -> float | None:
    return f.bandwidth_hz if f.betas else None


def _learning_text(r: IlcReport) -> str:
    model = r.spec.learning_model
    if model in ("robust_fir", "robust_fit"):
        return _fir_text(r) if model == "robust_fir" else fit_text(r.design.deployed.fit)
    if model == "nominal":
        return "L = G_ZPET of the nominal closed loop (report 4.2.1)"
    if model == "inverse":
        return ("L = two-sided stable inverse of the full nominal-plant closed loop (beyond the report: zeros inside "
                "the unit circle inverted causally, zeros outside anticausally over the recorded trial; "
                "L T_u = 1 for the nominal plant)")
    pair = r.loops.cases.get(r.loops.nominal_id)
    ff = r.loops.feedforward_zpet
    first, share = phase_reversal(ff.freqresp, *pair, _REVERSAL_ABOVE_HZ) if pair and ff else (None, 0.0)
    why = (f": with the ZPET of eq. 3.28's nominal loop, Re(L T_u) < 0 on the true loop from {first / 1e3:.1f} kHz, "
           f"on {share * 100:.0f} % of the frequencies above {_REVERSAL_ABOVE_HZ / 1e3:.0f} kHz"
           if first is not None else "")
    return f"L = G_ZPET of the full nominal-plant closed loop (beyond the report{why})"


def _fir_text(r: IlcReport) -> str:
    fir, spec = r.design.deployed.fir, r.spec
    sol, c = fir.chosen.solution, fir.chosen
    n_cert = sum(p[0].size for p in r.loops.stable_cases.values())
    return (f"L = FIR of {spec.fir_taps} taps (preview {spec.fir_preview_samples} samples) chosen with Q_ILC by a "
            f"second-order cone program over all {c.cases_stable} stable plant cases (beyond the report): minimise "
            f"the mean |1 - Q L T_u|^2 of the nominal plant plus {spec.fir_robust_weight:g} x the mean over the "
            f"other cases, under eq. 4.9 with its margin, |1 - Q L T_u,i| + m |Q L T_u,i| <= 1, on every case and "
            f"frequency; Q_ILC = the widest of {len(spec.fir_q_stop_frac)} candidate stop bands that is certified "
            f"on every stable case with a learning-band contraction gamma_r <= {spec.fir_robust_gamma} (tried: "
            f"{len(fir.candidates)}). Learning-band contraction (where Q >= {spec.fir_q_band}) gamma_0 = "
            f"{sol.gamma_nominal:.3f} (nominal), gamma_r = {sol.gamma_robust:.3f} (worst other case); Clarabel "
            f"{sol.status}, duality gap {sol.duality_gap:.1e}, {sol.iterations} iterations in {sol.rounds} exchange "
            f"rounds, {sol.solve_time_s:.1f} s; {sol.n_active} active cones on {sol.n_design_points} grid points, "
            f"certified on {n_cert} points; the growth constraint with the largest dual (what limits the learning) "
            f"is {sol.binding_case} near {sol.binding_f_hz:.0f} Hz" + (" (the nominal plant's own: its learnability "
            "binds, not the other cases)" if sol.binding_case == r.loops.nominal_id else "")
            + (f"; {fir.note}" if fir.note else ""))


def _design_text(r: IlcReport) -> str:
    dep, loops, spec, th = r.design.deployed, r.loops, r.spec, r.study.theorem41
    cert, qd, nid, unstable = dep.certificate, dep.q_design, loops.nominal_id, loops.unstable_cases
    bw = _bandwidth_hz(dep)
    return (
        _learning_text(r)
        + f"; Q_ILC = eq. 4.12 with {len(dep.betas)} zero pairs, b = {[round(b, 4) for b in dep.betas]} ("
          + (f"bandwidth {bw:.0f} Hz" if bw is not None and np.isfinite(bw) else "no -3 dB bandwidth below Nyquist")
        + (f"; the widest Q_ILC certifying the {qd.certified_set} set among {qd.n_evaluated} zero placements; "
           f"the report's example b = {REPORT_Q_BETAS} has {qd.report_betas_bandwidth_hz:.0f} Hz" if qd else "")
        + (f"; {dep.robust_note}" if dep.robust_note else "")
        + (f"; closed loop unstable (cannot learn, certificate fails): {', '.join(unstable)}" if unstable else "")
        + f"). Convergence (eq. 4.9): per case, max |1 - Q L T_u| <= 1 + {spec.growth_tolerance:g} and a "
          f"normalised margin >= {spec.convergence_margin} where Q >= -3 dB; {cert.cases_passed}/{cert.cases_total} "
          f"cases pass (nominal: max rho {cert.rho_max[nid]:.6f}); worst {cert.worst_case}"
          + (f" near {cert.worst_f_hz:.0f} Hz" if cert.worst_f_hz is not None and np.isfinite(cert.worst_f_hz)
             else "")
          + (f"; lifted-matrix norm ||I - Q L T_u|| = {cert.lifted_norm:.6f} for a {loops.lifted_samples}-sample "
             "trial (nominal): the largest singular value of the map from one trial's error to the next over a "
             "finite trial, the factor by which the 2-norm of the error can grow from trial to trial (below 1: "
             "monotone convergence in that norm; the frequency-domain condition above is its long-trial limit)"
             if cert.lifted_norm is not None and np.isfinite(cert.lifted_norm) else "")
          + ". Theorem "
          f"4.1: eq. 4.6 holds for simulated trials to {th.max_rel_residual:.1e} of the error "
          f"({th.residual_vs_reference:.1e} of the positions); a 10x larger nu changes the propagation by "
          f"{th.nu_rel_effect:.1e} (rejected perfectly). Norms: true error y_d - (y + d) over all samples of a "
          "trial, in TP.")


def _deterministic_text(r: IlcReport) -> str:
    """What the deterministic study ran, beside the deployed design's result."""
    det, dep, k4 = r.study.deterministic, r.study.deterministic_deployed, r.k4
    head = (f"Deterministic study (Fig. 4.9, 4.10: nominal plant, no disturbances): {r.deterministic_label}. "
            f"Max-error reduction after {k4} trials {r.reduction(det):.1%} (linf {det.linf_tp[0]:.4g} -> "
            f"{det.linf_tp[k4]:.4g} TP).")
    nom = r.design.nominal
    if nom is None:
        return head
    c = nom.certificate
    pk = np.round(np.sort(nom.peak_f_hz), -1)
    where = (f"; the largest |1 - Q L T_u| of the {pk.size} failing stable cases sits at "
             + ", ".join(f"{x:.0f}" for x in np.unique(pk)) + " Hz") if pk.size else ""
    qd = r.design.deployed.q_design
    certified = f"certified for the {qd.certified_set} set, " if qd else ""
    return (head + f" This design certifies {c.cases_passed}/{c.cases_total} plant cases (eq. 4.9){where}. The "
            f"perturbed models move the plant's modes, where L T_u = 1 of the nominal plant no longer holds. The "
            f"deployed design ({certified}used by the noisy and chapter-5 studies) reduces the max error by "
            f"{r.reduction(dep):.1%} after {k4} trials (linf {dep.linf_tp[0]:.4g} -> {dep.linf_tp[k4]:.4g} TP): "
            f"its Q_ILC must stay below those modes, and the first trial's error after the acceleration steps "
            f"rings them.")


def _deterministic_figure(r: IlcReport):
    det, dep, ts = r.study.deterministic, r.study.deterministic_deployed, r.loops.ts_s
    fig, ax = figure(2, 1, height_in=5.0)
    ax[0, 0].plot(np.arange(det.stacked_error_tp.size) * ts, det.stacked_error_tp, lw=0.5)
    ax[0, 0].set_xlabel("time [s] (trials stacked)")
    ax[0, 0].set_ylabel("error [TP]")
    k = np.arange(1, r.spec.trials + 1)
    ax[1, 0].semilogy(k, det.l2_tp, "o-", label="l2")
    ax[1, 0].semilogy(k, det.linf_tp, "s-", label="linf")
    if r.study.nominal_design_run:
        ax[1, 0].semilogy(k, dep.l2_tp, "o--", color="0.5", ms=3, label="l2, deployed design")
        ax[1, 0].semilogy(k, dep.linf_tp, "s--", color="0.7", ms=3, label="linf, deployed design")
    ax[1, 0].set_xlabel("trial")
    ax[1, 0].set_ylabel("norm [TP]")
    ax[1, 0].legend(fontsize=7)
    return to_block(fig, "ilc_deterministic", "Deterministic ILC: stacked errors of the trials and their norms "
                                              "(report Fig. 4.9, 4.10); dashed: the deployed design.")


def _noisy_figure(r: IlcReport):
    noisy, boost, spec, ts = r.study.noisy, r.study.boost, r.spec, r.loops.ts_s
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.6)
    for e, lab in ((noisy.first_error_tp, "trial 1"), (noisy.last_error_tp, f"trial {spec.noisy_trials}")):
        fw, pw = sig.welch(e, 1 / ts, nperseg=4096)
        ax[0, 0].loglog(fw[1:], np.sqrt(pw[1:]), lw=0.8, label=lab)
    ax[0, 0].set_xlabel("frequency [Hz]")
    ax[0, 0].set_ylabel("error ASD [TP/sqrt(Hz)]")
    ax[0, 0].legend(fontsize=8)
    kk = np.arange(1, spec.noisy_trials + 1)
    ax[0, 1].plot(kk, noisy.linf_tp, "o-", ms=3, label="NSS profile")
    ax[0, 1].plot(kk, boost.linf_tp, "s-", ms=3, label=f"nu x {spec.rro_boost:g}")
    ax[0, 1].set_xlabel("trial")
    ax[0, 1].set_ylabel("linf [TP]")
    ax[0, 1].legend(fontsize=8)
    return to_block(fig, "ilc_noisy", "Noisy ILC: error spectra of the first and last trial (report Fig. 4.11) and "
                                      "linf norms per trial with the NSS profile and with nu enlarged (Fig. 4.12, "
                                      "4.13).")


def _alternative_row(label: str, certified_on: str, bandwidth, cert: ConvergenceCertificate, run: TrialRun,
                     n_trials: int) -> tuple:
    """One row of the learning-filter table from a certificate and a deterministic run (>= ``n_trials`` trials)."""
    linf = run.linf_tp
    red = lambda k: 1 - linf[min(k, n_trials - 1)] / linf[0]  # noqa: E731
    return (label, certified_on, bandwidth, f"{cert.cases_passed}/{cert.cases_total}", f"{red(4):.0%}",
            f"{red(n_trials - 1):.0%}")


def _alternatives_table(r: IlcReport) -> Table:
    dep, study, n_alt = r.design.deployed, r.study, r.study.n_alternative_trials
    bw = _bandwidth_hz(dep)
    rows = [_alternative_row(LEARNING_LABEL[r.spec.learning_model], "as chosen", round(bw) if bw is not None else "-",
                             dep.certificate, study.deterministic_deployed, n_alt)]
    for model, label in _ALTERNATIVE_LABEL.items():
        d, on = r.design.alternatives.get(model), "every stable case" if model == "robust_fir" else "nominal plant"
        if d is None:
            if model in r.design.alternatives or model != "robust_fir":
                rows.append((label, on, "none certifies", "-", "-", "-"))
        else:
            bw = d.q_design.bandwidth_hz if d.q_design is not None else d.bandwidth_hz
            rows.append(_alternative_row(label, on, round(bw) if bw is not None else "-", d.certificate,
                                         study.alternatives[model], n_alt))
    nom = r.design.nominal
    if nom is not None:
        rows.append(_alternative_row("two-sided stable inverse of the full loop", "nominal plant",
                                     round(nom.q_design.bandwidth_hz), nom.certificate, study.deterministic, n_alt))
    return Table(("learning filter L", "Q_ILC certified on", "Q bandwidth [Hz]", "cases certified",
                  "max-error reduction after 4 trials", f"after {n_alt} trials"), tuple(rows),
                 "Deterministic ILC with other choices of L and Q (same loop and reference): the first row is the "
                 "one used")


def _case_table(r: IlcReport) -> Table:
    cert, cases, red = r.design.certificate, r.loops.cases, r.case_reductions
    lifted, inner = r.design.deployed.case_lifted_norm, r.design.deployed.case_lifted_interior_norm
    rows = tuple((c, "unstable loop" if cases[c] is None else round(cert.rho_max[c], 6),
                  "-" if cases[c] is None else round(cert.case_margin[c], 4),
                  "PASS" if cert.case_passed(c) else "FAIL", f"{red[c]:.0%}" if c in red else "-",
                  round(lifted[c], 4) if c in lifted else "-", round(inner[c], 4) if c in inner else "-")
                 for c in cert.case_margin)
    return Table(("plant case", "max |1 - Q L T_u|", "normalised margin", "result",
                  "max-error reduction after 4 trials (simulated)",
                  f"lifted ||I - Q L T_u|| ({r.loops.lifted_samples} samples)",
                  f"interior block (without {r.design.deployed.lifted_trim_samples} samples at each end)"), rows,
                 "Convergence certificate of the deployed design per plant case, and its deterministic trials on "
                 "that case's true loop")


def blocks(r: IlcReport) -> tuple:
    """The section's blocks in order.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    fir = (tradeoff_table(r.design.deployed.fir),) if r.design.deployed.fir is not None else ()
    b = r.bound
    bound = () if b is None else (Text(bound_text(b, r.loops.nominal_id)), *bound_tables(b), bound_figure(b))
    return (Text(_design_text(r)), Text(_deterministic_text(r)), q_figure(r.design.deployed, r.loops, r.spec),
            _deterministic_figure(r), _noisy_figure(r), _alternatives_table(r), *fir, *bound, _case_table(r))


def summary(r: IlcReport) -> dict:
    """The ``ilc.*`` summary keys (JSON-safe).

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    dep, cert, nid, st, spec = r.design.deployed, r.design.certificate, r.loops.nominal_id, r.study, r.spec
    det, ddep, nom, unstable = st.deterministic, st.deterministic_deployed, r.design.nominal, r.loops.unstable_cases
    nominal = st.nominal_design_run
    return {"ilc": {
        "deterministic": {"l2_tp": det.l2_tp.tolist(), "linf_tp": det.linf_tp.tolist(),
                          "max_error_reduction_4_trials": r.reduction(det), "monotone_l2": r.monotone,
                          "design": "nominal" if nominal else "deployed", "design_description": r.deterministic_label,
                          **({"q_betas": list(nom.betas), "q_bandwidth_hz": nom.q_design.bandwidth_hz,
                              "cases_passed": nom.certificate.cases_passed,
                              "cases_total": nom.certificate.cases_total} if nominal else {})},
        "deterministic_deployed": {"l2_tp": ddep.l2_tp.tolist(), "linf_tp": ddep.linf_tp.tolist(),
                                   "max_error_reduction_4_trials": r.reduction(ddep), "monotone_l2": monotone_run(ddep)},
        "noisy": {"l2_tp": st.noisy.l2_tp.tolist(), "linf_tp": st.noisy.linf_tp.tolist()},
        "noisy_rro_boost": {"rro_scale": spec.rro_boost, "l2_tp": st.boost.l2_tp.tolist(),
                            "linf_tp": st.boost.linf_tp.tolist(),
                            "no_learning_l2_tp": float(st.no_learning_boost.l2_tp[0])},
        "convergence": {"margin": cert.case_margin[nid], "margin_all_cases": cert.margin,
                        "cases_passed": cert.cases_passed, "cases_total": cert.cases_total,
                        "nominal_passed": cert.case_passed(nid), "nominal_rho_max": cert.rho_max[nid],
                        "worst_case": cert.worst_case, "worst_f_hz": cert.worst_f_hz,
                        "rho_max": max(v for k, v in cert.rho_max.items() if k not in unstable),
                        "growth_tolerance": spec.growth_tolerance,
                        "lifted_norm_600": cert.lifted_norm, "learning_model": spec.learning_model,
                        "certified_set": dep.q_design.certified_set if dep.q_design else None,
                        "unstable_cases": unstable},
        "q": {"betas": list(dep.betas), "bandwidth_hz": _bandwidth_hz(dep),
              "taps": int(dep.q.causal.taps.size) if hasattr(dep.q.causal, "taps") else None},
        "deployed": _deployed_summary(r),
        "theorem41": {"max_rel_residual": st.theorem41.max_rel_residual,
                      "residual_vs_reference": st.theorem41.residual_vs_reference,
                      "nu_rel_effect": st.theorem41.nu_rel_effect},
    }}


def _deployed_summary(r: IlcReport) -> dict:
    """``ilc.deployed.*``: the deployed design's simulated learning on every stable case and its optimality."""
    red, nid = r.case_reductions, r.loops.nominal_id
    n_ok, n_stable = stable_cases_passed(r)
    out = {"learning_model": r.spec.learning_model, "cases_certified": n_ok, "cases_stable": n_stable,
           "reduction_after_4_nominal": red[nid], "reduction_after_4_min_stable": min(red.values()),
           "reduction_after_4": dict(red), "monotone_l2": r.case_monotone,
           "residual_bands": [b.to_dict() for b in residual(r)]}
    dense = r.design.deployed.dense_certificate
    if dense is not None:
        stable = [c for c in dense.rho_max if c not in r.loops.unstable_cases]
        others = [c for c in stable if c != nid]
        out["dense_grid"] = {"passed": all(dense.case_passed(c) for c in stable), "grid_factor": dense.grid_factor,
                             "grid_points": dense.n_freq, "nominal_tolerance": dense.tolerance(nid),
                             "growth_tolerance": dense.growth_tolerance, "nominal_rho_max": dense.rho_max[nid],
                             "perturbed_rho_max": max((dense.rho_max[c] for c in others), default=None),
                             "margin": dense.margin,
                             "failed": {c: {"rho_max": dense.rho_max[c], "margin": dense.case_margin[c],
                                            "f_hz": dense.case_worst_f_hz[c]}
                                        for c in stable if not dense.case_passed(c)}}
    if r.bound is not None:
        out["bound"] = bound_summary(r.bound)
    fir = r.design.deployed.fir
    if fir is not None:
        sol = fir.chosen.solution
        out["fir"] = {"taps": r.spec.fir_taps, "preview_samples": r.spec.fir_preview_samples,
                      "q_stop_frac": fir.chosen.stop_frac, "q_betas": list(fir.chosen.betas),
                      "q_bandwidth_hz": fir.chosen.bandwidth_hz, "gamma_nominal": sol.gamma_nominal,
                      "gamma_robust": sol.gamma_robust, "status": sol.status, "duality_gap": sol.duality_gap,
                      "iterations": sol.iterations, "rounds": sol.rounds,
                      "active_cones": sol.n_active, "design_points": sol.n_design_points,
                      "max_violation": sol.max_violation, "binding_case": sol.binding_case,
                      "binding_f_hz": sol.binding_f_hz, "target_met": fir.target_met,
                      "lifted_norm": dict(r.design.deployed.case_lifted_norm),
                      "lifted_norm_interior": dict(r.design.deployed.case_lifted_interior_norm),
                      "lifted_trim_samples": r.design.deployed.lifted_trim_samples,
                      "lifted_end_share": r.design.deployed.lifted_end_share,
                      "tradeoff": [{"q_stop_frac": c.stop_frac, "q_bandwidth_hz": c.bandwidth_hz,
                                    "gamma_nominal": c.solution.gamma_nominal,
                                    "gamma_robust": c.solution.gamma_robust, "cases_certified": c.cases_certified,
                                    "binding_case": c.solution.binding_case,
                                    "binding_f_hz": c.solution.binding_f_hz} for c in fir.candidates]}
    if r.design.deployed.fit is not None:
        out["fit"] = fit_summary(r.design.deployed)
    return out


def published(r: IlcReport) -> list[tuple]:
    """Rows of the table of the report's published numbers beside this run.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    st, spec = r.study, r.spec
    red4, label = r.reduction(st.deterministic), r.deterministic_label
    return [
        ("deterministic ILC max-error reduction after 4 trials", "> 80 %", f"{red4:.1%}",
         label + (f"; the deployed design: {r.reduction(st.deterministic_deployed):.1%}"
                  if st.nominal_design_run else "")),
        ("deterministic ILC l2 norm", "monotone decrease", "monotone" if r.monotone else "NOT monotone", ""),
        ("noisy ILC, linf trial 1 -> 30 [TP]", "little change (noise dominates)",
         f"{st.noisy.linf_tp[0]:.3f} -> {st.noisy.linf_tp[-1]:.3f}", ""),
        (f"nu x {spec.rro_boost:g}: linf trial 1 -> last [TP]", "apparent improvement",
         f"{st.boost.linf_tp[0]:.3f} -> {st.boost.linf_tp[-1]:.3f}", ""),
    ]


def headline(r: IlcReport) -> list[str]:
    """The terminal summary line.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    cert, det, unstable = r.design.certificate, r.study.deterministic, r.loops.unstable_cases
    n_ok, n_stable = stable_cases_passed(r)
    return [f"ILC: convergence {n_ok}/{n_stable} stable cases"
            + (f" ({len(unstable)} unstable loop(s))" if unstable else "") + " (nominal margin "
            f"{cert.case_margin[r.loops.nominal_id]:.3f}); deterministic linf "
            f"{det.linf_tp[0]:.3g} -> {det.linf_tp[-1]:.2e} TP in {r.spec.trials} trials"]
