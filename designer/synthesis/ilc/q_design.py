"""The widest ``Q_ILC`` (report eq. 4.12) that certifies a set of plant cases (eq. 4.9).

The zero pairs are placed by their frequencies ``f_i = arccos(b_i) / (2 pi Ts)``:
every ordered pair on an ``n_grid`` grid (the report's two-pair structure),
and for ``n = 1..max_pairs`` pairs, ``n`` zeros spread evenly over a stop band
``[f_a, Nyquist]`` with ``f_a`` scanned. Each candidate is checked on every
case's full grid with the conditions of
:func:`~designer.synthesis.ilc.certificate.convergence_certificate`; the
widest certified one wins (candidates narrower than the best so far are not
checked).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from designer.synthesis.ilc.certificate import (CaseResponses, ConvergenceCertificate, convergence_certificate,
                                                rho_and_margin)
from designer.synthesis.ilc.filters import REPORT_Q_BETAS, q_bandwidth_hz, q_ilc_response

__all__ = ["QDesign", "no_q_message", "widest_certified_q"]


@dataclass(frozen=True, kw_only=True)
class QDesign:
    """Result of the Q_ILC bandwidth maximisation.

    Parameters
    ----------
    betas : tuple of float
        The chosen zero-pair parameters.
    bandwidth_hz : float
        -3 dB bandwidth of ``Q_ILC`` [Hz].
    certificate : ConvergenceCertificate
        On the set it was designed for.
    certified_set : str
        ``"perturbed"`` or ``"nominal"``.
    n_evaluated : int
        Candidates evaluated.
    report_betas_bandwidth_hz : float
        Bandwidth of the report's example (b = -0.3, -0.7), for comparison [Hz].
    """

    betas: tuple[float, ...]
    bandwidth_hz: float
    certificate: ConvergenceCertificate
    certified_set: str
    n_evaluated: int
    report_betas_bandwidth_hz: float


def _candidates(ts_s: float, max_pairs: int, n_grid: int) -> Iterator[tuple[float, ...]]:
    """Zero frequencies [Hz]: all ordered pairs on a grid (2 pairs) and evenly spread stop-band zeros (1..max)."""
    nyq = 0.5 / ts_s
    grid = np.linspace(0.04 * nyq, 0.999 * nyq, n_grid)
    yield ()  # eq. 4.10 alone
    if max_pairs >= 2:
        for i, f1 in enumerate(grid):
            for f2 in grid[: i + 1]:
                yield (f1, f2)
    for n in range(1, max_pairs + 1):
        for fa in np.linspace(0.05 * nyq, 0.9 * nyq, 4 * n_grid):
            yield tuple(fa + (np.arange(n) + 0.5) / n * (nyq - fa))


@functools.lru_cache(maxsize=8)
def _candidate_table(ts_s: float, max_pairs: int, n_grid: int) -> tuple[tuple[tuple[float, ...], float], ...]:
    """``(betas, bandwidth [Hz])`` of every candidate of :func:`_candidates`, in its order.

    A fixed table of the filter family (a function of the sample time and
    the grid alone, nothing of a design or a run): every search on the same
    grid reads it instead of bisecting each candidate's bandwidth again.
    """
    out = []
    for fz in _candidates(ts_s, max_pairs, n_grid):
        betas = tuple(float(np.cos(2 * np.pi * x * ts_s)) for x in fz)
        out.append((betas, q_bandwidth_hz(betas, ts_s)))
    return tuple(out)


class _QGrid:
    """:func:`~designer.synthesis.ilc.filters.q_ilc_response` on one fixed grid, its cosines computed once.

    The response is the closed form's product in the same order on the same
    ``cos(w / 2)^2`` and ``cos(w)``, so it is bitwise ``q_ilc_response(betas, f_hz, ts_s)``.
    """

    def __init__(self, f_hz: np.ndarray, ts_s: float) -> None:
        w = 2 * np.pi * np.asarray(f_hz, float) * ts_s
        self._c2 = np.cos(w / 2) ** 2
        self._cw = np.cos(w)

    def response(self, betas: tuple[float, ...]) -> np.ndarray:
        """``Q_ILC`` of ``betas`` on the grid."""
        q = self._c2
        for b in betas:
            q = q * ((self._cw - b) / (1 - b)) ** 2
        return q


def no_q_message(max_pairs: int, n_cases: int, margin: float, growth_tolerance: float) -> str:
    """Why :func:`widest_certified_q` found no ``Q_ILC`` (the message of the design's error).

    Parameters
    ----------
    max_pairs : int
        Most zero pairs tried.
    n_cases : int
        Plant cases to certify.
    margin : float
        Required normalised margin.
    growth_tolerance : float
        ``eps`` of the certificate.
    """
    return (f"no Q_ILC with up to {max_pairs} zero pairs certifies all {n_cases} plant cases "
            f"(margin {margin}, growth tolerance {growth_tolerance})")


def widest_certified_q(l_fn: Callable[[np.ndarray], np.ndarray], cases: CaseResponses, ts_s: float, margin: float,
                       growth_tolerance: float = 0.0, max_pairs: int = 8, n_grid: int = 40,
                       certified_set: str = "perturbed") -> QDesign | None:
    """Widest-bandwidth ``Q_ILC`` that certifies every case of ``cases`` (module doc), or ``None``.

    Parameters
    ----------
    l_fn : callable
        Learning-filter response ``f_hz -> L``.
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}`` (``None`` entries are skipped).
    ts_s : float
        Sample time [s].
    margin : float
        Required normalised margin.
    growth_tolerance : float
        ``eps`` of the certificate.
    max_pairs : int
        Most zero pairs tried.
    n_grid : int
        Grid size per pair of the two-pair search.
    certified_set : str
        Label of the set (recorded in the result).

    Returns
    -------
    QDesign or None
        ``None`` if no candidate certifies every case.
    """
    grids = [(_QGrid(pair[0], ts_s), l_fn(pair[0]) * pair[1]) for pair in cases.values() if pair is not None]

    def feasible(betas: tuple[float, ...]) -> bool:
        for grid, lt in grids:
            r, m, _, _ = rho_and_margin(grid.response(betas), lt)
            if r > 1 + growth_tolerance + 1e-12 or m < margin:
                return False
        return True

    best, count = None, 0
    for betas, bw in _candidate_table(float(ts_s), int(max_pairs), int(n_grid)):
        count += 1
        if best is not None and bw <= best[0]:
            continue
        if feasible(betas):
            best = (bw, betas)
    if best is None:
        return None
    bw, betas = best
    cert = convergence_certificate(lambda f: q_ilc_response(betas, f, ts_s), l_fn, cases, margin, growth_tolerance)
    return QDesign(betas=betas, bandwidth_hz=bw, certificate=cert, certified_set=certified_set, n_evaluated=count,
                   report_betas_bandwidth_hz=q_bandwidth_hz(REPORT_Q_BETAS, ts_s))
