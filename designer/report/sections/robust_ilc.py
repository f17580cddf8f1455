"""Report section of the chapter-5 study (report 5.1-5.3, Fig. 5.1-5.7) and of the iteration-domain optimal
gains beside it (report chapter 6): reads a :class:`~designer.simulation.robust_ilc.RobustIlcStudy`."""

from __future__ import annotations

import numpy as np

from designer.report.blocks import Certificate, Table, Text
from designer.report.figures import figure, to_block
from designer.simulation.robust_ilc import ITERATION_GAIN, RobustIlcSpec, RobustIlcStudy

__all__ = ["LABEL", "blocks", "certificates", "summary", "published", "headline", "nu_hat_drift"]

#: Names of the methods in the report.
LABEL = {
    "plain": "plain ILC (eq. 4.5)",
    "averaging": "multi-iteration averaging (5.1)",
    "error_estimation": "repetitive-error estimation (5.2, eq. 5.6-5.7)",
    "disturbance_estimation": "repetitive-disturbance estimation (5.3, eq. 5.15-5.17)",
    "nonrepetitive_only": "reference: nu = 0, no learning (Fig. 5.2)",
    ITERATION_GAIN: "iteration-domain optimal gain (chapter 6)",
}


def _text(study: RobustIlcStudy, spec: RobustIlcSpec) -> Text:
    return Text(
        f"{spec.spirals} spirals per method, the same disturbance realisations for every method (trial j of every "
        f"method sees the same w, eta, n; nu is the same in all trials). Norms of the true error over all samples "
        f"of each trial [TP]; 'final' is the mean over the last {spec.final_trials} trials. A method succeeds if its "
        f"final l2 is within {spec.band:.0%} of the reference without repetitive disturbance. The "
        f"repetitive-disturbance estimator (eq. 5.8-5.14 are missing from the report) is derived in "
        f"designer.synthesis.ilc.laws: T_d^-1 (m_j - T_u u_j) = nu + (eta_j + n_j + P w_j), whose empirical mean "
        f"over trials is the minimum-mean-square estimate of nu; u_j = u_1 - Q L T_d nu_hat (eq. 5.16-5.17 with "
        f"(PC)^-1 = T_d/T_u applied as L T_d), Q a zero-phase low-pass at {spec.estimator_cutoff_hz:g} Hz.")


def _norms_figure(study: RobustIlcStudy, spec: RobustIlcSpec):
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.8)
    trials = np.arange(1, spec.spirals + 1)
    for m, h in study.runs.items():
        ax[0, 0].plot(trials, h.l2_tp, lw=1, label=LABEL[m])
        ax[0, 1].plot(trials, h.linf_tp, lw=1)
    ax[0, 0].set_xlabel("spiral")
    ax[0, 0].set_ylabel("l2 [TP]")
    ax[0, 1].set_xlabel("spiral")
    ax[0, 1].set_ylabel("linf [TP]")
    ax[0, 0].legend(fontsize=6)
    return to_block(fig, "robust_ilc_norms", "Error norms per spiral for the three robust methods, plain ILC and the "
                                             "reference (report Fig. 5.1, 5.2, 5.4, 5.6).")


def nu_hat_drift(nu_hat_track: np.ndarray, nu_track: np.ndarray, ts_s: float) -> tuple[float, float, float]:
    """``(a, b, residual)``: the least-squares fit ``nu_hat - nu = a + b t`` over the trial and its largest residual.

    Every trial starts from the pre-rolled loop state (:class:`~designer.simulation.trials.TrialSetup`,
    ``preroll_samples``); the estimate subtracts the model ``P i`` from the trial's initial plant state, so
    ``a`` [track] and ``b`` [track/s] measure what is left of the rigid body's initial position and velocity
    (zero up to rounding for an exact model); a ``P i`` simulated from rest would leave them in ``nu_hat``.

    Parameters
    ----------
    nu_hat_track, nu_track : numpy.ndarray
        The estimate and the true ``nu`` of one trial [track].
    ts_s : float
        Sample time [s].
    """
    r = np.asarray(nu_hat_track, float) - np.asarray(nu_track, float)
    t = np.arange(r.size) * ts_s
    basis = np.c_[np.ones_like(t), t]
    coef = np.linalg.lstsq(basis, r, rcond=None)[0]
    return float(coef[0]), float(coef[1]), float(np.max(np.abs(r - basis @ coef)))


def _nu_figure(study: RobustIlcStudy, nu_track: np.ndarray, ts_s: float):
    nu_only = study.nu_only
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.4)
    ax[0, 0].semilogy(np.arange(1, nu_only.l2_tp.size + 1), nu_only.l2_tp, "o-")
    ax[0, 0].set_xlabel("trial")
    ax[0, 0].set_ylabel("l2 [TP], nu only (log)")
    t = np.arange(nu_track.size) * ts_s
    sel = t < 0.05
    ax[0, 1].plot(t[sel], nu_track[sel], lw=1.6, label="nu")
    caption = "Repetitive disturbance only: l2 per trial and nu against its estimate (report Fig. 5.7)."
    if nu_only.nu_hat_track is not None:
        a, b, res = nu_hat_drift(nu_only.nu_hat_track, nu_track, ts_s)
        worst = float(np.max(np.abs(np.asarray(nu_only.nu_hat_track) - nu_track)))
        ax[0, 1].plot(t[sel], nu_only.nu_hat_track[sel], "--", lw=1, label="nu_hat")
        caption += (f" The estimate m - P i, with P i simulated from the trial's initial plant state (the loop is "
                    f"pre-rolled on nu), matches nu over the whole trial: max |nu_hat - nu| = {worst:.2g} track "
                    f"(max |nu| {np.max(np.abs(nu_track)):.3g} track); a least-squares fit nu_hat - nu = a + b t "
                    f"gives a = {a:.2g} track, b = {b:.2g} track/s (largest residual {res:.2g} track): no drift "
                    f"of the initial position and velocity is left in the estimate.")
    ax[0, 1].set_xlabel("time [s]")
    ax[0, 1].set_ylabel("[track]")
    ax[0, 1].legend(fontsize=8)
    return to_block(fig, "robust_ilc_nu_estimate", caption)


def _gain_text(study: RobustIlcStudy, spec: RobustIlcSpec) -> Text:
    return Text(
        f"Iteration-domain optimal gain (report chapter 6: filtering in the iteration domain), derived in "
        f"designer.synthesis.ilc.iteration_gain. The law u_(j+1) = u_j + k_j Q L e_j scales the deployed Q L by one "
        f"gain per trial. With e_j = eps_j + v_j (eps_j the repeatable error, v_j the non-repetitive part: zero mean, "
        f"independent across trials, energy spectrum R) and G = T_u Q L, eps_(j+1) = (1 - k_j G) eps_j - k_j G v_j, "
        f"so per frequency P_(j+1) = |1 - k_j G|^2 P_j + k_j^2 |G|^2 R, P_1 the energy spectrum of the first trial's "
        f"repeatable error. The gain minimising the expected error of the next trial is k_j = sum Re(G) P_j / sum "
        f"|G|^2 (P_j + R), clipped to [0, {spec.gain_max:g}]. For G = 1 it is the Kalman filter of a constant "
        f"observed in white noise, k_j = 1/(j + R/P_1) (1/j without a prior, 1/(j + 1) for P_1 = R): the input "
        f"learned from the mean of all trials so far, i.e. multi-iteration averaging whose block grows by one trial "
        f"and which updates after every trial. G, P_1 and R come from the nominal model loop before any trial (R from "
        f"{spec.gain_noise_realisations} realisations of w, eta, n that the study does not use). Convergence: for "
        f"0 <= k <= 1, 1 - k G = (1 - k) + k (1 - G), so |1 - k G| <= (1 - k) + k |1 - G|: every case with "
        f"|1 - Q L T_u| <= 1 + eps keeps |1 - k_j Q L T_u| <= 1 + k_j eps (for eps = 0: Re(G) >= k |G|^2 / 2, "
        f"implied by Re(G) >= |G|^2 / 2), checked on every plant case's grid below. Trials to the floor: the first "
        f"trial from which a method's l2 stays within {spec.floor_band:.0%} of the reference's l2 in the same trial "
        f"(the same realisation of w, eta, n).")


def _floor_figure(study: RobustIlcStudy, spec: RobustIlcSpec):
    fig, ax = figure(1, 2, width_in=9.5, height_in=4.8)
    floor = study.floor_l2_tp
    trials = np.arange(1, floor.size + 1)
    for m, h in study.compared.items():
        line, = ax[0, 0].semilogy(trials, h.l2_tp, lw=1, label=LABEL[m])
        t = study.trials_to_floor[m]
        if t is not None:
            ax[0, 0].plot(t, h.l2_tp[t - 1], "o", ms=4, color=line.get_color())
    ax[0, 0].semilogy(trials, floor, "k--", lw=1, label="floor: " + LABEL["nonrepetitive_only"])
    ax[0, 0].semilogy(trials, (1 + spec.floor_band) * floor, "k:", lw=1, label=f"floor + {spec.floor_band:.0%}")
    ax[0, 0].set_xlabel("spiral")
    ax[0, 0].set_ylabel("l2 [TP]")
    ax[0, 0].legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    gains = study.gain_design.gains
    j = np.arange(1, gains.size + 1)
    ax[0, 1].loglog(j, gains, "o-", ms=3, lw=1, label="k_j")
    ax[0, 1].loglog(j, 1 / j, "k:", lw=1, label="1/j (G = 1, no prior)")
    ax[0, 1].set_xlabel("update j (after spiral j)")
    ax[0, 1].set_ylabel("gain")
    ax[0, 1].legend(fontsize=7)
    return to_block(fig, "robust_ilc_floor", f"l2 per spiral on a log scale with the non-repetitive floor and the "
                                             f"{spec.floor_band:.0%} band (dots: trials to the floor), and the "
                                             f"iteration-domain optimal gains (report chapter 6).")


def _certificate_table(study: RobustIlcStudy) -> Table:
    cert = study.gain_certificate
    rows = tuple((c, round(cert.rho_unit[c], 6), round(cert.rho_max[c], 6), round(cert.growth_bound[c], 6),
                  "yes" if cert.case_passed(c) else "no") for c in cert.rho_max)
    return Table(("case", "max |1 - Q L T_u| (k = 1)", "max_j max |1 - k_j Q L T_u|",
                  "prod_j max |1 - k_j Q L T_u|", f"<= 1 + {cert.growth_tolerance:g}"), rows,
                 "Eq. 4.9 under the iteration-domain gain sequence, per plant case (inf: unstable closed loop)")


def _floor(t: int | None) -> str:
    return "not reached" if t is None else str(t)


def blocks(study: RobustIlcStudy, spec: RobustIlcSpec, nu_track: np.ndarray, ts_s: float) -> tuple:
    """The section's blocks in order.

    Parameters
    ----------
    study : RobustIlcStudy
        The trials.
    spec : RobustIlcSpec
        The table.
    nu_track : numpy.ndarray
        The repeatable disturbance ``nu`` of a trial [track] (beside its estimate).
    ts_s : float
        Sample time [s].
    """
    every = study.compared | {"nonrepetitive_only": study.runs["nonrepetitive_only"]}
    rows = tuple((LABEL[m], round(h.l2_tp[0], 3), round(study.final_l2_tp[m], 3), round(study.final_linf_tp[m], 4),
                  "yes" if study.within_band[m] else "no", _floor(study.trials_to_floor[m])) for m, h in every.items())
    table = Table(("method", "l2 spiral 1", "final l2", "final linf", f"within {spec.band:.0%} of reference",
                   f"trials to the floor ({spec.floor_band:.0%})"), rows,
                  "Chapter 5 methods and the iteration-domain optimal gain")
    out = (_text(study, spec), _norms_figure(study, spec), _nu_figure(study, nu_track, ts_s), table,
           _gain_text(study, spec), _floor_figure(study, spec))
    return out + ((_certificate_table(study),) if study.gain_certificate is not None else ())


def _gain_certificates(study: RobustIlcStudy, spec: RobustIlcSpec) -> list[Certificate]:
    limit = (1 + spec.band) * study.reference_l2_tp
    t_gain, t_avg = study.trials_to_floor[ITERATION_GAIN], study.trials_to_floor["averaging"]
    faster = t_gain is not None and (t_avg is None or t_gain < t_avg)
    certs = [Certificate(f"{LABEL[ITERATION_GAIN]} ends within {spec.band:.0%} of the reference",
                         study.within_band[ITERATION_GAIN], f"{study.final_l2_tp[ITERATION_GAIN]:.3f}",
                         f"<= {limit:.3f}", role="study"),
             Certificate(f"{LABEL[ITERATION_GAIN]} reaches the {spec.floor_band:.0%} floor in fewer trials than "
                         f"multi-iteration averaging", faster, f"{_floor(t_gain)} trials", f"< {_floor(t_avg)}",
                         role="study")]
    cert = study.gain_certificate
    if cert is not None:
        failed = [c for c in cert.rho_max if not cert.case_passed(c)]
        certs.append(Certificate(
            "the gain sequence keeps eq. 4.9 on every case the deployed design keeps", cert.keeps_certified,
            f"{cert.cases_passed}/{cert.cases_total} cases", f"all {len(cert.unit_passed)} with |1 - Q L T_u| <= "
            f"1 + {cert.growth_tolerance:g}", note=("outside: " + ", ".join(failed)) if failed else "",
            role="study"))
    return certs


def certificates(study: RobustIlcStudy, spec: RobustIlcSpec) -> list[Certificate]:
    """Each robust method reaches the reference band; plain ILC does not; the iteration gain's checks.

    Parameters
    ----------
    study : RobustIlcStudy
        The trials.
    spec : RobustIlcSpec
        The table.
    """
    limit = (1 + spec.band) * study.reference_l2_tp
    certs = [Certificate(f"{LABEL[m]} ends within {spec.band:.0%} of the reference", study.within_band[m],
                         f"{study.final_l2_tp[m]:.3f}", f"<= {limit:.3f}", role="study")
             for m in ("averaging", "error_estimation", "disturbance_estimation")]
    certs.append(Certificate("plain ILC under the same noise does not reach the reference band",
                             not study.within_band["plain"], f"{study.final_l2_tp['plain']:.3f}", f"> {limit:.3f}",
                             role="study"))
    return certs + _gain_certificates(study, spec)


def _gain_summary(study: RobustIlcStudy) -> dict:
    h, d, m = study.iteration_gain, study.gain_design, ITERATION_GAIN
    out = {"l2_tp": h.l2_tp.tolist(), "linf_tp": h.linf_tp.tolist(), "final_l2_tp": study.final_l2_tp[m],
           "final_linf_tp": study.final_linf_tp[m], "within_band": study.within_band[m],
           "trials_to_floor": study.trials_to_floor[m], "gains": d.gains.tolist(), "clipped_gains": d.clipped,
           "predicted_measured_l2_tp": d.predicted_l2_tp.tolist()}
    cert = study.gain_certificate
    if cert is not None:
        out["certificate"] = {"cases_passed": cert.cases_passed, "cases_total": cert.cases_total,
                              "keeps_certified": cert.keeps_certified, "rho_max": dict(cert.rho_max),
                              "growth_bound": dict(cert.growth_bound)}
    return out


def summary(study: RobustIlcStudy, spec: RobustIlcSpec) -> dict:
    """The ``ilc.robust.*`` and ``ilc.iteration_gain.*`` summary keys.

    Parameters
    ----------
    study : RobustIlcStudy
        The trials.
    spec : RobustIlcSpec
        The table.
    """
    robust = {
        m: {"l2_tp": h.l2_tp.tolist(), "linf_tp": h.linf_tp.tolist(), "final_l2_tp": study.final_l2_tp[m],
            "final_linf_tp": study.final_linf_tp[m], "within_band": study.within_band[m],
            "trials_to_floor": study.trials_to_floor[m]}
        for m, h in study.runs.items()
    } | {"band": spec.band, "floor_band": spec.floor_band, "reference_l2_tp": study.reference_l2_tp,
         "nu_only_l2_tp": study.nu_only.l2_tp.tolist()}
    return {"ilc": {"robust": robust, "iteration_gain": _gain_summary(study)}}


def published(study: RobustIlcStudy, spec: RobustIlcSpec) -> list[tuple]:
    """Rows of the table of the report's published numbers beside this run.

    Parameters
    ----------
    study : RobustIlcStudy
        The trials.
    spec : RobustIlcSpec
        The table.
    """
    l2, linf, avg = study.final_l2_tp, study.final_linf_tp, study.runs["averaging"]
    return [
        ("reference (nu = 0): l2 / linf [TP]", "4.18 / 0.1245",
         f"{l2['nonrepetitive_only']:.2f} / {linf['nonrepetitive_only']:.4f}",
         "mean over the last trials; the report shows one simulation"),
        ("averaging (M = 7): final l2 [TP]", "about 4.5", f"{l2['averaging']:.2f}", ""),
        ("repetitive-error estimation: final l2 / linf [TP]", "4.4 / 0.12",
         f"{l2['error_estimation']:.2f} / {linf['error_estimation']:.3f}", ""),
        ("repetitive-disturbance estimation: final l2 / linf [TP]", "4.6 / 0.12",
         f"{l2['disturbance_estimation']:.2f} / {linf['disturbance_estimation']:.3f}", ""),
        ("averaging: l2 first update", "5.2 -> 4.8", f"{avg.l2_tp[0]:.2f} -> {avg.l2_tp[spec.average_m]:.2f}", ""),
    ]


def headline(study: RobustIlcStudy) -> list[str]:
    """The terminal summary lines.

    Parameters
    ----------
    study : RobustIlcStudy
        The trials.
    """
    t = study.trials_to_floor
    return ["robust ILC final l2 [TP]: " + ", ".join(f"{m} {study.final_l2_tp[m]:.2f}" for m in study.runs),
            f"iteration-gain ILC: at the floor from trial {_floor(t[ITERATION_GAIN])} (averaging "
            f"{_floor(t['averaging'])}, error_estimation {_floor(t['error_estimation'])}, disturbance_estimation "
            f"{_floor(t['disturbance_estimation'])}), final l2 {study.final_l2_tp[ITERATION_GAIN]:.2f} TP"]
