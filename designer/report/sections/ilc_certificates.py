"""Certificates of the ZPET-ILC design and its chapter-4 study (report 4.2-4.3, eq. 4.9).

The deployed design's (role ``"deployed"``: a failure marks the exported
files unverified) and the deterministic study's; reads an
:class:`~designer.report.sections.ilc_report.IlcReport`.
"""

from __future__ import annotations

import numpy as np

from designer.report.blocks import Certificate
from designer.report.sections.ilc_bound import bound_note, fit_certificate
from designer.report.sections.ilc_report import IlcReport, max_error_note, residual
from designer.synthesis.ilc.certificate import NOMINAL_GUARD
from designer.synthesis.ilc.residual import ResidualBand

__all__ = ["certificates"]


def _design_grid_passed(r: IlcReport) -> tuple[int, int]:
    """``(stable cases passing eq. 4.9 on the design grid, stable cases)``, the nominal plant held strictly."""
    cert, unstable = r.design.certificate, r.loops.unstable_cases
    stable = [c for c in cert.case_margin if c not in unstable]
    return sum(1 for c in stable if _design_case_passed(r, c)), len(stable)


def _design_case_passed(r: IlcReport, case_id: str) -> bool:
    """One case on the design grid: the design's certificate, and ``rho <= 1 + NOMINAL_GUARD`` for the nominal plant."""
    cert = r.design.certificate
    strict = case_id != r.loops.nominal_id or cert.rho_max[case_id] <= 1 + _nominal_guard(r) + 1e-12
    return cert.case_passed(case_id) and strict


def _nominal_guard(r: IlcReport) -> float:
    """The nominal plant's ``eps``: :data:`NOMINAL_GUARD` (the growth tolerance if that is smaller)."""
    return min(NOMINAL_GUARD, r.spec.growth_tolerance)


def _convergence_every_case(r: IlcReport) -> Certificate:
    """Eq. 4.9 for the deployed L and Q_ILC on every stable case (an unstable loop is the stability certificate's)."""
    unstable = r.loops.unstable_cases
    n_ok, n_stable = _design_grid_passed(r)
    return Certificate("ILC convergence (eq. 4.9), every stable plant case", n_stable > 0 and n_ok == n_stable,
                       f"{n_ok}/{n_stable} stable cases", "all",
                       (f"unstable loops (judged by the closed-loop stability certificate): {', '.join(unstable)}. "
                        if unstable else "") + r.design.deployed.robust_note[:160], role="deployed")


def _dense_certificate(r: IlcReport) -> list[Certificate]:
    """Eq. 4.9 of the deployed L and Q_ILC on every stable case's grid ten times denser, the nominal strictly."""
    dep, nid, unstable = r.design.deployed, r.loops.nominal_id, r.loops.unstable_cases
    cert = dep.dense_certificate
    if cert is None:
        return []
    stable = [c for c in cert.case_margin if c not in unstable]
    failed = [c for c in stable if not cert.case_passed(c)]
    others = [c for c in stable if c != nid]
    worst = max(others, key=lambda c: cert.rho_max[c]) if others else None
    value = (f"{len(stable) - len(failed)}/{len(stable)} stable cases; nominal max rho {cert.rho_max[nid]:.7f}"
             + (f", perturbed max rho {cert.rho_max[worst]:.6f} ({worst})" if worst else "")
             + f", smallest margin {cert.margin:.3f}")
    guard = cert.tolerance(nid)
    limit = (f"nominal rho <= 1 + {guard:g} (strict eq. 4.9 up to a guard"
             + (f" {cert.growth_tolerance / guard:.0f}x below the growth tolerance" if guard > 0 else "")
             + f"), perturbed rho <= {1 + cert.growth_tolerance:g}, margin >= {cert.required_margin}")
    fails = "; ".join(f"{c}{' (nominal)' if c == nid else ''}: max rho {cert.rho_max[c]:.6f}, margin "
                      f"{cert.case_margin[c]:.3f} (near {cert.case_worst_f_hz[c]:.0f} Hz)" for c in failed)
    return [Certificate(f"ILC convergence (eq. 4.9) on the {cert.grid_factor}x denser grid, every stable case",
                        bool(stable) and not failed, value, limit,
                        "; ".join(x for x in (f"fails: {fails}" if failed else "", f"{cert.n_freq} grid points",
                                              _lifted_note(r)) if x),
                        role="deployed")]


def _lifted_note(r: IlcReport) -> str:
    """The lifted-matrix norms of the finite trial the design has (every stable case's, or the nominal plant's)."""
    dep, n, nid = r.design.deployed, r.loops.lifted_samples, r.loops.nominal_id
    inner = dep.case_lifted_interior_norm
    if inner:
        w = max(inner, key=inner.get)
        return (f"lifted ||I - Q L T_u|| of a {n}-sample trial without {dep.lifted_trim_samples} samples at each "
                f"end: nominal {inner.get(nid, float('nan')):.6f}, largest {inner[w]:.6f} ({w})")
    lifted = dep.certificate.lifted_norm
    return (f"lifted ||I - Q L T_u|| of a {n}-sample trial (nominal): {lifted:.6f}"
            if lifted is not None and np.isfinite(lifted) else "")


def certificates(r: IlcReport) -> list[Certificate]:
    """Convergence of the deployed design, Theorem 4.1 and the deterministic study's checks.

    The deployed design's eq. 4.9 is judged on the design grid and on the grid
    ten times denser, the nominal plant strictly (``rho <= 1`` up to
    :data:`~designer.synthesis.ilc.certificate.NOMINAL_GUARD`), the perturbed
    stable cases with ``[ilc] growth_tolerance``.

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
        Certificate("ILC convergence (eq. 4.9), simulated nominal plant", _design_case_passed(r, nid),
                    f"max rho {cert.rho_max[nid]:.7f}, margin {cert.case_margin[nid]:.3f}",
                    f"rho <= 1 + {_nominal_guard(r):g} (strict; the growth tolerance {spec.growth_tolerance:g} is "
                    f"for the perturbed cases), margin >= {spec.convergence_margin}", role="deployed"),
        _convergence_every_case(r), *_dense_certificate(r),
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
    if r.design.deployed.fit is not None:
        out.append(fit_certificate(r.design.deployed.fit, r.loops.nominal_id))
    if r.design.deployed.case_lifted_interior_norm:
        out.append(_lifted_certificate(r))
    if not r.study.cases:
        return out
    others = {c: v for c, v in red.items() if c != nid}
    worst = min(others, key=others.get)
    out += [
        Certificate("deployed ILC: max-error reduction after 4 trials, nominal plant (simulated)",
                    red[nid] >= _TARGET_NOMINAL, f"{red[nid]:.1%}", f">= {_TARGET_NOMINAL:.0%}",
                    "; ".join(x for x in (bound_note(r.bound, _TARGET_NOMINAL), _residual_note(residual(r))) if x),
                    role="study"),
        Certificate("deployed ILC: max-error reduction after 4 trials, every stable perturbed case (simulated)",
                    others[worst] >= _TARGET_PERTURBED, f"min {others[worst]:.1%} ({worst})",
                    f">= {_TARGET_PERTURBED:.0%}", bound_note(r.bound, _TARGET_PERTURBED, case=True), role="study"),
        Certificate("deployed ILC: l2 norm non-increasing on every stable case (simulated)", all(mono.values()),
                    f"{sum(mono.values())}/{len(mono)} cases", "all",
                    ", ".join(c for c, ok in mono.items() if not ok), role="study"),
    ]
    return out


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
