"""Convergence certificate of ZPET-ILC (report eq. 4.6, 4.9), per plant case.

The repeatable error propagates as ``e_{j+1} = (1 - Q L T_u) e_j`` (eq. 4.6);
with ``rho(w) = |1 - Q(w) L(w) T_u(w)|`` the certificate of a plant case
requires

* ``rho(w) <= 1 + eps`` at every frequency of a dense grid (``eps = 0``: no
  error component grows, the report's eq. 4.9; ``rho = 1`` only where
  ``Q = 0``, where learning stops), and
* a normalised margin ``min (1 - rho(w)) / g(w) >= margin`` over the learning
  band ``g(w) = |Q L T_u| >= BAND_GAIN``. For ``Q L T_u = g e^{j phi}`` this is
  ``cos(phi) - g/2`` to first order: the phase error the learning tolerates
  (1 - g/2 for an exact inverse). Frequencies where ``Q L T_u`` is nearly 0
  (learning off, e.g. at the zeros ZPET cannot cancel) only need ``rho <= 1 + eps``.

Under the report's law ``u_{j+1} = u_j + Q L e_j``, ``rho > 1`` wherever
``Re(L T_u) < 0`` and ``Q > 0``. On a perturbed plant whose resonances moved
away from the notches, ``Re(L T_u) < 0`` on whole bands, which no FIR
``Q`` (finitely many zeros) can null: there a strict ``rho <= 1`` is impossible,
and the certificate is stated with a growth tolerance ``eps`` per trial
(``(1 + eps)^J`` bounds the growth of any component over ``J`` trials).

The tolerance is for those perturbed cases. The nominal plant, which the
learning filter is made for, is held to the strict eq. 4.9 by the deployed
design's certificate (:func:`deployed_convergence_certificate`), up to a guard
:data:`NOMINAL_GUARD` far below any growth tolerance, on grids
:data:`DENSE_FACTOR` times denser than the design grids
(:mod:`designer.synthesis.ilc.verify_grid`): a design may meet its conditions
at the grid points it was made on and break them between.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike

from designer.errors import SpecError
from designer.synthesis.ilc.lifted import (LiftedNorms, lifted_convergence_norm, lifted_convergence_norms,
                                           lifted_end_effect, lifted_norms)

__all__ = ["BAND_GAIN", "NOMINAL_GUARD", "DENSE_FACTOR", "CaseResponses", "ConvergenceCertificate", "rho_and_margin",
           "convergence_certificate", "deployed_convergence_certificate",
           "lifted_convergence_norm", "lifted_convergence_norms", "lifted_end_effect", "LiftedNorms", "lifted_norms",
           "phase_reversal"]

#: The learning band: ``|Q L T_u| >= BAND_GAIN``.
BAND_GAIN = 0.05

#: The nominal plant's guard on the strict eq. 4.9, ``rho <= 1 + NOMINAL_GUARD``: rounding level, far below any
#: growth tolerance (the perturbed cases').
NOMINAL_GUARD = 1e-9
#: The deployed design's certificate grid has this many times the points of the design grid.
DENSE_FACTOR = 10

#: ``{case_id: (f_hz, T_u response)}``, ``None`` for an unstable closed loop.
CaseResponses = Mapping[str, "tuple[np.ndarray, np.ndarray] | None"]


@dataclass(frozen=True, kw_only=True)
class ConvergenceCertificate:
    """Frequency-domain convergence certificate of eq. 4.9, per plant case.

    Parameters
    ----------
    passed : bool
        Every case passes.
    margin : float
        Smallest normalised margin over the stable cases (see module doc).
    required_margin : float
        The margin asked for.
    growth_tolerance : float
        ``eps``: ``rho <= 1 + eps`` is required everywhere (but for ``nominal_id`` with ``nominal_tolerance``).
    rho_max : Mapping
        ``{case_id: max_w rho(w)}`` (``inf`` for an unstable closed loop).
    case_margin : Mapping
        ``{case_id: normalised margin in the learning band}`` (``-inf`` if unstable).
    worst_case : str
        Case with the largest ``rho`` excess, or the smallest margin.
    worst_f_hz : float
        Frequency where it is attained [Hz].
    n_freq : int
        Grid points checked over all cases.
    lifted_norm : float or None
        ``||I - Q L T_u||_2`` of the lifted matrices for a short trial (nominal).
    nominal_id : str
        The case held to ``nominal_tolerance`` instead of ``growth_tolerance`` (empty: none).
    nominal_tolerance : float or None
        ``rho <= 1 + nominal_tolerance`` for ``nominal_id`` (``None``: the growth tolerance).
    grid_factor : int
        Points of the grid checked over those of the design grid (1: the design grid).
    case_worst_f_hz : Mapping
        ``{case_id: frequency of the case's largest rho excess, or of its smallest margin}`` [Hz] (stable cases).
    """

    passed: bool
    margin: float
    required_margin: float
    growth_tolerance: float
    rho_max: Mapping[str, float]
    case_margin: Mapping[str, float]
    worst_case: str
    worst_f_hz: float
    n_freq: int
    lifted_norm: float | None = None
    nominal_id: str = ""
    nominal_tolerance: float | None = None
    grid_factor: int = 1
    case_worst_f_hz: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "rho_max", MappingProxyType(dict(self.rho_max)))
        object.__setattr__(self, "case_margin", MappingProxyType(dict(self.case_margin)))
        object.__setattr__(self, "case_worst_f_hz", MappingProxyType(dict(self.case_worst_f_hz)))

    def tolerance(self, case_id: str) -> float:
        """``eps`` of one case: ``nominal_tolerance`` for the nominal plant if set, else the growth tolerance.

        Parameters
        ----------
        case_id : str
            A case of the certificate.
        """
        if case_id == self.nominal_id and self.nominal_tolerance is not None:
            return self.nominal_tolerance
        return self.growth_tolerance

    def case_passed(self, case_id: str) -> bool:
        """Whether one case meets both conditions.

        Parameters
        ----------
        case_id : str
            A case of the certificate.
        """
        return (self.case_margin[case_id] >= self.required_margin
                and self.rho_max[case_id] <= 1 + self.tolerance(case_id) + 1e-12)

    @property
    def cases_passed(self) -> int:
        """Cases meeting the condition."""
        return sum(1 for k in self.case_margin if self.case_passed(k))

    @property
    def cases_total(self) -> int:
        """Cases checked."""
        return len(self.case_margin)


def rho_and_margin(q: np.ndarray, lt: np.ndarray) -> tuple[float, float, int, int]:
    """``(max rho, band margin, argmax rho, argmin margin)`` of one case on its grid (module doc).

    Parameters
    ----------
    q : numpy.ndarray
        Real response of ``Q`` on the grid.
    lt : numpy.ndarray
        ``L T_u`` on the same grid.
    """
    g = q * lt
    rho = np.abs(1 - g)
    mag = np.abs(g)
    band = mag >= BAND_GAIN
    norm = np.where(band, (1 - rho) / np.where(band, mag, 1.0), np.inf)
    return float(np.max(rho)), float(np.min(norm)), int(np.argmax(rho)), int(np.argmin(norm))


def convergence_certificate(q_fn: Callable[[np.ndarray], np.ndarray], l_fn: Callable[[np.ndarray], np.ndarray],
                            cases: CaseResponses, margin: float, growth_tolerance: float = 0.0,
                            lifted_norm: float | None = None, *, nominal_id: str = "",
                            nominal_tolerance: float | None = None, grid_factor: int = 1) -> ConvergenceCertificate:
    """Check ``rho <= 1 + eps`` everywhere and the margin in the learning band, case by case.

    Parameters
    ----------
    q_fn : callable
        ``f_hz -> response`` of the filter actually applied (``Q_ILC``).
    l_fn : callable
        ``f_hz -> response`` of the learning filter (preview included).
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}``: each true closed loop on its own
        grid (a log grid refined around that loop's resonances); ``None``
        instead of the pair marks an unstable closed loop, which fails.
    margin : float
        Required normalised margin in the learning band.
    growth_tolerance : float
        ``eps`` (0 for the strict eq. 4.9).
    lifted_norm : float, optional
        Lifted-matrix norm to record.
    nominal_id : str
        Case held to ``nominal_tolerance`` (empty: none).
    nominal_tolerance : float, optional
        ``eps`` of ``nominal_id`` (default: ``growth_tolerance``).
    grid_factor : int
        Density of ``cases``' grids over the design grid, recorded.
    """
    tol = {cid: nominal_tolerance if cid == nominal_id and nominal_tolerance is not None else growth_tolerance
           for cid in cases}
    rho_max, case_margin, case_f = {}, {}, {}
    worst, worst_f, worst_score = "", 0.0, np.inf
    n_freq = 0
    for cid, pair in cases.items():
        if pair is None:  # unstable closed loop: no frequency-domain statement holds
            rho_max[cid], case_margin[cid] = float("inf"), float("-inf")
            if worst_score > -np.inf:
                worst, worst_f, worst_score = cid, float("nan"), -np.inf
            continue
        f, tu = pair
        r, m, kr, km = rho_and_margin(np.real(q_fn(f)), l_fn(f) * tu)
        rho_max[cid], case_margin[cid] = r, m
        n_freq += int(np.size(f))
        excess = 1 + tol[cid] - r
        score, k = (excess, kr) if excess < m - margin else (m - margin, km)
        case_f[cid] = float(f[k])
        if score < worst_score:
            worst, worst_f, worst_score = cid, float(f[k]), score
    passed = all(case_margin[c] >= margin and rho_max[c] <= 1 + tol[c] + 1e-12 for c in case_margin)
    finite = [m for m in case_margin.values() if np.isfinite(m)]
    return ConvergenceCertificate(passed=bool(passed), margin=float(min(finite)) if finite else float("nan"),
                                  required_margin=margin, growth_tolerance=growth_tolerance, rho_max=rho_max,
                                  case_margin=case_margin, worst_case=worst, worst_f_hz=worst_f, n_freq=n_freq,
                                  lifted_norm=lifted_norm, nominal_id=nominal_id if nominal_tolerance is not None
                                  else "", nominal_tolerance=nominal_tolerance, grid_factor=int(grid_factor),
                                  case_worst_f_hz=case_f)


def deployed_convergence_certificate(q_fn: Callable[[np.ndarray], np.ndarray],
                                     l_fn: Callable[[np.ndarray], np.ndarray], dense_cases: CaseResponses, *,
                                     nominal_id: str, margin: float, growth_tolerance: float,
                                     nominal_guard: float = NOMINAL_GUARD, grid_factor: int = DENSE_FACTOR,
                                     lifted_norm: float | None = None) -> ConvergenceCertificate:
    """Eq. 4.9 of a deployed ``Q_ILC`` and ``L`` on the dense grids, the nominal plant held strictly (module doc).

    The same conditions as :func:`convergence_certificate` (``rho`` everywhere, the normalised margin in the
    learning band) on every case's grid :data:`DENSE_FACTOR` times denser than its design grid
    (:func:`~designer.synthesis.ilc.verify_grid.verification_cases`): the perturbed stable cases with ``rho <= 1 + growth_tolerance``, the nominal
    plant with ``rho <= 1 + nominal_guard``. An unstable case fails (its loop is judged by the stability
    certificate; the caller counts the stable cases). Whatever chose the filters (ZPET, robust FIR, fitted FIR).

    Parameters
    ----------
    q_fn : callable
        ``f_hz -> response`` of the ``Q_ILC`` applied (ones for ``Q = 1``).
    l_fn : callable
        ``f_hz -> response`` of the learning filter (preview included).
    dense_cases : Mapping
        ``{case_id: (f_hz, T_u)}`` on the dense grids, ``None`` for an unstable loop.
    nominal_id : str
        The nominal plant's case.
    margin : float
        Required normalised margin in the learning band.
    growth_tolerance : float
        ``eps`` of the perturbed stable cases.
    nominal_guard : float
        ``eps`` of the nominal plant (:data:`NOMINAL_GUARD`; the growth tolerance if that is smaller).
    grid_factor : int
        Density of ``dense_cases``' grids over the design grid, recorded.
    lifted_norm : float, optional
        The nominal plant's lifted-matrix norm of the finite trial, recorded.
    """
    if nominal_id not in dense_cases:
        raise SpecError(f"deployed_convergence_certificate: the nominal case {nominal_id!r} is not among the cases")
    if not 0 <= nominal_guard < np.inf:
        raise SpecError(f"nominal_guard must be finite and >= 0, got {nominal_guard!r}")
    # the cases' dense grids share most points (the log part): the filters are evaluated once on their union
    grids = [pair[0] for pair in dense_cases.values() if pair is not None]
    f_all = np.unique(np.concatenate(grids)) if grids else np.zeros(0)
    q_all, l_all = (np.asarray(q_fn(f_all)), np.asarray(l_fn(f_all))) if grids else (None, None)

    def on_union(values: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        return lambda f: values[np.searchsorted(f_all, f)]

    return convergence_certificate(on_union(q_all), on_union(l_all), dense_cases, margin, growth_tolerance, lifted_norm,
                                   nominal_id=nominal_id, nominal_tolerance=min(nominal_guard, growth_tolerance),
                                   grid_factor=grid_factor)


def phase_reversal(l_fn: Callable[[np.ndarray], np.ndarray], f_hz: ArrayLike, tu: ArrayLike,
                   above_hz: float) -> tuple[float | None, float]:
    """Where ``Re(L T_u) < 0``, so that ``rho > 1`` for every ``Q > 0`` (module doc), on one case's grid.

    Parameters
    ----------
    l_fn : callable
        ``f_hz -> response`` of the learning filter.
    f_hz : array_like
        The case's grid [Hz].
    tu : array_like
        ``T_u`` on that grid.
    above_hz : float
        Frequency above which the share of the grid is counted [Hz].

    Returns
    -------
    tuple
        ``(lowest frequency with Re(L T_u) < 0 [Hz] or None, share of the grid points above above_hz where it is)``.
    """
    f = np.asarray(f_hz, float)
    neg = np.real(l_fn(f) * np.asarray(tu)) < 0
    above = f > above_hz
    return (float(f[neg].min()) if neg.any() else None), (float(np.mean(neg[above])) if above.any() else 0.0)
