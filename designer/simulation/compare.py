"""ZPET-ILC against norm-optimal ILC (nominal and robust design, with and without limits): the comparison study.

The laws run through one trial loop (:func:`designer.simulation.trials.run_trials`)
on the loop of a :class:`~designer.simulation.trials.TrialSetup`: the same
simulator, reference ``y_d``, first input ``u_1 = G_ZPET y_d`` and
disturbance realisation per trial index. Variants (:mod:`.compare_spec`):

``zpet_ilc``
    The report's law, eq. 4.5: ``u_{j+1} = u_j + Q L e_j`` with the setup's
    ``L`` and ``Q_ILC`` (whatever the ``ilc`` stage deploys).
``noilc``
    Norm-optimal ILC without limits (:class:`~designer.synthesis.ilc.noilc.RiccatiNoilc`),
    weights of the ``[noilc]`` table, model ``T_u: r -> y`` of the loop with
    the nominal plant model (:func:`~designer.lti.loop.closed_loop`).
``noilc_robust``
    The same law with the weights of the robust design
    (:func:`~designer.synthesis.ilc.noilc.robust.robust_noilc_design`: ``Ws``,
    a low-pass ``F`` and an input weight on the learnt input ``u - u_1``),
    certified to contract on every stable perturbed plant.
``noilc_constrained``, ``noilc_robust_constrained``
    The two with ``|i_k| <= i_max`` and ``|i_k - i_{k-1}| <= di_max``
    (:class:`~designer.synthesis.ilc.noilc.StructuredNoilc`); the limits are
    ``[noilc].current_max_a`` / ``current_step_max_a`` if given, else set by
    ``[compare] current_limit_rule`` from the unconstrained NOILC's ``|i|`` and
    ``|di|`` peaks over its deterministic trials: a fraction of the largest,
    or a point between the first trial's and the largest learned one (the
    same limits for both). Beside them, the limits diagnosis
    (:mod:`~designer.synthesis.ilc.noilc.feasibility`): whether the first
    trial lies within the limits, the smallest error any input within them
    gives on the model and where the amplitude limit binds.

Studies: deterministic (no disturbances) and noisy (the NSS profile) trials
on the nominal plant, the noisy ones beside a reference without learning and
without ``nu`` on the same realisations, and deterministic trials on each
perturbed plant (learning on the nominal model).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.lti.loop import closed_loop
from designer.lti.statespace import StateSpace
from designer.plants.catalogue import PlantCase
from designer.simulation.compare_spec import (CONSTRAINED, VARIANTS, CompareSpec, CurrentLimits, ROBUST_OF,
                                              with_robust)
from designer.simulation.engine import LoopSimulator
from designer.simulation.trial_run import ProgressTask, TrialRun
from designer.simulation.trials import TrialSetup, run_trials
from designer.synthesis.ilc import noilc
from designer.synthesis.ilc.laws import HoldInputLaw, ZpetIlcLaw
from designer.synthesis.ilc.noilc.feasibility import LimitDiagnosis, limit_diagnosis
from designer.synthesis.ilc.noilc.robust import RobustNoilcDesign
from designer.synthesis.ilc.noilc.spec import NoilcSpec
from designer.synthesis.ilc.noilc.trials import UpdateLaw

__all__ = ["VARIANTS", "RUN_STRIDE", "CompareSpec", "CurrentLimits", "CompareStudy", "compare_trials",
           "compare_laws", "needs_robust_design", "learning_loops", "first_trial_error", "diagnosis_record"]

#: Trial-index stride between the disturbance-realisation sets of the noisy runs.
RUN_STRIDE = 100_000


@dataclass(frozen=True, kw_only=True)
class CompareStudy:
    """Every run of the comparison (module doc).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table with the robust counterparts added (:func:`~.compare_spec.with_robust`).
    free_spec : NoilcSpec
        The unconstrained nominal NOILC's settings.
    constrained_spec : NoilcSpec or None
        The constrained nominal NOILC's settings (with its limits).
    limits : CurrentLimits or None
        The limits of both constrained variants.
    deterministic : Mapping
        ``{variant: TrialRun}`` on the nominal plant without disturbances.
    noisy : Mapping
        ``{variant: tuple of TrialRun}``, one per realisation set.
    reference : tuple of TrialRun
        No learning and ``nu = 0`` on each realisation set.
    robust : Mapping
        ``{case_id: {variant: TrialRun}}`` on each perturbed plant (``None``: unstable loop, not run).
    case_ids : tuple of str
        Every plant case of the problem (for the report when none matches).
    n_samples : int
        Samples per trial.
    model_states : int
        States of the nominal model ``T_u``.
    robust_design : RobustNoilcDesign or None
        The robust weights and their certificate (``None`` without robust variants).
    robust_constrained_spec : NoilcSpec or None
        The constrained robust NOILC's settings.
    diagnosis : LimitDiagnosis or None
        The first trial against the constrained NOILC's current limits and the smallest error within them
        (:func:`~designer.synthesis.ilc.noilc.feasibility.limit_diagnosis`; ``None`` without current limits).
    """

    spec: CompareSpec
    free_spec: NoilcSpec
    constrained_spec: NoilcSpec | None
    limits: CurrentLimits | None
    deterministic: Mapping[str, TrialRun]
    noisy: Mapping[str, tuple[TrialRun, ...]]
    reference: tuple[TrialRun, ...]
    robust: Mapping[str, Mapping[str, TrialRun] | None]
    case_ids: tuple[str, ...] = ()
    n_samples: int = 0
    model_states: int = 0
    robust_design: RobustNoilcDesign | None = None
    robust_constrained_spec: NoilcSpec | None = None
    diagnosis: LimitDiagnosis | None = None

    def __post_init__(self):
        robust = {c: None if r is None else MappingProxyType(dict(r)) for c, r in self.robust.items()}
        for name, value in (("deterministic", self.deterministic), ("noisy", self.noisy), ("robust", robust)):
            object.__setattr__(self, name, MappingProxyType(dict(value)))

    @property
    def reference_final_l2_tp(self) -> float | None:
        """Final l2 of the reference, mean over the realisation sets [TP]."""
        if not self.reference:
            return None
        return float(np.mean([r.final_l2_tp(self.spec.final_trials) for r in self.reference]))

    @property
    def robust_variants(self) -> list[str]:
        """Variants of the robustness study, in report order."""
        return [v for v in VARIANTS if v in self.spec.robust_variants]

    def noilc_spec(self, v: str) -> NoilcSpec | None:
        """The settings of NOILC variant ``v`` (``None`` for ZPET-ILC or a variant not run).

        Parameters
        ----------
        v : str
            A variant.
        """
        robust = self.robust_design.spec if self.robust_design is not None else None
        return {"noilc": self.free_spec, "noilc_constrained": self.constrained_spec, "noilc_robust": robust,
                "noilc_robust_constrained": self.robust_constrained_spec}.get(v)


def _free_spec(nspec: NoilcSpec) -> NoilcSpec:
    return replace(nspec, current_max_a=None, current_step_max_a=None, error_band_track=None,
                   solver="riccati" if nspec.solver in ("auto", "structured") else nspec.solver)


def _needs_free(spec: CompareSpec, nspec: NoilcSpec) -> bool:
    """The unconstrained NOILC runs if asked for or if it sets a constrained limit."""
    constrained = any(v in CONSTRAINED for v in spec.all_variants)
    return "noilc" in spec.all_variants or (constrained and (nspec.current_max_a is None
                                                              or nspec.current_step_max_a is None))


def _deterministic_variants(spec: CompareSpec, nspec: NoilcSpec) -> tuple[str, ...]:
    return tuple(v for v in VARIANTS if v in set(spec.variants) | ({"noilc"} if _needs_free(spec, nspec) else set()))


def needs_robust_design(spec: CompareSpec, nspec: NoilcSpec) -> bool:
    """Whether the study runs a robust NOILC variant (with the robust counterparts added).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table.
    nspec : NoilcSpec
        The ``[noilc]`` table.
    """
    return any(v in ROBUST_OF.values() for v in with_robust(spec, nspec).all_variants)


def compare_trials(spec: CompareSpec, nspec: NoilcSpec, plant_cases: Sequence[PlantCase]) -> int:
    """Trials the study runs (for a progress bar).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table.
    nspec : NoilcSpec
        The ``[noilc]`` table.
    plant_cases : sequence of PlantCase
        The problem's plant cases.
    """
    spec = with_robust(spec, nspec)
    n_robust = sum(1 for c in plant_cases if c.case_id.endswith(spec.robust_cases_suffix))
    return (len(_deterministic_variants(spec, nspec)) * spec.trials
            + (len(spec.noisy_variants) + 1) * spec.noisy_trials * spec.noise_runs
            + len(spec.robust_variants) * spec.robust_trials * n_robust)


def learning_loops(spec: CompareSpec, plant_model: StateSpace, controller: StateSpace,
                   plant_cases: Sequence[PlantCase], ts_s: float) -> tuple[StateSpace, dict[str, StateSpace | None]]:
    """``T_u: r -> y`` of the nominal model and of each perturbed plant of the robustness study (``None``: unstable).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table (``robust_cases_suffix``).
    plant_model : StateSpace
        The nominal plant model.
    controller : StateSpace
        The loop's controller.
    plant_cases : sequence of PlantCase
        The problem's plant cases.
    ts_s : float
        Sample time [s].
    """
    nominal = closed_loop(plant_model, controller).select("r", "y")
    cases = {}
    for c in plant_cases:
        if c.case_id.endswith(spec.robust_cases_suffix):
            tu = closed_loop(c.plant.discretize(ts_s).ss, controller).select("r", "y")
            cases[c.case_id] = tu if tu.is_stable() else None
    return nominal, cases


def first_trial_error(setup: TrialSetup) -> np.ndarray:
    """The true error of the first trial without disturbances (``u_1`` on the setup's loop) [track].

    Parameters
    ----------
    setup : TrialSetup
        Loop, reference and first input.
    """
    return np.array(run_trials(setup, HoldInputLaw(), 1, rro_scale=0.0, nonrepeatable=False).first_error_tp)


def _rule_limit(rule: str, frac: float, peaks: np.ndarray | None) -> float | None:
    """A limit of ``[compare] current_limit_rule`` from the unconstrained NOILC's per-trial peaks (``None``: none)."""
    if frac <= 0 or peaks is None:
        return None
    if rule == "peak":
        return float(frac * np.max(peaks))
    first, learned = float(peaks[0]), float(np.max(peaks[1:]))
    return first + frac * (learned - first)


def _limits(spec: CompareSpec, nspec: NoilcSpec, free: TrialRun | None) -> CurrentLimits:
    """Limits from ``[noilc]`` if given, else by ``[compare] current_limit_rule`` from the unconstrained NOILC's trials."""
    ref_i = float(np.max(free.i_peak_a)) if free is not None else None
    ref_di = float(np.max(free.di_max_a)) if free is not None else None
    rule = spec.current_limit_rule
    i_max = nspec.current_max_a if nspec.current_max_a is not None else _rule_limit(
        rule, spec.current_max_frac, free.i_peak_a if free is not None else None)
    di_max = nspec.current_step_max_a if nspec.current_step_max_a is not None else _rule_limit(
        rule, spec.current_step_max_frac, free.di_max_a if free is not None else None)

    def source(frac: float, what: str) -> str:
        if rule == "peak":
            return f"{frac:g} x unconstrained peak{what}"
        return f"first trial's peak{what} + {frac:g} x (unconstrained learned - first)"
    return CurrentLimits(
        current_max_a=i_max, current_step_max_a=di_max, error_band_track=nspec.error_band_track,
        constraint_signal=spec.constraint_signal, reference_peak_current_a=ref_i, reference_max_current_step_a=ref_di,
        source_current_max=("noilc.current_max_a" if nspec.current_max_a is not None
                            else source(spec.current_max_frac, "")),
        source_current_step_max=("noilc.current_step_max_a" if nspec.current_step_max_a is not None
                                 else source(spec.current_step_max_frac, " step")))


def _diagnosis(laws: _Laws, setup: TrialSetup) -> LimitDiagnosis | None:
    """The first trial against the constrained NOILC's limits and the smallest error within them."""
    spec = laws.specs.get("noilc_constrained")
    if spec is None or (spec.current_max_a is None and spec.current_step_max_a is None):
        return None
    first = run_trials(setup, HoldInputLaw(), 1, rro_scale=0.0, nonrepeatable=False)
    return limit_diagnosis(laws.problem("noilc_constrained", spec), first.first_error_tp, setup.u1_track,
                           first.i_last_a, setup.y_d_track, setup.sim.ts_s)


@dataclass
class _Laws:
    """The laws of the comparison: the unconstrained ones shared, a constrained one fresh per run.

    Every NOILC law learns on the same trial model and each variant's problem
    is built once (:func:`~designer.synthesis.ilc.noilc.law.law_for_problem`):
    a problem holds no per-trial state, a structured law does (its warm start).
    """

    setup: TrialSetup
    loop: StateSpace
    free: UpdateLaw | None = None
    robust_free: UpdateLaw | None = None
    specs: dict[str, NoilcSpec] = field(default_factory=dict)
    z_model: Callable[[np.ndarray], Mapping[str, np.ndarray]] | None = None
    _models: dict = field(default_factory=dict)
    _problems: dict = field(default_factory=dict)

    def problem(self, key: str, spec: NoilcSpec) -> noilc.NoilcProblem:
        """The problem of ``spec`` on the shared trial model (built on first use under ``key``)."""
        if key not in self._problems:
            z = (spec.constraint_output,)
            if z not in self._models:
                self._models[z] = noilc.TrialModel.from_loop(self.loop, int(self.setup.y_d_track.size), z=z)
            self._problems[key] = noilc.noilc_problem(self._models[z], spec, band_mask=self.setup.writing_mask)
        return self._problems[key]

    def law(self, key: str, spec: NoilcSpec, u_ref: np.ndarray | None = None) -> UpdateLaw:
        """A fresh law of ``spec`` on the shared trial model (its problem built on first use under ``key``)."""
        return noilc.law_for_problem(self.problem(key, spec), u_ref=u_ref)

    def make(self, v: str) -> UpdateLaw:
        if v == "zpet_ilc":
            return ZpetIlcLaw(learning=self.setup.learning, q=self.setup.q)
        if v == "noilc":
            return self.free
        if v == "noilc_robust":
            return self.robust_free
        # a fresh law per run: the structured solver warm-starts from its previous trial
        return self.law(v, self.specs[v], u_ref=self.setup.u1_track if v == "noilc_robust_constrained" else None)

    def options(self, v: str, catch: tuple) -> dict:
        """``catch`` and ``z_model`` of a run of variant ``v``."""
        return {"catch": catch, "z_model": self.z_model if v in CONSTRAINED else None}


def _robust_runs(spec: CompareSpec, laws: _Laws, plant_cases: Sequence[PlantCase], ts_s: float,
                 controller: StateSpace, progress: ProgressTask | None) -> dict[str, dict[str, TrialRun] | None]:
    """Deterministic trials on each perturbed plant, learning on the nominal model."""
    catch = (InfeasibleDesignError, SolverError)
    robust: dict = {}
    i_max_sim = getattr(laws.setup.sim, "i_max_a", None)
    for c in plant_cases:
        if not c.case_id.endswith(spec.robust_cases_suffix):
            continue
        cs = c.plant.discretize(ts_s).ss
        if not closed_loop(cs, controller).is_stable():
            robust[c.case_id] = None
            if progress is not None:
                progress.advance(len(spec.robust_variants) * spec.robust_trials)
            continue
        sim_c = LoopSimulator(cs, controller, i_max_a=i_max_sim)
        robust[c.case_id] = {v: run_trials(laws.setup, laws.make(v), spec.robust_trials, rro_scale=0.0,
                                           nonrepeatable=False, sim=sim_c, label=v, progress=progress,
                                           **laws.options(v, catch))
                             for v in VARIANTS if v in spec.robust_variants}
    return robust


def _laws(spec: CompareSpec, setup: TrialSetup, loop: StateSpace, nspec: NoilcSpec,
          robust_design: RobustNoilcDesign | None) -> _Laws:
    """The shared unconstrained laws and the z-model of the constrained ones."""
    laws = _Laws(setup=setup, loop=loop)
    if _needs_free(spec, nspec):
        laws.free = laws.law("noilc", _free_spec(nspec))
    if robust_design is not None and "noilc_robust" in spec.all_variants:
        laws.robust_free = laws.law("noilc_robust", _free_spec(robust_design.spec), u_ref=setup.u1_track)
    if spec.constraint_signal == "model":
        laws.z_model = lambda u: {"i": setup.model_sim.run(u).i_a}
    return laws


def compare_laws(spec: CompareSpec, setup: TrialSetup, *, nspec: NoilcSpec, plant_model: StateSpace,
                 controller: StateSpace, plant_cases: Sequence[PlantCase] = (), ts_s: float,
                 robust_design: RobustNoilcDesign | None = None, progress: ProgressTask | None = None) -> CompareStudy:
    """Run the comparison (module doc).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table (the robust counterparts are added, :func:`~.compare_spec.with_robust`).
    setup : TrialSetup
        Loop, reference, disturbances and the ZPET-ILC filters.
    nspec : NoilcSpec
        The ``[noilc]`` table.
    plant_model : StateSpace
        The nominal plant model (NOILC learns on its loop ``T_u: r -> y``).
    controller : StateSpace
        The loop's controller.
    plant_cases : sequence of PlantCase
        The problem's plant cases (the perturbed plants of the robustness study).
    ts_s : float
        Sample time [s].
    robust_design : RobustNoilcDesign, optional
        The robust NOILC weights (needed when a robust variant runs).
    progress : object with ``advance()``, optional
        Progress task (:func:`compare_trials` steps).

    Raises
    ------
    SpecError
        If a robust variant runs without ``robust_design``.
    """
    spec = with_robust(spec, nspec)
    if robust_design is None and needs_robust_design(spec, nspec):
        raise SpecError("the robust NOILC variants need the robust design (robust_noilc_design)")
    loop = closed_loop(plant_model, controller)
    laws = _laws(spec, setup, loop, nspec, robust_design)
    catch = (InfeasibleDesignError, SolverError)
    det_vars = _deterministic_variants(spec, nspec)
    det = {v: run_trials(setup, laws.make(v), spec.trials, rro_scale=0.0, nonrepeatable=False, label=v,
                         progress=progress) for v in det_vars if v not in CONSTRAINED}
    limits, diagnosis = None, None
    if any(v in CONSTRAINED for v in spec.all_variants):
        limits = _limits(spec, nspec, det.get("noilc"))
        laws.specs["noilc_constrained"] = limits.spec_for(nspec)
        if robust_design is not None:
            laws.specs["noilc_robust_constrained"] = limits.spec_for(robust_design.spec)
        diagnosis = _diagnosis(laws, setup)
        for v in (v for v in det_vars if v in CONSTRAINED):
            det[v] = run_trials(setup, laws.make(v), spec.trials, rro_scale=0.0, nonrepeatable=False, label=v,
                                progress=progress, **laws.options(v, catch))
    noisy, ref_runs = {}, []
    if spec.noisy_trials:
        ref_runs = [run_trials(setup, HoldInputLaw(), spec.noisy_trials, rro_scale=0.0, trial_offset=r * RUN_STRIDE,
                               label="reference", progress=progress) for r in range(spec.noise_runs)]
        for v in (v for v in VARIANTS if v in spec.noisy_variants):
            opts = laws.options(v, catch if v in CONSTRAINED else ())
            noisy[v] = tuple(run_trials(setup, laws.make(v), spec.noisy_trials, trial_offset=r * RUN_STRIDE, label=v,
                                        progress=progress, **opts) for r in range(spec.noise_runs))
    robust = _robust_runs(spec, laws, plant_cases, ts_s, controller, progress) if spec.robust_trials else {}
    return CompareStudy(spec=spec, free_spec=_free_spec(nspec), constrained_spec=laws.specs.get("noilc_constrained"),
                        limits=limits, deterministic=det, noisy=noisy, reference=tuple(ref_runs), robust=robust,
                        case_ids=tuple(c.case_id for c in plant_cases), n_samples=int(setup.y_d_track.size),
                        model_states=int(loop.n_states), robust_design=robust_design,
                        robust_constrained_spec=laws.specs.get("noilc_robust_constrained"), diagnosis=diagnosis)


def diagnosis_record(study: CompareStudy) -> dict | None:
    """The ``compare.noilc_constrained.diagnosis`` summary keys (``None`` without current limits).

    :meth:`~designer.synthesis.ilc.noilc.feasibility.LimitDiagnosis.to_dict`
    and whether the constrained trials attain the smallest error:
    ``final_l2_tp`` (last deterministic trial) and ``final_over_min_error``.

    Parameters
    ----------
    study : CompareStudy
        The runs.
    """
    d = study.diagnosis
    if d is None:
        return None
    rec = d.to_dict()
    run = study.deterministic.get("noilc_constrained")
    final = float(run.l2_tp[-1]) if run is not None else None
    rec["final_l2_tp"] = final
    rec["final_over_min_error"] = (final / d.min_error_l2_tp if final is not None and d.min_error_l2_tp else None)
    return rec
