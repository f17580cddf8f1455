"""Upper bounds of the joint DOB search's objective over a structure's whole parameter box (branch and bound).

For a structure (notched candidates, delay, Q family) every notch's response
lies, at every grid point, in the envelope of
:func:`~designer.synthesis.dob.joint.evaluate.notch_range` over its box; the
product of the envelopes puts ``R e^{j m theta} G_s`` in an annular sector,
whose distance from 1 is a pointwise lower bound of ``|Delta_bar|``
(:func:`~designer.synthesis.dob.joint.evaluate.sector_distance`), hence an
upper bound of the largest cutoff by the closed form
(:func:`~designer.synthesis.dob.joint.qfamily.max_tau_cutoff`) and of ``J``.
The bound holds for **every** parameter value in the box. Cutting each
notch's ``x`` range into log intervals and taking the largest bound over
every combination of intervals gives a tighter bound that is still valid.
Only a subset of the live grid points enters (every ``stride``-th point of
each plant plus its resonance peaks): dropping constraints keeps the bound
valid. The phase-lag cost enters with a lower bound of the lag over the box
(the notch envelopes at the phase reference; a notch centred above the
reference always lags there).

With an ``|S_DOB|`` limit (:mod:`~designer.synthesis.dob.joint.sensitivity`),
:meth:`StructureBounds.tightened` lowers a structure's cutoff bound below
the small-gain one by proving, interval by interval of the cutoff, that no
design of the box meets both limits at some point
(:func:`~designer.synthesis.dob.joint.sensitivity.box_cutoff_bound`).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import product

import numpy as np

from designer.synthesis.dob.joint.evaluate import NotchRange, notch_range, sector_distance, subset_grid
from designer.synthesis.dob.joint.evaluator import StructureEvaluator
from designer.synthesis.dob.joint.nlp import F_REF_HZ
from designer.synthesis.dob.joint.qfamily import max_tau_cutoff, q_family
from designer.synthesis.dob.joint.sensitivity import box_cutoff_bound
from designer.synthesis.dob.joint.spec import Structure

__all__ = ["StructureBounds"]


class StructureBounds:
    """Bounds of ``J`` valid over a structure's box, on a subset of the live grid (module doc).

    Parameters
    ----------
    ev : StructureEvaluator
        The search's grid, candidates and box.
    stride : int
        Every ``stride``-th point per plant (plus its resonance peaks) enters the bounds.
    """

    def __init__(self, ev: StructureEvaluator, stride: int) -> None:
        self.ev = ev
        self.idx = self._bound_points(stride)
        self.grid = subset_grid(ev.grid, self.idx, " (bound subset)")
        self._ranges: dict[tuple, NotchRange] = {}
        self._cache: dict[tuple, dict[str, tuple[float, float]]] = {}
        self._lag: dict[tuple, float] = {}
        self._order = np.arange(self.grid.size, dtype=np.int64)
        # envelopes depend on the frequency only: one per distinct frequency of the pooled grid
        self._uth, self._uinv = np.unique(self.grid.theta, return_inverse=True)

    @property
    def unique_theta(self) -> np.ndarray:
        """The distinct digital frequencies of the bound grid [rad/sample] (the envelopes' frequencies)."""
        return self._uth

    @property
    def unique_index(self) -> np.ndarray:
        """Each bound-grid point's index into :attr:`unique_theta`."""
        return self._uinv

    def lag_lower_bound(self, modes: Sequence[int], cap: float | None = None) -> float:
        """Smallest phase lag of ``G_s`` at the phase reference over the box [deg] (module doc).

        Parameters
        ----------
        modes : tuple of int
            Notched candidates.
        cap : float, optional
            Largest ``x`` (default ``x_max``).
        """
        ev = self.ev
        cap = ev.spec.x_max if cap is None else cap
        total = 0.0
        for i in modes:
            key = (i, round(float(cap), 12))
            if key not in self._lag:
                z, x, c = ev.box(i, cap)
                r = notch_range(ev.th_ref, ev.f_mode[i], z, x, c, ev.ts)
                lag = -float(np.degrees(r.ph_hi[0]))
                self._lag[key] = max(lag, 0.0) if ev.f_mode[i] * c[0] > ev.spec.phase_ref_hz else lag
            total += self._lag[key]
        return total

    def _sectors(self, modes: Sequence[int], cap: float, splits: int, part: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Radii and angles (delay 0) of the sectors of ``R G_s`` for each x-interval combination in ``part``."""
        g = self.grid
        lo = np.repeat(np.abs(g.ratio)[None, :], len(part), axis=0)
        hi, plo = lo.copy(), np.repeat(np.angle(g.ratio)[None, :], len(part), axis=0)
        phi = plo.copy()
        for n, i in enumerate(modes):
            e = [self._range(i, cap, splits, j) for j in range(splits)]
            lo *= np.stack([e[j].mag_lo for j in part[:, n]])
            hi *= np.stack([e[j].mag_hi for j in part[:, n]])
            plo += np.stack([e[j].ph_lo for j in part[:, n]])
            phi += np.stack([e[j].ph_hi for j in part[:, n]])
        return lo, hi, plo, phi

    def points(self, stride: int) -> np.ndarray:
        """Every ``stride``-th point of each plant's grid plus its resonance peaks (indices of the live grid).

        Parameters
        ----------
        stride : int
            Point stride.
        """
        return self._bound_points(stride)

    def _bound_points(self, stride: int) -> np.ndarray:
        """Points used by the bounds: every ``stride``-th point of each plant's grid plus its resonance peaks."""
        grid = self.ev.grid
        if stride <= 1:
            return np.arange(grid.size)
        keep = np.zeros(grid.size, bool)
        for a, b in zip(self.ev.seg_start, self.ev.seg_end):
            keep[a:b:stride] = True
            mag = np.abs(grid.ratio[a:b])
            loc = np.flatnonzero((mag[1:-1] >= mag[:-2]) & (mag[1:-1] >= mag[2:])) + 1 + a
            keep[loc] = True
            keep[np.clip(loc - 1, a, b - 1)] = True
            keep[np.clip(loc + 1, a, b - 1)] = True
        return np.flatnonzero(keep)

    def _range(self, i: int, cap: float, splits: int, j: int) -> NotchRange:
        """Envelope of notch ``i`` over the ``j``-th of ``splits`` log intervals of its ``x`` range."""
        key = (i, round(float(cap), 12), splits, j)
        if key not in self._ranges:
            ev = self.ev
            z, x, c = ev.box(i, cap)
            e = np.geomspace(x[0], x[1], splits + 1) if x[1] > x[0] else np.array([x[0], x[1]])
            r = notch_range(self._uth, ev.f_mode[i], z, (e[j], e[j + 1]), c, ev.ts)
            u = self._uinv
            self._ranges[key] = NotchRange(mag_lo=r.mag_lo[u], mag_hi=r.mag_hi[u], ph_lo=r.ph_lo[u],
                                           ph_hi=r.ph_hi[u], samples=r.samples)
        return self._ranges[key]

    def structure_bound(self, modes: Sequence[int], families: Sequence[str], delays: Sequence[int],
                        cap: float | None = None, splits: int = 1, chunk: int = 64) -> tuple[np.ndarray, np.ndarray]:
        """``(J_ub, f_c,ub)``, shape (families, delays), valid for every parameter value in the box (module doc).

        Parameters
        ----------
        modes : tuple of int
            Notched candidates.
        families : sequence of str
            Q families.
        delays : sequence of int
            Delays.
        cap : float, optional
            Largest ``x`` (default ``x_max``).
        splits : int
            Log intervals of each notch's ``x`` range.
        chunk : int
            Interval combinations evaluated at once.
        """
        ev, spec = self.ev, self.ev.spec
        cap = spec.x_max if cap is None else cap
        fams = [q_family(f) for f in families]
        g = self.grid
        combos = (np.array(list(product(range(splits), repeat=len(modes))), int) if modes
                  else np.zeros((1, 0), int))
        best = np.full((len(fams), len(delays)), -np.inf)
        for c0 in range(0, len(combos), chunk):
            part = combos[c0:c0 + chunk]
            lo, hi, plo, phi = self._sectors(modes, cap, splits, part)
            rows = np.vstack([sector_distance(lo, hi, plo + m * g.theta, phi + m * g.theta) for m in delays])
            for a, fam in enumerate(fams):
                ft = max_tau_cutoff(g.w_rad_s, rows, fam, ev.bound, ev.f_max / fam.kappa)
                best[a] = np.maximum(best[a], ft.reshape(len(delays), len(part)).max(axis=1))
        fc = np.array([f.kappa for f in fams])[:, None] * best
        with np.errstate(divide="ignore"):
            j = (np.log(fc / F_REF_HZ) - spec.notch_cost * len(modes)
                 - spec.delay_cost * np.asarray(delays)[None, :] - spec.phase_cost_per_deg * self.lag_lower_bound(
                        modes, cap))
        return j, fc

    def tightened(self, st: Structure, splits: int, f_stop_hz: float, f_top_hz: float, chunk: int = 64
                  ) -> tuple[float, float]:
        """``(J_ub, f_c,ub)`` of one structure under both limits (module doc), from the cutoff ``f_stop_hz`` up.

        A bound at or below ``f_stop_hz`` is returned as ``f_stop_hz`` (the
        scan stops there: the caller's incumbent is not beaten).

        Parameters
        ----------
        st : Structure
            The structure.
        splits : int
            Log intervals of each notch's ``x`` range.
        f_stop_hz : float
            Equivalent cutoff below which the bound need not be resolved [Hz].
        f_top_hz : float
            A valid bound already known (the small-gain one) [Hz]; the scan starts there.
        chunk : int
            Interval combinations whose sectors are built at once.
        """
        ev, spec = self.ev, self.ev.spec
        fam = q_family(st.family)
        g = self.grid
        combos = (np.array(list(product(range(splits), repeat=len(st.modes))), int) if st.modes
                  else np.zeros((1, 0), int))
        stop = f_stop_hz / fam.kappa
        top = f_top_hz / fam.kappa
        best = 0.0
        for c0 in range(0, len(combos), chunk):
            part = combos[c0:c0 + chunk]
            lo, hi, plo, phi = self._sectors(st.modes, spec.x_max, splits, part)
            plo, phi = plo + st.delay * g.theta, phi + st.delay * g.theta
            for r in range(len(part)):
                if ev.sdob is None:
                    f = float(max_tau_cutoff(g.w_rad_s, sector_distance(lo[r], hi[r], plo[r], phi[r]), fam,
                                             ev.bound, top)[0])
                else:
                    f = box_cutoff_bound(g, (lo[r], hi[r], plo[r], phi[r]), st.delay, fam, ev.bound, ev.sdob.s,
                                         top, max(best, stop), self._order)
                best = max(best, f)
                if best >= top:
                    break
        fc = fam.kappa * max(best, stop)
        j = (np.log(fc / F_REF_HZ) - spec.notch_cost * len(st.modes) - spec.delay_cost * st.delay
             - spec.phase_cost_per_deg * self.lag_lower_bound(st.modes))
        return float(j), float(fc)

    def binding_point(self, st: Structure) -> tuple[int, float, float, float]:
        """Where the small-gain bound of ``st`` over its whole box binds: ``(plant, f_hz, f_c,ub, |Delta|_lb)``.

        The point of the bound's grid with the largest ``|Q| |Delta|_lb`` at the bound's cutoff
        (``|Delta|_lb``: the distance from 1 of the point's sector, the lower bound of ``|Delta_bar|``
        over the box).

        Parameters
        ----------
        st : Structure
            The structure.
        """
        ev, g = self.ev, self.grid
        fam = q_family(st.family)
        lo, hi, plo, phi = self._sectors(st.modes, ev.spec.x_max, 1, np.zeros((1, len(st.modes)), int))
        d = sector_distance(lo, hi, plo + st.delay * g.theta, phi + st.delay * g.theta)[0]
        ft = float(max_tau_cutoff(g.w_rad_s, d, fam, ev.bound, ev.f_max / fam.kappa)[0])
        k = int(np.argmax(np.sqrt(fam.mag2((g.w_rad_s / (2 * np.pi * ft)) ** 2)) * d))
        return int(g.plant[k]), float(g.f_hz[k]), fam.kappa * ft, float(d[k])

    def refined(self, st: Structure, splits: int) -> tuple[float, float]:
        """``(J_ub, f_c,ub)`` of one structure with ``splits`` intervals per notch (every family at once, cached)."""
        key = (st.modes, st.delay, splits)
        if key not in self._cache:
            fams = self.ev.spec.q_families
            j, fc = self.structure_bound(st.modes, fams, [st.delay], splits=splits)
            self._cache[key] = {f: (float(j[a, 0]), float(fc[a, 0])) for a, f in enumerate(fams)}
        return self._cache[key][st.family]
