"""Contraction certificate of a norm-optimal ILC law on mismatched plants (frequency domain and lifted).

The law learns on the nominal loop ``T_n: r -> y`` and runs on a plant case
whose loop is ``T_c``. With ``w_j = u_j - u_1`` the learnt input, ``W = F'F``
the error weight and the input weight ``Wr`` acting on ``w``, one update of
:mod:`.problem` without limits is

    w_{j+1} = H^{-1} (We G' W (G - G_c) + Ws I) w_j + (terms of e_1),
    H = We G' W G + (Ws + Wr) I,

so the deviation from the fixed point ``w_inf`` obeys
``w_{j+1} - w_inf = T_c (w_j - w_inf)`` and, since ``e_j - e_inf = -G_c (w_j - w_inf)``,
the error deviation too. For a long trial (stationary Riccati gains) ``T_c``
is the LTI map with the frequency response

    phi_c(w) = |We |F|^2 conj(T_n) (T_n - T_c) + Ws| / (We |F T_n|^2 + Ws + Wr),

and ``max_w phi_c < 1`` makes every update a contraction: the learnt input
and the error converge monotonically (in the 2-norm of their deviation from
the limit), whatever ``e_1``. On the nominal loop ``phi = Ws / (We |F T_n|^2
+ Ws + Wr) < 1``; where ``Re(T_c / T_n) < 0`` (a resonance of the case where
the nominal loop has none), ``phi <= 1`` needs ``Wr > 0``: the input weight
on the learnt input is what makes the law robust; it leaves the error
``e_inf = Wr / (We |F T_n|^2 + Wr) e_1`` on the nominal loop.

With fixed current limits (a convex set ``C`` of learnt inputs, e.g. the
nominal model's current) a constrained update is the ``H``-norm projection
of the unconstrained one onto ``C``, which does not expand ``H``-norm
distances: the same factor bounds the constrained iteration in the ``H``-norm
(``H`` commutes with ``T_c`` in the stationary picture). Limits that act on the
measured current move with the plant error and are not covered.

The finite trial differs from the stationary picture near its ends;
:func:`lifted_contraction` computes ``||T_c||_H`` from the lifted matrices of a
short trial as a check of that.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import scipy.linalg as sla

from designer.lti.frequency import resonance_grid
from designer.lti.statespace import StateSpace
from designer.synthesis.ilc.noilc.modal import modal_form

__all__ = ["CaseGrid", "ContractionCertificate", "LoopResponse", "case_grid", "refine_peaks", "contraction_factor",
           "required_input_weight", "input_weight_from_products", "lifted_contraction"]


@dataclass(frozen=True, kw_only=True)
class CaseGrid:
    """One plant case on its grid: ``f_hz``, ``We conj(T_n) (T_n - T_c)`` and ``We |T_n|^2`` (F = 1).

    Parameters
    ----------
    f_hz : ndarray
        Grid [Hz] (refined at the resonances of both loops).
    mismatch : ndarray of complex
        ``We conj(T_n) (T_n - T_c)``.
    gain : ndarray
        ``We |T_n|^2``.
    """

    f_hz: np.ndarray
    mismatch: np.ndarray
    gain: np.ndarray


class LoopResponse:
    """Frequency response of a SISO discrete loop on its block-diagonal realisation (:func:`.modal.modal_form`).

    The realisation is built once; each diagonal block (a few states) is
    then solved for all frequencies at once, so a long grid costs O(n) per
    point instead of the O(n^3) of a dense solve.

    Parameters
    ----------
    loop : StateSpace
        SISO discrete loop.
    """

    def __init__(self, loop: StateSpace) -> None:
        self.ts_s = loop.ts_s
        self.poles = loop.poles()
        self._mr = modal_form(loop.a, loop.b[:, 0], loop.c, loop.d[:, 0], minimal=False)

    def __call__(self, f_hz: np.ndarray) -> np.ndarray:
        """The response at ``f_hz`` [Hz] (at most Nyquist)."""
        mr = self._mr
        z = np.exp(2j * np.pi * np.asarray(f_hz, float) * self.ts_s)
        out = np.full(z.size, complex(mr.d[0]))
        for i0, i1 in zip(mr.blocks[:-1], mr.blocks[1:]):
            ab, bb, cb = mr.a[i0:i1, i0:i1], mr.b[i0:i1], mr.c[0, i0:i1]
            if i1 - i0 == 1:
                out += cb[0] * bb[0] / (z - ab[0, 0])
                continue
            if i1 - i0 == 2:  # (zI - A)^-1 b in closed form
                d11, d22 = z - ab[0, 0], z - ab[1, 1]
                det = d11 * d22 - ab[0, 1] * ab[1, 0]
                out += (cb[0] * (d22 * bb[0] + ab[0, 1] * bb[1]) + cb[1] * (ab[1, 0] * bb[0] + d11 * bb[1])) / det
                continue
            m = z[:, None, None] * np.eye(i1 - i0) - ab
            x = np.linalg.solve(m, np.broadcast_to(bb.astype(complex), (z.size, i1 - i0))[..., None])[..., 0]
            out += x @ cb
        return out


def _case_at(nominal: LoopResponse, case: LoopResponse, error_weight: float, f_hz: np.ndarray) -> CaseGrid:
    tn, tc = nominal(f_hz), case(f_hz)
    return CaseGrid(f_hz=f_hz, mismatch=error_weight * np.conj(tn) * (tn - tc), gain=error_weight * np.abs(tn) ** 2)


def case_grid(nominal: LoopResponse, case: LoopResponse, error_weight: float, n_log: int) -> CaseGrid:
    """The case's grid from 1 Hz to Nyquist, refined at the poles of both loops.

    Parameters
    ----------
    nominal, case : LoopResponse
        Loops ``r -> y``: the learning model and the plant case.
    error_weight : float
        ``We``.
    n_log : int
        Log-spaced points (plus points at each resonance).
    """
    ts = nominal.ts_s
    f = resonance_grid(1.0, 0.5 / ts, n_log, np.concatenate([nominal.poles, case.poles]), ts)
    return _case_at(nominal, case, error_weight, f)


def refine_peaks(grid: CaseGrid, nominal: LoopResponse, case: LoopResponse, f2_fn: Callable[[np.ndarray], np.ndarray],
                 change_weight: float, input_weight: float, error_weight: float, n_peaks: int = 12,
                 n_sub: int = 32, rounds: int = 5) -> CaseGrid:
    """``grid`` with the local maxima of ``phi_c`` located between its points added (nested sub-grids).

    The largest ``n_peaks`` local maxima of ``phi_c`` on the grid are each
    bracketed by their neighbours; each round evaluates ``n_sub + 1``
    points across every bracket at once and narrows it to the two sub-grid
    steps around its best point, so ``rounds`` rounds resolve the peak to
    ``(2 / n_sub)^rounds`` of the grid spacing. The best point of each
    bracket joins the grid: its maximum is then the supremum to that
    resolution rather than the best point of the original grid.

    Parameters
    ----------
    grid : CaseGrid
        The case on its grid.
    nominal, case : LoopResponse
        The two loops.
    f2_fn : callable
        ``f_hz -> |F|^2``.
    change_weight, input_weight, error_weight : float
        ``Ws``, ``Wr`` and ``We``.
    n_peaks : int
        Local maxima refined.
    n_sub : int
        Sub-grid intervals per bracket and round.
    rounds : int
        Narrowing rounds.
    """
    f = grid.f_hz
    phi = contraction_factor(grid, f2_fn(f), change_weight, input_weight)
    inner = np.flatnonzero((phi[1:-1] >= phi[:-2]) & (phi[1:-1] >= phi[2:])) + 1
    top = inner[np.argsort(phi[inner])[::-1][:n_peaks]]
    if not top.size:
        return grid
    lo, hi = f[top - 1], f[top + 1]
    best_f, best_phi = f[top], phi[top]
    t = np.linspace(0.0, 1.0, n_sub + 1)
    for _ in range(rounds):
        fx = (lo[:, None] + (hi - lo)[:, None] * t[None, :]).ravel()
        g = _case_at(nominal, case, error_weight, fx)
        px = contraction_factor(g, f2_fn(fx), change_weight, input_weight).reshape(top.size, n_sub + 1)
        k = np.argmax(px, axis=1)
        rows = np.arange(top.size)
        better = px[rows, k] > best_phi
        best_f = np.where(better, fx.reshape(top.size, -1)[rows, k], best_f)
        best_phi = np.maximum(best_phi, px[rows, k])
        step = (hi - lo) / n_sub
        lo, hi = np.maximum(best_f - step, lo), np.minimum(best_f + step, hi)
    extra = _case_at(nominal, case, error_weight, best_f)
    order = np.argsort(np.concatenate([f, best_f]), kind="stable")
    return CaseGrid(f_hz=np.concatenate([f, best_f])[order],
                    mismatch=np.concatenate([grid.mismatch, extra.mismatch])[order],
                    gain=np.concatenate([grid.gain, extra.gain])[order])


def contraction_factor(grid: CaseGrid, f2: np.ndarray, change_weight: float, input_weight: float) -> np.ndarray:
    """``phi_c`` (module doc) on the case's grid, for ``|F|^2 = f2`` there.

    Parameters
    ----------
    grid : CaseGrid
        The case.
    f2 : ndarray
        ``|F|^2`` on ``grid.f_hz``.
    change_weight, input_weight : float
        ``Ws`` and ``Wr`` (on the learnt input).
    """
    return np.abs(grid.mismatch * f2 + change_weight) / (grid.gain * f2 + change_weight + input_weight)


def required_input_weight(grid: CaseGrid, f2: np.ndarray, change_weight: float, bound: float) -> float:
    """Smallest ``Wr >= 0`` with ``phi_c <= bound`` on the grid and in the limit ``|F T_n| -> 0``.

    ``phi_c <= bound`` is ``Wr >= |m f2 + Ws| / bound - g f2 - Ws`` at every
    grid point (``m``, ``g`` of :class:`CaseGrid`) and ``Wr >= Ws (1 - bound) / bound``
    where the learning gain vanishes.

    Parameters
    ----------
    grid : CaseGrid
        The case.
    f2 : ndarray
        ``|F|^2`` on the grid.
    change_weight : float
        ``Ws``.
    bound : float
        Required largest ``phi_c`` (``1 - margin``).
    """
    return input_weight_from_products(grid.mismatch * f2, grid.gain * f2, change_weight, bound)


def input_weight_from_products(mismatch_f2: np.ndarray, gain_f2: np.ndarray, change_weight: float,
                               bound: float) -> float:
    """:func:`required_input_weight` from the grid's ``m |F|^2`` and ``g |F|^2`` (a search that meets one
    filter with many ``Ws`` forms them once).

    Parameters
    ----------
    mismatch_f2 : ndarray of complex
        ``m |F|^2`` on the grid (:attr:`CaseGrid.mismatch` times ``|F|^2``).
    gain_f2 : ndarray
        ``g |F|^2`` (:attr:`CaseGrid.gain` times ``|F|^2``).
    change_weight : float
        ``Ws``.
    bound : float
        Required largest ``phi_c`` (``1 - margin``).
    """
    need = np.abs(mismatch_f2 + change_weight) / bound - gain_f2 - change_weight
    return float(max(0.0, need.max(), change_weight * (1.0 - bound) / bound))


def lifted_contraction(nominal_impulse: np.ndarray, case_impulse: np.ndarray, filter_impulse: np.ndarray | None,
                       error_weight: float, change_weight: float, input_weight: float) -> float:
    """``||T_c||_H`` of a trial of ``n`` samples from lifted (lower-triangular Toeplitz) matrices.

    With ``H = L L'`` (Cholesky), ``||T_c||_H = ||L^{-1} K L^{-T}||_2``,
    ``K = We G' W (G - G_c) + Ws I``.

    Parameters
    ----------
    nominal_impulse, case_impulse : ndarray (n,)
        Impulse responses of ``T_n`` and ``T_c``.
    filter_impulse : ndarray (n,) or None
        Impulse response of ``F`` (``None``: ``F = 1``).
    error_weight, change_weight, input_weight : float
        ``We``, ``Ws``, ``Wr``.
    """
    n = int(np.size(nominal_impulse))
    z = np.zeros(n)
    g = sla.toeplitz(np.asarray(nominal_impulse, float), z)
    gc = sla.toeplitz(np.asarray(case_impulse, float)[:n], z)
    fg = g if filter_impulse is None else sla.toeplitz(np.asarray(filter_impulse, float)[:n], z) @ g
    fgc = gc if filter_impulse is None else sla.toeplitz(np.asarray(filter_impulse, float)[:n], z) @ gc
    h = error_weight * fg.T @ fg + (change_weight + input_weight) * np.eye(n)
    k = error_weight * fg.T @ (fg - fgc) + change_weight * np.eye(n)
    low = np.linalg.cholesky(h)
    m = sla.solve_triangular(low, sla.solve_triangular(low, k.T, lower=True).T, lower=True)
    return float(np.sqrt(max(np.linalg.eigvalsh(m @ m.T)[-1], 0.0)))  # ||M||_2 (cheaper than an SVD)


@dataclass(frozen=True, kw_only=True)
class ContractionCertificate:
    """Contraction of a NOILC law on every plant case (module doc).

    Parameters
    ----------
    passed : bool
        Every stable case has ``max phi_c <= bound`` and (if checked) a lifted norm ``< 1``.
    bound : float
        Required largest ``phi_c`` (``1 - margin``).
    factor : Mapping
        ``{case_id: max_w phi_c(w)}`` on the verification grid.
    worst_f_hz : Mapping
        ``{case_id: frequency of that maximum}`` [Hz].
    lifted : Mapping
        ``{case_id: ||T_c||_H}`` of a short trial (empty if not checked).
    lifted_samples : int
        Trial length of the lifted check (0: none).
    unstable : tuple of str
        Cases whose closed loop is unstable (no learning law converges there; not certified).
    n_freq : int
        Grid points checked over all cases.
    """

    passed: bool
    bound: float
    factor: Mapping[str, float]
    worst_f_hz: Mapping[str, float]
    lifted: Mapping[str, float]
    lifted_samples: int
    unstable: tuple[str, ...]
    n_freq: int

    def __post_init__(self) -> None:
        for name in ("factor", "worst_f_hz", "lifted"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    def case_passed(self, case_id: str) -> bool:
        """Whether one stable case is certified.

        Parameters
        ----------
        case_id : str
            A case of :attr:`factor`.
        """
        return self.factor[case_id] <= self.bound and self.lifted.get(case_id, 0.0) < 1.0

    @property
    def worst_case(self) -> str:
        """The case with the largest factor."""
        return max(self.factor, key=self.factor.get) if self.factor else ""

    def to_dict(self) -> dict:
        """Summary keys."""
        return {"passed": self.passed, "bound": self.bound, "factor": dict(self.factor),
                "worst_f_hz": dict(self.worst_f_hz), "lifted": dict(self.lifted),
                "lifted_samples": self.lifted_samples, "unstable": list(self.unstable), "n_freq": self.n_freq,
                "worst_case": self.worst_case}
