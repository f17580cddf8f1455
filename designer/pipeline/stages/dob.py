"""Stage ``dob``: optimal plant shaping, Q cutoffs, PD loop and the standard-DOB baseline (report 3.2-3.3).

Maps the ``[shaping]``, ``[dob]`` and ``[loop]`` tables onto
:func:`designer.synthesis.dob.design.design_dob` (the report's replica) and
:func:`designer.synthesis.dob.deployed.deploy_dob` (the deployed DOB: with
``deploy = "joint"`` the joint robust optimum, searched with the
``[dob_joint]`` settings) and hands the result to its
report section (:mod:`designer.report.sections.dob`: text, tables, Fig.
3.8 and 3.10-3.12 analogues, the loop, the summary keys, the certificates and
the report's published numbers beside this run's) and to the coefficient file; every unstable case of its loops is diagnosed
(:func:`designer.analysis.instability.diagnose_dob`: the pole, the plant
mode beside it, the small-gain peak) for the certificates and the summary.
``data`` is the :class:`~designer.synthesis.dob.result.DobDesign` (``.shaped``,
the deployed controller every later stage uses, ``.replica`` and ``.standard``
are :class:`~designer.synthesis.dob.controller.DobController`).
An FRD-only plant (:mod:`designer.synthesis.dob.frd`) gives the same keys,
coefficients and figures from the measured data.
"""

from __future__ import annotations

from designer.analysis.instability import diagnose_dob
from designer.export.coefficients import filter_record
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.plants.spec import PlantModel
from designer.report.sections import dob as report
from designer.synthesis.dob.deployed import deploy_dob
from designer.synthesis.dob.design import design_dob
from designer.synthesis.dob.result import DobDesign

NAME = "dob"
TITLE = "Disturbance observer: optimal plant shaping, Q cutoff and PD loop"
REQUIRES: tuple[str, ...] = ("plant",)


def _coefficients(d: DobDesign, plant: PlantModel) -> dict:
    """The ``dob`` records of ``coefficients.json``: the deployed controller's filters, the notches, ``G_s(s)``.

    The standard baseline is a study (report and summary): the coefficient
    files describe the deployed design only.
    """
    iu, ou = plant.input_unit, plant.output_unit
    out = {}
    for tag, c, fc in (("shaped", d.shaped, d.shaped_q_cutoff_hz),):
        rec = {
            "pd": filter_record(c.pd, ou, iu, "G_PD (Fig. 3.16): PD with derivative filter, e = r - m -> u*"),
            "q": filter_record(c.q, iu, iu, "Q filter (eq. 3.9-3.10), bilinear, f_c = 1/(2 pi tau)"),
            "q_gni_inv": filter_record(c.q_gni_inv, ou, iu, "Q G_ni^-1 (m -> c), z = -1 cancelled exactly"),
            "q_delay": filter_record(c.q_delay, iu, iu, "Q z^-m (u -> c)"),
            "gni": filter_record(c.nominal.gni, iu, ou, "G_ni: nominal model without its delay (eq. 3.27)"),
            "delay_total_samples": int(c.nominal.delay_total),
            "delay_added_samples": int(c.nominal.delay_added),
            "q_cutoff_hz": fc,
        }
        if c.shaping is not None:
            rec["shaping"] = filter_record(c.shaping, iu, iu, "G_s (eq. 3.22), matched pole-zero, before the plant")
        if c.notch is not None:
            rec["notch"] = filter_record(c.notch, iu, iu, "notch filters after the PD (footnote 6 baseline)")
        out[tag] = rec
    if d.joint is not None:
        jd = d.joint.design
        out["notches"] = [{"f_hz": n.f_hz, "zeta": n.zeta, "x": n.x} for n in jd.notches]
        gsc = jd.shaping(plant.ts_s)[0]
        if gsc is not None:
            out["shaping_continuous"] = filter_record(gsc, iu, iu, "G_s(s) of eq. 3.22 (deployed notches)")
        out["shaped"]["q_family"] = jd.family
        out["shaped"]["q_tau_cutoff_hz"] = jd.tau_cutoff_hz
        out["deployed"] = "joint robust optimum (shaped)"
    else:
        out["notches"] = [{"f_hz": n.f_hz, "zeta": n.zeta, "x": n.x} for n in d.shaping.notches]
        out["shaping_continuous"] = filter_record(d.shaping.gs_continuous, iu, iu, "G_s(s) of eq. 3.22")
        out["deployed"] = f"the report's replica ({d.deploy} cutoff)"
    return {"dob": out}


def run(ctx: RunContext) -> StageOutput:
    """Design the shaped DOB and the baseline for the plant of the ``plant`` stage."""
    prob = ctx.problem
    plant = ctx.data("plant")
    sspec, dspec, lspec = prob.section("shaping"), prob.section("dob"), prob.section("loop")
    ctx.progress.step("replica: plant shaping, Q cutoffs, PD loop, standard baseline")
    replica = design_dob(plant, sspec, dspec, lspec)
    ctx.progress.step("deployed DOB" + (" (joint robust search)" if dspec.deploy == "joint" else ""))
    d = deploy_dob(plant, replica, prob.section("dob_joint"), sspec, dspec, lspec)
    ctx.progress.step("diagnoses, figures and certificates")
    diag = diagnose_dob(d)
    return StageOutput(summary=report.summary_dict(d, plant, sspec, diag, lspec, dspec), coefficients=_coefficients(d, plant),
                       section=report.section(d, plant, sspec, dspec, lspec, TITLE, diag),
                       certificates=report.certificates(d, dspec, lspec, diag), headline=report.headline(d),
                       published=report.published(d, plant), data=d)
