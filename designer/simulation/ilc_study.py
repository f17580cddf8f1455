"""The chapter-4 study of ZPET-ILC (report 4.3, Fig. 4.9-4.13): which trials run with which design.

* Theorem 4.1 (eq. 4.6) on two simulated trials of the deployed design;
* deterministic trials (no disturbances, Fig. 4.9, 4.10) of the deployed
  design and, if there is one, of the nominal-plant design;
* noisy trials with the NSS profile (Fig. 4.11, 4.12) and with ``nu``
  enlarged (Fig. 4.13), and one trial without learning with that ``nu``;
* a few deterministic trials of every alternative design (the learning-filter
  table);
* deterministic trials of the deployed design on every other stable plant
  case (its true loop), up to the trial after 4 learning steps.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from designer.simulation.engine import LoopSimulator
from designer.simulation.theorem41 import Theorem41Check, theorem41_check
from designer.simulation.trial_run import ProgressTask, TrialRun
from designer.simulation.trials import TrialSetup, run_trials
from designer.synthesis.ilc.design import IlcDesign
from designer.synthesis.ilc.laws import HoldInputLaw, ZpetIlcLaw
from designer.synthesis.ilc.spec import IlcSpec

__all__ = ["IlcStudy", "ilc_study", "study_trials", "ALTERNATIVE_TRIALS", "CASE_TRIALS"]

#: Most deterministic trials of an alternative design.
ALTERNATIVE_TRIALS = 8
#: Deterministic trials of the deployed design on each perturbed case (trial 1 and 4 learning steps).
CASE_TRIALS = 5


@dataclass(frozen=True, kw_only=True)
class IlcStudy:
    """Trials of the chapter-4 study (module doc).

    Parameters
    ----------
    theorem41 : Theorem41Check
        Eq. 4.6 on simulated trials.
    deterministic : TrialRun
        Deterministic trials of the study's design (the nominal-plant design
        if there is one, else the deployed design), errors stacked.
    deterministic_deployed : TrialRun
        Deterministic trials of the deployed design, errors stacked.
    noisy : TrialRun
        Trials with the NSS profile.
    boost : TrialRun
        Trials with ``nu`` multiplied by ``[ilc] rro_boost``.
    no_learning_boost : TrialRun
        One trial without learning with that ``nu``.
    alternatives : Mapping
        ``{learning_model: TrialRun or None}``: deterministic trials of each
        alternative design (``None``: no design).
    n_alternative_trials : int
        Trials per alternative design.
    cases : Mapping
        ``{case_id: TrialRun}``: deterministic trials of the deployed design
        on each other stable plant case (true loop).
    """

    theorem41: Theorem41Check
    deterministic: TrialRun
    deterministic_deployed: TrialRun
    noisy: TrialRun
    boost: TrialRun
    no_learning_boost: TrialRun
    alternatives: Mapping[str, TrialRun | None] = field(default_factory=dict)
    n_alternative_trials: int = 0
    cases: Mapping[str, TrialRun] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "alternatives", MappingProxyType(dict(self.alternatives)))
        object.__setattr__(self, "cases", MappingProxyType(dict(self.cases)))

    @property
    def nominal_design_run(self) -> bool:
        """True if the deterministic study ran the nominal-plant design."""
        return self.deterministic is not self.deterministic_deployed


def study_trials(design: IlcDesign, spec: IlcSpec) -> int:
    """Trials the study runs with progress (for a progress bar).

    Parameters
    ----------
    design : IlcDesign
        The design.
    spec : IlcSpec
        Trial counts.
    """
    return (2 if design.nominal is not None else 1) * spec.trials + 2 * spec.noisy_trials


def ilc_study(setup: TrialSetup, design: IlcDesign, spec: IlcSpec, *, progress: ProgressTask | None = None,
              case_sims: Mapping[str, LoopSimulator] | None = None) -> IlcStudy:
    """Run the chapter-4 study of ``design`` on ``setup``'s loop (module doc).

    Parameters
    ----------
    setup : TrialSetup
        Loop, reference, disturbances (its L and Q are the deployed design's).
    design : IlcDesign
        Deployed, nominal-plant and alternative designs.
    spec : IlcSpec
        ``trials``, ``noisy_trials``, ``rro_boost``.
    progress : object with ``advance()``, optional
        Progress task (:func:`study_trials` steps).
    case_sims : Mapping, optional
        ``{case_id: LoopSimulator}`` of the other stable plant cases (same controller).
    """
    th = theorem41_check(setup)
    deployed = ZpetIlcLaw(learning=design.learning, q=design.q)
    det_kw = dict(rro_scale=0.0, nonrepeatable=False)
    det_dep = run_trials(setup, deployed, spec.trials, keep_stack=spec.trials, progress=progress, **det_kw)
    det = det_dep
    if design.nominal is not None:
        nominal = ZpetIlcLaw(learning=design.nominal.learning, q=design.nominal.q)
        det = run_trials(setup, nominal, spec.trials, keep_stack=spec.trials, progress=progress, **det_kw)
    noisy = run_trials(setup, deployed, spec.noisy_trials, progress=progress)
    boost = run_trials(setup, deployed, spec.noisy_trials, rro_scale=spec.rro_boost, progress=progress)
    none_boost = run_trials(setup, HoldInputLaw(), 1, rro_scale=spec.rro_boost)
    n_alt = min(spec.trials, ALTERNATIVE_TRIALS)
    alts = {m: None if d is None else run_trials(setup, ZpetIlcLaw(learning=d.learning, q=d.q), n_alt, **det_kw)
            for m, d in design.alternatives.items()}
    n_case = min(spec.trials, CASE_TRIALS)
    cases = {cid: run_trials(setup, deployed, n_case, sim=sim, **det_kw) for cid, sim in (case_sims or {}).items()}
    return IlcStudy(theorem41=th, deterministic=det, deterministic_deployed=det_dep, noisy=noisy, boost=boost,
                    no_learning_boost=none_boost, alternatives=alts, n_alternative_trials=n_alt, cases=cases)
