"""A long FIR realising the bound's optimal learning ``F`` by least squares (``learning_model = "robust_fit"``).

The learning bound (:mod:`designer.synthesis.ilc.bound`) gives, frequency by
frequency, the ``F = Q L`` nearest to a perfect nominal inverse inside the
intersection over the stable cases of the convex sets of eq. 4.9. Here that
``F`` is computed on a uniform grid for a *shrunk* set (margin
``convergence_margin + margin_pad``, no growth slack: every point of it
passes the certificate with room for the fit's error) and realised by a
noncausal FIR ``F(z) = z^p sum_k f_k z^-k`` of ``n_taps`` taps and preview
``p`` fitted by weighted linear least squares (:func:`fit_fir`), with
``Q_ILC = 1``: ``F`` is the learning filter itself.

The weight is ``max_i |T_u,i|^2`` (the fit's error in ``g = F T_u`` of the
case where it is largest). Where the optimum's nominal contraction exceeds
``zero_contraction`` (little to learn, the set near its apex ``F = 0``),
the target is ``F = 0`` with the weight ``zero_weight`` times the largest
one: near ``g = 0`` the certificate accepts only ``|1 - g| <= 1 + eps``, so a
fit error there must be tiny whatever its phase. The certificate accepts a star-shaped set around
``g = 0`` (its convex part contains 0 on its boundary, and near 0 only
``|1 - g| <= 1 + eps`` is asked), so ``alpha F`` is certified for every
``alpha`` below a largest one, found by bisection on the fitted ``g`` of every
stable case (:func:`largest_certified_scale`). If that largest scale is below
``alpha_min``, the frequencies where ``F`` fails are weighted up and ``F``
refitted, ``rounds`` times at most; the round with the largest scale is
kept.

The scale is found on the grids' points and the perturbed cases' growth
tolerance; the nominal plant's strict ``|1 - F T_u,0| <= 1`` (where ``|T_u,0|``
is tiny a fit error of the wrong sign leaves it) and the points between the
grids' (a lightly damped loop on the certificate's denser grid) are not. So
the applied filter is ``alpha F + D`` with a short FIR correction ``D``
(``correction_taps``, preview ``correction_preview_samples``) chosen by the
cone program of :mod:`designer.synthesis.ilc.fit_correction`: the smallest
change of the learning ``|D T_u|`` that holds every cone of eq. 4.9 on the
design grids and, if given, the denser verification grids (cutting planes
from the points where ``alpha F`` fails). The sizes and tolerances are a
:class:`FitSpec` (not ``[ilc]`` keys). The result is certified by
:func:`~designer.synthesis.ilc.certificate.convergence_certificate` on every
case's own grid and on the verification grids, the nominal plant strictly
(``rho <= 1 + NOMINAL_GUARD``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.errors import InfeasibleDesignError, SolverError, SpecError
from designer.lti.noncausal import Fir, Noncausal
from designer.synthesis.ilc.bound import interpolate_cases
from designer.synthesis.ilc.bound_solver import disc_optimum
from designer.synthesis.ilc.certificate import (BAND_GAIN, NOMINAL_GUARD, CaseResponses, ConvergenceCertificate,
                                               convergence_certificate)
from designer.synthesis.ilc.fit_correction import corrected_learning, fir_response
from designer.synthesis.ilc.robust_fir import RobustFirSolution, RobustFirSpec
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.spec import IlcSpec

__all__ = ["FitSpec", "FitRound", "FitDesign", "fir_matrix", "fir_response", "fit_fir", "accepted", "largest_certified_scale",
           "robust_fit_design"]

#: Bisection steps of the largest certified scale (resolution 2^-30).
_BISECT_STEPS = 30
#: Optimality gap accepted for the fitted target (the fit's own error is far larger).
_GAP_TOL = 1e-3
#: Factor by which the weight grows at the frequencies failing in a refit round.
_REWEIGHT = 10.0
#: Tap energy weight of the correction (it only keeps the program strictly convex).
_CORRECTION_TAP_WEIGHT = 1e-6
#: The correction's first active set: the base's violated peaks only (a stride longer than any grid).
_NO_STRIDE = 1 << 30


@dataclass(frozen=True, kw_only=True)
class FitSpec:
    """Size and tolerances of the fit (module doc).

    Parameters
    ----------
    n_taps : int
        Taps of ``F``.
    preview_samples : int
        Preview ``p`` of ``F`` [samples].
    grid_per_tap : int
        Points of the uniform fit grid per tap.
    margin_pad : float
        The fitted optimum's set has margin ``convergence_margin + margin_pad`` and no growth slack.
    zero_contraction : float
        ``F`` is held at 0 where the optimum's nominal contraction exceeds this.
    zero_weight : float
        Weight of those bands, over the largest other weight.
    rounds : int
        Fits at most (the failing frequencies weighted up in each refit).
    alpha_min : float
        Refit while the largest certified scale is below this.
    correction_taps : int
        Taps of the correction ``D`` (0: none; clipped to ``F``'s support).
    correction_preview_samples : int
        Preview of ``D`` [samples] (at most ``preview_samples``).
    correction_slack : float
        Growth the correction allows on the perturbed cases, over the certificate's growth tolerance.
    correction_margin_pad : float
        The correction's margin over the certificate's (where the base learns).
    correction_add_per_round : int
        Worst violated peaks added per case and cutting-plane round.
    correction_rounds : int
        Most cutting-plane rounds (solves).
    """

    n_taps: int = 251
    preview_samples: int = 125
    grid_per_tap: int = 3
    margin_pad: float = 0.1
    zero_contraction: float = 0.8
    zero_weight: float = 300.0
    rounds: int = 4
    alpha_min: float = 0.95
    correction_taps: int = 61
    correction_preview_samples: int = 30
    correction_slack: float = 0.9
    correction_margin_pad: float = 0.001
    correction_add_per_round: int = 20
    correction_rounds: int = 20

    def __post_init__(self):
        if not (self.n_taps >= 3 and 0 <= self.preview_samples < self.n_taps and self.grid_per_tap >= 2
                and self.rounds >= 1 and 0 < self.alpha_min <= 1 and 0 < self.zero_contraction <= 1):
            raise SpecError(f"invalid FIR fit settings: {self}")
        if not (self.correction_taps >= 0 and self.correction_preview_samples >= 0 and 0 <= self.correction_slack < 1
                and self.correction_margin_pad >= 0 and self.correction_add_per_round >= 1
                and self.correction_rounds >= 1):
            raise SpecError(f"invalid correction settings of the FIR fit: {self}")


@dataclass(frozen=True, kw_only=True)
class FitRound:
    """One weighted fit: its largest certified scale and where the unscaled fit fails most.

    Parameters
    ----------
    alpha : float
        Largest scale of the fitted ``F`` certified on every stable case (fit grid and case grids).
    residual : float
        Relative weighted rms error of the fit to the optimal ``F``.
    worst_case : str
        Case whose certificate fails most for the unscaled fit (empty if it passes).
    worst_f_hz : float
        Frequency of that failure [Hz] (nan if it passes).
    """

    alpha: float
    residual: float
    worst_case: str = ""
    worst_f_hz: float = float("nan")


@dataclass(frozen=True, kw_only=True)
class FitDesign:
    """The fitted learning filter, its certificate and every fit round (module doc).

    Parameters
    ----------
    learning : Noncausal
        ``alpha F``: the learning filter applied (``Q_ILC = 1``).
    alpha : float
        Scale applied to the fitted ``F``.
    n_grid : int
        Points of the uniform fit grid.
    fit_margin : float
        Margin of the shrunk set whose optimum is fitted.
    certificate : ConvergenceCertificate
        Eq. 4.9 on every case's own grid.
    verify_certificate : ConvergenceCertificate or None
        Eq. 4.9 on the denser grids, if given.
    correction : RobustFirSolution or None
        The correction's cone program (``learning`` is ``alpha F + D``), if one was asked for and found.
    correction_note : str
        Why there is no correction, if one was asked for.
    correction_taps : int
        Taps of ``D`` (0: none asked for).
    correction_preview_samples : int
        Preview of ``D`` [samples].
    rounds : tuple of FitRound
        Every fit tried, in order.
    cases_certified : int
        Stable cases passing on both grids (the nominal plant strictly: ``rho <= 1 + NOMINAL_GUARD``).
    cases_stable : int
        Stable cases.
    """

    learning: Noncausal
    alpha: float
    n_grid: int
    fit_margin: float
    certificate: ConvergenceCertificate
    rounds: tuple[FitRound, ...]
    verify_certificate: ConvergenceCertificate | None = None
    correction: RobustFirSolution | None = None
    correction_note: str = ""
    correction_taps: int = 0
    correction_preview_samples: int = 0
    cases_certified: int
    cases_stable: int

    @property
    def all_certified(self) -> bool:
        """Every stable case passes eq. 4.9."""
        return self.cases_certified == self.cases_stable


def fir_matrix(f_hz: np.ndarray, n_taps: int, preview_samples: int, ts_s: float) -> np.ndarray:
    """``(len(f_hz), n_taps)`` map from the taps ``f_k`` to ``sum_k f_k e^{-j w (k - p)}`` on ``f_hz``.

    Parameters
    ----------
    f_hz : numpy.ndarray
        Frequencies [Hz].
    n_taps : int
        Taps.
    preview_samples : int
        Preview ``p``.
    ts_s : float
        Sample time [s].
    """
    w = 2 * np.pi * np.asarray(f_hz, float) * ts_s
    return np.exp(-1j * np.outer(w, np.arange(n_taps) - preview_samples))


def fit_fir(f_hz: np.ndarray, target: np.ndarray, weight: np.ndarray, n_taps: int, preview_samples: int,
            ts_s: float) -> np.ndarray:
    """Real taps minimising ``sum_f weight |A f - target|^2`` (``A``: :func:`fir_matrix`).

    Solved through the normal equations of the real and imaginary parts (Cholesky; the Gram matrix of a
    dense uniform grid is well conditioned).

    Parameters
    ----------
    f_hz : numpy.ndarray
        Frequencies [Hz].
    target : numpy.ndarray
        Complex response to fit on ``f_hz``.
    weight : numpy.ndarray
        Non-negative weight per frequency.
    n_taps : int
        Taps.
    preview_samples : int
        Preview ``p``.
    ts_s : float
        Sample time [s].
    """
    a = fir_matrix(f_hz, n_taps, preview_samples, ts_s)
    w = np.asarray(weight, float)
    if np.any(w < 0) or not np.any(w > 0):
        raise SpecError("the FIR fit needs non-negative weights, not all zero")
    ar, ai = a.real * w[:, None], a.imag * w[:, None]
    gram = a.real.T @ ar + a.imag.T @ ai
    rhs = ar.T @ np.real(target) + ai.T @ np.imag(target)
    return np.linalg.solve(gram, rhs)


def accepted(g: np.ndarray, margin: float, growth_tolerance: float) -> np.ndarray:
    """Where ``g = Q L T_u`` passes eq. 4.9 (:func:`~designer.synthesis.ilc.certificate.rho_and_margin`).

    Parameters
    ----------
    g : numpy.ndarray
        ``Q L T_u`` per frequency.
    margin : float
        Normalised margin required where ``|g| >= BAND_GAIN``.
    growth_tolerance : float
        ``eps``: ``|1 - g| <= 1 + eps`` everywhere.
    """
    rho, mag = np.abs(1 - g), np.abs(g)
    ok = rho <= 1 + growth_tolerance + 1e-12
    band = mag >= BAND_GAIN
    return ok & (~band | (1 - rho >= margin * mag))


def largest_certified_scale(gs: list[np.ndarray], margin: float, growth_tolerance: float) -> float:
    """Largest ``alpha`` in ``[0, 1]`` with ``alpha g`` accepted everywhere for every ``g`` in ``gs`` (bisection).

    The accepted set is star-shaped around 0 (module doc), so acceptance is monotone in ``alpha``.

    Parameters
    ----------
    gs : list of numpy.ndarray
        ``F T_u,i`` of every stable case on its grid.
    margin : float
        Normalised margin of the certificate.
    growth_tolerance : float
        ``eps`` of the certificate.
    """
    def ok(alpha: float) -> bool:
        return all(bool(np.all(accepted(alpha * g, margin, growth_tolerance))) for g in gs)

    if ok(1.0):
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(_BISECT_STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _worst(ids: tuple[str, ...], f: np.ndarray, g: np.ndarray, margin: float, eps: float) -> tuple[str, float]:
    """Case and frequency of the largest violation of the shrunk-set inequality (``g``: ``(n_f, n_c)``)."""
    viol = np.abs(1 - g) + margin * np.abs(g) - 1 - eps - margin * BAND_GAIN
    if not np.any(viol > 0):
        return "", float("nan")
    k, c = np.unravel_index(int(np.argmax(viol)), viol.shape)
    return ids[c], float(f[k])


def _fit_rounds(spec: IlcSpec, loops: IlcLoops, fit: FitSpec) -> tuple[float, np.ndarray, list[FitRound]]:
    """The fit rounds of the module doc: ``(largest certified scale, taps, rounds)`` of the best round."""
    ts, n, p = loops.ts_s, fit.n_taps, fit.preview_samples
    f = np.linspace(0.0, 0.5 / ts, fit.grid_per_tap * n)
    ids, tu = interpolate_cases(loops.cases, f)
    x_opt = disc_optimum(tu, spec.convergence_margin + fit.margin_pad, 0.0, gap_tol=_GAP_TOL).x
    weight = np.max(np.abs(tu), axis=1) ** 2
    # bands where even the optimum learns little: F held at 0 there, firmly (near g = 0 the certificate only
    # tolerates |1 - g| <= 1 + eps, which a fit error of any phase leaves unless it is tiny)
    held = np.abs(1 - x_opt) > fit.zero_contraction
    f_opt = np.where(held, 0.0, x_opt / tu[:, 0])
    weight = np.where(held, fit.zero_weight * weight.max(), weight)
    stable = [pair for pair in loops.cases.values() if pair is not None]
    m, eps = spec.convergence_margin, spec.growth_tolerance
    # the cases' grids share many points: the FIR is evaluated once on their union
    f_all, back = np.unique(np.concatenate([pf for pf, _ in stable]), return_inverse=True)
    cuts = np.cumsum([pf.size for pf, _ in stable])[:-1]
    best, rounds = None, []
    for _ in range(fit.rounds):
        taps = fit_fir(f, f_opt, weight, n, p, ts)
        resp = fir_matrix(f, n, p, ts) @ taps
        g_grid = resp[:, None] * tu
        on_cases = np.split(fir_response(taps, p, f_all, ts)[back], cuts)
        gs = [g_grid, *(h * ptu for h, (_, ptu) in zip(on_cases, stable))]
        alpha = largest_certified_scale(gs, m, eps)
        resid = float(np.sqrt(np.sum(weight * np.abs(resp - f_opt) ** 2) / np.sum(weight * np.abs(f_opt) ** 2)))
        wc, wf = _worst(ids, f, g_grid, m, eps)
        rounds.append(FitRound(alpha=alpha, residual=resid, worst_case=wc, worst_f_hz=wf))
        if best is None or alpha > best[0]:
            best = (alpha, taps)
        if alpha >= fit.alpha_min:
            break
        bad = ~np.all(accepted(g_grid, m, eps), axis=1)
        weight = np.where(np.convolve(bad, np.ones(5), mode="same") > 0, weight * _REWEIGHT, weight)
    return best[0], best[1], rounds


def _correction_spec(spec: IlcSpec, fit: FitSpec) -> RobustFirSpec:
    """The correction's program; ``D`` clipped to ``F``'s support (a short fit gets a correction as long as itself)."""
    preview = min(fit.correction_preview_samples, fit.preview_samples)
    n_taps = min(fit.correction_taps - (fit.correction_preview_samples - preview),
                 preview + fit.n_taps - fit.preview_samples)
    return RobustFirSpec(n_taps=n_taps, preview_samples=preview,
                         margin=spec.convergence_margin + fit.correction_margin_pad,
                         slack=fit.correction_slack * spec.growth_tolerance, tap_weight=_CORRECTION_TAP_WEIGHT,
                         initial_stride=_NO_STRIDE, add_per_round=fit.correction_add_per_round,
                         max_rounds=fit.correction_rounds, f_min_hz=0.0)


def _certificate(learning: Noncausal, cases: CaseResponses, spec: IlcSpec) -> ConvergenceCertificate:
    """Eq. 4.9 of ``F`` with ``Q_ILC = 1`` on ``cases`` (``F`` by Horner's rule: a long FIR on dense grids)."""
    taps, p, ts = learning.causal.taps, learning.preview_samples, learning.causal.ts_s
    return convergence_certificate(lambda x: np.ones_like(np.asarray(x, float)),
                                   lambda x: fir_response(taps, p, x, ts), cases, spec.convergence_margin,
                                   spec.growth_tolerance)


def _passed(cert: ConvergenceCertificate, cid: str, nominal: bool) -> bool:
    """Eq. 4.9 for one case; the nominal plant strictly (``rho <= 1 + NOMINAL_GUARD``)."""
    return cert.case_passed(cid) and (not nominal or cert.rho_max[cid] <= 1 + NOMINAL_GUARD)


def robust_fit_design(spec: IlcSpec, loops: IlcLoops, fit: FitSpec | None = None, *,
                      verify: CaseResponses | None = None) -> FitDesign:
    """The fitted, scaled, corrected and certified learning filter of the module doc.

    Parameters
    ----------
    spec : IlcSpec
        The ``[ilc]`` table (margin and growth tolerance of eq. 4.9).
    loops : IlcLoops
        Nominal loop and plant cases (certificate grids).
    fit : FitSpec, optional
        Size and tolerances of the fit (default: :class:`FitSpec`'s).
    verify : Mapping, optional
        ``{case_id: (f_hz, T_u response)}`` of the same cases on the certificate's denser grids: the correction
        holds eq. 4.9 there too, and the design is certified there as well.
    """
    fit = fit or FitSpec()
    ts = loops.ts_s
    alpha, taps, rounds = _fit_rounds(spec, loops, fit)
    learning = Noncausal(Fir(alpha * taps, ts), fit.preview_samples, name="fitted FIR L")
    correction, note, cspec = None, "", _correction_spec(spec, fit)
    if fit.correction_taps:
        try:
            correction = corrected_learning(learning, loops.cases, ts, cspec, verify=verify)
            learning = correction.learning
        except (InfeasibleDesignError, SolverError) as exc:
            note = f"no correction of {fit.correction_taps} taps: {exc}"
    cert = _certificate(learning, loops.cases, spec)
    vcert = None if verify is None else _certificate(learning, verify, spec)
    nid = loops.nominal_id
    stable = [cid for cid, pair in loops.cases.items() if pair is not None]
    ok = [cid for cid in stable if _passed(cert, cid, cid == nid)
          and (vcert is None or vcert.rho_max.get(cid) is None or _passed(vcert, cid, cid == nid))]
    return FitDesign(learning=learning, alpha=alpha, n_grid=fit.grid_per_tap * fit.n_taps,
                     fit_margin=spec.convergence_margin + fit.margin_pad, certificate=cert, verify_certificate=vcert,
                     correction=correction, correction_note=note,
                     correction_taps=cspec.n_taps if fit.correction_taps else 0,
                     correction_preview_samples=cspec.preview_samples, rounds=tuple(rounds), cases_certified=len(ok),
                     cases_stable=len(stable))
