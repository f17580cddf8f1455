"""The per-frequency optimum of the learning bound: the point of an intersection of discs nearest to 1.

At one frequency, with ``x = F T_u,0`` and ``r_i = T_u,i / T_u,0``, every stable case ``i`` asks
``|1 - x r_i| + m |x r_i| <= 1 + s`` (:mod:`designer.synthesis.ilc.bound`); their intersection ``K`` is convex
and contains 0. :func:`disc_optimum` finds the point of ``K`` nearest to 1, vectorised over frequency: the
radial extent of ``K`` along ``e^{j theta}`` is the smallest non-negative root over the cases of a quadratic
(closed form), the distance to 1 is searched over ``theta in [-pi/2, pi/2]`` on a grid and refined by golden
section, and the point found is certified by a lower bound from the cases' tangent half-planes there; where
the two differ, the search is repeated on a denser grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.lti._common import frozen_array

__all__ = ["DiscOptimum", "disc_optimum"]

_GOLDEN = (np.sqrt(5.0) - 1) / 2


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


def disc_optimum(tu: np.ndarray, margin: float, slack: float, *, n_angles: int = 17, n_refine: int = 30,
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
