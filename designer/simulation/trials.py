"""Repeated trials with learning: ZPET-ILC and the robust variants of chapter 5.

Notation of report 4.2 (Fig. 4.3-4.6): trial ``j`` feeds the loop reference
``u_j`` (``u_1 = G_ZPET y_d``, Fig. 4.1) and sees fresh ``w_j, eta_j, n_j`` and
the same ``nu``. The measured error is ``e_j = y_d - m_j``; the true error is
``e_j^o = y_d - (y_j + d_j)`` (head position relative to the disk, the
report's ``y`` including the output disturbance).

Norms (Fig. 4.10, 4.12, 5.1-5.7) are of the true error over the whole trial
(all ``N`` samples, ``N = 26 400``), in track pitch (TP): ``l2 = sqrt(sum_k
e_k^2)``, ``linf = max_k |e_k|``.

Update laws (``L`` = ZPET of the nominal ``T_u``, ``Q`` = ``Q_ILC``):

``plain`` (eq. 4.5)
    ``u_{j+1} = u_j + Q L e_j``.
``averaging`` (report 5.1, steps 1-4)
    keep ``u`` for ``M`` trials, then ``u <- u + Q L mean(e)`` over those ``M``.
``error_estimation`` (report 5.2, eq. 5.4-5.7)
    ``u_{j+1} = u_j + Q L eps_j`` with ``eps_j`` the least-squares
    (empirical-mean) estimate of the repeatable error at the current input.
    Errors of earlier trials were measured with other inputs; each is
    re-referenced to the current input with the nominal model,
    ``eps(u_j) = e_i - T_u (u_j - u_i)`` (exact for an exact model), so
    ``eps_j = mean_i (e_i + T_u u_i) - T_u u_j`` is the running mean of eq.
    5.6 made consistent while the input changes. (Read literally, eq. 5.6
    averages raw errors of different inputs, which keeps learning stale
    errors and never settles.)
``disturbance_estimation`` (report 5.3, eq. 5.15-5.17)
    derived below; ``u_j = u_1 - Q (PC)^{-1} nu_hat_j``.
``none``
    ``u_j = u_1`` every trial (ZPET + DOB only).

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
command with the plant model, no inverse needed. Substituting
``u_j = u_1 - (T_d/T_u) nu_hat`` (eq. 5.16; ``T_d/T_u = 1/(PA)``, the
report's ``1/(PC)``) gives ``m_j = T_u u_1 + T_d (nu - nu_hat_j) + ...``: ``nu``
is cancelled as ``nu_hat -> nu``. ``T_d/T_u`` is applied stably as ``L T_d``
(ZPET of ``T_u``), and the zero-phase low-pass ``Q`` of eq. 5.17 keeps the
high-frequency part of ``nu_hat`` (noise, model error) out. The model loop
provides ``T_u`` and ``T_d`` by simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from designer.errors import SpecError
from designer.lti.noncausal import Noncausal

__all__ = ["TrialSetup", "TrialSignals", "simulate_trial", "IlcHistory", "run_ilc", "METHODS", "Theorem41Check",
           "theorem41_check"]

METHODS = ("none", "plain", "averaging", "error_estimation", "disturbance_estimation")


@dataclass
class TrialSetup:
    """Everything fixed across trials.

    Parameters
    ----------
    sim : LoopSimulator
        The loop (true plant).
    y_d_track : numpy.ndarray
        Reference of one trial [track].
    u1_track : numpy.ndarray
        First-trial loop input ``G_ZPET y_d`` [track].
    disturbances : DisturbanceGenerator
        Seeded source of every trial's disturbances.
    learning : Noncausal
        ``L`` (ZPET of the model ``T_u``).
    q : Noncausal
        ``Q_ILC``.
    model_sim : LoopSimulator
        The model loop (nominal plant model and the same controller): gives
        ``T_u x`` and ``T_d x`` to the estimators by simulation.
    plant_sim : LoopSimulator
        The plant model alone (pass-through controller ``i = r``): ``P i``.
    writing_mask : numpy.ndarray of bool, optional
        Samples of the writing region (extra norms).
    preroll_samples : int
        Every trial starts in the loop's steady state after this many
        samples of track following the repeatable ``nu`` at rest (``nu`` is
        periodic in the trial, so the pre-roll is the end of the trial's
        ``nu``): the same initial condition in every trial (report 4.2.1),
        without a runout switched on at ``t = 0``. 0: start from rest.
    """

    sim: object
    y_d_track: np.ndarray
    u1_track: np.ndarray
    disturbances: object
    learning: Noncausal
    q: Noncausal
    model_sim: object
    plant_sim: object
    writing_mask: np.ndarray | None = None
    preroll_samples: int = 0
    _cache: dict = field(default_factory=dict, repr=False)

    def initial_state(self, rro_scale: float = 1.0):
        """Trial initial state for a given ``nu`` scale (``None``: from rest)."""
        if self.preroll_samples <= 0 or rro_scale == 0:
            return None
        key = ("x0", float(rro_scale))
        if key not in self._cache:
            nu = self.trial_disturbance(0).nu_track
            p = min(self.preroll_samples, nu.size)
            self._cache[key] = self.sim.settle(rro_scale * nu[nu.size - p:])
        return self._cache[key]

    def tu(self, x: np.ndarray) -> np.ndarray:
        """Model ``T_u x`` (loop input to position)."""
        return self.model_sim.run(x).y_track

    def td(self, x: np.ndarray) -> np.ndarray:
        """Model ``T_d x`` (output disturbance to position including it)."""
        return self.model_sim.run(np.zeros_like(x), d_track=x).y_track + x

    def trial_disturbance(self, j: int):
        """Trial ``j``'s disturbance (cached: every method sees the same realisation)."""
        if j not in self._cache:
            self._cache[j] = self.disturbances.trial(j)
        return self._cache[j]

    def learn(self, e: np.ndarray) -> np.ndarray:
        """``Q L e`` on a finite record (zero-padded error)."""
        return self.q.apply(self.learning.apply(e, pad="zero"), pad="zero")


@dataclass(frozen=True)
class TrialSignals:
    """One simulated trial: the response and both errors.

    Parameters
    ----------
    response : LoopResponse
        Simulator output.
    d_track : numpy.ndarray
        Output disturbance applied [track].
    e_true_tp : numpy.ndarray
        True error ``y_d - (y + d)`` [TP].
    e_meas_tp : numpy.ndarray
        Measured error ``y_d - m`` [TP] (what learning sees).
    """

    response: object
    d_track: np.ndarray
    e_true_tp: np.ndarray
    e_meas_tp: np.ndarray

    def norms(self, writing_mask=None) -> tuple[float, float, float | None, float | None]:
        """``(l2, linf, writing linf, writing sigma)`` of the true error [TP] (module doc).

        Parameters
        ----------
        writing_mask : numpy.ndarray of bool, optional
            Writing-region samples (``None``: the last two are ``None``).
        """
        e = self.e_true_tp
        wl = ws = None
        if writing_mask is not None:
            wl, ws = float(np.max(np.abs(e[writing_mask]))), float(np.std(e[writing_mask]))
        return float(np.sqrt(np.sum(e**2))), float(np.max(np.abs(e))), wl, ws


def simulate_trial(sim, y_d_track, u_track, dist, rro_scale: float = 1.0, nonrepeatable: bool = True,
                   x0=None) -> TrialSignals:
    """Simulate one trial with a disturbance realisation and measure both errors.

    Parameters
    ----------
    sim : LoopSimulator
        The loop.
    y_d_track, u_track : numpy.ndarray
        Reference and loop input [track].
    dist : Disturbance
        The trial's realisation.
    rro_scale : float
        Multiplies ``nu``.
    nonrepeatable : bool
        Include ``w``, ``eta``, ``n``.
    x0 : tuple of numpy.ndarray, optional
        Initial loop state (see :meth:`TrialSetup.initial_state`).
    """
    yd = np.asarray(y_d_track, float)
    if nonrepeatable:
        w, eta, nn = dist.w_a, dist.eta_track, dist.n_track
    else:
        w = eta = nn = np.zeros(yd.size)
    d = eta + rro_scale * dist.nu_track
    res = sim.run(u_track, w, d, nn, x0=x0)
    return TrialSignals(res, d, yd - res.y_track - d, yd - res.m_track)


@dataclass(frozen=True)
class IlcHistory:
    """Per-trial norms and selected signals of one learning run.

    Parameters
    ----------
    method : str
        Update law.
    l2_tp, linf_tp : numpy.ndarray
        Norms of the true error per trial [TP] (see module doc).
    writing_linf_tp, writing_std_tp : numpy.ndarray
        Max and sigma of the true error in the writing region per trial [TP].
    first_error_tp, last_error_tp : numpy.ndarray
        True error of the first and last trial [TP].
    u_last_track : numpy.ndarray
        Loop input of the last trial [track].
    nu_hat_track : numpy.ndarray or None
        Final repetitive-disturbance estimate (``disturbance_estimation``).
    """

    method: str
    l2_tp: np.ndarray
    linf_tp: np.ndarray
    writing_linf_tp: np.ndarray
    writing_std_tp: np.ndarray
    first_error_tp: np.ndarray
    last_error_tp: np.ndarray
    u_last_track: np.ndarray
    nu_hat_track: np.ndarray | None = None
    stacked_error_tp: np.ndarray | None = None


def run_ilc(setup: TrialSetup, n_trials: int, method: Literal["none", "plain", "averaging", "error_estimation",
            "disturbance_estimation"] = "plain", rro_scale: float = 1.0, nonrepeatable: bool = True,
            average_m: int = 7, estimator_q: Noncausal | None = None, keep_stack: int = 0,
            progress=None) -> IlcHistory:
    """Run ``n_trials`` trials with one update law.

    Parameters
    ----------
    setup : TrialSetup
        Loop, reference, disturbances, filters.
    n_trials : int
        Number of trials (spirals).
    method : str
        One of :data:`METHODS` (see module doc).
    rro_scale : float
        Multiplies ``nu`` (0: only non-repetitive disturbances, report Fig. 5.2;
        10: Fig. 4.13).
    nonrepeatable : bool
        Include ``w``, ``eta``, ``n`` (false: deterministic tracking).
    average_m : int
        ``M`` of the multi-iteration averaging.
    estimator_q : Noncausal, optional
        Low-pass of eq. 5.17 (default: ``setup.q``).
    keep_stack : int
        Keep the true errors of the first ``keep_stack`` trials (Fig. 4.9).
    progress : object with ``advance()``, optional
        Progress task.
    """
    if method not in METHODS:
        raise SpecError(f"unknown ILC method '{method}'; valid: {list(METHODS)}")
    if n_trials < 1:
        raise SpecError("n_trials must be >= 1")
    yd = np.asarray(setup.y_d_track, float)
    n = yd.size
    u = np.array(setup.u1_track, float)
    l2, linf, wlinf, wstd, stack = [], [], [], [], []
    first = last = None
    avg_acc = np.zeros(n)
    avg_count = 0
    mean_acc = np.zeros(n)  # error_estimation: sum_i (e_i + T_u u_i); disturbance: sum_i (m_i - P i_i)
    est_q = estimator_q or setup.q
    nu_hat = None
    wm = setup.writing_mask
    for j in range(n_trials):
        ts = simulate_trial(setup.sim, yd, u, setup.trial_disturbance(j), rro_scale, nonrepeatable,
                            setup.initial_state(rro_scale))
        res, e_true, e_meas = ts.response, ts.e_true_tp, ts.e_meas_tp
        a, b, c, dd = ts.norms(wm)
        l2.append(a)
        linf.append(b)
        if wm is not None:
            wlinf.append(c)
            wstd.append(dd)
        if j == 0:
            first = e_true
        if j < keep_stack:
            stack.append(e_true)
        last = e_true
        if progress is not None:
            progress.advance()
        if j == n_trials - 1:
            break
        # ---- update for trial j + 1
        if method == "plain":
            u = u + setup.learn(e_meas)
        elif method == "averaging":
            avg_acc += e_meas
            avg_count += 1
            if avg_count == average_m:
                u = u + setup.learn(avg_acc / average_m)
                avg_acc[:] = 0
                avg_count = 0
        elif method == "error_estimation":
            tu_u = setup.tu(u)
            mean_acc += e_meas + tu_u
            eps = mean_acc / (j + 1) - tu_u
            u = u + setup.learn(eps)
        elif method == "disturbance_estimation":
            mean_acc += res.m_track - setup.plant_sim.run(res.i_a).y_track
            nu_hat = mean_acc / (j + 1)
            corr = est_q.apply(setup.learning.apply(setup.td(nu_hat), pad="zero"), pad="zero")
            u = setup.u1_track - corr
    arr = lambda x: np.asarray(x, float)  # noqa: E731
    return IlcHistory(method, arr(l2), arr(linf), arr(wlinf), arr(wstd), first, last, u, nu_hat,
                      np.concatenate(stack) if stack else None)


@dataclass(frozen=True)
class Theorem41Check:
    """Numerical check of the error propagation of Theorem 4.1 (eq. 4.6).

    Parameters
    ----------
    max_rel_residual : float
        ``max |e_{j+1} - rhs| / max |e_{j+1}|`` with ``rhs`` of eq. 4.6.
    residual_vs_reference : float
        The same residual relative to ``max |y_d|``: the errors are small
        differences of positions of ~1e5 tracks, so this is the rounding scale.
    nu_rel_effect : float
        Relative change of ``e_{j+1} - (1 - T_u Q L) e_j`` when ``nu`` is
        multiplied by 10 (0: ``nu`` rejected perfectly).
    """

    max_rel_residual: float
    nu_rel_effect: float
    residual_vs_reference: float = 0.0


def theorem41_check(setup: TrialSetup, j: int = 0) -> Theorem41Check:
    """Simulate trials ``j, j+1`` of plain ILC and evaluate eq. 4.6 term by term.

    With the report's ``y`` including the output disturbance and ``e = y_d - m``
    (so ``e_j = e_j^o - n_j`` in this sign convention)::

        e_{j+1}^o = (1 - T_u Q L) e_j^o + T_u Q L n_j + T_w (w_j - w_{j+1})
                    + T_d (eta_j - eta_{j+1}) + T_n (n_j - n_{j+1})

    where each operator is the simulated loop with one input (``T_d x`` is the
    plant output due to ``d = x`` plus ``x``). No ``nu`` term appears: the
    identity is checked with the realistic ``nu`` and again with ``10 nu``.

    Parameters
    ----------
    setup : TrialSetup
        Loop, reference, disturbances and filters.
    j : int
        First of the two trials.
    """
    sim = setup.sim
    yd = np.asarray(setup.y_d_track, float)
    n = yd.size
    z = np.zeros(n)
    tu = lambda x: sim.run(x).y_track  # noqa: E731
    tw = lambda x: sim.run(z, w_a=x).y_track  # noqa: E731
    td = lambda x: sim.run(z, d_track=x).y_track + x  # noqa: E731
    tn = lambda x: sim.run(z, n_track=x).y_track  # noqa: E731
    a, b = setup.trial_disturbance(j), setup.trial_disturbance(j + 1)

    def two_trials(nu_scale: float):
        da = a.eta_track + nu_scale * a.nu_track
        db = b.eta_track + nu_scale * b.nu_track
        x0 = setup.initial_state(nu_scale)
        ra = sim.run(setup.u1_track, a.w_a, da, a.n_track, x0=x0)
        ea_true = yd - ra.y_track - da
        ea_meas = yd - ra.m_track
        u2 = setup.u1_track + setup.learn(ea_meas)
        rb = sim.run(u2, b.w_a, db, b.n_track, x0=x0)
        return ea_true, yd - rb.y_track - db

    e0, e1 = two_trials(1.0)
    ql = setup.learn
    rhs = (e0 - tu(ql(e0)) + tu(ql(a.n_track)) + tw(a.w_a - b.w_a) + td(a.eta_track - b.eta_track)
           + tn(a.n_track - b.n_track))
    resid_abs = float(np.max(np.abs(e1 - rhs)))
    resid = resid_abs / float(np.max(np.abs(e1)))
    e0b, e1b = two_trials(10.0)
    prop = lambda x0, x1: x1 - (x0 - tu(ql(x0)))  # noqa: E731
    nu_eff = float(np.max(np.abs(prop(e0b, e1b) - prop(e0, e1))) / np.max(np.abs(prop(e0, e1))))
    return Theorem41Check(resid, nu_eff, resid_abs / float(np.max(np.abs(yd))))
