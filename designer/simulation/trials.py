"""Repeated trials with learning: one trial loop for every update law.

Notation of report 4.2 (Fig. 4.3-4.6): trial ``j`` feeds the loop reference
``u_j`` (``u_1 = G_ZPET y_d``, Fig. 4.1) and sees fresh ``w_j, eta_j, n_j`` and
the same ``nu``. The measured error is ``e_j = y_d - m_j``; the true error is
``e_j^o = y_d - (y_j + d_j)`` (head position relative to the disk, the
report's ``y`` including the output disturbance).

:func:`run_trials` runs ``n_trials`` trials of the loop of a
:class:`TrialSetup` with any update law that has ``update(e_j, u_j, z_j) ->
record with u_next``: the ZPET-ILC laws of report chapters 4 and 5
(:mod:`designer.synthesis.ilc.laws`), the norm-optimal laws
(:mod:`designer.synthesis.ilc.noilc`), or no learning. Every law sees the same
simulator, the same disturbance realisation per trial index, the same
reference ``y_d`` and the same first input ``u_1``; every trial starts from
the setup's initial state (rest, or steady track following of ``nu`` after
its pre-roll). Learning uses the measured error; ``z_j`` holds the trial
signals the law names in its ``signals`` attribute (default the current
``i_j`` [A]; ``"m"``: the measured position; ``"x0_plant"``: the plant
model's state at the trial start, :meth:`TrialSetup.model_initial_state`,
``None`` from rest), or what ``z_model`` computes from the input.

Norms (Fig. 4.10, 4.12, 5.1-5.7) are of the true error over the whole trial
(all ``N`` samples), in track pitch (TP): ``l2 = sqrt(sum_k e_k^2)``,
``linf = max_k |e_k|`` (:class:`~designer.simulation.trial_run.TrialRun`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from designer.disturbances.nss import Disturbance, DisturbanceGenerator
from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.lti._common import frozen_array
from designer.lti.noncausal import Noncausal
from designer.simulation.engine import LoopResponse, LoopSimulator
from designer.simulation.trial_run import ProgressTask, TrialRun, current_step
from designer.synthesis.ilc.laws import IlcLaw, ilc_law, learn
from designer.synthesis.ilc.noilc.trials import UpdateLaw

__all__ = ["TrialCache", "TrialSetup", "TrialSignals", "simulate_trial", "run_trials"]

#: Trial signals a law may ask for in ``z_j`` (its ``signals`` attribute).
_SIGNALS: dict[str, Callable[[LoopResponse], np.ndarray]] = {"i": lambda r: r.i_a, "m": lambda r: r.m_track}


class TrialCache:
    """Memo of one :class:`TrialSetup`: its disturbance realisations and trial initial states.

    Every setup creates its own (it is not a constructor argument), so a
    setup derived with :func:`dataclasses.replace` starts with an empty memo:
    nothing memoised can outlive the loop, disturbances or pre-roll it was
    computed for.
    """

    def __init__(self) -> None:
        self._store: dict[Hashable, Any] = {}

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The value memoised under ``key``, built by ``build()`` on first use.

        Parameters
        ----------
        key : hashable
            Memo key.
        build : callable
            Computes the value.
        """
        if key not in self._store:
            self._store[key] = build()
        return self._store[key]


@dataclass(frozen=True, kw_only=True, eq=False)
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
        ``L`` of the deployed ZPET-ILC design.
    q : Noncausal
        ``Q_ILC`` of the deployed design.
    model_sim : LoopSimulator
        The model loop (nominal plant model and the same controller): gives
        ``T_u x`` and ``T_d x`` to the estimating laws by simulation.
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
    cache : TrialCache
        The setup's own memo (not an argument).
    """

    sim: LoopSimulator
    y_d_track: np.ndarray
    u1_track: np.ndarray
    disturbances: DisturbanceGenerator
    learning: Noncausal
    q: Noncausal
    model_sim: LoopSimulator
    plant_sim: LoopSimulator
    writing_mask: np.ndarray | None = None
    preroll_samples: int = 0
    cache: TrialCache = field(default_factory=TrialCache, init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "y_d_track", frozen_array(self.y_d_track, name="y_d_track"))
        object.__setattr__(self, "u1_track", frozen_array(self.u1_track, name="u1_track"))
        if self.writing_mask is not None:
            object.__setattr__(self, "writing_mask", frozen_array(self.writing_mask, dtype=bool, name="writing_mask"))

    def trial_disturbance(self, j: int) -> Disturbance:
        """Trial ``j``'s disturbance (memoised: every law sees the same realisation).

        Parameters
        ----------
        j : int
            Trial index.
        """
        return self.cache.get(("disturbance", j), lambda: self.disturbances.trial(j))

    def repeatable_disturbance(self) -> Disturbance:
        """The disturbance of a trial without ``w``, ``eta``, ``n``: ``nu`` alone (memoised, nothing drawn).

        :func:`simulate_trial` with ``nonrepeatable=False`` reads only
        ``nu_track``, which is the same in every trial, so this gives the
        numbers of any :meth:`trial_disturbance`.
        """
        return self.cache.get(("repeatable",), self.disturbances.repeatable_only)

    def initial_state(self, rro_scale: float = 1.0,
                      sim: LoopSimulator | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """Trial initial state for a given ``nu`` scale (``None``: from rest).

        Parameters
        ----------
        rro_scale : float
            Multiplies ``nu``.
        sim : LoopSimulator, optional
            Another loop run with the same pre-roll (default: :attr:`sim`); memoised per loop
            (:attr:`LoopSimulator.fingerprint`).
        """
        if self.preroll_samples <= 0 or rro_scale == 0:
            return None
        loop = self.sim if sim is None else sim
        return self.cache.get(("x0", loop.fingerprint, float(rro_scale)), lambda: self._settle(loop, rro_scale))

    def model_initial_state(self, rro_scale: float = 1.0) -> np.ndarray | None:
        """The plant model's state at the trial start: the model loop after the same pre-roll (``None``: rest).

        The estimating laws subtract the model's response ``P i`` from this
        state (its free response is in every measured trial), so that
        ``m - P i`` carries no trace of the initial position and velocity.

        Parameters
        ----------
        rro_scale : float
            Multiplies ``nu``.
        """
        if self.preroll_samples <= 0 or rro_scale == 0:
            return None
        return self.initial_state(rro_scale, self.model_sim)[0]

    def _settle(self, loop: LoopSimulator, rro_scale: float) -> tuple[np.ndarray, np.ndarray]:
        """``loop``'s state after the pre-roll: track following the end of ``rro_scale nu`` at rest."""
        nu = self.repeatable_disturbance().nu_track
        p = min(self.preroll_samples, nu.size)
        return loop.settle(rro_scale * nu[nu.size - p:])

    def first_trial(self, sim: LoopSimulator, rro_scale: float = 1.0, nonrepeatable: bool = True,
                    trial_offset: int = 0) -> TrialSignals:
        """The first trial of a run (input ``u_1`` from the run's initial state), simulated once per setup.

        Every run that starts with ``u_1`` on the same loop with the same
        disturbances (one realisation index, one ``nu`` scale) has this first
        trial, whatever its law: the comparison's variants, the chapter-5
        methods. The loop is told by :attr:`LoopSimulator.fingerprint`; the
        errors are the caller's own copies.

        Parameters
        ----------
        sim : LoopSimulator
            The run's loop.
        rro_scale : float
            Multiplies ``nu``.
        nonrepeatable : bool
            Include ``w``, ``eta``, ``n``.
        trial_offset : int
            Realisation index of the first trial (with ``nonrepeatable``).
        """
        dist_key = ("trial", int(trial_offset)) if nonrepeatable else ("repeatable",)
        key = ("first", sim.fingerprint, dist_key, float(rro_scale))

        def build() -> TrialSignals:
            dist = self.trial_disturbance(int(trial_offset)) if nonrepeatable else self.repeatable_disturbance()
            return simulate_trial(sim, self.y_d_track, self.u1_track, dist, rro_scale, nonrepeatable,
                                  self.initial_state(rro_scale, sim))
        ts = self.cache.get(key, build)
        return replace(ts, d_track=ts.d_track.copy(), e_true_tp=ts.e_true_tp.copy(), e_meas_tp=ts.e_meas_tp.copy())

    def tu(self, x: np.ndarray) -> np.ndarray:
        """Model ``T_u x`` (loop input to position).

        Parameters
        ----------
        x : numpy.ndarray
            Loop input [track].
        """
        return self.model_sim.run(x).y_track

    def td(self, x: np.ndarray) -> np.ndarray:
        """Model ``T_d x`` (output disturbance to position including it).

        Parameters
        ----------
        x : numpy.ndarray
            Output disturbance [track].
        """
        return self.model_sim.run(np.zeros_like(x), d_track=x).y_track + x

    def plant(self, i_a: np.ndarray, x0_plant: np.ndarray | None = None) -> np.ndarray:
        """Model ``P i`` (plant command to position), from rest or from the plant state ``x0_plant``.

        Parameters
        ----------
        i_a : numpy.ndarray
            Plant command [A].
        x0_plant : numpy.ndarray, optional
            Initial state of the plant model (:meth:`model_initial_state`); default rest.
        """
        x0 = None if x0_plant is None else (x0_plant, np.zeros(self.plant_sim.controller.n_states))
        return self.plant_sim.run(i_a, x0=x0).y_track

    def learn(self, e: np.ndarray) -> np.ndarray:
        """``Q L e`` of the deployed design on a finite record (zero-padded error).

        Parameters
        ----------
        e : numpy.ndarray
            Error [track].
        """
        return learn(self.q, self.learning, e)

    def law(self, method: str, **options) -> IlcLaw:
        """A fresh ZPET-ILC law (:func:`~designer.synthesis.ilc.laws.ilc_law`) with this setup's L, Q and model.

        Parameters
        ----------
        method : str
            One of :data:`~designer.synthesis.ilc.laws.METHODS`.
        **options
            ``average_m``, ``estimator_q``.
        """
        return ilc_law(method, learning=self.learning, q=self.q, model=self, **options)


@dataclass(frozen=True, kw_only=True)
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

    response: LoopResponse
    d_track: np.ndarray
    e_true_tp: np.ndarray
    e_meas_tp: np.ndarray

    def norms(self, writing_mask: np.ndarray | None = None) -> tuple[float, float, float | None, float | None]:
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


def simulate_trial(sim: LoopSimulator, y_d_track: ArrayLike, u_track: ArrayLike, dist: Disturbance,
                   rro_scale: float = 1.0, nonrepeatable: bool = True,
                   x0: tuple[np.ndarray, np.ndarray] | None = None) -> TrialSignals:
    """Simulate one trial with a disturbance realisation and measure both errors.

    Parameters
    ----------
    sim : LoopSimulator
        The loop.
    y_d_track, u_track : array_like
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
    return TrialSignals(response=res, d_track=d, e_true_tp=yd - res.y_track - d, e_meas_tp=yd - res.m_track)


class _Log:
    """Per-trial and per-update measurements while a run goes on."""

    def __init__(self, writing_mask: np.ndarray | None, keep_stack: int):
        self.wm, self.keep_stack = writing_mask, keep_stack
        self.l2, self.linf, self.wlinf, self.wstd, self.ipk, self.dimax, self.stack = [], [], [], [], [], [], []
        self.wall, self.solve, self.iters, self.kkt, self.active, self.solvers = [], [], [], [], [], []
        self.first = self.last = self.i_last = None

    def trial(self, j: int, ts: TrialSignals) -> None:
        a, b, c, d = ts.norms(self.wm)
        self.l2.append(a)
        self.linf.append(b)
        if self.wm is not None:
            self.wlinf.append(c)
            self.wstd.append(d)
        i = ts.response.i_a
        self.ipk.append(float(np.max(np.abs(i))))
        self.dimax.append(float(np.max(np.abs(current_step(i)))))
        if j == 0:
            self.first = ts.e_true_tp
        if j < self.keep_stack:
            self.stack.append(ts.e_true_tp)
        self.last, self.i_last = ts.e_true_tp, i

    def update(self, law: UpdateLaw, up: object, wall_s: float) -> None:
        self.wall.append(wall_s)
        self.solve.append(float(getattr(up, "solve_time_s", np.nan)))
        self.iters.append(int(getattr(up, "iterations", 0)))
        cert = getattr(up, "kkt", None)
        self.kkt.append(float(cert.worst) if cert is not None else np.nan)
        self.active.append(MappingProxyType(dict(cert.n_active)) if cert is not None else MappingProxyType({}))
        self.solvers.append(str(getattr(up, "solver", getattr(law, "solver_name", type(law).__name__))))


def _z(law: UpdateLaw, res: LoopResponse, x0_plant: Callable[[], np.ndarray | None]) -> dict[str, np.ndarray]:
    """The trial signals ``law`` names in ``signals`` (default the current; ``"x0_plant"``: the model's initial state)."""
    names = getattr(law, "signals", ("i",))
    unknown = [n for n in names if n not in _SIGNALS and n != "x0_plant"]
    if unknown:
        raise SpecError(f"a law asks for unknown trial signals {unknown}; valid: {sorted(_SIGNALS) + ['x0_plant']}")
    z = {n: _SIGNALS[n](res) for n in names if n in _SIGNALS}
    if "x0_plant" in names:
        z["x0_plant"] = x0_plant()
    return z


def _failure(exc: Exception) -> str:
    """Status of a run ended by an update error."""
    if isinstance(exc, InfeasibleDesignError):
        return "infeasible"
    return "solver_error" if isinstance(exc, SolverError) else type(exc).__name__


def run_trials(setup: TrialSetup, law: UpdateLaw, n_trials: int, *, rro_scale: float = 1.0, nonrepeatable: bool = True,
               sim: LoopSimulator | None = None, trial_offset: int = 0, label: str = "",
               catch: tuple[type[Exception], ...] = (InfeasibleDesignError,),
               z_model: Callable[[np.ndarray], Mapping[str, np.ndarray]] | None = None, keep_stack: int = 0,
               progress: ProgressTask | None = None) -> TrialRun:
    """Run ``n_trials`` trials of ``setup``'s loop with the update law ``law`` (module doc).

    Parameters
    ----------
    setup : TrialSetup
        Reference ``y_d``, first input ``u_1``, disturbances, simulator.
    law : object with ``update(e_j, u_j, z_j)``
        Update law; its result has ``u_next`` and optionally
        ``solve_time_s``, ``iterations``, ``kkt`` and ``solver``
        (:class:`~designer.synthesis.ilc.noilc.NoilcUpdate`); an optional
        ``signals`` attribute names the trial signals it needs in ``z_j``,
        an optional ``nu_hat_track`` its estimate of ``nu``.
    n_trials : int
        Trials (``n_trials - 1`` updates).
    rro_scale : float
        Multiplies ``nu`` (0: no repeatable disturbance, report Fig. 5.2;
        10: Fig. 4.13).
    nonrepeatable : bool
        Include ``w``, ``eta``, ``n`` (false with ``rro_scale = 0``:
        deterministic tracking).
    sim : LoopSimulator, optional
        Loop to run instead of ``setup.sim`` (e.g. a perturbed plant with
        the same controller; the law keeps its nominal model); it starts from
        the same pre-roll.
    trial_offset : int
        Trial ``j`` uses the disturbance realisation of index
        ``trial_offset + j`` (another set of seeds for ``trial_offset > 0``).
    label : str
        Name stored in the result (default the law's ``solver_name``).
    catch : tuple of exception classes
        Update errors that end the run with a status instead of raising
        (default: :class:`~designer.errors.InfeasibleDesignError`; add
        :class:`~designer.errors.SolverError` to record solver failures too).
    z_model : callable, optional
        ``z_model(u_j) -> {"i": ...}``: the signals handed to the law
        computed from the input (e.g. the nominal model's noise-free
        current) instead of those measured in trial ``j``.
    keep_stack : int
        Keep the true errors of the first ``keep_stack`` trials (Fig. 4.9).
    progress : object with ``advance()``, optional
        Progress task (one step per trial).
    """
    n_trials = int(n_trials)
    if n_trials < 1:
        raise SpecError("n_trials must be >= 1")
    sim = setup.sim if sim is None else sim
    yd = np.asarray(setup.y_d_track, float)
    u = np.array(setup.u1_track, float)
    log = _Log(setup.writing_mask, keep_stack)
    status, message = "ok", ""
    x0 = None
    for j in range(n_trials):
        if j == 0:
            ts = setup.first_trial(sim, rro_scale, nonrepeatable, trial_offset)
            x0 = setup.initial_state(rro_scale, sim) if n_trials > 1 else None
        else:
            dist = setup.trial_disturbance(trial_offset + j) if nonrepeatable else setup.repeatable_disturbance()
            ts = simulate_trial(sim, yd, u, dist, rro_scale, nonrepeatable, x0)
        log.trial(j, ts)
        if progress is not None:
            progress.advance()
        if j == n_trials - 1:
            break
        z = _z(law, ts.response, lambda: setup.model_initial_state(rro_scale)) if z_model is None else z_model(u)
        t0 = time.perf_counter()
        try:
            up = law.update(ts.e_meas_tp, u, z)
        except catch as exc:  # the run ends here; the caller reports it
            status, message = _failure(exc), f"update {j + 1} (after trial {j + 1}): {exc}"
            if progress is not None:
                progress.advance(n_trials - j - 1)
            break
        log.update(law, up, time.perf_counter() - t0)
        u = np.array(up.u_next, dtype=float)
    return TrialRun(
        label=label or getattr(law, "solver_name", type(law).__name__), n_requested=n_trials, l2_tp=log.l2,
        linf_tp=log.linf, writing_linf_tp=log.wlinf, writing_std_tp=log.wstd, i_peak_a=log.ipk, di_max_a=log.dimax,
        update_wall_s=log.wall, solve_time_s=log.solve, iterations=log.iters, kkt_worst=log.kkt,
        n_active=tuple(log.active), solvers=tuple(log.solvers), first_error_tp=log.first, last_error_tp=log.last,
        u_last_track=u, i_last_a=log.i_last, stacked_error_tp=np.concatenate(log.stack) if log.stack else None,
        nu_hat_track=getattr(law, "nu_hat_track", None), status=status, message=message)
