"""Stage ``ilc``: ZPET-ILC for multiple spirals (report chapter 4, Fig. 4.5-4.13).

Maps the ``[ilc]`` table onto the design
(:func:`~designer.synthesis.ilc.design.design_ilc`, on the loops of
:func:`~designer.synthesis.ilc.loops.ilc_loops`) and the chapter-4 study
(:func:`~designer.simulation.ilc_study.ilc_study`), and hands both to the
report section :mod:`designer.report.sections.ilc`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from designer.export.coefficients import filter_record
from designer.lti.loop import passthrough_controller
from designer.lti.noncausal import Noncausal
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.report.blocks import ReportSection
from designer.report.sections import ilc as section
from designer.simulation.engine import LoopSimulator
from designer.simulation.ilc_study import IlcStudy, ilc_study, study_trials
from designer.simulation.trials import TrialSetup
from designer.synthesis.ilc.bound import LearningBound, learning_bound, margin_tradeoff
from designer.synthesis.ilc.certificate import CaseResponses, ConvergenceCertificate
from designer.synthesis.ilc.design import IlcDesign, IlcFilters, design_ilc
from designer.synthesis.ilc.loops import IlcLoops, ilc_loops
from designer.synthesis.ilc.q_design import QDesign
from designer.synthesis.ilc.spec import IlcSpec
from designer.synthesis.ilc.verify_grid import verification_cases

NAME = "ilc"
TITLE = "Iterative learning control for multiple spirals"
REQUIRES: tuple[str, ...] = ("plant", "dob", "trajectory", "disturbances", "spiral")

#: Learning models of the learning-filter table's nominal-plant designs (with ``robust_fit`` deployed and
#: ``[ilc] compare_robust_fir``, the cone program's ``robust_fir`` design over the plant cases too).
ALTERNATIVE_MODELS = ("full", "nominal")

_LEARNING_RECORD = {
    "full": "learning filter L = G_ZPET (eq. 4.7) of the full nominal-plant loop",
    "nominal": "learning filter L = G_ZPET (eq. 4.7) of the nominal loop of eq. 3.28",
    "inverse": "learning filter L = two-sided stable inverse of the full nominal-plant loop (offline)",
    "robust_fir": "learning filter L = FIR chosen with Q_ILC by a second-order cone program over every stable plant "
                  "case (eq. 4.9; finite preview, runs in the header)",
    "robust_fit": "learning filter L = long noncausal FIR fitted by least squares to the learning bound's optimal "
                  "F = Q L over every stable plant case, scaled into the certificate of eq. 4.9 and corrected by a "
                  "short FIR chosen by a cone program that holds eq. 4.9 on the design and 10x denser grids "
                  "(Q_ILC = 1; applied offline between trials to the recorded error, with its preview)",
}


@dataclass(frozen=True, kw_only=True)
class IlcData:
    """The design and the trial setup, for the robust variants, the comparison and the campaign.

    Parameters
    ----------
    setup : TrialSetup
        Loop, reference, disturbances and the deployed filters.
    design : IlcDesign
        Deployed, nominal-plant and alternative designs.
    loops : IlcLoops or None
        Nominal loop and plant cases the design was certified on.
    """

    setup: TrialSetup | None
    design: IlcDesign
    loops: IlcLoops | None = None

    @property
    def learning(self) -> Noncausal:
        """``L`` of the deployed design."""
        return self.design.learning

    @property
    def q(self) -> Noncausal:
        """``Q_ILC`` of the deployed design."""
        return self.design.q

    @property
    def certificate(self) -> ConvergenceCertificate | None:
        """Eq. 4.9 certificate of the deployed design."""
        return self.design.certificate

    @property
    def q_design(self) -> QDesign | None:
        """The ``Q_ILC`` optimisation of the deployed design, if any."""
        return self.design.deployed.q_design

    @property
    def case_tu(self) -> CaseResponses:
        """``{case_id: (f_hz, T_u)}`` the certificate checked (``None``: unstable loop)."""
        return self.loops.cases if self.loops is not None else {}

    @property
    def nominal_design(self) -> IlcFilters | None:
        """The deterministic study's nominal-plant design, if any."""
        return self.design.nominal

    def export_filters(self) -> dict:
        """Learning filters for the C header (an offline, two-sided L is in ``coefficients.json`` only)."""
        return self.design.deployed.export_filters()


def _bound(spec: IlcSpec, loops: IlcLoops, design: IlcDesign, study: IlcStudy) -> LearningBound | None:
    """What any LTI learning certified on every stable case reaches on the study's first trials."""
    first = study.deterministic_deployed.first_error_tp
    if first is None or loops.cases.get(loops.nominal_id) is None:
        return None
    errors = {loops.nominal_id: first, **{cid: run.first_error_tp for cid, run in study.cases.items()
                                          if run.first_error_tp is not None}}
    dep = design.deployed

    def deployed_fn(f_hz: np.ndarray) -> np.ndarray:
        return dep.q_response(f_hz) * dep.learning.freqresp(f_hz)

    trials = min(4, spec.trials - 1)
    bound = learning_bound(loops.cases, errors, loops.ts_s, margin=spec.convergence_margin,
                           growth_tolerance=spec.growth_tolerance, trials=trials, deployed_fn=deployed_fn)
    if not spec.bound_margins:
        return bound
    return replace(bound, tradeoff=margin_tradeoff(loops.cases, errors, loops.ts_s, margins=spec.bound_margins,
                                                   growth_tolerance=spec.growth_tolerance, trials=trials))


def run(ctx: RunContext) -> StageOutput:
    """Design, certificate, Theorem 4.1 check and the chapter-4 studies."""
    prob = ctx.problem
    spec = prob.section("ilc")
    ts = prob.ts_s
    plant, sp, tr = ctx.data("plant"), ctx.data("spiral"), ctx.data("trajectory")
    ctrl = ctx.data("dob").shaped
    pss = plant.discrete.ss
    case_models = plant.case_models()
    ctx.progress.step("loops of the plant cases")
    loops = ilc_loops(pss, ctrl.ss(), [(cid, d.ss) for cid, d in case_models],
                      feedforward_zpet=sp.zpet_shaped.zpet)
    ctx.progress.step(f"ILC design ({spec.learning_model} learning model, Q_ILC, convergence certificate)")
    alternatives = ALTERNATIVE_MODELS + (("robust_fir",) if spec.learning_model == "robust_fit"
                                         and spec.compare_robust_fir else ())
    # the fitted filter's correction holds eq. 4.9 on the certificate's denser grid too
    verify = (verification_cases(ctrl.ss(), [(cid, d.ss) for cid, d in case_models])
              if spec.learning_model == "robust_fit" else None)
    design = design_ilc(spec, loops, zpet_spec=prob.section("zpet"), alternatives=alternatives,
                        nominal_study=spec.deterministic_design == "nominal", verify=verify)
    setup = TrialSetup(sim=sp.sim_shaped, y_d_track=tr.pos_track, u1_track=sp.u1_shaped,
                       disturbances=ctx.data("disturbances"), learning=design.learning, q=design.q,
                       model_sim=LoopSimulator(pss, ctrl.ss()),
                       plant_sim=LoopSimulator(pss, passthrough_controller(ts)), writing_mask=tr.writing_mask,
                       preroll_samples=sp.preroll_samples)
    case_sims = {cid: LoopSimulator(d.ss, ctrl.ss()) for cid, d in case_models
                 if cid != loops.nominal_id and loops.cases.get(cid) is not None}
    study = ilc_study(setup, design, spec, progress=ctx.progress.task(study_trials(design, spec), "ILC trials"),
                      case_sims=case_sims)
    ctx.progress.step("learning bound and report section")
    rep = section.IlcReport(spec=spec, loops=loops, design=design, study=study, trajectory=tr,
                            bound=_bound(spec, loops, design, study))
    u_last = study.noisy.u_last_track
    coeffs = {"ilc": {"q_ilc": filter_record(design.q, "track", "track", "zero-phase FIR Q_ILC (eq. 4.12)"),
                      "learning": filter_record(design.learning, "track", "track",
                                                _LEARNING_RECORD[spec.learning_model]),
                      "learned_input": {"file": "arrays/ilc_learned_input_track.npy", "unit": "track",
                                        "ts_s": ts, "shape": [int(u_last.size)],
                                        "description": f"loop input of trial {spec.noisy_trials} of the noisy study"}}}
    return StageOutput(
        summary=section.summary(rep), coefficients=coeffs, arrays={"ilc_learned_input_track": u_last},
        section=ReportSection(TITLE, section.blocks(rep)), certificates=section.certificates(rep),
        published=section.published(rep), data=IlcData(setup=setup, design=design, loops=loops),
        headline=section.headline(rep))
