"""``Q_ILC`` and the robust FIR ``L`` chosen together (``[ilc] learning_model = "robust_fir"``).

Outer search over ``Q_ILC`` (report eq. 4.12): each candidate puts
``fir_q_pairs`` zero pairs evenly over a stop band ``[frac x Nyquist,
Nyquist]`` (``frac = 1``: eq. 4.10 alone, the widest). For each candidate,
widest first, the second-order cone program of
:mod:`designer.synthesis.ilc.robust_fir` gives ``L`` and the learning-band
contractions ``gamma_0`` (nominal plant) and ``gamma_r`` (worst other stable
case), and eq. 4.9 is certified on every stable case on its full grid. The widest candidate certified on every stable case with
``gamma_r <= fir_robust_gamma`` is chosen and the search stops; if none
meets the bound, the certified candidate with the smallest objective (the
mean squared contraction, comparable across ``Q``); if none is certified on
every stable case, the one certified on most. Every candidate tried is kept:
the trade-off of bandwidth against robustness.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.synthesis.ilc.certificate import ConvergenceCertificate, convergence_certificate
from designer.synthesis.ilc.filters import q_bandwidth_hz, q_ilc_response
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.robust_fir import RobustFirSolution, RobustFirSpec, SpectralWeight, robust_fir_learning
from designer.synthesis.ilc.spec import IlcSpec

__all__ = ["FirCandidate", "RobustFirDesign", "stop_band_betas", "robust_fir_design"]


@dataclass(frozen=True, kw_only=True)
class FirCandidate:
    """One ``Q_ILC`` of the outer search with its optimal ``L`` and certificate.

    Parameters
    ----------
    stop_frac : float
        Stop band start over Nyquist.
    betas : tuple of float
        Zero-pair parameters of ``Q_ILC``.
    bandwidth_hz : float
        -3 dB bandwidth of ``Q_ILC`` [Hz].
    solution : RobustFirSolution
        The cone program's result.
    certificate : ConvergenceCertificate
        Eq. 4.9 on every case (full grid).
    cases_certified : int
        Stable cases passing.
    cases_stable : int
        Stable cases.
    """

    stop_frac: float
    betas: tuple[float, ...]
    bandwidth_hz: float
    solution: RobustFirSolution
    certificate: ConvergenceCertificate
    cases_certified: int
    cases_stable: int

    @property
    def all_certified(self) -> bool:
        """Every stable case passes eq. 4.9."""
        return self.cases_certified == self.cases_stable


@dataclass(frozen=True, kw_only=True)
class RobustFirDesign:
    """The chosen candidate and every candidate tried.

    Parameters
    ----------
    chosen : FirCandidate
        The deployed ``L`` and ``Q_ILC``.
    candidates : tuple of FirCandidate
        Every candidate tried, widest first (the trade-off curve).
    target_met : bool
        The chosen candidate meets ``gamma_r <= fir_robust_gamma`` and is certified on every stable case.
    note : str
        Why the target is not met, if it is not.
    """

    chosen: FirCandidate
    candidates: tuple[FirCandidate, ...]
    target_met: bool
    note: str = ""


def stop_band_betas(stop_frac: float, n_pairs: int, ts_s: float) -> tuple[float, ...]:
    """Zero-pair parameters of ``n_pairs`` zeros spread evenly over ``[stop_frac x Nyquist, Nyquist]``.

    Parameters
    ----------
    stop_frac : float
        Stop band start over Nyquist (1: no pairs).
    n_pairs : int
        Zero pairs.
    ts_s : float
        Sample time [s].
    """
    if stop_frac >= 1.0:
        return ()
    nyq = 0.5 / ts_s
    fa = stop_frac * nyq
    fz = fa + (np.arange(n_pairs) + 0.5) / n_pairs * (nyq - fa)
    return tuple(float(np.cos(2 * np.pi * x * ts_s)) for x in fz)


def _program_spec(spec: IlcSpec) -> RobustFirSpec:
    return RobustFirSpec(n_taps=spec.fir_taps, preview_samples=spec.fir_preview_samples, q_band=spec.fir_q_band,
                         robust_weight=spec.fir_robust_weight, margin=spec.convergence_margin + 0.05,
                         slack=0.2 * spec.growth_tolerance)


def _candidate(spec: IlcSpec, loops: IlcLoops, frac: float, weight: SpectralWeight | None) -> FirCandidate:
    ts = loops.ts_s
    betas = stop_band_betas(frac, spec.fir_q_pairs, ts)

    def q_fn(f):
        return q_ilc_response(betas, f, ts)

    sol = robust_fir_learning(loops.cases, q_fn, ts, _program_spec(spec), weight)
    cert = convergence_certificate(q_fn, sol.learning.freqresp, loops.cases, spec.convergence_margin,
                                   spec.growth_tolerance)
    stable = list(loops.stable_cases)
    return FirCandidate(stop_frac=frac, betas=betas, bandwidth_hz=q_bandwidth_hz(betas, ts), solution=sol,
                        certificate=cert, cases_certified=sum(1 for c in stable if cert.case_passed(c)),
                        cases_stable=len(stable))


def robust_fir_design(spec: IlcSpec, loops: IlcLoops, weight: SpectralWeight | None = None) -> RobustFirDesign:
    """The widest certified ``Q_ILC`` with its robust FIR ``L`` (module doc).

    Parameters
    ----------
    spec : IlcSpec
        The ``[ilc]`` table (``fir_*`` keys, margin and growth tolerance of eq. 4.9).
    loops : IlcLoops
        Nominal loop and plant cases (certificate grids).
    weight : SpectralWeight, optional
        Weight density over frequency of the cone program's objective (default: the mean over its grid).
    """
    tried = []
    for frac in sorted(spec.fir_q_stop_frac, reverse=True):
        cand = _candidate(spec, loops, frac, weight)
        tried.append(cand)
        if cand.all_certified and cand.solution.gamma_robust <= spec.fir_robust_gamma:
            return RobustFirDesign(chosen=cand, candidates=tuple(tried), target_met=True)
    certified = [c for c in tried if c.all_certified]
    if certified:
        chosen = min(certified, key=lambda c: c.solution.objective)
        note = (f"no Q_ILC candidate reaches gamma_r <= {spec.fir_robust_gamma} on every perturbed case; the "
                f"certified one with the fastest mean learning is deployed (gamma_r "
                f"{chosen.solution.gamma_robust:.3f}); the binding growth constraint is "
                f"{chosen.solution.binding_case} near {chosen.solution.binding_f_hz:.0f} Hz")
    else:
        chosen = max(tried, key=lambda c: (c.cases_certified, -c.solution.objective))
        note = (f"no Q_ILC candidate is certified on every stable case; the one certified on most "
                f"({chosen.cases_certified}/{chosen.cases_stable}) is deployed")
    return RobustFirDesign(chosen=chosen, candidates=tuple(tried), target_met=False, note=note)
