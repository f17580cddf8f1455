"""What any LTI learning filter can reach under the certificate of eq. 4.9: the per-frequency bound.

``Q_ILC`` and ``L`` act together as one (noncausal) filter ``F = Q L``; the
repeatable error of plant case ``i`` propagates as ``E_{j+1} = (1 - F T_u,i) E_j``
at every frequency (eq. 4.6). The certificate of eq. 4.9 asks, per case,
``|1 - g| <= 1 + eps`` everywhere and ``1 - |1 - g| >= m |g|`` where
``|g| >= BAND_GAIN`` (``g = F T_u,i``). Every ``g`` it accepts lies in the convex
disc-like set

    |1 - g| + m |g| <= 1 + eps + m BAND_GAIN,

so at each frequency the ``F`` any certified design can have lies in the
intersection ``K`` of these sets over the stable cases, and the smallest
nominal contraction ``min_{F in K} |1 - F T_u,0|`` bounds from below the
contraction of every certified LTI learning (any length, any preview, any
``Q``). It is solved frequency by frequency
(:func:`~designer.synthesis.ilc.bound_solver.disc_optimum`, with an optimality
gap).

Applying the optimum ``trials`` times to the first trial's error spectrum
(FFT of the trial; circular, which ignores the trial's ends) gives the ideal
error after ``trials`` learning steps and its maximum, the best reduction of
the maximum error any certified LTI learning reaches in that model; per case
with the same ``F``. The per-frequency optimum minimises every spectral
magnitude of the ideal error (its l2 norm exactly); its maximum is the
reduction this bound states. The same ``F`` is also applied to the finite
trial as the update applies a filter (the error zero-padded past the ends,
the input learnt confined to the trial: :func:`trial_error`), which the
circular model cannot see: an error at the trial's start would need input
before it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.synthesis.ilc.bound_solver import disc_optimum
from designer.synthesis.ilc.certificate import BAND_GAIN, CaseResponses

__all__ = ["LearningBound", "MarginPoint", "interpolate_cases", "ideal_error", "trial_error", "learning_bound",
           "margin_tradeoff", "certificate_slack", "COLLAPSE_CONTRACTION"]

#: Ideal contraction from which the feasible set counts as collapsed to ``F = 0`` (nothing learnt).
COLLAPSE_CONTRACTION = 0.99


def certificate_slack(margin: float, growth_tolerance: float) -> float:
    """``eps + m BAND_GAIN``: the slack of the convex set containing every ``g`` the certificate accepts.

    Parameters
    ----------
    margin : float
        Normalised margin ``m`` of the certificate.
    growth_tolerance : float
        ``eps`` of the certificate.
    """
    return float(growth_tolerance + margin * BAND_GAIN)


def interpolate_cases(cases: CaseResponses, f_hz: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """``T_u`` of every stable case on ``f_hz``: log magnitude and unwrapped phase interpolated from its grid.

    Parameters
    ----------
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``, the nominal plant first (``None``: unstable, skipped).
    f_hz : numpy.ndarray
        Frequencies [Hz] (within the grids' range; below it ``T_u`` is held at the first point).

    Returns
    -------
    ids : tuple of str
        The stable cases, in order.
    tu : numpy.ndarray
        ``(len(f_hz), len(ids))`` responses.
    """
    ids, cols = [], []
    f = np.asarray(f_hz, float)
    for cid, pair in cases.items():
        if pair is None:
            continue
        fg, tg = pair
        mag = np.interp(f, fg, np.log(np.maximum(np.abs(tg), 1e-300)))
        ph = np.interp(f, fg, np.unwrap(np.angle(tg)))
        ids.append(cid)
        cols.append(np.exp(mag + 1j * ph))
    if not ids:
        raise SpecError("the learning bound needs at least one stable plant case")
    return tuple(ids), np.stack(cols, axis=1)


def ideal_error(error_tp: np.ndarray, factor: np.ndarray, trials: int) -> np.ndarray:
    """``error_tp`` after ``trials`` learning steps of the per-bin factor ``1 - F T_u`` (circular FFT model).

    Parameters
    ----------
    error_tp : numpy.ndarray
        First trial's error [TP].
    factor : numpy.ndarray
        ``1 - F T_u`` on the ``rfft`` bins of ``error_tp``.
    trials : int
        Learning steps.
    """
    e = np.asarray(error_tp, float)
    return np.fft.irfft(np.fft.rfft(e) * np.asarray(factor) ** trials, n=e.size)


@dataclass(frozen=True, kw_only=True)
class MarginPoint:
    """The bound's reductions for one margin ``m`` of the certificate (the trade-off against the robustness).

    Parameters
    ----------
    margin : float
        Normalised margin ``m``.
    reduction_nominal : float
        Best nominal reduction after the trials (circular model).
    reduction_min_case : float
        Smallest best reduction over the cases (circular model).
    reduction_nominal_trial : float
        The optimal ``F``'s nominal reduction on the finite trial.
    reduction_min_case_trial : float
        Its smallest over the cases.
    binding_case : str
        Case bounding the set at the binding frequency.
    binding_f_hz : float
        Binding frequency [Hz].
    """

    margin: float
    reduction_nominal: float
    reduction_min_case: float
    reduction_nominal_trial: float
    reduction_min_case_trial: float
    binding_case: str
    binding_f_hz: float


@dataclass(frozen=True, kw_only=True)
class LearningBound:
    """The best reduction any certified LTI learning reaches, against the deployed one (module doc).

    Parameters
    ----------
    f_hz : numpy.ndarray
        ``rfft`` bins of the trial [Hz].
    contraction_ideal : numpy.ndarray
        Smallest nominal contraction ``|1 - F T_u,0|`` per bin.
    contraction_deployed : numpy.ndarray or None
        The deployed ``|1 - Q L T_u,0|`` on the same bins.
    trials : int
        Learning steps (the reduction is of trial ``trials + 1`` against trial 1).
    margin : float
        ``m`` of the sets.
    slack : float
        ``s`` of the sets (:func:`certificate_slack`).
    reduction_nominal : float
        Best reduction of the maximum error on the nominal plant.
    reduction_case : Mapping
        ``{case_id: reduction}`` with the same ``F``, for the cases whose first trial was given.
    reduction_nominal_trial : float
        The same ``F`` applied to the finite trial (:func:`trial_error`): the trial's ends, which the circular
        model ignores, included.
    reduction_case_trial : Mapping
        The same per case.
    deployed_reduction_model : float or None
        The deployed filter's nominal reduction in the circular model (against the simulated one: the model's
        fidelity).
    deployed_reduction_trial : float or None
        The same on the finite trial.
    binding_case : str
        Case whose set bounds ``K`` at the binding frequency.
    binding_f_hz : float
        Bin contributing most to the ideal nominal error at its peak sample [Hz].
    peak_sample : int
        That peak sample of the ideal nominal error.
    peak_sample_trial : int
        Peak sample of the same ``F``'s nominal error on the finite trial.
    collapse_bands_hz : tuple of (float, float)
        Frequency bands where ``K`` collapses to ``F = 0`` (ideal contraction >= ``COLLAPSE_CONTRACTION``).
    collapse_cases : tuple of str
        Cases that bound ``K`` there (by how many collapsed bins they bound, most first).
    max_gap : float
        Largest optimality gap of the per-frequency optimum (:class:`DiscOptimum`).
    tradeoff : tuple of MarginPoint
        The same bound for other margins (:func:`margin_tradeoff`), if asked for.
    """

    f_hz: np.ndarray
    contraction_ideal: np.ndarray
    contraction_deployed: np.ndarray | None
    trials: int
    margin: float
    slack: float
    reduction_nominal: float
    reduction_case: Mapping[str, float] = field(default_factory=dict)
    reduction_nominal_trial: float = float("nan")
    reduction_case_trial: Mapping[str, float] = field(default_factory=dict)
    deployed_reduction_model: float | None = None
    deployed_reduction_trial: float | None = None
    binding_case: str = ""
    binding_f_hz: float = float("nan")
    peak_sample: int = 0
    peak_sample_trial: int = 0
    collapse_bands_hz: tuple[tuple[float, float], ...] = ()
    collapse_cases: tuple[str, ...] = ()
    max_gap: float = 0.0
    tradeoff: tuple[MarginPoint, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "f_hz", frozen_array(self.f_hz, name="f_hz"))
        object.__setattr__(self, "contraction_ideal", frozen_array(self.contraction_ideal, name="contraction_ideal"))
        if self.contraction_deployed is not None:
            object.__setattr__(self, "contraction_deployed",
                               frozen_array(self.contraction_deployed, name="contraction_deployed"))
        object.__setattr__(self, "reduction_case", MappingProxyType(dict(self.reduction_case)))
        object.__setattr__(self, "reduction_case_trial", MappingProxyType(dict(self.reduction_case_trial)))

    @property
    def reduction_min_case(self) -> float:
        """Smallest best reduction over the cases given (the nominal included)."""
        return float(min([self.reduction_nominal, *self.reduction_case.values()]))

    @property
    def reduction_min_case_trial(self) -> float:
        """Smallest reduction of the finite-trial application over the cases given (the nominal included)."""
        return float(min([self.reduction_nominal_trial, *self.reduction_case_trial.values()]))

    @property
    def min_case_trial(self) -> str:
        """Case of :attr:`reduction_min_case_trial` (empty: the nominal plant)."""
        worst = min(self.reduction_case_trial.items(), key=lambda kv: kv[1], default=("", np.inf))
        return worst[0] if worst[1] < self.reduction_nominal_trial else ""

    @property
    def min_case(self) -> str:
        """Case of :attr:`reduction_min_case` (empty: the nominal plant)."""
        worst = min(self.reduction_case.items(), key=lambda kv: kv[1], default=("", np.inf))
        return worst[0] if worst[1] < self.reduction_nominal else ""


def _bands(f: np.ndarray, mask: np.ndarray) -> tuple[tuple[float, float], ...]:
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(int), 0]))
    return tuple((float(f[a]), float(f[b - 1])) for a, b in zip(edges[::2], edges[1::2]))


def _reduction(e1: np.ndarray, e5: np.ndarray) -> float:
    return float(1 - np.max(np.abs(e5)) / np.max(np.abs(e1)))


def trial_error(error_tp: np.ndarray, f_resp: np.ndarray, tu_resp: np.ndarray, trials: int) -> np.ndarray:
    """``error_tp`` after ``trials`` learning steps on the finite trial: ``u = W F W e``, ``e <- e - W T_u u``.

    ``W`` keeps the trial's samples: the filter reads the error zero-padded past both ends (as the update
    does) and the input learnt exists inside the trial only. Linear convolutions by FFT over twice the trial.

    Parameters
    ----------
    error_tp : numpy.ndarray
        First trial's error [TP], ``N`` samples.
    f_resp : numpy.ndarray
        ``F = Q L`` on the ``rfft`` bins of ``2 N`` samples.
    tu_resp : numpy.ndarray
        ``T_u`` on the same bins.
    trials : int
        Learning steps.
    """
    e = np.asarray(error_tp, float)
    n = e.size
    for _ in range(trials):
        u = np.fft.irfft(np.fft.rfft(e, 2 * n) * f_resp, 2 * n)[:n]
        e = e - np.fft.irfft(np.fft.rfft(u, 2 * n) * tu_resp, 2 * n)[:n]
    return e


def _binding_bin(e1: np.ndarray, factor: np.ndarray, trials: int) -> tuple[int, int]:
    """``(peak sample of the ideal error, bin contributing most to it there)``."""
    spec5 = np.fft.rfft(e1) * factor ** trials
    k = int(np.argmax(np.abs(np.fft.irfft(spec5, e1.size))))
    w = np.full(spec5.size, 2.0)
    w[0] = 1.0
    if e1.size % 2 == 0:
        w[-1] = 1.0
    contrib = np.abs(w * np.real(spec5 * np.exp(2j * np.pi * np.arange(spec5.size) * k / e1.size)))
    return k, int(np.argmax(contrib))


def learning_bound(cases: CaseResponses, first_error_tp: Mapping[str, np.ndarray], ts_s: float, *, margin: float,
                   growth_tolerance: float, trials: int = 4,
                   deployed_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> LearningBound:
    """The bound of the module doc on the first trial's error of the nominal plant (and of the cases given).

    The optimum is taken on the bins of twice the trial: its even bins are the trial's own (the circular
    bound), all of them give the same ``F`` applied to the finite trial (:func:`trial_error`).

    Parameters
    ----------
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``, the nominal plant first (``None``: unstable, skipped).
    first_error_tp : Mapping
        ``{case_id: first trial's error [TP]}``; must hold the nominal plant's, all of one length.
    ts_s : float
        Sample time [s].
    margin : float
        Normalised margin ``m`` of the certificate.
    growth_tolerance : float
        ``eps`` of the certificate.
    trials : int
        Learning steps.
    deployed_fn : callable, optional
        ``f_hz -> Q L`` response of the deployed filter (its contraction on the same bins).
    """
    nid = next(iter(cases))
    if nid not in first_error_tp:
        raise SpecError(f"the learning bound needs the first trial's error of the nominal plant {nid}")
    e1 = np.asarray(first_error_tp[nid], float)
    f2 = np.fft.rfftfreq(2 * e1.size, ts_s)
    ids, tu2 = interpolate_cases(cases, f2)
    slack = certificate_slack(margin, growth_tolerance)
    opt2 = disc_optimum(tu2, margin, slack)
    f, tu, x, act = f2[::2], tu2[::2], opt2.x[::2], opt2.active_case[::2]
    f_ideal = opt2.x / tu2[:, 0]
    given = [(i, cid) for i, cid in enumerate(ids) if i > 0 and cid in first_error_tp]
    red_case = {cid: _reduction(first_error_tp[cid], ideal_error(first_error_tp[cid], 1 - x * tu[:, i] / tu[:, 0],
                                                                   trials)) for i, cid in given}
    red_trial = {cid: _reduction(first_error_tp[cid], trial_error(first_error_tp[cid], f_ideal, tu2[:, i], trials))
                 for i, cid in given}
    k, jb = _binding_bin(e1, 1 - x, trials)
    e_trial = trial_error(e1, f_ideal, tu2[:, 0], trials)
    contraction = np.abs(1 - x)
    collapsed = contraction >= COLLAPSE_CONTRACTION
    counts = np.bincount(act[collapsed & (act >= 0)], minlength=len(ids))
    dep = dep_red = dep_trial = None
    if deployed_fn is not None:
        g2 = np.asarray(deployed_fn(f2))
        dep = np.abs(1 - g2[::2] * tu[:, 0])
        dep_red = _reduction(e1, ideal_error(e1, 1 - g2[::2] * tu[:, 0], trials))
        dep_trial = _reduction(e1, trial_error(e1, g2, tu2[:, 0], trials))
    return LearningBound(
        f_hz=f, contraction_ideal=contraction, contraction_deployed=dep, trials=trials, margin=margin, slack=slack,
        reduction_nominal=_reduction(e1, ideal_error(e1, 1 - x, trials)), reduction_case=red_case,
        reduction_nominal_trial=_reduction(e1, e_trial), peak_sample_trial=int(np.argmax(np.abs(e_trial))),
        reduction_case_trial=red_trial, deployed_reduction_model=dep_red, deployed_reduction_trial=dep_trial,
        binding_case=ids[act[jb]] if act[jb] >= 0 else "", binding_f_hz=float(f[jb]), peak_sample=k,
        collapse_bands_hz=_bands(f, collapsed), max_gap=float(np.max(opt2.gap, initial=0.0)),
        collapse_cases=tuple(ids[i] for i in np.argsort(-counts, kind="stable") if counts[i] > 0))


def margin_tradeoff(cases: CaseResponses, first_error_tp: Mapping[str, np.ndarray], ts_s: float, *,
                    margins: tuple[float, ...], growth_tolerance: float, trials: int = 4) -> tuple[MarginPoint, ...]:
    """:func:`learning_bound` for each of ``margins``: how much speed of learning the robustness margin costs.

    Parameters
    ----------
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``, the nominal plant first (``None``: unstable, skipped).
    first_error_tp : Mapping
        ``{case_id: first trial's error [TP]}`` (the nominal plant's at least).
    ts_s : float
        Sample time [s].
    margins : tuple of float
        Normalised margins ``m``.
    growth_tolerance : float
        ``eps`` of the certificate.
    trials : int
        Learning steps.
    """
    out = []
    for m in margins:
        b = learning_bound(cases, first_error_tp, ts_s, margin=m, growth_tolerance=growth_tolerance, trials=trials)
        out.append(MarginPoint(margin=float(m), reduction_nominal=b.reduction_nominal,
                               reduction_min_case=b.reduction_min_case, reduction_nominal_trial=b.reduction_nominal_trial,
                               reduction_min_case_trial=b.reduction_min_case_trial, binding_case=b.binding_case,
                               binding_f_hz=b.binding_f_hz))
    return tuple(out)
