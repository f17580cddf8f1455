"""Exact evaluation of notch parameters for one structure of the joint DOB search (report eq. 3.19-3.22).

A :class:`StructureEvaluator` holds what does not change while one search
runs: the candidate modes, the parameter box of every notch and the points of
the pooled design grid that some design of the box can make binding (the
others provably cannot, by
:func:`~designer.synthesis.dob.joint.evaluate.delta_upper_bound`, and are
dropped). It evaluates a batch of parameter values of a structure: the
closed-form largest cutoff on the grid (eq. 3.20, exact on the grid), the
objective ``J`` of :mod:`~designer.synthesis.dob.joint.search` and the
phase lag of ``G_s`` at the phase reference.

Parameters are batches of shape ``(B, 3, C)`` over the ``C`` candidates:
row 0 the notch coefficients ``x``, row 1 the numerator dampings ``zeta``,
row 2 the centre factors (centre = factor x the mode's frequency); a
candidate outside the structure is ignored.

With a limit ``s_dob_max_db`` on the DOB's own sensitivity
``|S_DOB| = |1 - Q z^-M| / |1 + Q z^-M Delta_bar|`` (``M = 1 + m``) the
cutoff of a design is the largest one meeting **both** limits at every grid
point: the small-gain closed form if ``|S_DOB|`` holds there, else the
largest value of a fine geometric ladder below it at which both hold
(:func:`~designer.synthesis.dob.joint._kernels.ladder_cutoff`, every value
checked exactly at every point); :meth:`StructureEvaluator.design` refines
it between ladder values by bisection. No point is dropped then (a point
that cannot bind the small-gain bound may bind ``|S_DOB|``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from designer.synthesis.dob.joint.evaluate import (
    DesignGrid,
    delta_upper_bound,
    notch_range,
    notch_response,
    subset_grid,
)
from designer.synthesis.dob.joint.nlp import F_REF_HZ
from designer.synthesis.dob.joint.qfamily import max_tau_cutoff, q_family
from designer.synthesis.dob.joint.sensitivity import LADDER_LOG_RHO, SdobLimit
from designer.synthesis.dob.joint.spec import Candidate, DobJointSpec, JointDesign, Structure
from designer.synthesis.dob.notch import Notch

__all__ = ["StructureEvaluator"]


class StructureEvaluator:
    """Design-independent data of one search and the exact evaluation of parameter batches (module doc).

    Parameters
    ----------
    grid : DesignGrid
        Pooled design grid (:func:`~designer.synthesis.dob.joint.evaluate.design_grid`).
    candidates : sequence of Candidate
        Candidate modes.
    spec : DobJointSpec
        Search settings (margin, costs, box).
    tune_centre, tune_zeta : bool
        Which notch parameters besides ``x_i`` are variables.
    x_start : array_like, optional
        Start ``x_i`` per candidate (e.g. the eq. 3.25 fit); default 0.1.
    label : str
        ``"nominal"`` or ``"robust"``.
    s_dob_max_db : float, optional
        Limit on ``|S_DOB|`` at every grid point [dB] (module doc); none: the small-gain bound alone.
    """

    def __init__(self, grid: DesignGrid, candidates: Sequence[Candidate], spec: DobJointSpec,
                 tune_centre: bool = False, tune_zeta: bool = False, x_start: ArrayLike | None = None,
                 label: str = "nominal", s_dob_max_db: float | None = None) -> None:
        self.cands, self.spec = tuple(candidates), spec
        self.tune_centre, self.tune_zeta = bool(tune_centre), bool(tune_zeta)
        self.label = label
        self.ts = grid.ts_s
        self.f_mode = np.array([c.f_hz for c in self.cands], float)
        self.zeta = np.array([c.zeta for c in self.cands], float)
        xs = np.full(len(self.cands), 0.1) if x_start is None else np.asarray(x_start, float)
        self.x_start = np.clip(xs, self.zeta, spec.x_max)
        self.bound = 1.0 - spec.margin
        self.f_max = spec.cutoff_max_hz or 0.9 * 0.5 / self.ts
        # Points that no design of the box can make binding are dropped (exact: an upper bound of |Delta|).
        self.full_grid = grid
        self.sdob = None if s_dob_max_db is None else SdobLimit(s_dob_max_db)
        if self.sdob is not None:
            live = np.ones(grid.size, bool)
        else:
            envelopes = [notch_range(grid.theta, self.f_mode[i], *self.box(i, spec.x_max), self.ts)
                         for i in range(len(self.cands))]
            g_peak = max(q_family(f).g_peak for f in spec.q_families)
            live = delta_upper_bound(grid, envelopes, spec.delays) > self.bound / np.sqrt(g_peak)
        self.grid = subset_grid(grid, np.flatnonzero(live), " (points that can bind)")
        # the plants of a set share most grid frequencies: G_s is evaluated once per distinct frequency
        self._uth, self._uinv = np.unique(self.grid.theta, return_inverse=True)
        self._utrig = (np.cos(self._uth), np.sin(self._uth))
        self._trig = (np.cos(self.grid.theta), np.sin(self.grid.theta))
        st = self.grid.starts()
        self.seg_start = st
        self.seg_end = np.concatenate([st[1:], [self.grid.size]])
        self.th_ref = np.array([2 * np.pi * spec.phase_ref_hz * self.ts])
        self._sdob_pts: dict[tuple, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def sdob_points(self, delay: int, idx: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``SdobLimit.points`` of the live grid or of its points ``idx`` (kept for reuse).

        Parameters
        ----------
        delay : int
            Added delay ``m``.
        idx : numpy.ndarray of int, optional
            Points (default all).
        """
        key = (delay, None if idx is None else np.asarray(idx).tobytes())
        if key not in self._sdob_pts:
            if len(self._sdob_pts) > 64:  # the point sets of a coordinate search change slowly: keep the recent ones
                self._sdob_pts = {k: v for k, v in self._sdob_pts.items() if k[1] is None}
            sel = slice(None) if idx is None else idx
            self._sdob_pts[key] = self.sdob.points(self.grid, delay, sel)
        return self._sdob_pts[key]

    def box(self, i: int, cap: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """Ranges ``(zeta, x, centre factor)`` of candidate ``i`` with ``x <= cap`` (equal ends: fixed)."""
        z = (self.zeta[i], max(self.zeta[i], min(self.spec.zeta_max, cap))) if self.tune_zeta else (
            self.zeta[i], self.zeta[i])
        x = (self.zeta[i], max(self.zeta[i], cap))
        c = (1 - self.spec.centre_range, 1 + self.spec.centre_range) if self.tune_centre else (1.0, 1.0)
        return z, x, c

    def params(self, x: ArrayLike | None = None, z: ArrayLike | None = None, c: ArrayLike | None = None,
               b: int = 1) -> np.ndarray:
        """Parameter batch ``(B, 3, C)``: rows x, zeta, centre factor (defaults: notches off, nominal centres)."""
        n = len(self.cands)
        p = np.empty((b, 3, n))
        p[:, 0] = self.zeta if x is None else x
        p[:, 1] = self.zeta if z is None else z
        p[:, 2] = 1.0 if c is None else c
        return p

    def response(self, modes: Sequence[int], p: np.ndarray, theta: np.ndarray | None = None,
                 idx: np.ndarray | None = None) -> np.ndarray:
        """``G_s`` of the notches ``modes``, parameters ``p`` (B, 3, C), on the grid (points ``idx``) or ``theta``."""
        if theta is None and idx is None and modes:
            ii = list(modes)
            g = notch_response(self._uth, self.f_mode[ii] * p[:, 2, ii], p[:, 1, ii], p[:, 0, ii], self.ts,
                               self._utrig)
            return g[:, self._uinv]
        if theta is not None:
            th, trig = theta, None
        elif idx is None:
            th, trig = self.grid.theta, self._trig
        else:
            th, trig = self.grid.theta[idx], (self._trig[0][idx], self._trig[1][idx])
        ii = list(modes)
        if not ii:
            return np.ones((p.shape[0], th.size), complex)
        return notch_response(th, self.f_mode[ii] * p[:, 2, ii], p[:, 1, ii], p[:, 0, ii], self.ts, trig)

    def _objective(self, st: Structure, fc: np.ndarray, lag: np.ndarray) -> np.ndarray:
        """``J`` of equivalent cutoffs ``fc`` [Hz] with phase lags ``lag`` [deg] (module doc of the search)."""
        with np.errstate(divide="ignore"):
            return (np.log(fc / F_REF_HZ) - self.spec.notch_cost * len(st.modes) - self.spec.delay_cost * st.delay
                    - self.spec.phase_cost_per_deg * lag)

    def evaluate(self, st: Structure, p: np.ndarray, idx: np.ndarray | None = None, best_only: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Exact grid cutoff and objective of a batch: ``(f_tau [Hz], q_cutoff [Hz], J, lag [deg], |Delta|)``.

        With ``idx`` only those points enter (an optimistic value: fewer constraints). With
        ``best_only`` (and an ``|S_DOB|`` limit) only the best design of the batch is needed: the
        designs are taken in decreasing small-gain ``J`` (an upper bound of their ``J``), a design
        whose bound is below the best ``J`` found is skipped, and the cutoff ladder of the others
        stops at the cutoff that would tie it; a skipped design reads ``f_tau = 0``, ``J = -inf``.
        The best design (the first of equal ones) and its values are those of the full evaluation.
        """
        fam = q_family(st.family)
        g = self.grid
        gs = self.response(st.modes, p, idx=idx)
        sel = slice(None) if idx is None else idx
        dc = (g.ratio[sel] * np.exp(1j * st.delay * g.theta[sel]))[None, :] * gs - 1.0
        d = np.abs(dc)
        ft = max_tau_cutoff(g.w_rad_s[sel], d, fam, self.bound, self.f_max / fam.kappa)
        lag = -np.degrees(np.angle(self.response(st.modes, p, self.th_ref)[:, 0]))
        if self.sdob is not None:
            pts = self.sdob_points(st.delay, idx)
            if best_only and ft.size > 1:
                ft = self._best_cutoffs(st, pts, dc, fam, ft, lag)
            else:
                ft = np.array([self.sdob.cutoff(pts, row, fam, self.bound, f)[0] if f > 0 else 0.0
                               for row, f in zip(dc, ft)])
        fc = fam.kappa * ft
        return ft, fc, self._objective(st, fc, lag), lag, d

    def evaluate_set(self, structures: Sequence[Structure], p: np.ndarray, idx: np.ndarray | None = None
                     ) -> list[np.ndarray]:
        """``J`` of one batch ``p`` for several structures of the same notches (as :meth:`evaluate`, per structure).

        The shaping response and the phase lag are computed once for the notch set.

        Parameters
        ----------
        structures : sequence of Structure
            Structures sharing their notched modes.
        p : numpy.ndarray
            Parameter batch (B, 3, C).
        idx : numpy.ndarray of int, optional
            Points (default all).
        """
        if not structures:
            return []
        modes = structures[0].modes
        if any(tuple(st.modes) != tuple(modes) for st in structures):
            raise ValueError("evaluate_set: the structures must share their notched modes")
        g = self.grid
        gs = self.response(modes, p, idx=idx)
        sel = slice(None) if idx is None else idx
        lag = -np.degrees(np.angle(self.response(modes, p, self.th_ref)[:, 0]))
        rot = {m: (g.ratio[sel] * np.exp(1j * m * g.theta[sel]))[None, :] * gs - 1.0
               for m in dict.fromkeys(st.delay for st in structures)}
        out = []
        for st in structures:
            fam = q_family(st.family)
            dc = rot[st.delay]
            ft = max_tau_cutoff(g.w_rad_s[sel], np.abs(dc), fam, self.bound, self.f_max / fam.kappa)
            if self.sdob is not None:
                pts = self.sdob_points(st.delay, idx)
                ft = np.array([self.sdob.cutoff(pts, row, fam, self.bound, f)[0] if f > 0 else 0.0
                               for row, f in zip(dc, ft)])
            out.append(self._objective(st, fam.kappa * ft, lag))
        return out

    def _best_cutoffs(self, st: Structure, pts: tuple[np.ndarray, np.ndarray, np.ndarray], dc: np.ndarray, fam,
                      ft_sg: np.ndarray, lag: np.ndarray) -> np.ndarray:
        """Cutoffs under both limits of the designs that can be the batch's best (``evaluate(best_only=True)``)."""
        j_ub = self._objective(st, fam.kappa * ft_sg, lag)
        out = np.zeros(ft_sg.size)
        j_best = -np.inf
        for r in sorted(range(ft_sg.size), key=lambda i: (-j_ub[i], i)):
            if ft_sg[r] <= 0 or j_ub[r] < j_best:
                continue
            # the tau-cutoff at which this design would tie the best so far (the ladder need not go lower),
            # less a rounding allowance so that a design equal to the best is still evaluated
            floor = None
            if np.isfinite(j_best):
                floor = ft_sg[r] * np.exp(j_best - j_ub[r]) * (1 - 1e-12)
            f, _ = self.sdob.cutoff(pts, dc[r], fam, self.bound, ft_sg[r], f_min=floor)
            if f <= 0:
                continue
            out[r] = f
            j_best = max(j_best, float(self._objective(st, np.array([fam.kappa * f]), lag[r:r + 1])[0]))
        return out

    def delta(self, st: Structure, p: np.ndarray) -> np.ndarray:
        """Complex ``Delta_bar`` (eq. 3.19) of one design ``p`` (3, C) on the grid."""
        g = self.grid
        return (g.ratio * np.exp(1j * st.delay * g.theta)) * self.response(st.modes, p[None])[0] - 1.0

    def violation(self, st: Structure, p: np.ndarray, f_taus: Sequence[float]) -> np.ndarray:
        """``max over f_taus of ln(|Q Delta|^2 / bound^2)`` at every grid point (positive: violated).

        With an ``|S_DOB|`` limit, also ``ln(|S_DOB|^2 / s^2)``.
        """
        fam = q_family(st.family)
        dc = self.delta(st, p)
        ld = np.log(np.abs(dc) ** 2 + 1e-12)
        hs = [np.log(fam.mag2((self.grid.w_rad_s / (2 * np.pi * f)) ** 2)) + ld for f in f_taus]
        h = np.max(hs, axis=0) - 2 * np.log(self.bound)
        if self.sdob is not None:
            pts = self.sdob_points(st.delay)
            hv = [2 * np.log(self.sdob.abs(pts, dc, fam, f) + 1e-300) for f in f_taus]
            h = np.maximum(h, np.max(hv, axis=0) - 2 * np.log(self.sdob.s))
        return h

    def peaks(self, h: np.ndarray, positive: bool = False, spread: int = 2, floor: float = -np.inf) -> np.ndarray:
        """Local maxima of ``h`` per plant (and ``spread`` neighbours); only ``h > 0`` if ``positive``, else ``> floor``."""
        left = np.r_[-np.inf, h[:-1]]
        right = np.r_[h[1:], -np.inf]
        left[self.seg_start] = -np.inf
        right[self.seg_end - 1] = -np.inf
        loc = np.flatnonzero((h >= left) & (h >= right) & ((h > 0) if positive else (h > floor)))
        out = np.concatenate([loc + d for d in range(-spread, spread + 1)])
        return np.unique(np.clip(out, 0, h.size - 1))

    def design(self, st: Structure, p: np.ndarray, label: str, method: str, status: str = "-", iters: int = 0,
               rounds: int = 0, nws: int = 0) -> JointDesign:
        """The :class:`~designer.synthesis.dob.joint.spec.JointDesign` of parameters ``p`` on the full live grid.

        Under an ``|S_DOB|`` limit the ladder cutoff is refined by bisection
        up to the next ladder value (or the small-gain cutoff), keeping a
        value at which both limits hold at every point.
        """
        pp = p if p.ndim == 2 else p[0]
        ft, fc, j, lag, d = self.evaluate(st, pp[None])
        fam = q_family(st.family)
        f_tau, binding = float(ft[0]), "small-gain"
        s_peak = float("nan")
        if self.sdob is not None and f_tau > 0:
            dc = self.delta(st, pp)
            pts = self.sdob_points(st.delay)
            f_sg = float(max_tau_cutoff(self.grid.w_rad_s, np.abs(dc)[None], fam, self.bound,
                                        self.f_max / fam.kappa)[0])
            if f_tau < f_sg:
                binding = "S_DOB"
                f_tau = self.sdob.refine(pts, dc, fam, self.bound, f_tau, min(f_sg, f_tau * np.exp(LADDER_LOG_RHO)))
            s_peak = float(20 * np.log10(np.max(self.sdob.abs(pts, dc, fam, f_tau))))
        if f_tau != float(ft[0]):
            fc = np.array([fam.kappa * f_tau])
            j = j + np.log(f_tau / ft[0])
        u = (self.grid.w_rad_s / (2 * np.pi * f_tau)) ** 2 if f_tau > 0 else np.zeros(self.grid.size)
        qd = np.sqrt(fam.mag2(u)) * d[0]
        k = int(np.argmax(qd))
        notches = tuple(Notch(float(self.f_mode[i] * pp[2, i]), float(pp[1, i]), float(pp[0, i])) for i in st.modes)
        return JointDesign(label=label, structure=st, notches=notches, family=st.family, delay_steps=st.delay,
                           tau_cutoff_hz=f_tau, q_cutoff_hz=float(fc[0]), objective=float(j[0]),
                           phase_lag_deg=float(lag[0]), binding_f_hz=float(self.grid.f_hz[k]),
                           design_peak=float(qd[k]), n_plants=self.grid.n_plants, method=method,
                           solver_status=status, iterations=iters, exchange_rounds=rounds, working_points=nws,
                           binding=binding, s_dob_peak_db=s_peak)
