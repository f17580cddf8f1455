"""Branch and bound in a structure's continuous parameters: prove that no design reaches a cutoff.

For a structure (notched candidates, delay, Q family) and a target
tau-cutoff ``f_t``, :meth:`BoxRefuter.refute` proves that no point of the
parameter box (every notch's centre factor, numerator damping ``zeta`` and
coefficient ``x``) meets both limits

    |Q Delta_bar_p| <= 1 - margin,   |S_DOB,p| <= s_max          (every plant p, every point of the bound grid)

at any cutoff ``>= f_t``. A sub-box is refuted when, with the envelopes of
its own notch ranges (:func:`~designer.synthesis.dob.joint._bb_kernels.notch_envelope`,
cached per notch and sub-range: the structures of one notch share them),
some point proves infeasibility over the whole cutoff range at once by the
small gain (``|Q|^2`` is unimodal in ``u = (W tau)^2``, so its smallest value
over ``[f_t, f_top]`` is at an end: no monotonicity in the cutoff is needed,
and none holds, ``|Q|`` falls back to 1 above its peak) or, interval by
interval of the cutoff, by the small gain or the ``|S_DOB|`` proof
(:func:`~designer.synthesis.dob.joint._bb_kernels.leaf_top`). A sub-box
not refuted is split in two: the notch with the widest envelope at the
point nearest to the small-gain limit, along the parameter whose halves
narrow that envelope most on average (``x`` and ``zeta`` in log, the centre
linearly); the halves start their scan at the parent's highest interval not
refuted (a valid bound: each half is inside the parent). Best first: the
open sub-box of the highest bound is split next, so the structure's bound
(the highest over its open sub-boxes) falls as the budget of leaves is
spent; when it is spent the structure stays open with its sub-box and bound
on record. Dropping grid points keeps every proof valid (they are a subset
of the points every certificate checks), and a sub-box with ``x < zeta``
everywhere holds no design.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from designer.lti._common import frozen_array
from designer.synthesis.dob.joint.bounds import StructureBounds
from designer.synthesis.dob.joint.qfamily import q_family
from designer.synthesis.dob.joint.sensitivity import BOUND_LOG_RHO, family_coefficients
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import Structure

__all__ = ["Refutation", "BoxRefuter", "structure_items"]

_N_CENTRE_MAX = 4096  # centre samples per (zeta, x) lattice point and frequency, at most


@dataclass(frozen=True, kw_only=True)
class Refutation:
    """Result of :meth:`BoxRefuter.refute` for one structure and target.

    Parameters
    ----------
    structure : Structure
        The structure.
    target_hz : float
        Equivalent cutoff asked for [Hz].
    refuted : bool
        No design of the box meets both limits at an equivalent cutoff ``>= target_hz``.
    leaves : int
        Sub-boxes evaluated.
    by_small_gain, by_sdob : int
        Leaves refuted by the small gain alone, and with ``|S_DOB|`` proofs.
    bound_hz : float
        Valid upper bound of the equivalent cutoff over the sub-boxes left open
        (``target_hz`` when refuted: no cutoff at or above it).
    open_box : numpy.ndarray or None
        The sub-box left open with the highest bound, shape (notches, 3, 2): rows
        ``x``, ``zeta``, centre factor, columns low and high ends.
    refuted_boxes : tuple of numpy.ndarray
        The refuted leaves (only when asked for: the validity tests sample them).
    """

    structure: Structure
    target_hz: float
    refuted: bool
    leaves: int
    by_small_gain: int
    by_sdob: int
    bound_hz: float
    open_box: np.ndarray | None = field(default=None, repr=False)
    refuted_boxes: tuple[np.ndarray, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if self.open_box is not None:
            object.__setattr__(self, "open_box", frozen_array(self.open_box, name="open_box"))

    @property
    def binding(self) -> str:
        """The limit of the refutation: ``"S_DOB"`` if any leaf needed its proof, else ``"small-gain"``."""
        return "S_DOB" if self.by_sdob else "small-gain"


class BoxRefuter:
    """Branch and bound over sub-boxes of a structure's parameters on the points of its bounds (module doc).

    Parameters
    ----------
    bounds : StructureBounds
        The bounds of the search (grid subset, evaluator, box).
    s_max_db : float or None
        ``|S_DOB|`` limit [dB] of the proof (``None``: the small gain only).
    band_hz : (float, float), optional
        Prove on the points of the bound grid in this band only (a subset: every proof stays valid); the
        notches far from the band have narrow envelopes there, so the splits go to those near it.
    """

    def __init__(self, bounds: StructureBounds, s_max_db: float | None,
                 band_hz: tuple[float, float] | None = None) -> None:
        ev, g = bounds.ev, bounds.grid
        self.ev = ev
        self.in_band = (np.ones(g.size, bool) if band_hz is None
                        else (g.f_hz >= float(band_hz[0])) & (g.f_hz <= float(band_hz[1])))
        if not np.any(self.in_band):
            raise ValueError(f"BoxRefuter: no point of the bound grid in the band {band_hz} Hz")
        self.s = 0.0 if s_max_db is None else float(10.0 ** (s_max_db / 20.0))
        self.uth = np.ascontiguousarray(bounds.unique_theta, float)
        self.uidx = np.ascontiguousarray(bounds.unique_index, np.int64)
        self.wn = np.ascontiguousarray(g.w_rad_s / (2 * np.pi))
        self.theta = np.ascontiguousarray(g.theta, float)
        self.r_abs = np.ascontiguousarray(np.abs(g.ratio))
        self.r_arg = np.ascontiguousarray(np.angle(g.ratio))
        self.order = np.arange(g.size, dtype=np.int64)
        self._env: dict[tuple, tuple[np.ndarray, ...]] = {}

    def root_box(self, modes: Sequence[int]) -> np.ndarray:
        """The whole box of the notches ``modes``: shape (notches, 3, 2), rows ``x``, ``zeta``, centre factor.

        Parameters
        ----------
        modes : tuple of int
            Notched candidates.
        """
        out = np.empty((len(modes), 3, 2))
        for n, i in enumerate(modes):
            z, x, c = self.ev.box(i, self.ev.spec.x_max)
            out[n] = [x, z, c]
        return out

    def envelope(self, i: int, row: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(mag_lo, mag_hi, ph_lo, ph_hi)`` of candidate ``i`` over its sub-box ``row`` (3, 2) (cached).

        Parameters
        ----------
        i : int
            Candidate.
        row : numpy.ndarray, shape (3, 2)
            Ranges of ``x``, ``zeta`` and the centre factor.
        """
        from designer.synthesis.dob.joint import _bb_kernels as bk

        key = (i, *np.round(row.ravel(), 15).tolist())
        if key not in self._env:
            (xl, xh), (zl, zh), (cl, ch) = row
            self._env[key] = bk.notch_envelope(self.uth, float(self.ev.f_mode[i]), float(self.ev.ts), zl, zh, xl, xh,
                                               cl, ch, _N_CENTRE_MAX)
        return self._env[key]

    def points(self, st: Structure, box: np.ndarray, thin: int = 8) -> tuple[np.ndarray, ...]:
        """The points of the proofs of ``st`` over ``box``: ``(wn, mt, |R|, arg R + m theta, uidx, order)``.

        A point whose ``|Delta_bar|`` can stay below ``(1 - margin) / max|Q|`` over the whole box never
        proves small-gain infeasibility; of these only every ``thin``-th is kept (for the ``|S_DOB|``
        proof). Any subset keeps the proofs valid.

        Parameters
        ----------
        st : Structure
            The structure.
        box : numpy.ndarray, shape (notches, 3, 2)
            The box of its parameters.
        thin : int
            Keep every ``thin``-th of the other points.
        """
        env = [self.envelope(i, box[n]) for n, i in enumerate(st.modes)]
        u = self.uidx
        lo, hi = self.r_abs.copy(), self.r_abs.copy()
        plo = self.r_arg + st.delay * self.theta
        phi = plo.copy()
        for m_lo, m_hi, p_lo, p_hi in env:
            lo, hi, plo, phi = lo * m_lo[u], hi * m_hi[u], plo + p_lo[u], phi + p_hi[u]
        hw, pc = 0.5 * (phi - plo), np.angle(np.exp(0.5j * (phi + plo)))
        cmin = np.where((hw >= np.pi) | (np.pi - np.abs(pc) <= hw), -1.0, np.minimum(np.cos(plo), np.cos(phi)))
        far = np.sqrt(np.maximum(np.maximum(lo * lo, hi * hi) + 1 - 2 * np.where(cmin < 0, hi, lo) * cmin, 0.0))
        fam = q_family(st.family)
        keep = np.sqrt(fam.g_peak) * far > self.ev.bound * (1 - 1e-9)
        keep[::thin] = True
        k = np.flatnonzero(keep & self.in_band)
        return (self.wn[k], np.ascontiguousarray((1 + st.delay) * self.theta[k]), self.r_abs[k],
                np.ascontiguousarray(self.r_arg[k] + st.delay * self.theta[k]), self.uidx[k],
                np.arange(k.size, dtype=np.int64))

    def ladder(self, st: Structure, pts: tuple[np.ndarray, ...], f_t: float, top: float
               ) -> tuple[np.ndarray, np.ndarray]:
        """Cutoffs ``f_t rho^j`` up to ``top`` or beyond, and ``|Q|`` at every point for each: ``(ladder, qtab)``.

        Parameters
        ----------
        st : Structure
            The structure (its family).
        pts : tuple of numpy.ndarray
            :meth:`points`.
        f_t, top : float
            Target and top tau-cutoffs [Hz].
        """
        fam = q_family(st.family)
        n = max(1, int(np.ceil(np.log(top / f_t) / BOUND_LOG_RHO - 1e-9)))
        lad = f_t * np.exp(BOUND_LOG_RHO * np.arange(n + 1))
        q = np.sqrt(fam.mag2((pts[0][None, :] / lad[:, None]) ** 2))
        return lad, np.ascontiguousarray(q)

    def evaluate(self, st: Structure, box: np.ndarray, j_top: int, pts: tuple[np.ndarray, ...],
                 lad: tuple[np.ndarray, np.ndarray]) -> tuple[int, int, int]:
        """``(j, kind, point)`` of a sub-box over the ladder's cutoffs up to ``j_top`` (``leaf_top``).

        Parameters
        ----------
        st : Structure
            The structure.
        box : numpy.ndarray, shape (notches, 3, 2)
            The sub-box.
        j_top : int
            Index of the top cutoff in the ladder.
        pts : tuple of numpy.ndarray
            :meth:`points` (``point`` indexes them).
        lad : (numpy.ndarray, numpy.ndarray)
            :meth:`ladder`.
        """
        from designer.synthesis.dob.joint import _bb_kernels as bk

        fam = q_family(st.family)
        num, den = family_coefficients(fam)
        env = [self.envelope(i, box[n]) for n, i in enumerate(st.modes)]
        nu = self.uth.size
        e = [np.ascontiguousarray(np.stack([v[j] for v in env])) if env else np.zeros((0, nu)) for j in range(4)]
        j, kind, k = bk.leaf_top(*pts[:5], *e, num, den, fam.u_peak, fam.g_peak, float(self.ev.bound), self.s,
                                 lad[0], lad[1], int(j_top), pts[5])
        return int(j), int(kind), int(k)

    def _width(self, i: int, row: np.ndarray, u: int) -> float:
        """``ln(mag_hi / mag_lo) + (ph_hi - ph_lo)`` of candidate ``i`` over ``row`` at the frequency ``u``."""
        from designer.synthesis.dob.joint import _bb_kernels as bk

        key = (i, *np.round(row.ravel(), 15).tolist())
        if key in self._env:
            m_lo, m_hi, p_lo, p_hi = (float(a[u]) for a in self._env[key])
        else:
            (xl, xh), (zl, zh), (cl, ch) = row
            m_lo, m_hi, p_lo, p_hi = (float(a[0]) for a in bk.notch_envelope(
                self.uth[u:u + 1], float(self.ev.f_mode[i]), float(self.ev.ts), zl, zh, xl, xh, cl, ch, _N_CENTRE_MAX))
        return float(np.log(m_hi / m_lo) + (p_hi - p_lo))

    def split(self, st: Structure, box: np.ndarray, point: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The two halves of ``box`` (module doc: the widest notch at ``point``, the parameter narrowing it most).

        Parameters
        ----------
        st : Structure
            The structure.
        box : numpy.ndarray, shape (notches, 3, 2)
            The sub-box.
        point : int
            Frequency (index of the envelopes) where the box is nearest to the small-gain limit.

        Returns
        -------
        (numpy.ndarray, numpy.ndarray) or None
            The halves; ``None`` if no parameter has a range left (a point of the box).
        """
        u = int(point)
        widths = [self._width(i, box[n], u) for n, i in enumerate(st.modes)]
        best = None
        for n in np.argsort(widths)[::-1]:
            for p in range(3):
                lo, hi = box[n, p]
                if hi <= lo * (1 + 1e-9):
                    continue
                mid = np.sqrt(lo * hi) if p < 2 else 0.5 * (lo + hi)
                a, b = box.copy(), box.copy()
                a[n, p, 1], b[n, p, 0] = mid, mid
                i = st.modes[n]
                w = 0.5 * ((self._width(i, a[n], u) if a[n, 0, 1] >= a[n, 1, 0] else 0.0)
                           + (self._width(i, b[n], u) if b[n, 0, 1] >= b[n, 1, 0] else 0.0))
                rel = np.log(hi / lo) if p < 2 else (hi - lo) / box[n, 1, 0]
                key = (w, -rel)
                if best is None or key < best[0]:
                    best = (key, a, b)
            if best is not None and best[0][0] < widths[n] * (1 - 1e-6):
                break
        return None if best is None else (best[1], best[2])

    def refute(self, st: Structure, target_hz: float, top_hz: float, max_leaves: int = 2000,
               keep_leaves: bool = False, box: np.ndarray | None = None) -> Refutation:
        """Prove that no design of ``st`` reaches the equivalent cutoff ``target_hz`` (module doc).

        Parameters
        ----------
        st : Structure
            The structure.
        target_hz : float
            Equivalent cutoff [Hz].
        top_hz : float
            A valid upper bound of the structure's equivalent cutoff [Hz] (its small-gain bound).
        max_leaves : int
            Budget of sub-boxes.
        keep_leaves : bool
            Keep the refuted sub-boxes (for the validity tests).
        box : numpy.ndarray, optional
            Start from this sub-box (default: the whole box).
        """
        return self.refute_all([(st, top_hz)], target_hz, max_leaves, keep_leaves, box)[0]

    def refute_all(self, jobs: Sequence[tuple[Structure, float]], target_hz: float, max_leaves: int,
                   keep_leaves: bool = False, box: np.ndarray | None = None) -> list[Refutation]:
        """:meth:`refute` for several structures at once, best first across them within one budget of leaves.

        The open sub-box of the highest equivalent-cutoff bound over all the structures is split next, so the
        largest bound of the set falls as fast as the budget allows.

        Parameters
        ----------
        jobs : sequence of (Structure, float)
            Each structure with a valid upper bound of its equivalent cutoff [Hz].
        target_hz : float
            Equivalent cutoff [Hz].
        max_leaves : int
            Budget of sub-boxes over all the structures (each root counts one).
        keep_leaves : bool
            Keep the refuted sub-boxes.
        box : numpy.ndarray, optional
            Start every structure from this sub-box (default: its whole box).
        """
        heap: list[tuple[float, int, int, int, np.ndarray, int]] = []  # (-bound, order, job, j, sub-box, freq)
        runs = []
        for n, (st, top_hz) in enumerate(jobs):
            kappa = q_family(st.family).kappa
            root = self.root_box(st.modes) if box is None else np.array(box, float)
            pts = self.points(st, root)
            runs.append({"st": st, "kappa": kappa, "pts": pts, "lad": self.ladder(st, pts, target_hz / kappa,
                                                                                  top_hz / kappa),
                         "leaves": 0, 1: 0, 2: 0, "kept": [], "root": root})
        seq = [0]

        def visit(n: int, b: np.ndarray, j_top: int) -> None:
            r = runs[n]
            if any(row[0, 1] < row[1, 0] for row in b):  # x < zeta everywhere: no design
                return
            j, kind, k = self.evaluate(r["st"], b, j_top, r["pts"], r["lad"])
            r["leaves"] += 1
            if j < 0:
                r[kind] += 1
                if keep_leaves:
                    r["kept"].append(b)
                return
            seq[0] += 1
            heapq.heappush(heap, (-r["kappa"] * r["lad"][0][j], seq[0], n, j, b, int(r["pts"][4][k])))

        for n, r in enumerate(runs):
            visit(n, r["root"], r["lad"][0].size - 1)
        parked = []  # sub-boxes that cannot be split (a point of the box): open with their bound
        while heap and sum(r["leaves"] for r in runs) < max_leaves:
            item = heapq.heappop(heap)
            n, j, b, u = item[2:]
            halves = self.split(runs[n]["st"], b, u) if runs[n]["st"].modes else None
            if halves is None:
                parked.append(item)
                continue
            for h in halves:
                visit(n, h, j)
        return [self._result(n, r, heap + parked, target_hz) for n, r in enumerate(runs)]

    @staticmethod
    def _result(n: int, r: dict, heap: list, target_hz: float) -> Refutation:
        """The :class:`Refutation` of job ``n`` from its counts and the open sub-boxes left in ``heap``."""
        mine = [it for it in heap if it[2] == n]
        done = dict(structure=r["st"], target_hz=float(target_hz), leaves=r["leaves"], by_small_gain=r[1],
                    by_sdob=r[2], refuted_boxes=tuple(r["kept"]))
        if not mine:
            return Refutation(refuted=True, bound_hz=float(target_hz), **done)
        top = min(mine)
        return Refutation(refuted=False, bound_hz=float(-top[0]), open_box=top[4], **done)


def structure_items(problem: StructureProblem) -> list[tuple[float, float, Structure]]:
    """Every structure with its small-gain bound ``(J_ub, f_c,ub, structure)``, in a fixed order.

    Parameters
    ----------
    problem : StructureProblem
        The search (its candidates, families, delays and bounds).
    """
    sp, n = problem.spec, len(problem.cands)
    out = []
    for k in range(min(sp.max_notches, n) + 1):
        for modes in combinations(range(n), k):
            jub, fub = problem.bounds.structure_bound(modes, sp.q_families, sp.delays)
            out += [(float(jub[a, i]), float(fub[a, i]), Structure(modes, m, fam))
                    for a, fam in enumerate(sp.q_families) for i, m in enumerate(sp.delays)]
    return out
