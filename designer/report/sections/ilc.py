"""Report section of the ZPET-ILC design and its chapter-4 study (report 4.2-4.3, Fig. 4.8-4.13).

Reads a :class:`~designer.synthesis.ilc.design.IlcDesign`, its
:class:`~designer.synthesis.ilc.loops.IlcLoops` and the
:class:`~designer.simulation.ilc_study.IlcStudy`; prints only numbers of this run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal as sig

from designer.report.blocks import Certificate, Table, Text
from designer.report.figures import figure, to_block
from designer.report.sections.ilc_bound import (bound_figure, bound_note, bound_summary, bound_tables, bound_text,
                                                 fit_certificate, fit_summary, fit_text, tradeoff_table)
from designer.report.sections.ilc_figures import q_figure
from designer.simulation.ilc_study import IlcStudy
from designer.simulation.trial_run import TrialRun
from designer.synthesis.ilc.bound import LearningBound
from designer.synthesis.ilc.certificate import ConvergenceCertificate, phase_reversal
from designer.synthesis.ilc.design import IlcDesign, IlcFilters
from designer.synthesis.ilc.filters import REPORT_Q_BETAS
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.residual import ResidualBand, residual_bands
from designer.synthesis.ilc.spec import IlcSpec
from designer.trajectory.spiral import Trajectory

__all__ = ["IlcReport", "blocks", "certificates", "summary", "published", "headline", "LEARNING_LABEL"]

#: Short names of the learning filters (table rows).
LEARNING_LABEL = {"full": "ZPET of the full loop", "nominal": "ZPET of eq. 3.28",
                  "inverse": "stable inverse of the full loop", "robust_fir": "robust FIR (cone program)",
                  "robust_fit": "fitted FIR (least squares)"}
#: Rows of the learning-filter table beyond the deployed design: learning model -> label.
_ALTERNATIVE_LABEL = {"full": "ZPET of the full loop", "nominal": "ZPET of eq. 3.28 (report)",
                      "robust_fir": "robust FIR with Q_ILC (cone program)"}
#: The share of frequencies with ``Re(L T_u) < 0`` is counted above this [Hz].
_REVERSAL_ABOVE_HZ = 6000.0


@dataclass(frozen=True, kw_only=True)
class IlcReport:
    """What the section reads.

    Parameters
    ----------
    spec : IlcSpec
        The ``[ilc]`` table.
    loops : IlcLoops
        Nominal loop and plant cases.
    design : IlcDesign
        Deployed, nominal-plant and alternative designs.
    study : IlcStudy
        The trials.
    trajectory : Trajectory
        The reference (phases, writing region).
    bound : LearningBound or None
        What any certified LTI learning can reach (:mod:`designer.synthesis.ilc.bound`).
    """

    spec: IlcSpec
    loops: IlcLoops
    design: IlcDesign
    study: IlcStudy
    trajectory: Trajectory
    bound: LearningBound | None = None

    @property
    def k4(self) -> int:
        """Trial index of "after 4 trials" (0-based)."""
        return min(4, self.spec.trials - 1)

    def reduction(self, run: TrialRun) -> float:
        """Max-error reduction of deterministic trials ``run`` after 4 trials (fewer if it ran fewer)."""
        k = min(self.k4, run.linf_tp.size - 1)
        return 1 - run.linf_tp[k] / run.linf_tp[0]

    @property
    def case_reductions(self) -> dict[str, float]:
        """``{case_id: max-error reduction after 4 trials}`` of the deployed design, nominal plant first."""
        out = {self.loops.nominal_id: self.reduction(self.study.deterministic_deployed)}
        out.update({cid: self.reduction(run) for cid, run in self.study.cases.items()})
        return out

    @property
    def case_monotone(self) -> dict[str, bool]:
        """``{case_id: l2 non-increasing}`` of the deployed design's deterministic trials."""
        out = {self.loops.nominal_id: _monotone(self.study.deterministic_deployed)}
        out.update({cid: _monotone(run) for cid, run in self.study.cases.items()})
        return out

    @property
    def deterministic_label(self) -> str:
        """What the deterministic study ran."""
        nom = self.design.nominal
        if nom is not None:
            return (f"L = two-sided stable inverse of the full nominal-plant loop, Q_ILC certified on the nominal "
                    f"plant ({nom.q_design.bandwidth_hz:.0f} Hz)")
        note = self.design.nominal_note
        return "the deployed L and Q_ILC" + (f" ({note})" if note else "")

    @property
    def monotone(self) -> bool:
        """The deterministic study's l2 norm is non-increasing (to rounding)."""
        return _monotone(self.study.deterministic)


def _monotone(run: TrialRun) -> bool:
    return bool(np.all(np.diff(run.l2_tp) <= 1e-9 * run.l2_tp[0]))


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


def max_error_note(run: TrialRun, tr: Trajectory, k: int) -> str:
    """Where the largest deterministic error sits in trial ``k + 1`` (the phase of the trajectory).

    Parameters
    ----------
    run : TrialRun
        Deterministic trials with stacked errors.
    tr : Trajectory
        The reference.
    k : int
        Trial (0-based).
    """
    n = tr.n_samples
    if run.stacked_error_tp is None or run.stacked_error_tp.size < (k + 1) * n:
        return ""
    e = run.stacked_error_tp[k * n:(k + 1) * n]  # the trials are stacked end to end (Fig. 4.9)
    i = int(np.argmax(np.abs(e)))
    t = i * tr.ts_s
    phase = next((name for name, (t0, t1) in tr.phases.items() if t0 - 1e-12 <= t < t1 - 1e-12), "?")
    w = float(np.abs(e[tr.writing_mask]).max())
    note = (f"trial {k + 1}: max |e| {abs(e[i]):.3g} TP at t = {t:.4f} s ({phase}); in the writing region "
            f"{w:.3g} TP")
    names = list(tr.phases)
    after_writing = "writing" in names and phase in names and names.index(phase) > names.index("writing")
    if after_writing and tr.spec.ramp_s == 0.0:
        note += ("; the acceleration steps after the writing region ring modes beyond Q_ILC's bandwidth "
                 "(trajectory.ramp_s makes them jerk limited)")
    return note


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


def _stable_cases_passed(r: IlcReport) -> tuple[int, int]:
    """``(cases passing eq. 4.9, cases with a stable closed loop)``."""
    cert, unstable = r.design.certificate, r.loops.unstable_cases
    stable = [c for c in cert.case_margin if c not in unstable]
    return sum(1 for c in stable if cert.case_passed(c)), len(stable)


def _convergence_every_case(r: IlcReport) -> Certificate:
    """Eq. 4.9 for the deployed L and Q_ILC on every stable case (an unstable loop is the stability certificate's)."""
    unstable = r.loops.unstable_cases
    n_ok, n_stable = _stable_cases_passed(r)
    return Certificate("ILC convergence (eq. 4.9), every stable plant case", n_stable > 0 and n_ok == n_stable,
                       f"{n_ok}/{n_stable} stable cases", "all",
                       (f"unstable loops (judged by the closed-loop stability certificate): {', '.join(unstable)}. "
                        if unstable else "") + r.design.deployed.robust_note[:160], role="deployed")


def certificates(r: IlcReport) -> list[Certificate]:
    """Convergence of the deployed design, Theorem 4.1 and the deterministic study's checks.

    The deterministic study's targets (the report's published numbers) are
    the replica's when it runs the nominal-plant design, a study's otherwise.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    cert, spec, nid, th = r.design.certificate, r.spec, r.loops.nominal_id, r.study.theorem41
    det, label = r.study.deterministic, r.deterministic_label
    red4, note = r.reduction(det), max_error_note(det, r.trajectory, r.k4)
    role = "replica" if r.study.nominal_design_run else "study"
    return [
        Certificate("ILC convergence (eq. 4.9), simulated nominal plant", cert.case_passed(nid),
                    f"max rho {cert.rho_max[nid]:.6f}, margin {cert.case_margin[nid]:.3f}",
                    f"rho <= {1 + spec.growth_tolerance:g}, margin >= {spec.convergence_margin}", role="deployed"),
        _convergence_every_case(r),
        Certificate("Theorem 4.1 identity (eq. 4.6) on simulated trials", th.residual_vs_reference < 1e-12,
                    f"{th.residual_vs_reference:.1e} of |y_d|", "< 1e-12", role="study"),
        Certificate("deterministic ILC: l2 norm decreases monotonically", r.monotone,
                    " ".join(f"{x:.3g}" for x in det.l2_tp[:6]) + " ...", "non-increasing", label, role=role),
        Certificate("deterministic ILC: max-error reduction after 4 trials", red4 >= 0.8, f"{red4:.1%}", ">= 80 %",
                    (f"{label}; {note}; deployed design {r.reduction(r.study.deterministic_deployed):.1%}"
                     if r.study.nominal_design_run else note), role=role),
        *_replica_certificates(r), *_deployed_study_certificates(r),
    ]


#: The report's speed of learning on the nominal plant, and the floor asked of every perturbed case.
_TARGET_NOMINAL, _TARGET_PERTURBED = 0.8, 0.7


def _replica_certificates(r: IlcReport) -> list[Certificate]:
    """The report's learning filter (ZPET of eq. 3.28) with the widest Q_ILC certifying the nominal plant."""
    if "nominal" not in r.design.alternatives:
        return []
    d = r.design.alternatives["nominal"]
    return [Certificate("replica ZPET-ILC (L = ZPET of eq. 3.28): eq. 4.9 on the nominal plant", d is not None,
                        "certified" if d is not None else "no Q_ILC certifies", "certified",
                        "" if d is None else f"Q_ILC bandwidth {d.q_design.bandwidth_hz:.0f} Hz", role="replica")]


def _deployed_study_certificates(r: IlcReport) -> list[Certificate]:
    """The deployed design's simulated speed of learning on every stable case, and its optimality."""
    red, mono, nid = r.case_reductions, r.case_monotone, r.loops.nominal_id
    out = []
    fir = r.design.deployed.fir
    if fir is not None:
        sol = fir.chosen.solution
        out.append(Certificate("robust FIR learning filter: cone program solved (Clarabel)",
                               sol.status in ("Solved", "AlmostSolved") and sol.duality_gap <= 1e-6
                               and sol.max_violation <= 1e-6,
                               f"{sol.status}, duality gap {sol.duality_gap:.1e}, constraint violation on the grid "
                               f"{sol.max_violation:.1e}", "Solved or AlmostSolved, gap and violation <= 1e-6",
                               fir.note, role="deployed"))
        out.append(_lifted_certificate(r))
    if r.design.deployed.fit is not None:
        out += [fit_certificate(r.design.deployed.fit, r.loops.nominal_id), _lifted_certificate(r)]
    if not r.study.cases:
        return out
    others = {c: v for c, v in red.items() if c != nid}
    worst = min(others, key=others.get)
    out += [
        Certificate("deployed ILC: max-error reduction after 4 trials, nominal plant (simulated)",
                    red[nid] >= _TARGET_NOMINAL, f"{red[nid]:.1%}", f">= {_TARGET_NOMINAL:.0%}",
                    "; ".join(x for x in (bound_note(r.bound, _TARGET_NOMINAL), _residual_note(_residual(r))) if x),
                    role="study"),
        Certificate("deployed ILC: max-error reduction after 4 trials, every stable perturbed case (simulated)",
                    others[worst] >= _TARGET_PERTURBED, f"min {others[worst]:.1%} ({worst})",
                    f">= {_TARGET_PERTURBED:.0%}", bound_note(r.bound, _TARGET_PERTURBED, case=True), role="study"),
        Certificate("deployed ILC: l2 norm non-increasing on every stable case (simulated)", all(mono.values()),
                    f"{sum(mono.values())}/{len(mono)} cases", "all",
                    ", ".join(c for c, ok in mono.items() if not ok), role="study"),
    ]
    return out


#: Band edges of the residual-error split [Hz] (Nyquist closes the last band).
_BAND_EDGES_HZ = (0.0, 200.0, 1000.0, 2000.0, 5000.0)


def _residual(r: IlcReport) -> tuple[ResidualBand, ...]:
    """The nominal plant's error of trial 1 and after 4 trials per band, with ``max |1 - Q L T_u|`` there."""
    run, dep = r.study.deterministic_deployed, r.design.deployed
    if run.stacked_error_tp is None or r.loops.cases.get(r.loops.nominal_id) is None:
        return ()
    n = run.first_error_tp.size
    k = min(r.k4, run.stacked_error_tp.size // n - 1)
    f, tu = r.loops.cases[r.loops.nominal_id]
    rho = np.abs(1 - dep.q_response(f) * dep.learning.freqresp(f) * tu)
    return residual_bands(run.stacked_error_tp[:n], run.stacked_error_tp[k * n:(k + 1) * n], dep.ts_s,
                          (*_BAND_EDGES_HZ, 0.5 / dep.ts_s), f, rho)


def _residual_note(bands: tuple[ResidualBand, ...]) -> str:
    if not bands:
        return ""
    b = max(bands, key=lambda x: x.last_rms_tp)
    return (f"the error left after 4 trials is largest in {b.f_lo_hz:.0f}-{b.f_hi_hz:.0f} Hz (RMS "
            f"{b.first_rms_tp:.3g} -> {b.last_rms_tp:.3g} TP; max |1 - Q L T_u| there {b.rho_max:.3f}); per band: "
            + ", ".join(f"{x.f_lo_hz:.0f}-{x.f_hi_hz:.0f} Hz {x.first_rms_tp:.3g} -> {x.last_rms_tp:.3g}"
                        for x in bands))


def _lifted_certificate(r: IlcReport) -> Certificate:
    """The lifted map of the finite trial: its interior block against eq. 4.9, the end block explained."""
    dep, n = r.design.deployed, r.loops.lifted_samples
    full, inner, k = dep.case_lifted_norm, dep.case_lifted_interior_norm, dep.lifted_trim_samples
    worst, w_in = max(full, key=full.get), max(inner, key=inner.get)
    return Certificate(
        f"deployed ILC: lifted ||I - Q L T_u|| of a {n}-sample trial without its first and last {k} samples "
        "(interior block), every stable case", inner[w_in] <= 1 + r.spec.growth_tolerance,
        f"max {inner[w_in]:.4f} ({w_in})", f"<= {1 + r.spec.growth_tolerance:g}",
        f"the full trial's map has norm up to {full[worst]:.3f} ({worst}); {dep.lifted_end_share:.1%} of its "
        f"largest singular vector lies in the last {k} samples, where L's preview reads past the recorded error "
        "(zero padding) and the input learnt acts after the trial: an end effect that does not shrink as the "
        "trial grows, while the interior block's norm tends to the frequency-domain bound of eq. 4.9",
        role="study")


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
                                   "max_error_reduction_4_trials": r.reduction(ddep), "monotone_l2": _monotone(ddep)},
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
    n_ok, n_stable = _stable_cases_passed(r)
    out = {"learning_model": r.spec.learning_model, "cases_certified": n_ok, "cases_stable": n_stable,
           "reduction_after_4_nominal": red[nid], "reduction_after_4_min_stable": min(red.values()),
           "reduction_after_4": dict(red), "monotone_l2": r.case_monotone,
           "residual_bands": [b.to_dict() for b in _residual(r)]}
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
    n_ok, n_stable = _stable_cases_passed(r)
    return [f"ILC: convergence {n_ok}/{n_stable} stable cases"
            + (f" ({len(unstable)} unstable loop(s))" if unstable else "") + " (nominal margin "
            f"{cert.case_margin[r.loops.nominal_id]:.3f}); deterministic linf "
            f"{det.linf_tp[0]:.3g} -> {det.linf_tp[-1]:.2e} TP in {r.spec.trials} trials"]
