"""The whole DOB synthesis of report 3.3 as one call: shaping, delay, Q cutoffs, PD, baseline.

:func:`design_dob` chains the explicit optimisation problems of
:mod:`~designer.synthesis.shaping` (eq. 3.21-3.26),
:mod:`~designer.synthesis.delay_match` (eq. 3.27),
:mod:`~designer.synthesis.q_cutoff` (eq. 3.9-3.20) and
:mod:`~designer.synthesis.pd_design` (Fig. 3.16), builds the shaped
controller and the standard-DOB baseline (:mod:`~designer.synthesis.baseline`,
footnote 6) and verifies both by the closed-loop poles on every plant of the
perturbed set. The pipeline stage ``dob`` only maps the problem file onto
this call and reports the result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.errors import SpecError

__all__ = ["DobDesign", "design_dob"]


@dataclass(frozen=True)
class DobDesign:
    """Everything the ``dob`` stage designed (later stages read ``shaped`` and ``standard``).

    Parameters
    ----------
    shaped : DobController
        Proposed controller: shaping filter, shaped DOB, PD (Fig. 3.16).
    standard : DobController
        Baseline: standard DOB, the same PD cascaded with the notches (footnote 6).
    shaping : ShapingResult
        Notch fit (eq. 3.25) and its certificates.
    delay : DelayMatch
        Phase matching of the shaped DOB (eq. 3.27).
    delay_standard : DelayMatch
        Phase matching of the standard DOB (``G_s = 1``).
    q_standard, q_shaped, q_robust, q_standard_robust : QCutoffResult
        Largest cutoffs: standard DOB (eq. 3.11, 3.15), shaped DOB (eq. 3.19,
        3.20), shaped DOB robust over the plant set, standard DOB robust.
    zero_check : ZeroCheck
        Eq. 3.14's zero condition for the deployed shaped DOB.
    deploy : str
        Which cutoffs the controllers use (``"robust"`` or ``"nominal"``).
    pd : PdDesign
        PD of the shaped loop.
    pd_standard : PdDesign or None
        PD redesigned for the baseline (``loop.baseline_pd = "redesign"``).
    loop_shaped, loop_standard : LoopCheck
        Closed-loop poles and margins per plant case.
    """

    shaped: object
    standard: object
    shaping: object
    delay: object
    delay_standard: object
    q_standard: object
    q_shaped: object
    q_robust: object
    q_standard_robust: object
    zero_check: object
    deploy: str
    pd: object
    pd_standard: object | None
    loop_shaped: object
    loop_standard: object

    @property
    def shaped_q_cutoff_hz(self) -> float:
        """Cutoff of the shaped controller's Q [Hz] (robust or nominal, per ``deploy``)."""
        return (self.q_robust if self.deploy == "robust" else self.q_shaped).f_c_hz

    @property
    def standard_q_cutoff_hz(self) -> float:
        """Cutoff of the baseline's Q [Hz] (robust or nominal, per ``deploy``)."""
        return (self.q_standard_robust if self.deploy == "robust" else self.q_standard).f_c_hz

    def export_filters(self) -> dict:
        """Filters of both controllers for the DSP export (``{name: Zpk | Sos}``).

        ``G_ni`` itself (double pole at ``z = 1``) is not exported; the DOB runs
        ``Q G_ni^-1`` and ``Q`` with the delay ``z^-m`` of ``q_delay``.
        """
        out = {}
        for tag, c in (("shaped", self.shaped), ("standard", self.standard)):
            out[f"{tag}_pd"] = c.pd
            out[f"{tag}_q_gni_inv"] = c.q_gni_inv
            out[f"{tag}_q_delay"] = c.q_delay
            if c.shaping is not None:
                out[f"{tag}_shaping"] = c.shaping
            if c.notch is not None:
                out[f"{tag}_notch"] = c.notch
        return out


def _q_result(plants, nominal, ts, spec, gs, label):
    from designer.synthesis.q_cutoff import delta_pairs, max_q_cutoff

    fd, dd = delta_pairs(plants, nominal, ts, spec, gs)
    fv, dv = delta_pairs(plants, nominal, ts, spec, gs, factor=spec.verify_factor)
    return max_q_cutoff(fd, dd, ts, spec, label, (fv, dv), len(plants))


def _design_loop_pd(plant, cases, q, nominal, gs, notch, loop_spec, dob_spec, label):
    from designer.simulation.loop import closed_loop
    from designer.synthesis._freq import SchurResponse, resonance_grid
    from designer.synthesis.dob import DobController
    from designer.synthesis.pd_design import design_pd, dob_sensitivity, outer_plant

    ts = plant.ts_s
    gs_z = gs.to_zpk() if gs is not None else None
    poles = plant.discrete.ss.poles()
    if gs_z is not None:
        poles = np.concatenate([poles, gs_z.poles])
    f = resonance_grid(1.0, 0.5 / ts * (1 - 1e-5), loop_spec.grid_points, poles, ts, dob_spec.resonance_points)
    plants = [plant.discrete] + ([c for _, c in cases[1:]] if loop_spec.margins_over == "all_cases" else [])

    def outer(p):
        resp = SchurResponse(p.ss)
        return lambda ff: outer_plant(ff, resp(ff), q, nominal, gs_z, notch)

    def inner(p):
        resp = SchurResponse(p.ss)
        return lambda ff: dob_sensitivity(ff, resp(ff), q, nominal, gs_z)

    def is_stable(pd):
        ctrl = DobController(pd, q, nominal, shaping=gs, notch=notch, label=label)
        return closed_loop(plant.discrete.ss, ctrl.ss()).max_pole_radius() < 1.0

    return design_pd(f, [outer(p) for p in plants], loop_spec, ts, is_stable, label,
                     inner_sensitivities=[inner(p) for p in plants])


def design_dob(plant, shaping_spec=None, dob_spec=None, loop_spec=None) -> DobDesign:
    """Design the shaped DOB of Fig. 3.16 and the standard-DOB baseline for ``plant``.

    Parameters
    ----------
    plant : PlantModel
        Plant with a discrete model and its perturbed set (``plant.cases``,
        nominal first).
    shaping_spec : ShapingSpec, optional
        ``[shaping]`` table (defaults: the report's settings).
    dob_spec : DobSpec, optional
        ``[dob]`` table.
    loop_spec : LoopSpec, optional
        ``[loop]`` table.

    Returns
    -------
    DobDesign
    """
    from designer.synthesis.baseline import standard_controller
    from designer.synthesis.delay_match import match_delay
    from designer.synthesis.dob import DobController, nominal_double_integrator, q_filter
    from designer.synthesis.pd_design import LoopSpec, check_loop
    from designer.synthesis.q_cutoff import DobSpec, nominal_zero_check
    from designer.synthesis.shaping import ShapingSpec, design_shaping

    shaping_spec = shaping_spec or ShapingSpec()
    dob_spec = dob_spec or DobSpec()
    loop_spec = loop_spec or LoopSpec()
    if not plant.has_model:
        raise SpecError("the DOB design needs a plant model (catalogue, modes or tf), not FRD data alone",
                        key="plant")
    ts, k0 = plant.ts_s, plant.nominal_gain
    shaping = design_shaping(plant, shaping_spec)
    gs_sos = shaping.sos
    f = np.geomspace(shaping_spec.delay_f_min_hz, shaping_spec.delay_band_hz, 600)
    gp = plant.discrete_freqresp(f)
    delay = match_delay(f, gp * shaping.gs.freqresp(f), k0, ts, shaping_spec.delay_max_steps)
    delay_std = match_delay(f, gp, k0, ts, shaping_spec.delay_max_steps)
    nom_sh = nominal_double_integrator(k0, ts, delay.delay_added)
    nom_std = nominal_double_integrator(k0, ts, delay_std.delay_added)
    cases = plant.case_models() or [(plant.name, plant.discrete)]
    case_plants = [c for _, c in cases]
    q_std = _q_result([plant.discrete], nom_std, ts, dob_spec, None, "standard")
    q_sh = _q_result([plant.discrete], nom_sh, ts, dob_spec, shaping.gs, "shaped")
    q_rob = _q_result(case_plants, nom_sh, ts, dob_spec, shaping.gs, "shaped, robust")
    q_std_rob = _q_result(case_plants, nom_std, ts, dob_spec, None, "standard, robust")
    fc_sh = q_rob.f_c_hz if dob_spec.deploy == "robust" else q_sh.f_c_hz
    fc_std = q_std_rob.f_c_hz if dob_spec.deploy == "robust" else q_std.f_c_hz
    q_s = q_filter(fc_sh, ts, dob_spec.q_family)
    q_b = q_filter(fc_std, ts, dob_spec.q_family)
    zero_check = nominal_zero_check(nom_sh, q_s)
    pd = _design_loop_pd(plant, cases, q_s, nom_sh, gs_sos, None, loop_spec, dob_spec, "shaped")
    shaped = DobController(pd.pd, q_s, nom_sh, shaping=gs_sos, label="shaped")
    pd_std = None
    pd_b = pd.pd
    if loop_spec.baseline_pd == "redesign":
        pd_std = _design_loop_pd(plant, cases, q_b, nom_std, None, gs_sos, loop_spec, dob_spec, "standard")
        pd_b = pd_std.pd
    standard = standard_controller(pd_b, q_b, nom_std, gs_sos)
    loop_sh = check_loop(shaped, cases, "shaped", loop_spec, dob_spec)
    loop_std = check_loop(standard, cases, "standard", loop_spec, dob_spec)
    return DobDesign(shaped, standard, shaping, delay, delay_std, q_std, q_sh, q_rob, q_std_rob, zero_check,
                     dob_spec.deploy, pd, pd_std, loop_sh, loop_std)
