"""Spec records of norm-optimal ILC: the ``[noilc]`` problem-file table and its limits.

The trial model (report ch. 4, eq. 4.5-4.6, lifted) is
``e_{j+1} = e_j - G (u_{j+1} - u_j)``, ``z_{j+1} = z_j + G_z (u_{j+1} - u_j)``
and each trial's update solves

    min  We ||F e_{j+1}||^2 + Ws ||u_{j+1} - u_j||^2 + Wr ||u_{j+1}||^2
    s.t. |z_k| <= z_max, |z_k - z_{k-1}| <= dz_max   (every sample)
         |e_k| <= e_max                              (on a sample mask)

with ``F`` an optional causal shaping filter on the error (identity by
default). ``e`` and ``u`` share the loop's position unit (track), so the
weights are dimensionless; the limits carry the unit of the output they
bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.lti.convert import to_ss
from designer.lti.sos import Sos
from designer.lti.statespace import StateSpace
from designer.problem.fields import check_params, param
from designer.problem.spec import Problem

__all__ = ["NoilcSpec", "RobustNoilcSpec", "OutputLimit", "ErrorBand"]


@dataclass(frozen=True, kw_only=True)
class OutputLimit:
    """Amplitude and per-sample step limit of one constraint output ``z``.

    Parameters
    ----------
    output : str
        Name of the closed-loop output (e.g. ``"i"``, the actuator current [A]).
    amplitude_max : float or None
        ``|z_k| <= amplitude_max`` for every sample [unit of the output].
    step_max : float or None
        ``|z_k - z_{k-1}| <= step_max`` for every sample, ``z_{-1} = 0``
        (the loop rests before each trial) [unit of the output per sample].
    """

    output: str
    amplitude_max: float | None = None
    step_max: float | None = None

    def __post_init__(self) -> None:
        for key in ("amplitude_max", "step_max"):
            v = getattr(self, key)
            if v is not None and not (float(v) > 0):
                raise SpecError(f"{v!r} must be > 0 (or None for no limit)", key=key)
        if self.amplitude_max is None and self.step_max is None:
            raise SpecError(f"limit on '{self.output}' has neither amplitude_max nor step_max")


@dataclass(frozen=True, kw_only=True)
class ErrorBand:
    """Error band ``|e_k| <= e_max`` on the samples where ``mask`` is true.

    Parameters
    ----------
    e_max : float
        Half-width of the band [track].
    mask : numpy.ndarray of bool or None
        Samples of the trial where the band applies (the writing region,
        :attr:`designer.trajectory.spiral.Trajectory.writing_mask`); ``None``
        means every sample. Stored read-only.
    """

    e_max: float
    mask: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not float(self.e_max) > 0:
            raise SpecError(f"error band e_max = {self.e_max!r} must be > 0", key="e_max")
        if self.mask is not None:
            object.__setattr__(self, "mask", frozen_array(np.ravel(self.mask), dtype=bool, name="mask"))

    def mask_for(self, n_samples: int) -> np.ndarray:
        """The mask as a length-``n_samples`` boolean array.

        Parameters
        ----------
        n_samples : int
            Samples per trial.
        """
        if self.mask is None:
            return np.ones(n_samples, dtype=bool)
        if self.mask.size != n_samples:
            raise SpecError(f"error band mask has {self.mask.size} samples but the trial has {n_samples}")
        return self.mask


@dataclass(frozen=True, kw_only=True)
class RobustNoilcSpec:
    """Robust norm-optimal ILC design (problem-file table ``[noilc.robust]``, :mod:`.robust`).

    The design keeps ``We`` of ``[noilc]`` and chooses the change weight
    ``Ws``, an input weight ``Wr`` on the learnt input ``u - u_1`` and a
    Butterworth low-pass ``F`` on the error so that the update contracts on
    every certified plant case (:mod:`.contraction`) with the smallest
    predicted nominal error after ``design_trials`` updates.
    """

    compare: bool = param(True, doc="the comparison runs the robust design beside each NOILC variant it lists "
                                    "(noilc -> noilc_robust, noilc_constrained -> noilc_robust_constrained)")
    margin: float = param(0.05, doc="contraction margin: max |phi| <= 1 - margin on every certified case",
                          gt=0, lt=1)
    design_trials: int = param(10, doc="updates whose predicted nominal error norm the weights minimise", min=1,
                              max=1000)
    filter_orders: tuple[int, ...] = param((1, 2, 3, 4), doc="orders of the Butterworth low-pass F searched",
                                           min=1, max=8)
    cutoff_min_hz: float = param(100.0, doc="lowest cutoff of F searched", unit="Hz", gt=0)
    cutoff_max_hz: float = param(8000.0, doc="highest cutoff of F searched (below Nyquist)", unit="Hz", gt=0)
    change_weight_min: float = param(1e-8, doc="smallest Ws searched (dimensionless)", gt=0)
    change_weight_max: float = param(1e-1, doc="largest Ws searched (dimensionless)", gt=0)
    n_log: int = param(1000, doc="log-spaced points of each case's design grid (plus points at the "
                                 "resonances of the nominal and the case loop)", min=100, max=100_000)
    verify_factor: int = param(10, doc="the certificate is checked on a grid this many times denser", min=1,
                               max=100)
    lifted_samples: int = param(300, doc="trial length of the lifted (finite-trial) contraction check; 0: none",
                                min=0, max=2000)

    def __post_init__(self) -> None:
        check_params(self)
        if not self.filter_orders:
            raise SpecError("at least one filter order is needed", key="filter_orders")
        if not self.cutoff_min_hz < self.cutoff_max_hz:
            raise SpecError(f"cutoff_min_hz = {self.cutoff_min_hz} must be below cutoff_max_hz = "
                            f"{self.cutoff_max_hz}", key="cutoff_min_hz")
        if not self.change_weight_min < self.change_weight_max:
            raise SpecError(f"change_weight_min = {self.change_weight_min} must be below change_weight_max = "
                            f"{self.change_weight_max}", key="change_weight_min")

    def check_problem(self, problem: Problem) -> None:
        """The highest cutoff must lie below the Nyquist frequency.

        Parameters
        ----------
        problem : Problem
            The validated problem file (its ``ts_s``).
        """
        if not self.cutoff_max_hz < 0.5 / problem.ts_s:
            raise SpecError(f"cutoff_max_hz = {self.cutoff_max_hz} must be below the Nyquist frequency "
                            f"{0.5 / problem.ts_s:g} Hz", key="noilc.robust.cutoff_max_hz")


@dataclass(frozen=True, kw_only=True)
class NoilcSpec:
    """Norm-optimal ILC update (problem-file table ``[noilc]``).

    The weights multiply squared 2-norms over one trial (sums over samples),
    see the module docstring; ``change_weight + input_weight`` must be
    positive so the update is unique (the QP Hessian is at least that times
    the identity).
    """

    error_weight: float = param(1.0, doc="We: weight of ||F e_{j+1}||^2 (dimensionless)", gt=0)
    change_weight: float = param(1e-4, doc="Ws: weight of ||u_{j+1} - u_j||^2 relative to We (dimensionless)",
                                 min=0)
    input_weight: float = param(0.0, doc="Wr: weight of ||u_{j+1}||^2 (dimensionless)", min=0)
    error_filter_sos: tuple[tuple[float, ...], ...] = param(
        (), doc="shaping filter F on the error, SOS rows [b0, b1, b2, 1, a1, a2] at the servo rate; "
                "empty: F = 1", max_len=50)
    constraint_output: str = param("i", doc="closed-loop output the current limits apply to")
    current_max_a: float | None = param(None, doc="|i_k| <= current_max_a on every sample", unit="A", gt=0)
    current_step_max_a: float | None = param(None, doc="|i_k - i_{k-1}| <= current_step_max_a", unit="A", gt=0)
    error_band_track: float | None = param(None, doc="|e_k| <= error_band_track in the writing region",
                                           unit="track", gt=0)
    solver: Literal["auto", "riccati", "structured", "dense"] = param(
        "auto", doc="auto: riccati without constraints, structured (Riccati interior point) with them",
        choices=("auto", "riccati", "structured", "dense"))
    tol: float = param(1e-8, doc="relative KKT tolerance of the structured interior point before its "
                       "active-set polish", gt=0, lt=1e-3)
    max_iterations: int = param(100, doc="interior-point iteration limit of an update (the structured solver's); "
                                 "the PIQP fallback may spend 2.5 times as many over a run of updates: an update "
                                 "neither solves within them is reported failed", min=5, max=10_000)
    fallback: Literal["piqp", "none"] = param(
        "piqp", doc="when the structured update fails its KKT certificate: solve the same state-space QP with "
                    "PIQP and certify that answer the same way (none: raise)", choices=("piqp", "none"))
    robust: RobustNoilcSpec = param(default_factory=RobustNoilcSpec, doc="robust design ([noilc.robust])")

    def __post_init__(self) -> None:
        check_params(self)
        if not (self.change_weight + self.input_weight) > 0:
            raise SpecError("change_weight + input_weight must be > 0 (strictly convex update)",
                            key="change_weight")
        for i, row in enumerate(self.error_filter_sos):
            if len(row) != 6:
                raise SpecError(f"SOS row must have 6 numbers [b0, b1, b2, 1, a1, a2], got {len(row)}",
                                key=f"error_filter_sos[{i}]")

    def check_problem(self, problem: Problem) -> None:
        """Cross-check with the problem: the shaping filter must be stable at the servo rate.

        Parameters
        ----------
        problem : Problem
            The validated problem file (its ``ts_s``).
        """
        try:
            self.error_filter(problem.ts_s)
        except SpecError as exc:
            raise SpecError(exc.message, key=f"noilc.{exc.key}" if exc.key else "noilc") from None
        self.robust.check_problem(problem)

    @property
    def has_constraints(self) -> bool:
        """True if any limit or band is set."""
        return (self.current_max_a is not None or self.current_step_max_a is not None
                or self.error_band_track is not None)

    def output_limits(self) -> tuple[OutputLimit, ...]:
        """The current limits as :class:`OutputLimit` records (empty if none)."""
        if self.current_max_a is None and self.current_step_max_a is None:
            return ()
        return (OutputLimit(output=self.constraint_output, amplitude_max=self.current_max_a,
                            step_max=self.current_step_max_a),)

    def error_band(self, mask: np.ndarray | None = None) -> ErrorBand | None:
        """The error band on ``mask`` (the writing region), or ``None``.

        Parameters
        ----------
        mask : array_like of bool, optional
            Samples of the band (default every sample).
        """
        if self.error_band_track is None:
            return None
        return ErrorBand(e_max=self.error_band_track, mask=mask)

    def error_filter(self, ts_s: float) -> StateSpace | None:
        """``F`` as a :class:`~designer.lti.StateSpace` at ``ts_s`` or ``None``.

        Parameters
        ----------
        ts_s : float
            Sample time [s].
        """
        if not self.error_filter_sos:
            return None
        sos = Sos(np.array(self.error_filter_sos, dtype=float), ts_s, name="F (NOILC error shaping)")
        if sos.max_pole_radius() >= 1.0:
            raise SpecError("the error shaping filter must be stable", key="error_filter_sos")
        return to_ss(sos)
