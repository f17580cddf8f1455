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
``Q``). The problem is solved in ``x = F T_u,0`` (the target is ``x = 1``): ``K``
is convex and contains 0, its radial extent along ``e^{j theta}`` is the
smallest positive root over the cases of a quadratic (closed form), and the
point of ``K`` nearest to 1 is found on ``theta in [-pi/2, pi/2]`` (a point with
``Re x < 0`` is farther from 1 than ``x = 0``) by a grid and a golden-section
refinement, vectorised over frequency.

Applying the optimum ``trials`` times to the first trial's error spectrum
(FFT of the trial; circular, which ignores the trial's ends) gives the ideal
error after ``trials`` learning steps and its maximum, the best reduction of
the maximum error any certified LTI learning reaches; per case with the same
``F``. The per-frequency optimum minimises every spectral magnitude of the
ideal error (its l2 norm exactly); its maximum is the reduction this bound
states.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.synthesis.ilc.certificate import BAND_GAIN, CaseResponses

__all__ = ["DiscOptimum", "LearningBound", "interpolate_cases", "disc_optimum", "ideal_error", "learning_bound",
           "certificate_slack", "COLLAPSE_CONTRACTION"]

#: Ideal contraction from which the feasible set counts as collapsed to ``F = 0`` (nothing learnt).
COLLAPSE_CONTRACTION = 0.99

_GOLDEN = (np.sqrt(5.0) - 1) / 2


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


@dataclass(frozen=True, kw_only=True)
class DiscOptimum:
    """Per-frequency optimum of ``min |1 - x|`` over ``x = F T_u,0`` in ``K`` (module doc).

    Parameters
    ----------
    x : numpy.ndarray
        Optimal ``F T_u,0`` per frequency.
    contraction : numpy.ndarray
        ``|1 - x|``: the smallest nominal contraction per frequency.
    active_case : numpy.ndarray
        Index of the case whose set bounds ``K`` at the optimum (-1 where ``x = 1`` is feasible).
    gap : numpy.ndarray
        ``contraction`` minus a lower bound on the optimum (tangent half-planes): its optimality gap.
    """

    x: np.ndarray
    contraction: np.ndarray
    active_case: np.ndarray
    gap: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "x", frozen_array(self.x, dtype=complex, name="x"))
        object.__setattr__(self, "contraction", frozen_array(self.contraction, name="contraction"))
        object.__setattr__(self, "active_case", frozen_array(self.active_case, dtype=int, name="active_case"))
        object.__setattr__(self, "gap", frozen_array(self.gap, name="gap"))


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


@dataclass(frozen=True)
class _Sets:
    """Per-frequency constants of the cases' sets in one block of frequencies (``(n_f, 1, n_c)`` arrays)."""

    re: np.ndarray
    im: np.ndarray
    shift: np.ndarray  # (1 + s) m |r|
    disc: np.ndarray  # -|r|^2 (1 - m^2) (1 - (1 + s)^2) >= 0
    inv_a: np.ndarray  # 1 / (|r|^2 (1 - m^2)), inf where r = 0


def _sets(r: np.ndarray, margin: float, slack: float) -> _Sets:
    ra = np.abs(r)[:, None, :]
    qa = ra ** 2 * (1 - margin ** 2)
    with np.errstate(divide="ignore"):
        inv = np.where(qa > 0, 1 / np.where(qa > 0, qa, 1.0), np.inf)
    return _Sets(re=r.real[:, None, :], im=r.imag[:, None, :], shift=(1 + slack) * margin * ra,
                 disc=-qa * (1 - (1 + slack) ** 2), inv_a=inv)


def _extent(c: _Sets, theta: np.ndarray, case: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Radial extent of ``K`` along ``e^{j theta}`` (``theta``: ``(n_f, n_a)``) and, if asked, the case setting it.

    For ``a = r e^{j theta}`` (``r = T_u,i / T_u,0``) the set ``|1 - t a| + m t |a| <= 1 + s`` along ``t >= 0`` is
    ``[0, t+]`` with ``t+`` the non-negative root of ``|a|^2 (1 - m^2) t^2 - 2 (Re a - (1 + s) m |a|) t + 1 -
    (1 + s)^2`` (``|a| = |r|``: only ``Re a`` turns with ``theta``).
    """
    qb = c.re * np.cos(theta)[:, :, None] - c.im * np.sin(theta)[:, :, None] - c.shift
    with np.errstate(invalid="ignore"):
        t = (qb + np.sqrt(qb * qb + c.disc)) * c.inv_a
    t = np.where(np.isnan(t), np.inf, t)  # r = 0: the case does not constrain
    if not case:
        return np.maximum(t.min(axis=2), 0.0), None
    k = np.argmin(t, axis=2)
    return np.maximum(np.take_along_axis(t, k[:, :, None], axis=2)[:, :, 0], 0.0), k


def _distance(c: _Sets, theta: np.ndarray, case: bool = False):
    rho, k = _extent(c, theta, case)
    p = np.minimum(rho, 1e300) * np.exp(1j * theta)
    return np.abs(1 - p), p, k


def _search(r: np.ndarray, margin: float, slack: float, n_angles: int, n_refine: int) -> tuple[np.ndarray, np.ndarray]:
    """Boundary point of ``K`` nearest to 1 over a grid of directions refined by golden section, per row of ``r``."""
    c_sets = _sets(r, margin, slack)
    m = r.shape[0]
    rows = np.arange(m)
    grid = np.linspace(-np.pi / 2, np.pi / 2, n_angles)
    step = grid[1] - grid[0]
    # a uniform grid, and a finer one around the direction of K's largest extent (a thin K, a sliver along
    # that direction, has narrow basins of the distance to 1 there)
    rho, _ = _extent(c_sets, np.broadcast_to(grid, (m, n_angles)))
    axis = grid[np.argmax(rho, axis=1)]
    th = np.sort(np.concatenate([np.broadcast_to(grid, (m, n_angles)), np.clip(
        axis[:, None] + 2 * step * np.linspace(-1.0, 1.0, n_angles), -np.pi / 2, np.pi / 2)], axis=1), axis=1)
    d, _, _ = _distance(c_sets, th)
    j = np.argmin(d, axis=1)
    best = th[rows, j]
    lo, hi = th[rows, np.maximum(j - 1, 0)], th[rows, np.minimum(j + 1, th.shape[1] - 1)]
    c, e = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
    dc, de = _distance(c_sets, c[:, None])[0][:, 0], _distance(c_sets, e[:, None])[0][:, 0]
    for _ in range(n_refine):  # golden section: one new point per step
        left = dc <= de
        hi, lo = np.where(left, e, hi), np.where(left, lo, c)
        new = np.where(left, hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo))
        dn = _distance(c_sets, new[:, None])[0][:, 0]
        c, e = np.where(left, new, e), np.where(left, c, new)
        dc, de = np.where(left, dn, de), np.where(left, dc, dn)
    d, p, k = _distance(c_sets, np.stack([0.5 * (lo + hi), best], axis=1), case=True)
    j = np.argmin(d, axis=1)
    return p[rows, j], k[rows, j]


def _half_plane_distance(g: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from 1 to ``{y: Re(conj(g) y) <= b}``."""
    return np.maximum(0.0, (g.real - b) / np.maximum(np.abs(g), 1e-300))


def _wedge_distance(g1, b1, g2, b2) -> np.ndarray:
    """Distance from 1 to the intersection of two half-planes ``Re(conj(g_k) y) <= b_k``."""
    best = np.full(g1.shape, np.inf)
    for ga, ba, gb, bb in ((g1, b1, g2, b2), (g2, b2, g1, b1)):
        viol = np.maximum(0.0, ga.real - ba)
        proj = 1 - viol * ga / np.maximum(np.abs(ga) ** 2, 1e-300)
        ok = np.real(np.conj(gb) * proj) <= bb + 1e-15
        best = np.where(ok, np.minimum(best, np.abs(1 - proj)), best)
    det = g1.real * g2.imag - g1.imag * g2.real  # apex: Re(conj(g_k) y) = b_k for both
    with np.errstate(divide="ignore", invalid="ignore"):
        apex = (b1 * g2.imag - b2 * g1.imag) / det + 1j * (g1.real * b2 - g2.real * b1) / det
    return np.where(np.isfinite(apex), np.minimum(best, np.abs(1 - apex)), best)


def _lower_bound(r: np.ndarray, x: np.ndarray, margin: float, slack: float, n_active: int = 3) -> np.ndarray:
    """A lower bound on ``min |1 - y|`` over ``K``: the distance from 1 to two tangent half-planes at ``x``.

    ``h_i(y) = |1 - y r_i| + m |y r_i| - 1 - s`` is convex, so ``K_i`` lies in ``h_i(x) + <grad h_i(x), y - x>
    <= 0`` for every ``x``; ``K`` lies in the intersection of any two of these, whose distance from 1 is
    exact (closed form). The best over the pairs of the ``n_active`` most nearly active cases is returned.
    """
    xc = x[:, None]
    w = 1 - xc * r
    ax = np.abs(xc)
    h = np.abs(w) + margin * np.abs(r) * ax - (1 + slack)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = -np.conj(r) * np.where(np.abs(w) > 0, w / np.abs(w), 0) + margin * np.abs(r) * np.where(
            ax > 0, xc / ax, 0)
    b = np.real(np.conj(g) * xc) - h
    top = np.argsort(-h, axis=1, kind="stable")[:, :n_active]
    gs, bs = np.take_along_axis(g, top, axis=1), np.take_along_axis(b, top, axis=1)
    lb = np.max(_half_plane_distance(gs, bs), axis=1)
    for i in range(top.shape[1]):
        for j in range(i + 1, top.shape[1]):
            lb = np.maximum(lb, _wedge_distance(gs[:, i], bs[:, i], gs[:, j], bs[:, j]))
    return lb


def disc_optimum(tu: np.ndarray, margin: float, slack: float, *, n_angles: int = 41, n_refine: int = 30,
                 gap_tol: float = 1e-6, chunk: int = 512) -> DiscOptimum:
    """The point of ``K`` nearest to ``x = 1`` at every frequency, with its optimality gap (module doc).

    The search over directions (a grid, then golden section) gives a point of ``K`` (an upper bound on the
    contraction); two tangent half-planes of the cases' sets at that point give a lower bound
    (:func:`_lower_bound`). Where the two differ by more than ``gap_tol`` (a basin the grid missed), the
    search is repeated with a grid eight times denser, up to three times.

    Parameters
    ----------
    tu : numpy.ndarray
        ``(n_f, n_cases)`` responses, the nominal plant in column 0.
    margin : float
        ``m`` of the sets.
    slack : float
        ``s``: each set is ``|1 - g| + m |g| <= 1 + s``.
    n_angles : int
        Grid of directions on ``[-pi/2, pi/2]`` (a point with ``Re x < 0`` is farther from 1 than ``x = 0``).
    n_refine : int
        Golden-section steps around the best direction.
    gap_tol : float
        Largest accepted gap between the contraction found and its lower bound.
    chunk : int
        Frequencies per vectorised block (memory).
    """
    tu = np.asarray(tu, complex)
    t0 = tu[:, :1]
    r = tu / np.where(np.abs(t0) > 1e-300, t0, 1e-300)
    n_f = tu.shape[0]
    x, act, lb = np.ones(n_f, complex), np.full(n_f, -1), np.zeros(n_f)
    # x = 1 (F = 1 / T_u,0) is in K where every case admits it: nothing to search there
    todo = np.flatnonzero(np.any(np.abs(1 - r) + margin * np.abs(r) > 1 + slack, axis=1))
    for level in range(4):
        size = max(8, chunk // 8 ** level)
        for s in range(0, todo.size, size):
            idx = todo[s:s + size]
            xs, ks = _search(r[idx], margin, slack, n_angles * 8 ** level, n_refine)
            better = np.abs(1 - xs) < np.abs(1 - x[idx]) if level else np.ones(idx.size, bool)
            x[idx[better]], act[idx[better]] = xs[better], ks[better]
            lb[idx] = _lower_bound(r[idx], x[idx], margin, slack)
        todo = todo[np.abs(1 - x[todo]) - lb[todo] > gap_tol]
        if not todo.size:
            break
    contraction = np.abs(1 - x)
    return DiscOptimum(x=x, contraction=contraction, active_case=act, gap=np.maximum(contraction - lb, 0.0))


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
