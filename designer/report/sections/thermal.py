"""Report section of the thermal study (report chapter 6).

It reads a :class:`~designer.simulation.thermal.ThermalStudy`.
"""

from __future__ import annotations

import numpy as np

from designer.report.blocks import Certificate, Table, Text
from designer.report.figures import figure, to_block
from designer.simulation.thermal import ThermalSpec, ThermalStudy
from designer.synthesis.ilc.certificate import ConvergenceCertificate
from designer.synthesis.thermal.laws import LAWS

__all__ = ["LABEL", "LEARNING_LABEL", "COLOR", "blocks", "certificates", "summary", "per_spiral_csv",
           "headline"]

#: Names of the laws and loop variants in the report.
LABEL = {
    "none": "no scaling",
    "report_rule": "report's rule (last measured distance)",
    "estimator": "Kalman estimator (predicted distance)",
    "no_drift": "no drift (cold disk)",
    "estimator_unmapped": "estimator, learned input not mapped",
}

#: Names of the learning laws in the report.
LEARNING_LABEL = {"zpet_ilc": "ZPET-ILC (deployed design)", "noilc": "norm-optimal ILC (unconstrained)"}

#: One colour per law or variant in every figure.
COLOR = {"none": "C0", "report_rule": "C1", "estimator": "C2", "no_drift": "k", "estimator_unmapped": "C3"}


def _drift_text(study: ThermalStudy, spec: ThermalSpec) -> str:
    d = study.drift
    if d.kind == "first_order":
        return (f"first-order rise of the seed-track distance to {d.growth_tracks:g} tracks with time constant "
                f"{d.time_constant_s:g} s (report chapter 6: about 40 tracks, its reference [16])")
    return f"recorded growth from {spec.drift_csv} ({d.t_s.size} points, final {d.growth_tracks:g} tracks)"


def _text(study: ThermalStudy, spec: ThermalSpec) -> Text:
    k = study.kalman
    return Text(
        f"{study.n_spirals} spirals, one per {k.period_s:g} s, through a {_drift_text(study, spec)}. After each "
        f"spiral the distance is measured when the head reaches the far seed track, with noise sigma "
        f"{spec.measurement_sigma_tracks:g} track; the next spiral's velocity profile (SMART acceleration, "
        f"writing speed, deceleration, return) is scaled by s = 1 + p / D_0 (D_0 = {study.stroke_tracks:g} "
        f"tracks), p the law's prediction of the growth. Positions count from the OD seed track, so the end point "
        f"is compared with the other seed track; the error is the mismatch of the two distances whichever seed "
        f"track is the origin. What is simulated how: the end-point error of every spiral follows from the scale, "
        f"(s - 1) D_0 - delta(t); the writing-region error comes from the full closed loop (NSS disturbances, "
        f"learning from spiral to spiral with {', '.join(LEARNING_LABEL.get(n, n) for n in study.learning)}) "
        f"on the first {spec.closed_loop_spirals} spirals, where the "
        f"first-order drift is fastest, every law on the same disturbance realisations. The session starts from "
        f"the input learned in {spec.warmup_trials} trials on the cold disk. The learned input is mapped to the "
        f"scaled reference: its reference-driven part (learned in {spec.reference_trials} deterministic trials "
        f"on the unscaled reference) scales with the reference, the part driven by the repetitive disturbance "
        f"does not. The no-scaling law writes the cold reference every spiral: its loop is the no-drift loop. "
        f"Estimator: Kalman filter on the first-order model x = [delta, g], tau = {k.time_constant_s:g} s, "
        f"process sigmas {k.process_sigma_tracks[0]:g} / {k.process_sigma_tracks[1]:g} track per spiral, prior "
        f"growth {k.prior_growth_tracks:g} +- {k.prior_growth_sigma_tracks:g} tracks; the Riccati recursion from "
        f"the prior converges to the steady-state gain of the DARE, K = [{k.gain_steady[0]:.4f}, "
        f"{k.gain_steady[1]:.4f}] (error dynamics radius {k.error_radius:.4f}). The writer's limits are the "
        f"profile's peak acceleration and speed plus {spec.limit_headroom:.2%}: scales above "
        f"{study.scale_max:.6f} are refused and the largest admissible one is written.")


def _endpoint_figure(study: ThermalStudy, spec: ThermalSpec):
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.6)
    j = np.arange(1, study.n_spirals + 1)
    for law in LAWS:
        ax[0, 0].plot(j, study.endpoint_error_tracks[law], lw=1, color=COLOR[law], label=LABEL[law])
    for law in ("report_rule", "estimator"):
        ax[0, 1].plot(j, study.endpoint_error_tracks[law], lw=0.8, color=COLOR[law], label=LABEL[law])
    for sgn in (1, -1):
        ax[0, 1].axhline(sgn * spec.endpoint_target_tracks, color="k", ls=":", lw=1)
    for a in ax[0]:
        a.set_xlabel("spiral")
        a.set_ylabel("end-point error [track]")
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].legend(fontsize=7)
    return to_block(fig, "thermal_endpoint", f"End-point error per spiral, (s - 1) D_0 - delta(t) (right: the two "
                                             f"scaling laws with the +-{spec.endpoint_target_tracks:g} track target).")


def _writing_figure(study: ThermalStudy):
    runs = list(study.learning.values())
    fig, ax = figure(1, len(runs), width_in=4.8 * len(runs), height_in=3.4, sharey=True)  # one scale
    for a, run in zip(ax[0], runs):
        for v, loop in run.loops.items():
            a.plot(np.arange(1, loop.writing_linf_tp.size + 1), loop.writing_linf_tp, lw=1, color=COLOR[v],
                   ls="--" if v in ("report_rule", "estimator") else "-", label=LABEL[v])
        a.set_yscale("log")
        a.set_title(LEARNING_LABEL.get(run.name, run.name), fontsize=9)
        a.set_xlabel("spiral")
        a.set_ylabel("writing-region max |e| [TP]")
    ax[0, 0].legend(fontsize=7)
    return to_block(fig, "thermal_writing", "Writing-region error per closed-loop spiral (the no-scaling law's loop "
                                            "is the no-drift loop); one error scale for every learning law.")


def _drift_figure(study: ThermalStudy):
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.6)
    t = study.t_measure_s
    ax[0, 0].plot(t, study.measured_tracks, ".", ms=2, color="0.6", label="measured")
    ax[0, 0].plot(t, study.true_growth_tracks, "k", lw=1.2, label="true growth delta(t)")
    est = study.schedules["estimator"].kalman
    if est is not None:
        ax[0, 0].plot(t, est.predicted_tracks, lw=1, color=COLOR["estimator"], label="estimator prediction")
    ax[0, 0].set_xlabel("time [s]")
    ax[0, 0].set_ylabel("growth [track]")
    ax[0, 0].legend(fontsize=7)
    for law in ("report_rule", "estimator"):
        ax[0, 1].plot(t, np.asarray(study.schedules[law].predicted_tracks) - study.true_growth_tracks, lw=0.8,
                      color=COLOR[law], label=LABEL[law])
    ax[0, 1].set_xlabel("time [s]")
    ax[0, 1].set_ylabel("prediction - true [track]")
    ax[0, 1].legend(fontsize=7)
    return to_block(fig, "thermal_drift", "The drift, its measurements and the estimator's prediction (left); "
                                          "prediction errors of both laws (right).")


def _table(study: ThermalStudy) -> Table:
    main = study.main
    rows = []
    for law in LAWS:
        e = study.endpoint_error_tracks[law]
        rows.append((LABEL[law], round(float(np.max(np.abs(e))), 4), round(float(np.sqrt(np.mean(e**2))), 4),
                     len(study.refused[law]), round(main.writing_error_max_tp(law), 4),
                     f"{main.forced_bound_tp[law]:.3g}"))
    return Table(("law", "max |end-point error| [track]", "rms end-point error [track]", "refused scales",
                  f"writing-region max |e| [TP], {study.main.name}", "forced-error bound [TP]"), tuple(rows),
                 "Scaling laws over the session")


def _writing_table(study: ThermalStudy) -> Table:
    variants = list(study.main.loops)
    rows = tuple((LEARNING_LABEL.get(r.name, r.name), *(round(r.writing_error_max_tp(v), 4) for v in variants))
                 for r in study.learning.values())
    return Table(("learning law", *(LABEL[v] for v in variants)), rows,
                 "Largest writing-region error over the closed-loop spirals [TP]")


def blocks(study: ThermalStudy, spec: ThermalSpec) -> tuple:
    """The section's blocks in order.

    Parameters
    ----------
    study : ThermalStudy
        The session.
    spec : ThermalSpec
        The table.
    """
    conv = Text(
        f"Learning under scaling: with r_0 = y_d - T_u u_ref the residual of the unscaled reference "
        f"(||r_0||_2 = {study.main.residual_l2_tp:.4g} TP, {study.main.name}), the true error obeys e_(j+1) = "
        f"(1 - T_u Q L) e_j + (s_(j+1) - s_j) r_0 + disturbance terms: the iteration map is the deployed design's "
        f"(eq. 4.9), unchanged by the scaling, and the scale steps only force it. With |1 - T_u Q L| <= 1 + eps "
        f"(eps = {study.main.growth_tolerance:g}, the ilc certificate) the forced error is at most (1 + eps)^n "
        f"sum_j |s_(j+1) - s_j| ||r_0||_2 (Parseval), listed per law. Without the mapping the learning law alone "
        f"must absorb (s_(j+1) - s_j) y_d each spiral, y_d reaching {study.stroke_tracks:g} tracks.")
    return (_text(study, spec), _drift_figure(study), _endpoint_figure(study, spec), _writing_figure(study),
            _table(study), _writing_table(study), conv)


def certificates(study: ThermalStudy, spec: ThermalSpec, ilc_certificate: ConvergenceCertificate | None) \
        -> list[Certificate]:
    """End-point target, writing error within the band of the no-drift run, convergence kept (role "study").

    Parameters
    ----------
    study : ThermalStudy
        The session.
    spec : ThermalSpec
        The table.
    ilc_certificate : ConvergenceCertificate or None
        The deployed ILC design's eq. 4.9 certificate.
    """
    e_max = float(np.max(np.abs(study.endpoint_error_tracks["estimator"])))
    zpet = study.learning.get("zpet_ilc")
    ilc_ok = ilc_certificate is not None and ilc_certificate.passed
    certs = [Certificate(f"estimator: end-point error below {spec.endpoint_target_tracks:g} track on every spiral",
                         e_max < spec.endpoint_target_tracks, f"{e_max:.4f} track",
                         f"< {spec.endpoint_target_tracks:g}", role="study")]
    for run in study.learning.values():
        w = run.writing_error_max_tp("estimator")
        limit = (1 + spec.writing_band) * run.writing_error_max_tp("no_drift")
        certs.append(Certificate(f"estimator, {run.name}: writing-region error within {spec.writing_band:.0%} of "
                                 f"the no-drift run", w <= limit, f"{w:.4f} TP", f"<= {limit:.4f} TP", role="study"))
    if zpet is not None:
        bound, w0 = zpet.forced_bound_tp["estimator"], zpet.writing_error_max_tp("no_drift")
        certs.append(Certificate(
            "the scaling keeps ZPET-ILC convergence (eq. 4.9 of the deployed design, forced error bounded)",
            ilc_ok and bound <= spec.writing_band * w0, f"bound {bound:.3g} TP",
            f"<= {spec.writing_band * w0:.3g} TP with eq. 4.9 passed",
            note="" if ilc_ok else "the deployed ILC design's eq. 4.9 certificate did not pass", role="study"))
    return certs + [
        Certificate("drift estimator: steady-state error dynamics stable", study.kalman.error_radius < 1,
                    f"radius {study.kalman.error_radius:.6f}", "< 1", role="study"),
    ]


def summary(study: ThermalStudy, spec: ThermalSpec) -> dict:
    """The ``thermal.*`` summary keys.

    Parameters
    ----------
    study : ThermalStudy
        The session.
    spec : ThermalSpec
        The table.
    """
    main = study.main
    out: dict = {law: {"endpoint_error_max_tracks": float(np.max(np.abs(study.endpoint_error_tracks[law]))),
                       "writing_error_max_tp": main.writing_error_max_tp(law),
                       "refused_spirals": len(study.refused[law]), "forced_bound_tp": main.forced_bound_tp[law]}
                 for law in LAWS}
    out["no_drift"] = {"writing_error_max_tp": main.writing_error_max_tp("no_drift")}
    out["learning"] = {r.name: {v: {"writing_error_max_tp": r.writing_error_max_tp(v)} for v in r.loops}
                       for r in study.learning.values()}
    out |= {"main_learning": main.name, "spirals": study.n_spirals, "closed_loop_spirals": spec.closed_loop_spirals,
            "scale_max": study.scale_max, "estimator_gain_steady": study.kalman.gain_steady.tolist()}
    return {"thermal": out}


def per_spiral_csv(study: ThermalStudy) -> str:
    """The per-spiral table as CSV text (round-trip floats), for ``thermal_per_spiral.csv``.

    Parameters
    ----------
    study : ThermalStudy
        The session.
    """
    names, table = study.per_spiral_table()
    lines = [",".join(names)] + [",".join(repr(float(v)) for v in row) for row in table]
    return "\n".join(lines) + "\n"


def headline(study: ThermalStudy) -> list[str]:
    """The terminal summary lines.

    Parameters
    ----------
    study : ThermalStudy
        The session.
    """
    e = {law: float(np.max(np.abs(study.endpoint_error_tracks[law]))) for law in LAWS}
    return ["thermal end-point error max [track]: " + ", ".join(f"{law} {v:.3f}" for law, v in e.items())] + [
        f"thermal writing-region error max [TP], {r.name}: no drift {r.writing_error_max_tp('no_drift'):.4f}, "
        f"report rule {r.writing_error_max_tp('report_rule'):.4f}, estimator {r.writing_error_max_tp('estimator'):.4f}"
        for r in study.learning.values()]
