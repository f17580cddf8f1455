"""Whether current limits admit a trial, and the smallest error any input within them gives on the model.

A constrained NOILC update (:mod:`.problem`) keeps the error of trial ``j``
only if ``du = 0`` is feasible, i.e. trial ``j`` lies within the limits:
the QP's cost then cannot exceed ``We ||F e_j||^2`` and on an exact model
the error norm never increases. When the first trial exceeds a limit, no
input within the limits keeps its error, and how far the error must rise is
the smallest error within the limits,

    E_min = min_v  ||F (e_1 - G v)||^2   s.t.  lo <= E v <= hi

(the update's QP with the change and input weights at 0): a lower bound for
the error of every trial whose input respects the limits on the model. It is
solved by the structured law (:class:`.ipm.StructuredNoilc`, with its PIQP
fallback if the problem's spec asks for it) with the change weight at
:data:`MIN_ERROR_CHANGE_WEIGHT` instead of 0 (the QP needs a strictly convex
Hessian), and certified by its KKT residuals: the input found respects the
limits, so its error is attained, and it exceeds ``E_min`` by at most
``Ws ||v_0||^2`` (``v_0`` the smallest-norm minimiser of the ``Ws = 0``
problem; ``Ws ||v||^2`` of the solution is reported beside it). Where the
amplitude limit binds at that optimum, and where the
first trial exceeds it, are given as time ranges with the phase of the
reference ``y_d`` there (:func:`reference_phases`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError
from designer.synthesis.ilc.noilc.ipm import StructuredNoilc
from designer.synthesis.ilc.noilc.problem import NoilcProblem

__all__ = ["PHASES", "LimitDiagnosis", "limit_diagnosis", "reference_phases", "sample_ranges"]

#: Phases of the reference, in report order.
PHASES = ("accelerating", "decelerating", "constant velocity", "at rest")
#: Fraction of the largest |acceleration| (|velocity|) of ``y_d`` under which it counts as zero.
_PHASE_FRAC = 1e-3
#: Change weight of the smallest-error QP (module doc; dimensionless, as ``[noilc] change_weight``).
MIN_ERROR_CHANGE_WEIGHT = 1e-6
#: Distance from a limit (fraction of the limit) within which a sample counts as binding.
BIND_RTOL = 1e-6


def reference_phases(y_d_track: np.ndarray) -> np.ndarray:
    """Phase of the reference at each sample, an index into :data:`PHASES`.

    From the central differences of ``y_d``: accelerating where the
    acceleration is not zero and has the sign of the velocity (or the
    reference starts from rest), decelerating where the signs differ, then
    constant velocity and rest.

    Parameters
    ----------
    y_d_track : numpy.ndarray
        Reference [track].
    """
    y = np.asarray(y_d_track, float)
    v = np.gradient(y)
    a = np.gradient(v)
    a_on = np.abs(a) > _PHASE_FRAC * max(float(np.max(np.abs(a))), 1e-300)
    v_on = np.abs(v) > _PHASE_FRAC * max(float(np.max(np.abs(v))), 1e-300)
    out = np.where(v_on, 2, 3)
    speeding = a_on & ((np.sign(a) == np.sign(v)) | ~v_on)
    out[a_on & ~speeding] = 1
    out[speeding] = 0
    return out


def sample_ranges(mask: np.ndarray, ts_s: float, gap_samples: int = 0) -> tuple[tuple[float, float], ...]:
    """Time ranges ``(t_start_s, t_end_s)`` of the runs of ``True`` in ``mask`` (runs closer than ``gap_samples`` merged).

    Parameters
    ----------
    mask : numpy.ndarray of bool
        Per sample.
    ts_s : float
        Sample time [s].
    gap_samples : int
        Runs separated by at most this many samples form one range.
    """
    idx = np.flatnonzero(np.asarray(mask, bool))
    if idx.size == 0:
        return ()
    breaks = np.flatnonzero(np.diff(idx) > gap_samples + 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    return tuple((float(a * ts_s), float(b * ts_s)) for a, b in zip(starts, ends))


def _phase_shares(mask: np.ndarray, phases: np.ndarray) -> Mapping[str, float]:
    n = int(np.sum(mask))
    return MappingProxyType({p: (float(np.sum(mask & (phases == k))) / n if n else 0.0) for k, p in enumerate(PHASES)})


@dataclass(frozen=True, kw_only=True)
class LimitDiagnosis:
    """The first trial against the current limits and the smallest error within them (module doc).

    Parameters
    ----------
    first_peak_current_a, first_max_step_a : float
        Largest ``|i|`` [A] and ``|i_k - i_(k-1)|`` [A per sample] of the first trial.
    current_max_a, current_step_max_a : float or None
        The limits (``None``: not limited).
    first_within_limits : bool
        Whether the first trial respects every limit (``du = 0`` feasible: monotone descent possible).
    first_l2_tp : float
        The first trial's error ``||F e_1||`` [TP].
    min_error_l2_tp : float or None
        ``sqrt(E_min)``: the smallest error any input within the limits gives on the model [TP]
        (``None``: the QP was not solved, see ``status``).
    min_error_change_term : float or None
        ``Ws ||v||^2`` of that solution (``Ws`` = :data:`MIN_ERROR_CHANGE_WEIGHT`) [TP^2].
    status : str
        The solver and its status on the smallest-error QP (or the error that stopped it).
    min_error_kkt : float or None
        Worst KKT residual of that solution (:class:`~.result.KktResiduals`).
    exceed_ranges_s : tuple of (float, float)
        Where the first trial exceeds the amplitude limit [s].
    exceed_phases : Mapping
        ``{phase: fraction of those samples}`` (:data:`PHASES`).
    binding_ranges_s : tuple of (float, float)
        Where the amplitude limit binds at the smallest-error input [s].
    binding_phases : Mapping
        ``{phase: fraction of those samples}``.
    binding_samples : int
        Samples at which the amplitude limit binds at that input.
    """

    first_peak_current_a: float
    first_max_step_a: float
    current_max_a: float | None
    current_step_max_a: float | None
    first_within_limits: bool
    first_l2_tp: float
    min_error_l2_tp: float | None
    status: str
    min_error_change_term: float | None = None
    min_error_kkt: float | None = None
    exceed_ranges_s: tuple[tuple[float, float], ...] = ()
    exceed_phases: Mapping[str, float] = field(default_factory=dict)
    binding_ranges_s: tuple[tuple[float, float], ...] = ()
    binding_phases: Mapping[str, float] = field(default_factory=dict)
    binding_samples: int = 0

    def __post_init__(self) -> None:
        for name in ("exceed_phases", "binding_phases"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    def to_dict(self) -> dict:
        """The ``compare.<variant>.diagnosis`` summary keys."""
        return {"first_peak_current_a": self.first_peak_current_a, "first_max_step_a": self.first_max_step_a,
                "current_max_a": self.current_max_a, "current_step_max_a": self.current_step_max_a,
                "first_peak_over_limit": (self.first_peak_current_a / self.current_max_a
                                          if self.current_max_a else None),
                "first_step_over_limit": (self.first_max_step_a / self.current_step_max_a
                                          if self.current_step_max_a else None),
                "first_within_limits": self.first_within_limits, "first_l2_tp": self.first_l2_tp,
                "min_error_l2_tp": self.min_error_l2_tp, "min_error_change_weight": MIN_ERROR_CHANGE_WEIGHT,
                "min_error_change_term": self.min_error_change_term, "min_error_kkt": self.min_error_kkt,
                "status": self.status,
                "exceed_ranges_s": [list(r) for r in self.exceed_ranges_s], "exceed_phases": dict(self.exceed_phases),
                "binding_ranges_s": [list(r) for r in self.binding_ranges_s],
                "binding_phases": dict(self.binding_phases), "binding_samples": self.binding_samples}


def _limit(problem: NoilcProblem, kind: str, output: str) -> float | None:
    return next((r.limit for r in problem.rows if r.kind == kind and r.output == output), None)


def limit_diagnosis(problem: NoilcProblem, e_1: np.ndarray, u_1: np.ndarray, i_1: np.ndarray,
                    y_d_track: np.ndarray, ts_s: float, *, gap_samples: int = 26) -> LimitDiagnosis:
    """The first trial against ``problem``'s current limits and the smallest error within them (module doc).

    Parameters
    ----------
    problem : NoilcProblem
        The constrained update's problem (current limits on output ``"i"``; the weights are not used).
    e_1 : numpy.ndarray
        Error of the first trial [track].
    u_1 : numpy.ndarray
        Its loop input [track].
    i_1 : numpy.ndarray
        Its current [A].
    y_d_track : numpy.ndarray
        The reference (its phases) [track].
    ts_s : float
        Sample time [s].
    gap_samples : int
        Binding runs closer than this are reported as one time range.
    """
    i_1 = np.asarray(i_1, float)
    i_max, di_max = _limit(problem, "amplitude", "i"), _limit(problem, "step", "i")
    peak, step = float(np.max(np.abs(i_1))), float(np.max(np.abs(np.diff(i_1, prepend=0.0))))
    within = (i_max is None or peak <= i_max) and (di_max is None or step <= di_max)
    phases = reference_phases(y_d_track)
    exceed = np.abs(i_1) > i_max if i_max is not None else np.zeros(i_1.size, bool)
    target = problem.target(e_1)
    smallest = NoilcProblem(model=problem.model, spec=replace(problem.spec, change_weight=MIN_ERROR_CHANGE_WEIGHT,
                                                              input_weight=0.0),
                            limits=problem.limits, band=problem.band, error_filter=problem.error_filter)
    common = dict(first_peak_current_a=peak, first_max_step_a=step, current_max_a=i_max, current_step_max_a=di_max,
                  first_within_limits=within, first_l2_tp=float(np.linalg.norm(target)),
                  exceed_ranges_s=sample_ranges(exceed, ts_s, gap_samples), exceed_phases=_phase_shares(exceed, phases))
    try:
        # Straight to the interior point: this QP's unconstrained minimiser (change weight ~0, no input
        # weight) is the model's inverse, far outside the limits, a poor start for active-set rounds from
        # its violations; when they fail, their factorisations are spent before the same interior point.
        up = StructuredNoilc(smallest, method="ipm").update(e_1, u_1, {"i": i_1})
    except (SolverError, InfeasibleDesignError) as exc:
        return LimitDiagnosis(min_error_l2_tp=None, status=str(exc)[:200], **common)
    e_min = target - smallest.apply(up.du)[:, 0]
    bind = (np.abs(up.z_pred["i"]) >= (1.0 - BIND_RTOL) * i_max if i_max is not None
            else np.zeros(i_1.size, bool))
    return LimitDiagnosis(min_error_l2_tp=float(np.linalg.norm(e_min)), status=f"{up.solver}: {up.status}",
                          min_error_change_term=MIN_ERROR_CHANGE_WEIGHT * float(up.du @ up.du),
                          min_error_kkt=float(up.kkt.worst), binding_ranges_s=sample_ranges(bind, ts_s, gap_samples),
                          binding_phases=_phase_shares(bind, phases), binding_samples=int(np.sum(bind)), **common)
