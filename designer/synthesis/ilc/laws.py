"""Update laws of ZPET-ILC (report 4.2) and of its robust variants (report chapter 5), as law objects.

Every law maps the data of trial ``j`` to the next trial's loop input,
``update(e_j, u_j, z_j) -> LawStep`` (the protocol of the norm-optimal laws,
:class:`designer.synthesis.ilc.noilc.UpdateLaw`): ``e_j = y_d - m_j`` is the
measured error, ``u_j`` the loop input, ``z_j`` a mapping of the trial's
signals that the law names in its ``signals`` attribute (``"i"``: the plant
command [A], the default; ``"m"``: the measured position [track]). ``L`` is
the learning filter, ``Q`` is ``Q_ILC``; ``Q L e`` is applied to the finite
record with zero padding (:func:`learn`).

:class:`ZpetIlcLaw` (eq. 4.5)
    ``u_{j+1} = u_j + Q L e_j``.
:class:`AveragingLaw` (report 5.1, steps 1-4)
    keep ``u`` for ``M`` trials, then ``u <- u + Q L mean(e)`` over those ``M``.
:class:`ErrorEstimationLaw` (report 5.2, eq. 5.4-5.7)
    ``u_{j+1} = u_j + Q L eps_j`` with ``eps_j`` the least-squares
    (empirical-mean) estimate of the repeatable error at the current input.
    Errors of earlier trials were measured with other inputs; each is
    re-referenced to the current input with the nominal model,
    ``eps(u_j) = e_i - T_u (u_j - u_i)`` (exact for an exact model), so
    ``eps_j = mean_i (e_i + T_u u_i) - T_u u_j`` is the running mean of eq.
    5.6 made consistent while the input changes. (Read literally, eq. 5.6
    averages raw errors of different inputs, which keeps learning stale
    errors and never settles.)
:class:`DisturbanceEstimationLaw` (report 5.3, eq. 5.15-5.17)
    derived below; ``u_j = u_1 - Q (PC)^{-1} nu_hat_j``.
:class:`HoldInputLaw`
    ``u_j = u_1`` every trial (ZPET + DOB only).
:class:`IterationGainLaw` (report chapter 6: filtering in the iteration domain)
    ``u_{j+1} = u_j + k_j Q L e_j`` with the gain sequence of
    :func:`designer.synthesis.ilc.iteration_gain.iteration_gains`.

Repetitive-disturbance estimator (the report's eq. 5.8-5.14 are missing; this
is the derivation from eq. 5.15-5.17). Write the controller as
``i = A r - B m`` (for the DOB loop ``A`` is the PD path, ``B`` the PD plus
observer paths; the report's Fig. 4.6 has ``A = B = C``). Then
``T_u = PA/(1+PB)``, ``T_d = 1/(1+PB)``, ``T_w = P T_d`` and ``T_n + 1 = T_d``,
so eq. 4.3 reads ``m_j = T_u u_j + T_d (nu + eta_j + n_j + P w_j)``, i.e.
``T_d^{-1}(m_j - T_u u_j) = m_j - P i_j = nu + (eta_j + n_j + P w_j)``: the
repeatable ``nu`` plus a zero-mean term. The minimum-mean-square estimate
from ``j`` trials is the empirical mean ``nu_hat_j = (1/j) sum_i (m_i - P i_i)``
(eq. 5.5 applied to ``nu``), computed from the measured position and the
command with the plant model, no inverse needed (``P i`` simulated from the
trial's initial plant state: trials that start from a pre-rolled loop carry
its free response in ``m``). Substituting
``u_j = u_1 - (T_d/T_u) nu_hat`` (eq. 5.16; ``T_d/T_u = 1/(PA)``, the
report's ``1/(PC)``) gives ``m_j = T_u u_1 + T_d (nu - nu_hat_j) + ...``: ``nu``
is cancelled as ``nu_hat -> nu``. ``T_d/T_u`` is applied stably as ``L T_d``
(ZPET of ``T_u``), and the zero-phase low-pass ``Q`` of eq. 5.17 keeps the
high-frequency part of ``nu_hat`` (noise, model error) out.

The model operations the estimating laws need (``T_u x``, ``T_d x``, ``P i``
of the nominal model) are handed to them as callables; a :class:`LoopModel`
provides all three. The estimating laws keep running sums over the trials
they have seen, and the iteration-gain law counts its updates: use one law
object per run.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from numpy.typing import ArrayLike

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.lti.noncausal import Noncausal

__all__ = ["METHODS", "LawStep", "LoopModel", "learn", "ZpetIlcLaw", "HoldInputLaw", "AveragingLaw",
           "ErrorEstimationLaw", "DisturbanceEstimationLaw", "IlcLaw", "ilc_law", "IterationGainLaw"]

#: Names of the update laws of :func:`ilc_law` (``[campaign] ilc_method``).
METHODS = ("none", "plain", "averaging", "error_estimation", "disturbance_estimation")

Signal = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, kw_only=True)
class LawStep:
    """Result of a direct (non-optimising) update.

    Parameters
    ----------
    u_next : numpy.ndarray
        Next trial's loop input [track].
    solve_time_s : float
        Wall time of the update computation [s].
    """

    u_next: np.ndarray
    solve_time_s: float


class LoopModel(Protocol):
    """The nominal model's operations on a trial record (simulated by the caller)."""

    def tu(self, x: np.ndarray) -> np.ndarray:
        """``T_u x``: loop input to position [track]."""

    def td(self, x: np.ndarray) -> np.ndarray:
        """``T_d x``: output disturbance to position including it [track]."""

    def plant(self, i_a: np.ndarray, x0_plant: np.ndarray | None = None) -> np.ndarray:
        """``P i``: plant command [A] to position [track], from rest or from the plant state ``x0_plant``."""


def learn(q: Noncausal, learning: Noncausal, e: np.ndarray) -> np.ndarray:
    """``Q L e`` on a finite record (zero-padded at both ends).

    Parameters
    ----------
    q : Noncausal
        ``Q``.
    learning : Noncausal
        ``L``.
    e : numpy.ndarray
        The record [track].
    """
    return q.apply(learning.apply(e, pad="zero"), pad="zero")


class _RunningMean:
    """Mean of the records added since the start or the last :meth:`reset` (the estimating laws' sums)."""

    def __init__(self):
        self._sum: np.ndarray | None = None
        self.count = 0

    def add(self, x: np.ndarray) -> np.ndarray:
        """Add record ``x``; return the mean so far."""
        if self._sum is None:
            self._sum = np.zeros(np.size(x))
        self._sum += x
        self.count += 1
        return self._sum / self.count

    def reset(self) -> None:
        """Start a new mean."""
        self._sum[:] = 0
        self.count = 0


class ZpetIlcLaw:
    """The report's ZPET-ILC, eq. 4.5: ``u_{j+1} = u_j + Q L e_j``.

    Parameters
    ----------
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC``.
    """

    solver_name = "zpet-ilc"

    def __init__(self, *, learning: Noncausal, q: Noncausal):
        self.learning, self.q = learning, q

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """Next input from the measured error ``e_j`` and the input ``u_j`` [track]."""
        t0 = time.perf_counter()
        u = u_j + learn(self.q, self.learning, e_j)
        return LawStep(u_next=u, solve_time_s=time.perf_counter() - t0)


class HoldInputLaw:
    """No learning: ``u_{j+1} = u_j`` (the first input every trial)."""

    solver_name = "none"

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """Return ``u_j`` unchanged."""
        return LawStep(u_next=u_j, solve_time_s=0.0)


class AveragingLaw:
    """Multi-iteration averaging (report 5.1): learn from the mean error of every ``m`` trials.

    Parameters
    ----------
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC``.
    m : int
        Trials per averaged update (the report's ``M``).
    """

    solver_name = "averaging"

    def __init__(self, *, learning: Noncausal, q: Noncausal, m: int):
        if m < 1:
            raise SpecError(f"the averaging law needs m >= 1 trials per update, got {m}")
        self.learning, self.q, self.m = learning, q, int(m)
        self._mean = _RunningMean()

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """Add ``e_j`` to the running mean; every ``m``-th trial learn from it."""
        t0 = time.perf_counter()
        mean = self._mean.add(e_j)
        u = u_j
        if self._mean.count == self.m:
            u = u_j + learn(self.q, self.learning, mean)
            self._mean.reset()
        return LawStep(u_next=u, solve_time_s=time.perf_counter() - t0)


class ErrorEstimationLaw:
    """Repetitive-error estimation (report 5.2, eq. 5.4-5.7; module doc).

    Parameters
    ----------
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC``.
    tu : callable
        ``x -> T_u x`` of the nominal model [track].
    """

    solver_name = "error_estimation"

    def __init__(self, *, learning: Noncausal, q: Noncausal, tu: Signal):
        self.learning, self.q, self.tu = learning, q, tu
        self._mean = _RunningMean()  # of e_i + T_u u_i

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """``u_j + Q L eps_j`` with ``eps_j = mean_i (e_i + T_u u_i) - T_u u_j``."""
        t0 = time.perf_counter()
        tu_u = self.tu(u_j)
        eps = self._mean.add(e_j + tu_u) - tu_u
        return LawStep(u_next=u_j + learn(self.q, self.learning, eps), solve_time_s=time.perf_counter() - t0)


class DisturbanceEstimationLaw:
    """Repetitive-disturbance estimation (report 5.3, eq. 5.15-5.17; module doc).

    Parameters
    ----------
    learning : Noncausal
        ``L`` (applies ``T_d / T_u`` as ``L T_d``).
    q : Noncausal
        The zero-phase low-pass ``Q`` of eq. 5.17.
    td : callable
        ``x -> T_d x`` of the nominal model [track].
    plant : callable
        ``(i, x0_plant) -> P i`` of the plant model from the initial plant state ``x0_plant`` (``None``:
        rest) [track].

    Attributes
    ----------
    nu_hat_track : numpy.ndarray or None
        The latest estimate of ``nu`` [track] (``None`` before the first update).
    """

    solver_name = "disturbance_estimation"
    signals = ("i", "m", "x0_plant")

    def __init__(self, *, learning: Noncausal, q: Noncausal, td: Signal, plant: Signal):
        self.learning, self.q, self.td, self.plant = learning, q, td, plant
        self._mean = _RunningMean()  # of m_i - P i_i
        self._u1: np.ndarray | None = None
        self.nu_hat_track: np.ndarray | None = None

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """``u_1 - Q L T_d nu_hat_j`` with ``nu_hat_j = mean_i (m_i - P i_i)`` (``z_j`` gives ``m`` and ``i``).

        ``P i_i`` starts from the trial's initial plant state ``z_j["x0_plant"]``
        (absent or ``None``: rest): the free response of a pre-rolled plant
        is in ``m_i`` and would otherwise stay in the estimate as a drift
        ``a + b t`` (initial position and velocity of the rigid body).

        Parameters
        ----------
        e_j : numpy.ndarray
            Measured error of trial ``j`` [track] (unused: the law learns from ``m`` and ``i``).
        u_j : numpy.ndarray
            Loop input of trial ``j`` [track].
        z_j : mapping
            ``"m"`` [track], ``"i"`` [A] and optionally ``"x0_plant"`` of trial ``j``.
        """
        t0 = time.perf_counter()
        if z_j is None or "m" not in z_j or "i" not in z_j:
            raise SpecError("the disturbance-estimation law needs the measured position 'm' and the current 'i' "
                            "of each trial in z_j")
        if self._u1 is None:
            self._u1 = np.array(u_j, float)
        x0 = z_j.get("x0_plant")
        p_i = self.plant(z_j["i"]) if x0 is None else self.plant(z_j["i"], x0)
        self.nu_hat_track = self._mean.add(z_j["m"] - p_i)
        corr = learn(self.q, self.learning, self.td(self.nu_hat_track))
        return LawStep(u_next=self._u1 - corr, solve_time_s=time.perf_counter() - t0)


#: Every law of this module.
IlcLaw = ZpetIlcLaw | HoldInputLaw | AveragingLaw | ErrorEstimationLaw | DisturbanceEstimationLaw


def ilc_law(method: Literal["none", "plain", "averaging", "error_estimation", "disturbance_estimation"], *,
            learning: Noncausal, q: Noncausal, model: LoopModel | None = None, average_m: int = 7,
            estimator_q: Noncausal | None = None) -> IlcLaw:
    """The law of one of :data:`METHODS` (module doc), a fresh object.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC``.
    model : LoopModel, optional
        Nominal model (``error_estimation``, ``disturbance_estimation``).
    average_m : int
        ``M`` of the multi-iteration averaging.
    estimator_q : Noncausal, optional
        Low-pass of eq. 5.17 (``disturbance_estimation``; default ``q``).
    """
    if method not in METHODS:
        raise SpecError(f"unknown ILC method '{method}'; valid: {list(METHODS)}")
    if method in ("error_estimation", "disturbance_estimation") and model is None:
        raise SpecError(f"the ILC method '{method}' needs the nominal model's T_u, T_d and P")
    if method == "none":
        return HoldInputLaw()
    if method == "plain":
        return ZpetIlcLaw(learning=learning, q=q)
    if method == "averaging":
        return AveragingLaw(learning=learning, q=q, m=average_m)
    if method == "error_estimation":
        return ErrorEstimationLaw(learning=learning, q=q, tu=model.tu)
    return DisturbanceEstimationLaw(learning=learning, q=estimator_q or q, td=model.td, plant=model.plant)


class IterationGainLaw:
    """ZPET-ILC with an iteration-varying gain: ``u_{j+1} = u_j + k_j Q L e_j`` (report chapter 6).

    The gains minimise the expected error of each next trial
    (:func:`designer.synthesis.ilc.iteration_gain.iteration_gains`); after
    the last one the law keeps it.

    Parameters
    ----------
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC``.
    gains : array_like
        ``k_1, k_2, ...`` (update ``j`` after trial ``j``), each in ``[0, 1]``.
    """

    solver_name = "iteration_gain"

    def __init__(self, *, learning: Noncausal, q: Noncausal, gains: ArrayLike):
        self.learning, self.q = learning, q
        self.gains = frozen_array(gains, ndim=1, name="gains")
        if self.gains.size == 0 or self.gains.min() < 0 or self.gains.max() > 1:
            raise SpecError("the iteration-gain law needs at least one gain, each in [0, 1]")
        self.updates = 0

    def update(self, e_j: np.ndarray, u_j: np.ndarray, z_j: Mapping | None = None) -> LawStep:
        """``u_j + k_j Q L e_j`` with ``k_j`` the gain of this update."""
        t0 = time.perf_counter()
        k = float(self.gains[min(self.updates, self.gains.size - 1)])
        self.updates += 1
        return LawStep(u_next=u_j + k * learn(self.q, self.learning, e_j), solve_time_s=time.perf_counter() - t0)
