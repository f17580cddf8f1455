"""The ``shaping.*``, ``dob.*`` and ``loop.*`` summary keys of the ``dob`` stage (JSON-safe).

``loop.*`` describes the loop of the **deployed** controller (the one in the
coefficient files and every later stage): with ``deploy = "joint"`` the joint
optimum's PD and its closed loops, the report's replica then under
``loop.replica.*``. Each unstable case of a loop is listed with its computed
diagnosis (pole, plant mode, small-gain peak:
:mod:`designer.analysis.instability`) under ``dob.<loop>.unstable``.
"""

from __future__ import annotations

import numpy as np

from designer.analysis.instability import DobDiagnoses
from designer.plants.spec import PlantModel
from designer.report.sections.dob_deployed import deployed_summary
from designer.report.sections.dob_loop_figures import case_responses, plant_side_margins
from designer.synthesis.dob.margins import Margins
from designer.synthesis.dob.nyquist import NyquistCount
from designer.synthesis.dob.pd import LoopCheck, LoopSpec, PdDesign
from designer.synthesis.dob.q_cutoff import DobSpec, QCutoffResult
from designer.synthesis.dob.result import DobDesign
from designer.synthesis.dob.shaping import ShapingSpec

__all__ = ["summary_dict", "NA_POLES"]

#: What a model-only number reads for an FRD-only design.
NA_POLES = "n/a (FRD only)"
_NA_ROBUST = "n/a (FRD only: one measured plant, no perturbed set)"


def _num(x: float) -> float | None:
    """JSON-safe float (None if not finite)."""
    x = float(x)
    return x if np.isfinite(x) else None


def _margins_dict(m: Margins) -> dict:
    return {"crossover_hz": _num(m.crossover_hz), "n_crossovers": m.n_crossovers,
            "phase_margin_deg": _num(m.phase_margin_deg), "phase_margin_all_deg": _num(m.phase_margin_all_deg),
            "gain_margin_db": _num(m.gain_margin_db), "sensitivity_peak_db": _num(m.sensitivity_peak_db)}


def _q_dict(q: QCutoffResult | None) -> dict | str:
    if q is None:
        return _NA_ROBUST
    return {"q_cutoff_hz": q.f_c_hz, "tau_s": q.tau_s, "small_gain_peak": q.verify_peak,
            "small_gain_peak_f_hz": q.verify_peak_f_hz, "design_peak": q.design_peak, "binding_f_hz": q.binding_f_hz,
            "closed_form_hz": q.exact_f_c_hz, "scan_hz": q.scan_f_c_hz, "solver_status": q.status,
            "solver_iterations": q.iterations, "n_plants": q.n_plants, "verify_points": q.verify_points}


def _nyquist_dict(n: NyquistCount) -> dict:
    return {"unstable_poles": n.unstable_poles, "phase_change_deg": n.phase_change_deg,
            "f_first_hz": n.f_first_hz, "f_last_hz": n.f_last_hz, "delta_allowed_below_first": n.delta_allowed,
            "delta_measured_at_first": n.delta_measured, "gain_allowed_above_last": _num(n.gain_allowed),
            "gain_measured_at_last": n.gain_measured, "max_phase_step_deg": n.max_phase_step_deg,
            "edges_ok": n.edges_ok, "stable": n.stable}


def _loop_dict(pdd: PdDesign, lc: LoopCheck, ls: LoopCheck, unit: str, frd: bool) -> dict:
    """One PD loop (its design, its closed loops per case, beside the standard baseline's)."""
    cases = [{"case_id": a.case_id, "shaped_max_pole_radius": NA_POLES if frd else a.max_pole_radius,
              "shaped_stable": a.stable,
              "shaped_small_gain_peak": a.small_gain_peak,
              "standard_max_pole_radius": NA_POLES if frd else b.max_pole_radius,
              "standard_stable": b.stable, **{f"shaped_{k}": v for k, v in _margins_dict(a.margins).items()},
              **{f"standard_{k}": v for k, v in _margins_dict(b.margins).items()},
              **({"shaped_nyquist": _nyquist_dict(a.nyquist), "standard_nyquist": _nyquist_dict(b.nyquist)}
                 if frd else {})}
             for a, b in zip(lc.cases, ls.cases)]
    return {**_margins_dict(pdd.margins), "kp": pdd.kp, "kd_s": pdd.kd_s, "gain_unit": unit,
            "zero_ratio": pdd.zero_ratio, "derivative_filter_hz": pdd.derivative_filter_hz,
            "stable_cases": lc.n_stable, "total_cases": lc.n_total,
            "unstable_cases": [c.case_id for c in lc.unstable],
            "worst_phase_margin_deg": _num(min(c.margins.phase_margin_deg for c in lc.cases)),
            "worst_gain_margin_db": _num(min(c.margins.gain_margin_db for c in lc.cases)),
            "max_sensitivity_peak_db": _num(max(c.margins.sensitivity_peak_db for c in lc.cases)),
            "search_evaluations": pdd.n_evaluated, "rejected_unstable": pdd.rejected_unstable, "cases": cases}


def _shaping_dict(d: DobDesign) -> dict:
    sh = d.shaping
    return {"notch_f_hz": [n.f_hz for n in sh.notches], "notch_zeta": [n.zeta for n in sh.notches],
            "notch_x": list(sh.x), "selection": sh.selection, "fit_band_hz": [float(sh.f_hz[0]), float(sh.f_hz[-1])],
            "residual_rms_db": sh.fit.residual_rms_db, "solver_status": sh.fit.status,
            "solver_iterations": sh.fit.iterations, "kkt_residual": sh.fit.kkt_residual,
            "grid_best_rms_db": float(np.sqrt(sh.fit.grid.best_objective)),
            "grid_points_per_dim": sh.fit.grid.points_per_dim,
            "delay_steps": d.delay.delay_added, "delay_steps_standard": d.delay_standard.delay_added,
            "delay_rms_phase_error_deg": list(d.delay.rms_phase_error_deg),
            "delay_band_hz": list(d.delay.band_hz)}


def _cases_certified(d: DobDesign) -> int:
    """Plant cases on which every per-case certificate of the deployed design passes.

    The joint optimum: closed-loop poles inside the unit circle, ``|Q Delta_bar| < 1`` and ``|S_DOB|`` within
    its limit on the certificate grid; the replica: its closed-loop poles.
    """
    j = d.joint
    if j is None:
        return d.loop_shaped.n_stable
    return sum(c.stable and sg.passed and s <= j.s_dob_max_db + 1e-6
               for c, sg, s in zip(j.loop.cases, j.small_gain.cases, j.s_dob_peak_db))


def _dob_dict(d: DobDesign, diag: DobDiagnoses) -> dict:
    joint = d.joint
    deployed = (deployed_summary(d) if joint is not None else {"design": "replica", "replica_cutoff": d.deploy})
    loop = joint.loop if joint is not None else d.loop_shaped
    deployed.update({"cases_certified": _cases_certified(d), "cases_total": loop.n_total,
                     "unstable": diag.summary("deployed" if joint is not None else "replica")})
    standard = _q_dict(d.q_standard)
    if isinstance(standard, dict):
        standard["unstable"] = diag.summary("standard")
    return {"margin": d.q_shaped.margin, "deploy": d.deploy, "standard": standard,
            "shaped": _q_dict(d.q_shaped), "robust": _q_dict(d.q_robust),
            "standard_robust": _q_dict(d.q_standard_robust),
            "cutoff_ratio_shaped_to_standard": d.q_shaped.f_c_hz / d.q_standard.f_c_hz,
            "deployed": {"shaped_q_cutoff_hz": d.shaped_q_cutoff_hz,
                         "standard_q_cutoff_hz": d.standard_q_cutoff_hz,
                         "shaped_delay_total_samples": d.shaped.nominal.delay_total,
                         "standard_delay_total_samples": d.standard.nominal.delay_total, **deployed},
            "replica": {"q_cutoff_hz": d.replica_q_cutoff_hz, "stable_cases": d.loop_shaped.n_stable,
                        "total_cases": d.loop_shaped.n_total, "unstable": diag.summary("replica")},
            "replica_q_cutoff_hz": d.replica_q_cutoff_hz,
            "nominal_zeros_ok": d.zero_check.passed}


def _plant_side(d: DobDesign, plant: PlantModel, lspec: LoopSpec, dspec: DobSpec) -> dict:
    """Worst margins of the deployed loop broken at the plant input or output (the loop check's grids)."""
    ms = plant_side_margins(case_responses(d, plant, lspec, dspec))
    if not ms:
        return {}
    return {"plant_worst_phase_margin_deg": _num(min(m.phase_margin_deg for m in ms)),
            "plant_worst_gain_margin_db": _num(min(m.gain_margin_db for m in ms)),
            "plant_max_sensitivity_peak_db": _num(max(m.sensitivity_peak_db for m in ms))}


def summary_dict(d: DobDesign, plant: PlantModel, sspec: ShapingSpec | None = None,
                 diagnoses: DobDiagnoses | None = None, lspec: LoopSpec | None = None,
                 dspec: DobSpec | None = None) -> dict:
    """The ``shaping.*``, ``dob.*`` and ``loop.*`` summary keys (module doc).

    Parameters
    ----------
    d : DobDesign
        The design.
    plant : PlantModel
        The plant (units of the PD gains).
    sspec : ShapingSpec, optional
        The ``[shaping]`` table (FRD-only designs: the fit weights).
    diagnoses : DobDiagnoses, optional
        The computed diagnoses of the unstable cases (:func:`~designer.analysis.instability.diagnose_dob`).
    lspec, dspec : LoopSpec, DobSpec, optional
        The ``[loop]`` and ``[dob]`` tables: with both, the ``loop.plant_*`` keys (the deployed loop broken at
        the plant input or output, :mod:`designer.report.sections.dob_loop_figures`).
    """
    diag = diagnoses if diagnoses is not None else DobDiagnoses()
    ls = d.loop_standard
    frd = d.basis == "frd"
    unit = f"{plant.input_unit}/{plant.output_unit}"
    standard = {**_margins_dict(ls.cases[0].margins), "stable_cases": ls.n_stable, "total_cases": ls.n_total,
                "unstable_cases": [c.case_id for c in ls.unstable],
                "pd": "redesigned" if d.pd_standard is not None else "same as shaped"}
    replica_loop = _loop_dict(d.pd, d.loop_shaped, ls, unit, frd)
    if d.joint is not None:
        loop = {**_loop_dict(d.joint.pd, d.joint.loop, ls, unit, frd), "design": "deployed (joint)",
                "replica": replica_loop}
    else:
        loop = {**replica_loop, "design": "deployed (replica)"}
    loop["standard"] = standard
    deployed_cases = (d.joint.loop if d.joint is not None else d.loop_shaped).cases
    loop["max_output_sensitivity_peak_db"] = _num(max(c.margins.output_sensitivity_peak_db
                                                      for c in deployed_cases))
    if lspec is not None and dspec is not None:
        loop.update(_plant_side(d, plant, lspec, dspec))
    out = {"shaping": _shaping_dict(d), "dob": _dob_dict(d, diag), "loop": loop}
    if frd:
        sh = d.shaping
        out["shaping"].update({
            "basis": "frd", "fit_points": int(sh.f_hz.size), "fit_weights": getattr(sspec, "frd_fit_weights", None),
            "identified_modes": [{"f_hz": m.f_hz, "zeta": m.zeta, "peak_f_hz": m.peak_f_hz, "peak_db": m.peak_db,
                                  "dominance_db": m.dominance_db, "zeta_half_power": _num(m.zeta_half_power),
                                  "fit_points": m.fit_points, "fit_band_hz": list(m.fit_band_hz),
                                  "fit_residual": m.fit_residual,
                                  "notched": any(abs(n.f_hz - m.f_hz) < 1e-9 for n in sh.notches)}
                                 for m in sh.identified]})
        out["dob"]["basis"] = "frd"
        out["dob"]["grid"] = "measured points (design = verification grid)"
        out["loop"]["stability_basis"] = ("Nyquist count on the measured data (assumption A1: the plant's only "
                                          "poles on or outside the unit circle are the rigid-body double pole at "
                                          "z = 1; A2/A3 at the band edges, see nyquist)")
        out["loop"]["closed_loop_poles"] = NA_POLES
    return out
