"""What the ZPET-ILC report section reads, and the figures of it that its text, certificates and summary share.

Reads a :class:`~designer.synthesis.ilc.design.IlcDesign`, its
:class:`~designer.synthesis.ilc.loops.IlcLoops` and the
:class:`~designer.simulation.ilc_study.IlcStudy` (report 4.2-4.3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.simulation.ilc_study import IlcStudy
from designer.simulation.trial_run import TrialRun
from designer.synthesis.ilc.bound import LearningBound
from designer.synthesis.ilc.design import IlcDesign
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.residual import ResidualBand, residual_bands
from designer.synthesis.ilc.spec import IlcSpec
from designer.trajectory.spiral import Trajectory

__all__ = ["IlcReport", "monotone_run", "max_error_note", "stable_cases_passed", "residual"]


@dataclass(frozen=True, kw_only=True)
class IlcReport:
    """What the section reads.

    Parameters
    ----------
    spec : IlcSpec
        The ``[ilc]`` table.
    loops : IlcLoops
        Nominal loop and plant cases.
    design : IlcDesign
        Deployed, nominal-plant and alternative designs.
    study : IlcStudy
        The trials.
    trajectory : Trajectory
        The reference (phases, writing region).
    bound : LearningBound or None
        What any certified LTI learning can reach (:mod:`designer.synthesis.ilc.bound`).
    """

    spec: IlcSpec
    loops: IlcLoops
    design: IlcDesign
    study: IlcStudy
    trajectory: Trajectory
    bound: LearningBound | None = None

    @property
    def k4(self) -> int:
        """Trial index of "after 4 trials" (0-based)."""
        return min(4, self.spec.trials - 1)

    def reduction(self, run: TrialRun) -> float:
        """Max-error reduction of deterministic trials ``run`` after 4 trials (fewer if it ran fewer)."""
        k = min(self.k4, run.linf_tp.size - 1)
        return 1 - run.linf_tp[k] / run.linf_tp[0]

    @property
    def case_reductions(self) -> dict[str, float]:
        """``{case_id: max-error reduction after 4 trials}`` of the deployed design, nominal plant first."""
        out = {self.loops.nominal_id: self.reduction(self.study.deterministic_deployed)}
        out.update({cid: self.reduction(run) for cid, run in self.study.cases.items()})
        return out

    @property
    def case_monotone(self) -> dict[str, bool]:
        """``{case_id: l2 non-increasing}`` of the deployed design's deterministic trials."""
        out = {self.loops.nominal_id: monotone_run(self.study.deterministic_deployed)}
        out.update({cid: monotone_run(run) for cid, run in self.study.cases.items()})
        return out

    @property
    def deterministic_label(self) -> str:
        """What the deterministic study ran."""
        nom = self.design.nominal
        if nom is not None:
            return (f"L = two-sided stable inverse of the full nominal-plant loop, Q_ILC certified on the nominal "
                    f"plant ({nom.q_design.bandwidth_hz:.0f} Hz)")
        note = self.design.nominal_note
        return "the deployed L and Q_ILC" + (f" ({note})" if note else "")

    @property
    def monotone(self) -> bool:
        """The deterministic study's l2 norm is non-increasing (to rounding)."""
        return monotone_run(self.study.deterministic)


def monotone_run(run: TrialRun) -> bool:
    """The l2 norm of deterministic trials ``run`` is non-increasing (to rounding).

    Parameters
    ----------
    run : TrialRun
        Deterministic trials.
    """
    return bool(np.all(np.diff(run.l2_tp) <= 1e-9 * run.l2_tp[0]))


def max_error_note(run: TrialRun, tr: Trajectory, k: int) -> str:
    """Where the largest deterministic error sits in trial ``k + 1`` (the phase of the trajectory).

    Parameters
    ----------
    run : TrialRun
        Deterministic trials with stacked errors.
    tr : Trajectory
        The reference.
    k : int
        Trial (0-based).
    """
    n = tr.n_samples
    if run.stacked_error_tp is None or run.stacked_error_tp.size < (k + 1) * n:
        return ""
    e = run.stacked_error_tp[k * n:(k + 1) * n]  # the trials are stacked end to end (Fig. 4.9)
    i = int(np.argmax(np.abs(e)))
    t = i * tr.ts_s
    phase = next((name for name, (t0, t1) in tr.phases.items() if t0 - 1e-12 <= t < t1 - 1e-12), "?")
    w = float(np.abs(e[tr.writing_mask]).max())
    note = (f"trial {k + 1}: max |e| {abs(e[i]):.3g} TP at t = {t:.4f} s ({phase}); in the writing region "
            f"{w:.3g} TP")
    names = list(tr.phases)
    after_writing = "writing" in names and phase in names and names.index(phase) > names.index("writing")
    if after_writing and tr.spec.ramp_s == 0.0:
        note += ("; the acceleration steps after the writing region ring modes beyond Q_ILC's bandwidth "
                 "(trajectory.ramp_s makes them jerk limited)")
    return note


def stable_cases_passed(r: IlcReport) -> tuple[int, int]:
    """``(stable cases passing eq. 4.9, cases with a stable closed loop)`` of the deployed design.

    Judged by its certificate on the dense grids, the nominal plant held strictly, when it was computed
    (``IlcFilters.dense_certificate``), else by the design-grid certificate.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    dep, unstable = r.design.deployed, r.loops.unstable_cases
    cert = dep.dense_certificate if dep.dense_certificate is not None else dep.certificate
    stable = [c for c in cert.case_margin if c not in unstable]
    return sum(1 for c in stable if cert.case_passed(c)), len(stable)


#: Band edges of the residual-error split [Hz] (Nyquist closes the last band).
_BAND_EDGES_HZ = (0.0, 200.0, 1000.0, 2000.0, 5000.0)


def residual(r: IlcReport) -> tuple[ResidualBand, ...]:
    """The nominal plant's error of trial 1 and after 4 trials per band, with ``max |1 - Q L T_u|`` there.

    Parameters
    ----------
    r : IlcReport
        Design and study.
    """
    run, dep = r.study.deterministic_deployed, r.design.deployed
    if run.stacked_error_tp is None or r.loops.cases.get(r.loops.nominal_id) is None:
        return ()
    n = run.first_error_tp.size
    k = min(r.k4, run.stacked_error_tp.size // n - 1)
    f, tu = r.loops.cases[r.loops.nominal_id]
    rho = np.abs(1 - dep.q_response(f) * dep.learning.freqresp(f) * tu)
    return residual_bands(run.stacked_error_tp[:n], run.stacked_error_tp[k * n:(k + 1) * n], dep.ts_s,
                          (*_BAND_EDGES_HZ, 0.5 / dep.ts_s), f, rho)
