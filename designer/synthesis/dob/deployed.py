"""The deployed DOB: the joint robust optimum with its PD, certified on every plant case.

:func:`deploy_dob` takes the report's replica of :func:`~designer.synthesis.dob.design.design_dob`
and, with ``[dob] deploy = "joint"``, replaces its deployed controller by the
optimum of the joint structure / Q-filter search over the whole plant set
(:func:`~designer.synthesis.dob.joint.robust.robust_optimum`: notch subset,
centres and dampings, added delay, Q family and cutoff under the small-gain
bound and the ``|S_DOB|`` limit at every grid point of every case), a PD
designed for it with the ``[loop]`` limits imposed on every case
(:func:`~designer.synthesis.dob.design.design_loop_pd`), and its
certificates: the small-gain bound and ``|S_DOB|`` per case on a grid
``verify_factor`` times denser with the actual discrete filters, and the
closed-loop poles and margins of every case
(:func:`~designer.synthesis.dob.pd.check_loop`). The replica stays in the
record (``replica``) for the side-by-side with the report.

With ``[dob_joint] deploy_global_target_hz`` and a branch-and-bound design
certified below it, the global step
(:func:`~designer.synthesis.dob.joint.global_step.global_step`: differential
evolution at the target on the local optimum's notch set and its supersets
by one candidate, seeded with the local optimum) follows; a design it finds
that is certified at or above the target (the dense grid, its PD under
``[loop]`` on every case, every closed loop stable) is deployed, the best
``J`` of those: the target is the cutoff, so such a design replaces the
branch and bound's design whatever their ``J`` (:func:`_global`).

Every limit's role at the deployed design is computed
(:mod:`~designer.synthesis.dob.roles`): which DOB limit sets the cutoff, on
which case and at which frequency, and the tightest ``[loop]`` limit of its PD.

When no certified design reaches ``[dob] cutoff_min_hz``,
:class:`~designer.errors.InfeasibleDesignError` names the relaxations that the
optimiser's own designs make feasible (:mod:`~designer.synthesis.dob.relax`):
the cutoff floor lowered to the best certified cutoff found, and the
``|S_DOB|`` limit at which a design of the search reaches the floor; a PD that
cannot meet ``[loop]`` gets the smallest relaxation of each limit by bisection.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from designer.errors import InfeasibleDesignError, SpecError
from designer.lti.convert import to_sos
from designer.plants.modal import DiscretePlant
from designer.plants.spec import PlantModel
from designer.synthesis.dob.controller import DobController, nominal_double_integrator
from designer.synthesis.dob.design import design_loop_pd
from designer.synthesis.dob.joint.certify import certificate_grid, certify_design
from designer.synthesis.dob.joint.global_step import global_step
from designer.synthesis.dob.joint.global_study import design_params
from designer.synthesis.dob.joint.qfamily import q_family, warped_rad_s
from designer.synthesis.dob.joint.reach import cutoff_reachable
from designer.synthesis.dob.joint.robust import RobustOptimum, joint_problem, robust_optimum
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.sensitivity import SdobLimit
from designer.synthesis.dob.joint.spec import DobJointSpec, JointDesign
from designer.synthesis.dob.margins import dob_sensitivity
from designer.synthesis.dob.pd import LoopCheck, LoopSpec, PdDesign, check_loop
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.dob.relax import (
    best_found,
    cutoff_relaxation,
    pd_relaxation,
    sdob_at_floor,
    sdob_relaxation,
)
from designer.synthesis.dob.result import DobDesign, JointDeployment
from designer.synthesis.dob.roles import dob_constraint_roles, loop_constraint_roles
from designer.synthesis.dob.shaping import ShapingSpec

__all__ = ["deploy_dob", "joint_loop", "sdob_peaks_db"]


def sdob_peaks_db(design: JointDesign, cases, k0: float, ts_s: float, spec: DobJointSpec) -> tuple[float, ...]:
    """``max |S_DOB|`` per case [dB] on the certificate grid of :func:`~designer.synthesis.dob.joint.certify.certify_design`.

    Parameters
    ----------
    design : JointDesign
        The design.
    cases : sequence of (str, DiscretePlant)
        The plant set.
    k0 : float
        Nominal gain ``K0``.
    ts_s : float
        Sample time [s].
    spec : DobJointSpec
        Grid settings (``grid_points x verify_factor`` log points, refined at every root).
    """
    q, gs = design.q(ts_s), design.shaping(ts_s)[1]
    nominal = nominal_double_integrator(k0, ts_s, design.delay_steps)
    return tuple(float(20 * np.log10(np.max(np.abs(dob_sensitivity(c.f_hz, c.plant, q, nominal, gs)))))
                 for c in certificate_grid(design, cases, k0, ts_s, spec))


def _dense_cutoff(design: JointDesign, cases, k0: float, ts_s: float, spec: DobJointSpec, s_max_db: float
                  ) -> JointDesign:
    """The design with its cutoff lowered, if needed, until ``|S_DOB| <= s_max_db`` on the certificate grid.

    The search imposes the limit (less its guard) on its own grid; the
    certificate grid is ``verify_factor`` times denser and also resolves the
    notches' roots, where a peak between design-grid points can be higher.
    ``Delta_bar`` there does not depend on the cutoff, so the largest cutoff
    that meets the limit (and ``|Q Delta| <= 1 - margin``) at every point of
    every case follows from the ladder of
    :meth:`~designer.synthesis.dob.joint.sensitivity.SdobLimit.cutoff`.
    """
    vf = spec.verify_factor
    grid = certificate_grid(design, cases, k0, ts_s, spec)
    f, dc = np.concatenate([c.f_hz for c in grid]), np.concatenate([c.delta for c in grid])
    th = 2 * np.pi * f * ts_s
    mt = (1 + design.delay_steps) * th
    pts = (np.ascontiguousarray(warped_rad_s(f, ts_s) / (2 * np.pi)), np.cos(mt), np.sin(mt))
    lim = SdobLimit(s_max_db)
    fam = q_family(design.family)
    f_tau, _ = lim.cutoff(pts, dc, fam, 1.0 - spec.margin, design.tau_cutoff_hz)
    if f_tau >= design.tau_cutoff_hz or f_tau <= 0:
        return design
    f_tau = lim.refine(pts, dc, fam, 1.0 - spec.margin, f_tau, design.tau_cutoff_hz)
    qd = np.max(np.sqrt(fam.mag2((2 * np.pi * pts[0] / (2 * np.pi * f_tau)) ** 2)) * np.abs(dc))
    binding = "small-gain" if qd >= (1.0 - spec.margin) * (1 - 1e-3) else "S_DOB"
    return replace(design, tau_cutoff_hz=f_tau, q_cutoff_hz=fam.kappa * f_tau,
                   objective=design.objective + float(np.log(f_tau / design.tau_cutoff_hz)), binding=binding,
                   method=design.method + f"; cutoff lowered from {design.q_cutoff_hz:.1f} Hz to meet the limits on "
                                          f"the {vf}x grid")


def _no_design(plant: PlantModel, problem, opt, best: JointDesign | None, certified, joint_spec: DobJointSpec,
               shaping_spec: ShapingSpec, dob_spec: DobSpec) -> str:
    """The message when no certified design reaches ``dob.cutoff_min_hz``: the relaxations the search found."""
    low = best if best is not None else best_found(problem, opt)
    msgs = [cutoff_relaxation(certified(low) if best is None else low, problem.cands, dob_spec)] if low else []
    at_floor = sdob_at_floor(problem, opt, dob_spec)
    if at_floor is not None:
        msgs.append(at_floor)
    return "; or ".join(msgs) if msgs else sdob_relaxation(plant, joint_spec, shaping_spec, dob_spec)


def _all_cases(loop_spec: LoopSpec) -> LoopSpec:
    """The ``[loop]`` limits imposed on every case (the deployed PD)."""
    return replace(loop_spec, margins_over="all_cases")


def joint_loop(design: JointDesign, plant: PlantModel, cases: Sequence[tuple[str, DiscretePlant]],
               loop_spec: LoopSpec, dob_spec: DobSpec, label: str) -> tuple[PdDesign, DobController, LoopCheck]:
    """The PD of a joint design under ``[loop]`` on every case, its controller and the loop check of every case.

    Parameters
    ----------
    design : JointDesign
        Structure, notches, delay, Q family and cutoff.
    plant : PlantModel
        Nominal plant and cases.
    cases : sequence of (case_id, DiscretePlant)
        The plant cases.
    loop_spec : LoopSpec
        The ``[loop]`` limits (imposed on every case).
    dob_spec : DobSpec
        The ``[dob]`` table.
    label : str
        Name of the design in messages.

    Raises
    ------
    InfeasibleDesignError
        If no PD meets the limits.
    """
    ts, k0 = plant.ts_s, plant.nominal_gain
    gsd = design.shaping(ts)[1]
    gs_sos = to_sos(gsd) if gsd is not None else None
    q, nominal = design.q(ts), nominal_double_integrator(k0, ts, design.delay_steps)
    ls = _all_cases(loop_spec)
    pd = design_loop_pd(plant, cases, q, nominal, shaping=gs_sos, notch=None, loop_spec=ls, dob_spec=dob_spec,
                        label=label)
    ctrl = DobController(pd.pd, q, nominal, shaping=gs_sos, label="shaped")
    return pd, ctrl, check_loop(ctrl, cases, label, ls, dob_spec)


def _global(problem: StructureProblem, opt: RobustOptimum, certified: Callable[[JointDesign], JointDesign],
            spec: DobJointSpec, plant: PlantModel,
            cases: Sequence[tuple[str, DiscretePlant]], loop_spec: LoopSpec, dob_spec: DobSpec
            ) -> tuple[RobustOptimum, tuple[JointDesign, tuple[PdDesign, DobController, LoopCheck]] | None]:
    """The global step at ``deploy_global_target_hz`` and the design it deploys, if any (module doc).

    The step's candidates get the dense-grid cutoff (``certified``); those certified at or above the
    target are taken in decreasing ``J`` (ties: the step's order), and the first whose PD meets ``[loop]``
    on every case with every closed loop stable is deployed. None such: the branch and bound's design
    stays. The dense grid only lowers a cutoff, so a candidate whose ``J`` on the search grid is at or
    below a certified one's is not certified (it cannot come first). The step's record joins the
    search's (``opt.global_step``).
    """
    target = spec.deploy_global_target_hz
    step = global_step(problem, opt.records, opt.best, design_params(problem, opt.best), target,
                       spec.deploy_global_structures, spec.global_seed, spec.deploy_global_maxiter,
                       spec.deploy_global_popsize, spec.deploy_global_slack)
    opt = replace(opt, global_step=step)
    ok: list[tuple[int, JointDesign]] = []
    for n, c in sorted(enumerate(step.candidates), key=lambda t: (-t[1].objective, t[0])):
        if any(c.objective <= k.objective for _, k in ok):
            continue
        c = certified(c)
        if c.q_cutoff_hz >= target:
            ok.append((n, c))
    for _, c in sorted(ok, key=lambda t: (-t[1].objective, t[0])):
        try:
            loop = joint_loop(c, plant, cases, loop_spec, dob_spec, "deployed")
        except InfeasibleDesignError:
            continue
        if loop[2].n_stable == loop[2].n_total:
            return replace(opt, deployed_by="global step"), (c, loop)
    return opt, None


def deploy_dob(plant: PlantModel, replica: DobDesign, joint_spec: DobJointSpec, shaping_spec: ShapingSpec,
               dob_spec: DobSpec, loop_spec: LoopSpec) -> DobDesign:
    """The design record with its deployed controller chosen by ``dob_spec.deploy`` (module doc).

    Parameters
    ----------
    plant : PlantModel
        The plant (a modal model and its perturbed set for ``deploy = "joint"``).
    replica : DobDesign
        The report's replica (:func:`~designer.synthesis.dob.design.design_dob`).
    joint_spec : DobJointSpec
        The ``[dob_joint]`` table (candidates, families, delays, costs, box, robust grid, budget).
    shaping_spec : ShapingSpec
        The ``[shaping]`` table (the fit that starts the search).
    dob_spec : DobSpec
        The ``[dob]`` table (margin, ``|S_DOB|`` limit, target cutoff, certificate grid).
    loop_spec : LoopSpec
        The ``[loop]`` limits (imposed on every case for the deployed PD).

    Raises
    ------
    InfeasibleDesignError
        If no design meets the limits; the message names the smallest relaxation found feasible.
    """
    if dob_spec.deploy != "joint":
        return replica
    if replica.basis != "model" or not getattr(plant.continuous, "modes", None):
        raise SpecError("dob.deploy = \"joint\" needs a modal plant model (its modes are the notch candidates) and "
                        "its plant set; use \"replica\" for this plant", key="dob.deploy")
    spec = replace(joint_spec, margin=dob_spec.margin)
    t0 = time.perf_counter()
    problem = joint_problem(plant, spec, shaping_spec,
                            dob_spec.sensitivity_peak_max_db - dob_spec.sensitivity_guard_db, replica.cases)
    opt = robust_optimum(problem, max_optimised=spec.deploy_max_optimised, floor_hz=dob_spec.cutoff_min_hz,
                         polish=spec.deploy_polish, close=spec.deploy_close)
    times = {"search_s": time.perf_counter() - t0}
    ts, k0 = plant.ts_s, plant.nominal_gain
    cases = list(replica.cases)
    dense = replace(spec, verify_factor=dob_spec.verify_factor)

    def certified(design: JointDesign) -> JointDesign:
        return _dense_cutoff(design, cases, k0, ts, dense, dob_spec.sensitivity_peak_max_db)

    d = certified(opt.best) if opt.best is not None else None
    if d is None or d.q_cutoff_hz < dob_spec.cutoff_min_hz:
        raise InfeasibleDesignError(_no_design(plant, problem, opt, d, certified, spec, shaping_spec, dob_spec))
    t1 = time.perf_counter()
    ls = _all_cases(loop_spec)
    found = None
    if spec.deploy_global_target_hz is not None and d.q_cutoff_hz < spec.deploy_global_target_hz:
        opt, found = _global(problem, opt, certified, spec, plant, cases, loop_spec, dob_spec)
        times["global_s"] = time.perf_counter() - t1
        t1 = time.perf_counter()
    if found is not None:
        d, (pd, ctrl, loop) = found
    else:
        try:
            pd, ctrl, loop = joint_loop(d, plant, cases, loop_spec, dob_spec, "deployed")
        except InfeasibleDesignError as exc:
            gsd = d.shaping(ts)[1]
            gs_sos = to_sos(gsd) if gsd is not None else None
            q, nominal = d.q(ts), nominal_double_integrator(k0, ts, d.delay_steps)
            raise InfeasibleDesignError(f"{exc}. {pd_relaxation(plant, cases, q, nominal, gs_sos, ls, dob_spec)}"
                                        ) from exc
    times["pd_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    cert = certify_design(d, cases, k0, ts, dense)
    s_peaks = sdob_peaks_db(d, cases, k0, ts, dense)
    reach = (cutoff_reachable(problem, dob_spec.target_cutoff_hz, s_max_db=dob_spec.sensitivity_peak_max_db,
                              max_leaves=spec.reach_max_leaves)
             if dob_spec.target_cutoff_hz is not None and d.q_cutoff_hz < dob_spec.target_cutoff_hz else None)
    roles = dob_constraint_roles(d, problem.full_grid, cases, k0, ts, dense, dob_spec.margin,
                                 dob_spec.sensitivity_peak_max_db, dob_spec.sensitivity_guard_db)
    times["certificates_s"] = time.perf_counter() - t2
    joint = JointDeployment(design=d, optimum=opt, candidates=problem.cands, controller=ctrl, pd=pd, loop=loop,
                            small_gain=cert, s_dob_peak_db=s_peaks, s_dob_max_db=dob_spec.sensitivity_peak_max_db,
                            reach=reach, roles=roles, loop_roles=loop_constraint_roles(loop, ls), times_s=times)
    return replace(replica, shaped=ctrl, replica=replica.shaped, joint=joint)
