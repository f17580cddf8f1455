"""Report section of the ZPET-ILC / norm-optimal ILC comparison (nominal and robust NOILC design).

Reads a :class:`~designer.simulation.compare.CompareStudy` and its metrics
(:mod:`designer.simulation.compare_metrics`): text, figures, tables and
certificates; the wall times of the updates go to a file of their own.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

from designer.report.blocks import Certificate, Table, Text
from designer.report.figures import figure, to_block
from designer.report.sections.compare_limits import (diagnosis_certificates, diagnosis_headline, diagnosis_sentence,
                                                      exclusion_text)
from designer.simulation.compare import VARIANTS, CompareStudy
from designer.simulation.compare_metrics import LIMIT_RTOL, limit_start, monotone
from designer.simulation.compare_spec import CONSTRAINED

__all__ = ["LABEL", "KKT_TOL", "blocks", "certificates", "headline", "timings_file"]

#: Names of the variants in the report.
LABEL = {"zpet_ilc": "ZPET-ILC (eq. 4.5)", "noilc": "NOILC", "noilc_robust": "NOILC (robust)",
         "noilc_constrained": "NOILC, current limits", "noilc_robust_constrained": "NOILC (robust), current limits",
         "reference": "reference: nu = 0, no learning"}
#: Certificate-name prefix of each constrained variant.
_CPREFIX = {"noilc_constrained": "constrained NOILC", "noilc_robust_constrained": "robust constrained NOILC"}
#: Largest KKT residual accepted (the structured solver's own acceptance threshold).
KKT_TOL = 1e-6


def _f(x, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def _ratio(x) -> str:
    """A ratio near 1 as ``1 + 3.4e-10`` (its distance from 1 is the point)."""
    if x is None:
        return "-"
    if abs(x - 1) > 1e-3:
        return f"{x:.4g}"
    return f"1 {'+' if x >= 1 else '-'} {abs(x - 1):.1e}"


def _count(study: CompareStudy) -> str:
    n = len([v for v in VARIANTS if v in study.spec.all_variants])
    return {1: "One", 2: "Two", 3: "Three", 4: "Four", 5: "Five"}.get(n, str(n))


def _robust_note(study: CompareStudy) -> str:
    spec, ids = study.spec, study.case_ids
    if study.robust or not spec.robust_trials:
        return ""
    return (f" No robustness study: no plant case id ends with '{spec.robust_cases_suffix}' (cases: "
            f"{', '.join(ids[:6]) or 'none'}{' ...' if len(ids) > 6 else ''}).")


def _limits_text(study: CompareStudy) -> str:
    lim = study.limits
    if lim is None:
        return ""
    return ((f"; the constrained variant adds |i_k| <= {_f(lim.current_max_a * 1e3)} mA "
             f"({lim.source_current_max})" if lim.current_max_a else "")
            + (f" and |i_k - i_(k-1)| <= {_f(lim.current_step_max_a * 1e3)} mA per sample "
               f"({lim.source_current_step_max})" if lim.current_step_max_a else "")
            + " (structured active-set / interior-point QP, every update with a KKT certificate; the limits act on "
            + ("the measured current of the last trial plus the predicted change, so a fresh noise realisation can "
               "exceed them" if study.spec.constraint_signal == "measured" else
               "the nominal model's noise-free current; disturbances add to it") + ")")


def _robust_text(study: CompareStudy) -> str:
    d = study.robust_design
    if d is None:
        return ""
    sp, cert = d.spec, d.certificate
    return (f". NOILC (robust) is the same update with weights chosen by optimisation (synthesis.ilc.noilc.robust): "
            f"Ws = {sp.change_weight:.3g}, an input weight Wr = {sp.input_weight:.3g} on the learnt input u - u_1 "
            f"and a Butterworth low-pass F of order {d.filter_order} at {d.cutoff_hz:.4g} Hz on the error, the "
            f"smallest predicted nominal error after {len(d.predicted_l2_tp) - 1} updates among the weights whose "
            f"update contracts on every stable perturbed plant: max |phi| <= {cert.bound:g} on a grid of "
            f"{cert.n_freq} points (phi = |We |F|^2 conj(T_n)(T_n - T_c) + Ws| / (We |F T_n|^2 + Ws + Wr), the "
            f"factor by which the learnt input's distance to its limit shrinks per trial)"
            + (f" and ||T_c||_H < 1 on the lifted matrices of a {cert.lifted_samples}-sample trial"
               if cert.lifted_samples else "")
            + "; with the limits of the constrained variants it is the same QP with the robust weights")


def _text(study: CompareStudy, robust_ref_l2: float | None) -> Text:
    spec, fs, band, ref_final = study.spec, study.free_spec, study.spec.converge_band, study.reference_final_l2_tp
    return Text(
        f"{_count(study)} learning laws through one trial loop (designer.simulation.trials.run_trials) on the loop "
        f"of the ILC stage: shaped DOB + PD on the simulated plant, the same reference, the same first input u_1 = G_ZPET "
        f"y_d and the same disturbance realisation for trial j of every law. ZPET-ILC is eq. 4.5 with the ILC "
        f"stage's L and Q_ILC. NOILC minimises We ||e_(j+1)||^2 + Ws ||u_(j+1) - u_j||^2 + Wr ||u_(j+1)||^2 "
        f"(We = {fs.error_weight:g}, Ws = {fs.change_weight:g}, Wr = {fs.input_weight:g}"
        f"{', shaped error' if fs.error_filter_sos else ''}) on the lifted nominal model T_u: r -> y of the "
        f"shaped-DOB loop ({study.model_states} states; exact O(N) Riccati update)"
        + _limits_text(study) + _robust_text(study)
        + f". Learning uses the measured error y_d - m; norms are of the true error y_d - (y + d) over all "
          f"{study.n_samples} samples of a trial [TP]. Deterministic: {spec.trials} trials without disturbances. "
        + (f"Noisy: {spec.noisy_trials} trials with the NSS profile, {spec.noise_runs} realisation set(s) (set 0 = "
           f"the ILC stage's), final = mean of the last {spec.final_trials} trials; noise amplification = final "
           f"noisy l2 / the l2 without learning and without nu on the same realisations ({_f(ref_final)} TP"
           + (f"; the robust-ILC stage's reference over its spirals: {_f(robust_ref_l2)} TP" if robust_ref_l2 else "")
           + "). " if spec.noisy_trials else "")
        + f"'Trials to within {band:.0%}': the first trial after which every l2 stays within {band:.0%} of the "
          f"final l2. "
        + (f"Robustness: {spec.robust_trials} deterministic trials on each perturbed plant ending in "
           f"'{spec.robust_cases_suffix}', every law learning with its nominal model." if study.robust else "")
        + _robust_note(study))


def _l2_figure(study: CompareStudy, summary: Mapping):
    from matplotlib.ticker import MaxNLocator

    noisy, ref_final = study.noisy, study.reference_final_l2_tp
    fig, ax = figure(1, 2 if noisy else 1, width_in=9.5 if noisy else 6.5, height_in=3.6)
    for v, r in study.deterministic.items():
        ax[0, 0].semilogy(np.arange(1, r.n_trials + 1), r.l2_tp, "o-", ms=3, label=LABEL[v])
    ax[0, 0].set_xlabel("trial")
    ax[0, 0].set_ylabel("l2 [TP], deterministic")
    ax[0, 0].legend(fontsize=7)
    if noisy:
        for v in noisy:
            m = summary[v]["noisy"]["l2_tp"]
            ax[0, 1].plot(np.arange(1, len(m) + 1), m, "o-", ms=3, label=LABEL[v])
        if ref_final:
            ax[0, 1].axhline(ref_final, color="k", ls="--", lw=0.8, label=LABEL["reference"])
        ax[0, 1].set_xlabel("trial")
        ax[0, 1].set_ylabel(f"l2 [TP], noisy (mean of {study.spec.noise_runs} set(s))")
        ax[0, 1].legend(fontsize=7)
    for a in ax.ravel():
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    return to_block(fig, "compare_l2", "Error l2 norm per trial of each law: deterministic (left) and with the NSS "
                                       "disturbance profile (right), the same realisations for every law.")


def _current_figure(study: CompareStudy):
    from matplotlib.ticker import MaxNLocator

    lim = study.limits
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.4)
    for v, r in study.deterministic.items():
        kk = np.arange(1, r.n_trials + 1)
        ax[0, 0].plot(kk, r.i_peak_a * 1e3, "o-", ms=3, label=LABEL[v])
        ax[0, 1].plot(kk, r.di_max_a * 1e3, "o-", ms=3, label=LABEL[v])
    if lim is not None and lim.current_max_a:
        ax[0, 0].axhline(lim.current_max_a * 1e3, color="k", ls="--", lw=0.8, label="limit")
    if lim is not None and lim.current_step_max_a:
        ax[0, 1].axhline(lim.current_step_max_a * 1e3, color="k", ls="--", lw=0.8, label="limit")
    ax[0, 0].set_xlabel("trial")
    ax[0, 0].set_ylabel("max |i| [mA]")
    ax[0, 1].set_xlabel("trial")
    ax[0, 1].set_ylabel("max |i_k - i_(k-1)| [mA / sample]")
    ax[0, 0].legend(fontsize=7)
    for a in ax.ravel():
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    return to_block(fig, "compare_current", "Peak current and largest current step per deterministic trial, with "
                                            "the limits of the constrained NOILC.")


def _robust_figure(study: CompareStudy):
    spec, robust, rv = study.spec, study.robust, study.robust_variants
    stable_ids = [c for c, rc in robust.items() if rc is not None]
    fig, ax = figure(1, 1, width_in=9.0, height_in=3.6)
    x = np.arange(len(stable_ids))
    wbar = 0.8 / max(len(rv) + 1, 1)
    first = [robust[c][rv[0]].l2_tp[0] if rv else np.nan for c in stable_ids]
    ax[0, 0].bar(x - 0.4 + wbar / 2, first, wbar, label="trial 1 (all laws)", color="0.7")
    for i, v in enumerate(rv):
        ax[0, 0].bar(x - 0.4 + (i + 1.5) * wbar, [robust[c][v].l2_tp[-1] for c in stable_ids], wbar,
                     label=f"{LABEL[v]}, trial {spec.robust_trials}")
    ax[0, 0].set_yscale("log")
    ax[0, 0].set_xticks(x)
    ax[0, 0].set_xticklabels([c.replace(spec.robust_cases_suffix, "") for c in stable_ids], fontsize=7)
    ax[0, 0].set_ylabel("l2 [TP], deterministic")
    ax[0, 0].legend(fontsize=7)
    return to_block(fig, "compare_robust", "Perturbed plants (learning on the nominal model): l2 of the first and "
                                           "the last trial per law.")


def _norms_table(study: CompareStudy, summary: Mapping) -> Table:
    spec, band = study.spec, study.spec.converge_band
    rows = []
    for v in (v for v in VARIANTS if v in summary):
        d_, z_ = summary[v].get("deterministic", {}), summary[v].get("noisy", {})
        rows.append((LABEL[v], _f(d_.get("final_l2_tp")), _f(d_.get("final_linf_tp")),
                     _f(d_.get("first_update_l2_ratio"), 3),
                     d_.get("trials_to_within_band", "-") or "-", _f(z_.get("final_l2_tp")),
                     _f(z_.get("final_linf_tp")), z_.get("trials_to_within_band", "-") or "-",
                     _f(z_.get("noise_amplification"), 3), summary[v]["status"]))
    return Table(("law", "det. final l2 [TP]", "det. final linf [TP]", "det. l2 trial 2 / trial 1",
                  f"det. trials to {band:.0%}", "noisy final l2 [TP]", "noisy final linf [TP]",
                  f"noisy trials to {band:.0%}", "noise amplification", "status"), tuple(rows),
                 f"Error norms on the nominal plant (deterministic: trial {spec.trials}; noisy: mean of the last "
                 f"{spec.final_trials} trials)")


def _cost_table(summary: Mapping, timings: Mapping) -> Table:
    rows = []
    # a variant that did not run (its robust design found no weights: status only) has no update cost
    for v in (v for v in VARIANTS if v in summary and v in timings):
        d_, z_, t_, c_ = (summary[v].get("deterministic", {}), summary[v].get("noisy", {}), timings[v],
                          summary[v]["update_cost"])
        rows.append((LABEL[v],
                     _f(d_["i_peak_a"][0] * 1e3) if d_ else "-",
                     _f(summary[v].get("peak_current_a", np.nan) * 1e3),
                     _f(max(z_["i_peak_a"][1:] or z_["i_peak_a"]) * 1e3) if z_ else "-",
                     _f(summary[v].get("max_current_step_a", np.nan) * 1e3),
                     _f(max(z_["di_max_a"][1:] or z_["di_max_a"]) * 1e3) if z_ else "-",
                     _f(t_["update_ms_median"], 3), _f(t_["solve_ms_median"], 3),
                     _f(c_["median_iterations"], 3), ", ".join(f"{s} x{m}" for s, m in c_["solver_paths"].items())))
    return Table(("law", "max |i| trial 1 [mA]", "max |i| det. last [mA]", "max |i| noisy, learned [mA]",
                  "max |di| det. last [mA/sample]", "max |di| noisy, learned [mA/sample]",
                  "update [ms], median", "solver [ms], median", "iterations, median", "update path"),
                 tuple(rows), "Current, slew and update cost per trial (wall time of the update step only, this "
                              "machine, this run; NOILC: including its KKT certificate)")


def _constrained_table(study: CompareStudy, v: str, cr: Mapping) -> Table:
    lim = study.limits
    crow = [("|i| limit [mA]", _f((lim.current_max_a or np.nan) * 1e3), lim.source_current_max),
            ("|di| limit [mA/sample]", _f((lim.current_step_max_a or np.nan) * 1e3), lim.source_current_step_max),
            ("worst KKT residual of any update", _f(cr.get("kkt_worst"), 3), f"accepted <= {KKT_TOL:g}")]
    for key in ("deterministic", "noisy"):
        if key in cr:
            crow.append((f"{key}: max |i| / limit, learned trials",
                         _ratio(cr[key].get("learned_peak_current_over_limit")), ""))
            crow.append((f"{key}: max |di| / limit, learned trials",
                         _ratio(cr[key].get("learned_max_step_over_limit")), ""))
    if cr.get("n_active_last_update"):
        crow.append(("active rows, last deterministic update",
                     ", ".join(f"{a} {b}" for a, b in cr["n_active_last_update"].items()), ""))
    for key in ("deterministic", "noisy"):
        if key in cr and cr[key]["status"] != "ok":
            crow.append((f"{key}: {cr[key]['status']}", cr[key]["message"][:300], ""))
    return Table((_CPREFIX[v], "value", "note"), tuple(crow),
                 f"{LABEL[v]}: limits, optimality certificate and the limits in simulation")


def _design_table(study: CompareStudy, summary: Mapping) -> Table:
    d = study.robust_design
    cert, rows = d.certificate, []
    obs = summary.get("noilc_robust", {}).get("robust", {})
    for cid in cert.factor:
        o = obs.get(cid, {})
        seen = ("-" if not o else ("converging" if o.get("converging") else "grows")
                + (", monotone" if o.get("monotone_l2") else ""))
        rows.append((cid, _f(d.base_factor.get(cid), 4), _f(cert.factor[cid], 4), _f(cert.worst_f_hz[cid], 5),
                     _f(cert.lifted.get(cid), 4), "yes" if cert.case_passed(cid) else "NO", seen))
    rows += [(cid, "-", "-", "-", "-", "unstable loop", "-") for cid in cert.unstable]
    return Table(("plant case", "max phi, nominal weights", "max phi, robust weights", "at [Hz]",
                  f"lifted ||T_c||_H ({cert.lifted_samples} samples)", "certified", "robustness trials"), tuple(rows),
                 f"Robust NOILC: contraction factor per case (certified: <= {cert.bound:g}); predicted nominal l2 "
                 f"after {len(d.predicted_l2_tp) - 1} updates {_f(float(d.predicted_l2_tp[-1]))} TP (nominal "
                 f"weights: {_f(float(d.base_predicted_l2_tp[-1]))} TP)")


def _robust_table(study: CompareStudy) -> Table:
    rv, rows = study.robust_variants, []
    for cid, rc in study.robust.items():
        if rc is None:
            rows.append((cid, "unstable loop", "-", *["-"] * len(rv)))
            continue
        cells = []
        for v in rv:
            t = rc[v]
            cell = _f(float(t.l2_tp[-1]))
            if t.status != "ok":
                cell += f" ({t.status} at trial {t.n_trials})"
            elif t.l2_tp[-1] > t.l2_tp[0]:
                cell += " (grows)"
            cells.append(cell)
        rows.append((cid, "stable", _f(float(rc[rv[0]].l2_tp[0])) if rv else "-", *cells))
    return Table(("plant case", "loop", "l2 trial 1 [TP]",
                  *[f"{LABEL[v]}: l2 trial {study.spec.robust_trials}" for v in rv]), tuple(rows),
                 "Robustness: deterministic trials on the perturbed plants, learning on the nominal model")


def blocks(study: CompareStudy, summary: Mapping, timings: Mapping, robust_ref_l2: float | None = None) -> tuple:
    """The section's blocks in order.

    Parameters
    ----------
    study : CompareStudy
        The runs.
    summary : Mapping
        Their metrics (:func:`~designer.simulation.compare_metrics.metrics`).
    timings : Mapping
        Wall times of the updates (:func:`~designer.simulation.compare_metrics.timings`).
    robust_ref_l2 : float, optional
        The chapter-5 study's reference l2 [TP].
    """
    excl = exclusion_text(summary)
    out = ([excl] if excl is not None else []) + [_text(study, robust_ref_l2), _l2_figure(study, summary),
                                                  _current_figure(study)]
    if study.robust:
        out.append(_robust_figure(study))
    out += [_norms_table(study, summary), _cost_table(summary, timings)]
    if study.robust_design is not None:
        out.append(_design_table(study, summary))
    if diagnosis_sentence(summary):
        out.append(Text(diagnosis_sentence(summary).strip()))
    for v in (v for v in CONSTRAINED if study.limits is not None and v in summary):
        out.append(_constrained_table(study, v, summary[v]))
    if study.robust:
        out.append(_robust_table(study))
    return tuple(out)


#: Role of the robustness check of each law: ZPET-ILC is the deployed learning law, the others are studied.
_ROBUST_ROLE = {"zpet_ilc": "deployed"}


def _descent_certificates(study: CompareStudy) -> list[Certificate]:
    certs = []
    for v in ("noilc", "noilc_robust", "noilc_constrained", "noilc_robust_constrained"):
        if v not in study.deterministic:
            continue
        r = study.deterministic[v]
        start = limit_start(r, study.limits) if v in CONSTRAINED else 0
        mono, inc = monotone(r.l2_tp, start)
        certs.append(Certificate(
            f"{LABEL[v]}: deterministic error norm non-increasing on the nominal model", mono and r.n_trials > 1,
            " ".join(f"{x:.3g}" for x in r.l2_tp[:6]) + (" ..." if r.n_trials > 6 else "")
            + f" (largest increase {inc:.1e} TP)",
            "non-increasing" + (f" from trial {start + 1}" if start else ""),
            r.message[:200], role="study"))
    return certs


def _constrained_certificates(study: CompareStudy, v: str, cr: Mapping) -> list[Certificate]:
    name = _CPREFIX[v]
    all_c = ([study.deterministic[v]] if v in study.deterministic else []) + list(study.noisy.get(v, ()))
    failed = [r for r in all_c if r.status != "ok"]
    certs = [Certificate(f"{name}: every nominal-plant update solved", not failed,
                         f"{sum(r.update_wall_s.size for r in all_c)} updates" + (f"; {failed[0].status}" if failed
                                                                                  else ""),
                         "no infeasible set, no solver error", failed[0].message[:240] if failed else "",
                         role="study")]
    kw = cr.get("kkt_worst")
    certs.append(Certificate(f"{name}: KKT residuals of every returned update",
                             kw is not None and kw <= KKT_TOL, _f(kw, 3), f"<= {KKT_TOL:g}", role="study"))
    if "deterministic" in cr:
        ratios = [x for x in (cr["deterministic"].get("learned_peak_current_over_limit"),
                              cr["deterministic"].get("learned_max_step_over_limit")) if x is not None]
        certs.append(Certificate(f"{name}: current limits respected in simulation (deterministic, "
                                 "learned trials)", bool(ratios) and max(ratios) <= 1 + LIMIT_RTOL,
                                 ("max / limit = " + ", ".join(f"{x:.9f}" for x in ratios)) if ratios
                                 else "no learned trial", f"<= 1 + {LIMIT_RTOL:g}",
                                 "" if ratios else "every update was refused (see the solves above): no trial "
                                 "with a learned input to check", role="study"))
    return certs


def certificates(study: CompareStudy, summary: Mapping) -> list[Certificate]:
    """Descent of NOILC, the constrained law's solves, KKT residuals and limits, and each law on the perturbed plants.

    NOILC is a study beside the deployed design (its checks are findings when
    they fail); ZPET-ILC runs the ILC stage's deployed ``L`` and ``Q_ILC`` on
    the deployed loop, so its robustness check is the deployed design's.

    Parameters
    ----------
    study : CompareStudy
        The runs.
    summary : Mapping
        Their metrics.
    """
    certs = _descent_certificates(study) + diagnosis_certificates(summary)
    if study.robust_design is not None:
        cert = study.robust_design.certificate
        certs.append(Certificate(
            "NOILC (robust): update contracts on every stable perturbed plant (frequency domain and lifted)",
            cert.passed, f"max phi = {_f(max(cert.factor.values(), default=float('nan')), 4)} ({cert.worst_case})",
            f"<= {cert.bound:g}", f"unstable loops (not certifiable): {', '.join(cert.unstable) or 'none'}",
            role="study"))
    for v in (v for v in CONSTRAINED if study.limits is not None and v in summary):
        certs += _constrained_certificates(study, v, summary[v])
    for v in study.robust_variants if study.robust else ():
        stable = [rc[v] for rc in study.robust.values() if rc is not None]
        good = [t for t in stable if t.status == "ok" and t.l2_tp[-1] <= t.l2_tp[0]]
        certs.append(Certificate(f"{LABEL[v]}: l2 after {study.spec.robust_trials} trials <= trial 1 on every "
                                 f"stable perturbed plant", len(good) == len(stable),
                                 f"{len(good)}/{len(stable)} stable cases",
                                 "all", f"unstable loops (not run): "
                                        f"{', '.join(summary['settings']['unstable_cases']) or 'none'}",
                                 role=_ROBUST_ROLE.get(v, "study")))
    return certs


def headline(study: CompareStudy, summary: Mapping) -> list[str]:
    """The terminal summary lines.

    Parameters
    ----------
    study : CompareStudy
        The runs.
    summary : Mapping
        Their metrics.
    """
    head = ", ".join(f"{v} {summary[v]['deterministic']['final_l2_tp']:.3g}" for v in VARIANTS
                     if v in summary and "deterministic" in summary[v])
    lines = diagnosis_headline(summary) + [f"ILC comparison: deterministic final l2 [TP] {head}"]
    if study.robust:
        ok = {v: [rc[v] for rc in study.robust.values() if rc is not None] for v in study.robust_variants}
        lines.append("ILC comparison: converging on the stable perturbed plants " + ", ".join(
            f"{v} {sum(1 for t in runs if t.status == 'ok' and t.l2_tp[-1] <= t.l2_tp[0])}/{len(runs)}"
            for v, runs in ok.items()))
    if study.noisy:
        lines.append("ILC comparison: noise amplification " + ", ".join(
            f"{v} {_f(summary[v]['noisy']['noise_amplification'], 3)}" for v in study.noisy))
    return lines


def timings_file(timings: Mapping) -> bytes:
    """``noilc_compare_timings.json``: the wall times, which vary from run to run (kept out of ``summary.json``).

    Parameters
    ----------
    timings : Mapping
        Wall times of the updates.
    """
    return (json.dumps({"note": "wall time of the update step per trial, this run", **timings}, indent=2)
            + "\n").encode()
