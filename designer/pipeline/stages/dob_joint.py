"""Stage ``dob_joint``: the DOB shaping structure and Q filter chosen jointly, nominally and robustly.

Maps the ``[dob_joint]`` table onto
:func:`designer.synthesis.dob.joint.study.search_jointly` (the branch and
bound over notched modes, delay and Q family on the nominal plant and over
the perturbed set, the fixed-structure table, the dense-grid certificates),
deploys every design of the consequence study with its own PD
(:func:`designer.synthesis.dob.joint.deploy.study_designs`), runs each
controller on the noisy single spiral with the same disturbance seeds (as
the ``spiral`` stage) and hands the result to its report section
(:mod:`designer.report.sections.dob_joint`). With ``global_target_hz`` it
also runs the global feasibility search at that cutoff on the deployed DOB's
search (:func:`designer.synthesis.dob.joint.global_study.global_study`,
seeded with the dob stage's deployed design) and gives its best design the
deployed DOB's certificates (dense ``|S_DOB|``, a PD under ``[loop]`` on
every case, the closed-loop poles). ``data`` is the
:class:`~designer.synthesis.dob.joint.study.JointStudy`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from designer.errors import InfeasibleDesignError
from designer.export.coefficients import filter_record
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.plants.spec import PlantModel
from designer.report.sections import dob_joint as report
from designer.simulation.engine import LoopSimulator
from designer.synthesis.dob.deployed import joint_loop, sdob_peaks_db
from designer.synthesis.dob.joint.deploy import DeployedDesign, study_designs
from designer.synthesis.dob.joint.global_study import (
    GlobalStudy,
    design_params,
    global_study,
)
from designer.synthesis.dob.joint.robust import joint_problem
from designer.synthesis.dob.joint.spec import DobJointSpec
from designer.synthesis.dob.joint.study import JointStudy, StudyRow, search_jointly
from designer.synthesis.dob.pd import LoopSpec
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.zpet import zpet_for_loop

NAME = "dob_joint"
TITLE = "DOB structure and Q filter optimised jointly (nominal and robust)"
REQUIRES: tuple[str, ...] = ("plant", "dob", "trajectory", "disturbances")


def _simulate(ctx: RunContext, plant: PlantModel, deployed: Sequence[DeployedDesign]
              ) -> tuple[tuple[StudyRow, ...], int]:
    """Noisy single-spiral runs of each controller on the same disturbance seeds (as the ``spiral`` stage)."""
    prob = ctx.problem
    sspec, zspec = prob.section("spiral"), prob.section("zpet")
    tr, gen = ctx.data("trajectory"), ctx.data("disturbances")
    pss = plant.discrete.ss
    yd, wm = tr.pos_track, tr.writing_mask
    n_seeds = sspec.n_seeds
    live = [e for e in deployed if e.controller is not None]
    sims, u1 = [], []
    for e in live:
        ctrl = e.controller
        zp = zpet_for_loop(ctrl, zspec, pss)
        sims.append(LoopSimulator(pss, ctrl.ss(), i_max_a=sspec.i_max_a))
        u1.append(zp.apply(yd))
    res = [([], []) for _ in live]
    task = ctx.progress.task(n_seeds * max(len(live), 1), "dob_joint: noisy spirals")
    for s in range(n_seeds):
        dist = gen.trial(s)
        for i, sim in enumerate(sims):
            y = sim.run(u1[i], dist.w_a, dist.d_track, dist.n_track).y_track
            e = yd - y - dist.d_track
            res[i][0].append(float(np.max(np.abs(e[wm]))))
            res[i][1].append(float(np.std(e[wm])))
            task.advance()
    out, k = [], 0
    for e in deployed:
        if e.controller is None:
            out.append(StudyRow(label=e.label, q_cutoff_hz=e.q_cutoff_hz, controller=None, note=e.note,
                                s_dob_peak_db=e.s_dob_peak_db))
            continue
        mx, sd = res[k]
        k += 1
        out.append(StudyRow(label=e.label, q_cutoff_hz=e.q_cutoff_hz, controller=e.controller,
                            pd_crossover_hz=e.pd_crossover_hz, stable_cases=e.loop.n_stable, n_cases=e.loop.n_total,
                            max_error_tp=float(np.mean(mx)), std_error_tp=float(np.mean(sd)),
                            max_error_per_seed_tp=tuple(mx), std_error_per_seed_tp=tuple(sd), note=e.note,
                            s_dob_peak_db=e.s_dob_peak_db))
    return tuple(out), n_seeds


def _coefficients(data: JointStudy, plant: PlantModel) -> dict:
    """The ``dob_joint`` records of ``coefficients.json``: the filters of every joint design studied."""
    iu, ou = plant.input_unit, plant.output_unit
    out = {}
    for r in data.study:
        if r.controller is None or not r.label.startswith("joint"):
            continue
        c = r.controller
        rec = {"pd": filter_record(c.pd, ou, iu, "G_PD (Fig. 3.16)"),
               "q": filter_record(c.q, iu, iu, "Q filter, bilinear"),
               "q_gni_inv": filter_record(c.q_gni_inv, ou, iu, "Q G_ni^-1, z = -1 cancelled exactly"),
               "q_delay": filter_record(c.q_delay, iu, iu, "Q z^-m"),
               "delay_total_samples": int(c.nominal.delay_total), "q_cutoff_hz": r.q_cutoff_hz}
        if c.shaping is not None:
            rec["shaping"] = filter_record(c.shaping, iu, iu, "G_s (eq. 3.22), matched, before the plant")
        out[r.label.replace(" ", "_")] = rec
    return {"dob_joint": out} if out else {}


def _global(ctx: RunContext, plant: PlantModel) -> GlobalStudy:
    """The global feasibility search at ``global_target_hz`` on the dob stage's search, from its deployed design."""
    prob = ctx.problem
    dspec = prob.section("dob")
    spec = replace(prob.section("dob_joint"), margin=dspec.margin, verify_factor=dspec.verify_factor)
    dob = ctx.data("dob")
    cases = list(dob.cases)
    problem = joint_problem(plant, spec, prob.section("shaping"),
                            dspec.sensitivity_peak_max_db - dspec.sensitivity_guard_db, cases)
    starts = [design_params(problem, dob.joint.design)] if dob.joint is not None else []
    g = global_study(problem, spec, spec.global_target_hz, starts, cases, plant.nominal_gain, plant.ts_s)
    return _loop_check(g, plant, cases, spec, prob.section("loop"), dspec) if g.best is not None else g


def _loop_check(g: GlobalStudy, plant: PlantModel, cases: list, spec: DobJointSpec, loop_spec: LoopSpec,
                dob_spec: DobSpec) -> GlobalStudy:
    """The global search's best design with the deployed DOB's other certificates (dense ``|S_DOB|``, PD, poles).

    Its PD is designed under ``[loop]`` on every case and the closed-loop poles of every case are checked,
    as for the deployed DOB.
    """
    d = g.best
    s_db = max(sdob_peaks_db(d, cases, plant.nominal_gain, plant.ts_s, spec))
    try:
        pd, _, loop = joint_loop(d, plant, cases, loop_spec, dob_spec, "global search")
    except InfeasibleDesignError as exc:
        return replace(g, s_dob_peak_db=s_db, loop_note=f"no PD meets [loop]: {exc}")
    return replace(g, s_dob_peak_db=s_db, loop_stable=loop.n_stable, loop_total=loop.n_total,
                   loop_note=f"PD crossover {pd.crossover_hz:.0f} Hz")


def run(ctx: RunContext) -> StageOutput:
    """Nominal and robust structure searches, table reproduction, certificates, curves, consequence study."""
    prob = ctx.problem
    spec = prob.section("dob_joint")
    plant = ctx.data("plant")
    search = search_jointly(plant, spec, prob.section("shaping"))
    times = dict(search.times_s)
    study, n_seeds = (), 0
    if spec.study and plant.has_model:
        t3 = time.perf_counter()
        deployed = study_designs(plant, ctx.data("dob"), search, spec, prob.section("loop"), prob.section("dob"))
        study, n_seeds = _simulate(ctx, plant, deployed)
        times["study_s"] = time.perf_counter() - t3
    glob = None
    if spec.global_target_hz is not None and plant.has_model:
        t4 = time.perf_counter()
        ctx.progress.step(f"global search at {spec.global_target_hz:g} Hz")
        glob = _global(ctx, plant)
        times["global_s"] = time.perf_counter() - t4
    data = JointStudy(search=search, study=study, n_seeds=n_seeds, times_s=times, global_search=glob)
    return StageOutput(summary=report.summary_dict(data, spec), coefficients=_coefficients(data, plant),
                       section=report.section(data, spec, plant, TITLE), certificates=report.certificates(data),
                       published=report.published(data, spec), headline=report.headline(data), data=data)
