"""Stage ``noilc_compare``: ZPET-ILC against norm-optimal ILC (nominal and robust design), with and without limits.

Maps the ``[compare]`` and ``[noilc]`` tables onto the robust NOILC design
(:func:`~designer.synthesis.ilc.noilc.robust.robust_noilc_design`, on the
nominal loop, the perturbed plants of the robustness study and the nominal
first-trial error; a design that finds no weights is reported as a failed
study check and the other variants run), then
:func:`~designer.simulation.compare.compare_laws` on the ``ilc`` stage's trial
setup, its metrics (:mod:`designer.simulation.compare_metrics`) and the report
section :mod:`designer.report.sections.compare`. Wall times of the updates
vary from run to run, so they are written to ``noilc_compare_timings.json``
and the report, not to ``summary.json`` (which must be reproducible byte for
byte).
"""

from __future__ import annotations

from designer.errors import InfeasibleDesignError
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.report.blocks import Certificate, ReportSection
from designer.report.sections import compare as section
from designer.simulation.compare import (compare_laws, compare_trials, diagnosis_record, first_trial_error,
                                         learning_loops, needs_robust_design)
from designer.simulation.compare_metrics import metrics, timings
from designer.simulation.compare_spec import without_robust
from designer.synthesis.ilc.noilc.robust import robust_noilc_design

NAME = "noilc_compare"
TITLE = "ZPET-ILC against norm-optimal ILC"
REQUIRES: tuple[str, ...] = ("ilc",)


def run(ctx: RunContext) -> StageOutput:
    """The robust NOILC design, then deterministic, noisy and perturbed-plant trials of every variant."""
    prob = ctx.problem
    spec = prob.section("compare")
    spec.check_problem(prob)
    nspec = prob.section("noilc")
    plant, setup = ctx.data("plant"), ctx.data("ilc").setup
    controller = ctx.data("dob").shaped.ss()
    design, failed = None, []
    if needs_robust_design(spec, nspec):
        nominal, cases = learning_loops(spec, plant.discrete.ss, controller, plant.cases, plant.ts_s)
        try:
            design = robust_noilc_design(nspec.robust, nspec, nominal, cases, first_trial_error(setup))
        except InfeasibleDesignError as exc:
            spec, nspec = without_robust(spec, nspec)
            failed = [Certificate("NOILC (robust): weights that contract on every stable perturbed plant", False,
                                  "none found", "a certified design", str(exc)[:240], role="study")]
    task = ctx.progress.task(max(compare_trials(spec, nspec, plant.cases), 1), "ILC comparison trials")
    study = compare_laws(spec, setup, nspec=nspec, plant_model=plant.discrete.ss, controller=controller,
                         plant_cases=plant.cases, ts_s=plant.ts_s, robust_design=design, progress=task)
    robust = ctx.results.get("robust_ilc")
    robust_ref_l2 = (robust.summary.get("ilc", {}).get("robust", {}).get("reference_l2_tp")
                     if robust is not None else None)
    summary = metrics(study, labels=section.LABEL, zpet_q_betas=ctx.output("ilc").summary["ilc"]["q"]["betas"],
                      robust_ilc_reference_l2_tp=robust_ref_l2)
    diagnosis = diagnosis_record(study)
    if diagnosis is not None and "noilc_constrained" in summary:
        summary["noilc_constrained"]["diagnosis"] = diagnosis
    for c in failed:
        summary["noilc_robust"] = {"status": "infeasible", "message": c.note}
    times = timings(study)
    return StageOutput(summary={"compare": summary},
                       section=ReportSection(TITLE, section.blocks(study, summary, times, robust_ref_l2)),
                       certificates=section.certificates(study, summary) + failed,
                       files={"noilc_compare_timings.json": section.timings_file(times)},
                       headline=section.headline(study, summary) + [f"ILC comparison: {c.note}" for c in failed],
                       data={"deterministic": study.deterministic, "noisy": study.noisy, "reference": study.reference,
                             "robust": study.robust, "limits": study.limits.to_dict() if study.limits else {},
                             "study": study})
