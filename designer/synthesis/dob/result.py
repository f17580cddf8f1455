"""The record of one DOB synthesis (report 3.3): both controllers and every certificate behind them.

Built by :func:`~designer.synthesis.dob.design.design_dob` from a plant model
and by :func:`~designer.synthesis.dob.frd.design_dob_frd` from measured
frequency-response data alone; later stages read the two controllers
(``shaped`` and ``standard``) and the report reads the rest.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

import numpy as np

from designer.lti._common import frozen_array
from designer.lti.sos import Sos
from designer.lti.zpk import Zpk
from designer.plants.modal import DiscretePlant
from designer.synthesis.dob.controller import DobController
from designer.synthesis.dob.delay import DelayMatch
from designer.synthesis.dob.joint.certify import DesignCertificate
from designer.synthesis.dob.joint.robust import Reachability, RobustOptimum
from designer.synthesis.dob.joint.spec import Candidate, JointDesign
from designer.synthesis.dob.pd import LoopCheck, PdDesign
from designer.synthesis.dob.q_cutoff import QCutoffResult, ZeroCheck
from designer.synthesis.dob.roles import ConstraintRole
from designer.synthesis.dob.shaping import ShapingResult

__all__ = ["DobDesign", "SmallGainData", "JointDeployment"]

#: Per plant ``(f_hz, |Delta|)`` on the grid the small-gain bound was verified on (read-only arrays).
SmallGainData = tuple[tuple[np.ndarray, np.ndarray], ...]


@dataclass(frozen=True, kw_only=True)
class JointDeployment:
    """The deployed DOB: the joint robust optimum, its PD and every certificate behind it.

    Parameters
    ----------
    design : JointDesign
        Structure, notches, delay, Q family and cutoff (:func:`~designer.synthesis.dob.joint.robust.robust_optimum`).
    optimum : RobustOptimum
        The branch and bound that found it (records, bound, time).
    candidates : tuple of Candidate
        The candidate modes of the search.
    controller : DobController
        The deployed controller (Fig. 3.16).
    pd : PdDesign
        Its PD, with the ``[loop]`` limits imposed on every plant case.
    loop : LoopCheck
        Closed-loop poles and margins per plant case.
    small_gain : DesignCertificate
        ``max |Q Delta_bar|`` per case on the grid ``verify_factor`` times denser (actual filters).
    s_dob_peak_db : tuple of float
        ``max |S_DOB|`` per case on that grid [dB].
    s_dob_max_db : float
        The ``|S_DOB|`` limit of the search [dB].
    reach : Reachability or None
        Whether the target cutoff is reachable under both limits (``None``: not asked).
    roles : tuple of ConstraintRole
        Both DOB limits at the deployed cutoff, on the search and certificate grids
        (:func:`~designer.synthesis.dob.roles.dob_constraint_roles`).
    loop_roles : tuple of ConstraintRole
        The ``[loop]`` limits of its PD, worst case over the plant set.
    times_s : Mapping[str, float]
        Wall time of the parts [s].
    """

    design: JointDesign
    optimum: RobustOptimum = field(repr=False)
    candidates: tuple[Candidate, ...]
    controller: DobController = field(repr=False)
    pd: PdDesign
    loop: LoopCheck
    small_gain: DesignCertificate
    s_dob_peak_db: tuple[float, ...]
    s_dob_max_db: float
    reach: Reachability | None = None
    roles: tuple[ConstraintRole, ...] = ()
    loop_roles: tuple[ConstraintRole, ...] = ()
    times_s: Mapping[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "times_s", MappingProxyType(dict(self.times_s)))


@dataclass(frozen=True, kw_only=True)
class DobDesign:
    """Everything the ``dob`` stage designed (later stages read ``shaped`` and ``standard``).

    Parameters
    ----------
    shaped : DobController
        The deployed controller (what the coefficient files and every later
        stage use): the joint robust optimum (``deploy = "joint"``, see
        ``joint``) or the report's replica (``"replica"``/``"nominal"``, or
        ``"robust"``: the replica's structure at its robust cutoff).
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
        3.20), shaped DOB robust over the plant set, standard DOB robust
        (the robust ones ``None`` for FRD-only designs).
    zero_check : ZeroCheck
        Eq. 3.14's zero condition for the deployed shaped DOB.
    deploy : str
        What is deployed (``"joint"``, ``"replica"``, ``"nominal"`` or ``"robust"``).
    pd : PdDesign
        PD of the shaped loop.
    pd_standard : PdDesign or None
        PD redesigned for the baseline (``loop.baseline_pd = "redesign"``).
    loop_shaped, loop_standard : LoopCheck
        Closed-loop poles and margins per plant case.
    cases : tuple of (str, DiscretePlant)
        The plant set the design was verified on (nominal first).
    small_gain_data : Mapping[str, SmallGainData]
        Per robust design label (``"shaped, robust"``, ``"standard, robust"``)
        the verification data of every plant, ``((f_hz, |Delta|), ...)``
        (read-only arrays; what the report's Fig. 3.8/3.12 analogue draws);
        FRD-only designs: ``"shaped, data"`` and ``"standard, data"`` on the
        measured grid.
    replica : DobController or None
        The report's replica (eq. 3.25 fit, eq. 3.27 delay, the nominal or,
        with ``deploy = "robust"``, the robust cutoff); ``None``: the same as ``shaped``.
    joint : JointDeployment or None
        The deployed joint design and its certificates (``deploy = "joint"``).
    basis : str
        ``"model"`` (discrete plant model and its perturbed set) or ``"frd"``
        (measured data only, :func:`~designer.synthesis.dob.frd.design_dob_frd`:
        no robust cutoffs, ``q_robust = q_standard_robust = None``, stability by
        the Nyquist count on the data).
    """

    shaped: DobController
    standard: DobController
    shaping: ShapingResult
    delay: DelayMatch
    delay_standard: DelayMatch
    q_standard: QCutoffResult
    q_shaped: QCutoffResult
    q_robust: QCutoffResult | None
    q_standard_robust: QCutoffResult | None
    zero_check: ZeroCheck
    deploy: Literal["joint", "replica", "robust", "nominal"]
    pd: PdDesign
    pd_standard: PdDesign | None
    loop_shaped: LoopCheck
    loop_standard: LoopCheck
    cases: tuple[tuple[str, DiscretePlant], ...] = field(default=(), repr=False)
    small_gain_data: Mapping[str, SmallGainData] = field(default_factory=dict, repr=False, compare=False)
    replica: DobController | None = field(default=None, repr=False)
    joint: JointDeployment | None = None
    basis: Literal["model", "frd"] = "model"

    def __post_init__(self) -> None:
        data = {label: tuple((frozen_array(f, name="f_hz"), frozen_array(d, name="|Delta|")) for f, d in parts)
                for label, parts in self.small_gain_data.items()}
        object.__setattr__(self, "small_gain_data", MappingProxyType(data))

    @property
    def replica_controller(self) -> DobController:
        """The report's replica controller (``shaped`` when it is the deployed one)."""
        return self.replica if self.replica is not None else self.shaped

    @property
    def replica_q_cutoff_hz(self) -> float:
        """Cutoff of the replica's Q [Hz] (robust or nominal, per ``deploy``)."""
        return (self.q_robust if self.deploy == "robust" else self.q_shaped).f_c_hz

    @property
    def shaped_q_cutoff_hz(self) -> float:
        """Cutoff of the deployed controller's Q [Hz] (equivalent cutoff of the joint design)."""
        if self.joint is not None:
            return self.joint.design.q_cutoff_hz
        return self.replica_q_cutoff_hz

    @property
    def standard_q_cutoff_hz(self) -> float:
        """Cutoff of the baseline's Q [Hz] (robust or nominal, per ``deploy``)."""
        return (self.q_standard_robust if self.deploy == "robust" else self.q_standard).f_c_hz

    def export_filters(self) -> dict[str, Zpk | Sos]:
        """Filters of the deployed controller for the DSP export (``{name: Zpk | Sos}``).

        ``shaped`` is the deployed controller; the replica and the standard
        baseline are studies (report and summary), not exported. ``G_ni``
        itself (double pole at ``z = 1``) is not exported; the DOB runs
        ``Q G_ni^-1`` and ``Q`` with the delay ``z^-m`` of ``q_delay``.
        """
        out = {}
        for tag, c in (("shaped", self.shaped),):
            out[f"{tag}_pd"] = c.pd
            out[f"{tag}_q_gni_inv"] = c.q_gni_inv
            out[f"{tag}_q_delay"] = c.q_delay
            if c.shaping is not None:
                out[f"{tag}_shaping"] = c.shaping
            if c.notch is not None:
                out[f"{tag}_notch"] = c.notch
        return out
