"""Fast, vectorised evaluation for the joint DOB structure search (report eq. 3.9-3.10, 3.19-3.20, 3.22).

The structure search (:mod:`designer.synthesis.dob.joint.search`) evaluates the
small-gain bound (eq. 3.20)

    |Q(f_c, e^{j w_k})| |Delta_bar_k| <= 1 - margin,
    Delta_bar = G_p G_s / (z^-m G_n0) - 1                                  (eq. 3.19)

for many shaping filters ``G_s`` (products of matched notches, eq. 3.22),
delays ``m`` and Q families at once. Everything that does not depend on the
design is computed once per plant set (:class:`DesignGrid`: the grid, the
warped frequencies and the ratio ``R = G_p / G_n0`` with ``G_n0`` the ZOH
double integrator without added delay); a design then costs one complex
product per notch and point (:func:`notch_response`, :func:`delta_abs`); the
largest cutoff of a batch is the closed form of
:func:`~designer.synthesis.dob.joint.qfamily.max_tau_cutoff`.

For the branch and bound, :func:`notch_range` gives the envelope of one
notch's response over its parameter box, :func:`delta_lower_bound` the
pointwise lower bound of ``|Delta_bar|`` it implies (hence an upper bound on
the cutoff) and :func:`delta_upper_bound` the upper bound that drops points no
design of the box can make binding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.lti.frequency import resonance_grid, ss_freqresp
from designer.plants.modal import DiscretePlant
from designer.synthesis.dob.controller import nominal_double_integrator
from designer.synthesis.dob.joint.qfamily import warped_rad_s

__all__ = ["DesignGrid", "design_grid", "log_design_grid", "notch_response", "delta_abs", "NotchRange",
           "notch_range", "delta_lower_bound", "delta_upper_bound", "subset_grid", "sector_distance"]


@dataclass(frozen=True, kw_only=True)
class DesignGrid:
    """Design-independent data of the small-gain bound on a pooled grid (all plants).

    The arrays are read-only, one entry per point.

    Parameters
    ----------
    f_hz : numpy.ndarray
        Grid points [Hz] (each plant's grid, concatenated).
    theta : numpy.ndarray
        ``w Ts`` [rad/sample].
    w_rad_s : numpy.ndarray
        Warped frequencies [rad/s].
    ratio : numpy.ndarray of complex
        ``G_p / G_n0`` (``G_n0`` = ZOH double integrator, no added delay).
    plant : numpy.ndarray of int
        Plant index of each point.
    n_plants : int
        Plants pooled.
    ts_s : float
        Sample time [s].
    label : str
        Grid description.
    """

    f_hz: np.ndarray = field(repr=False)
    theta: np.ndarray = field(repr=False)
    w_rad_s: np.ndarray = field(repr=False)
    ratio: np.ndarray = field(repr=False)
    plant: np.ndarray = field(repr=False)
    n_plants: int
    ts_s: float
    label: str = ""

    def __post_init__(self) -> None:
        for name, dtype in (("f_hz", float), ("theta", float), ("w_rad_s", float), ("ratio", complex),
                            ("plant", int)):
            object.__setattr__(self, name, frozen_array(getattr(self, name), dtype=dtype, ndim=1, name=name))

    @property
    def size(self) -> int:
        """Points (all plants)."""
        return int(self.f_hz.size)

    def starts(self) -> np.ndarray:
        """Index of each plant's first point (the grids are sorted per plant)."""
        return np.concatenate([[0], np.flatnonzero(np.diff(self.plant)) + 1])


def _grid(fs: Sequence[np.ndarray], plants: Sequence[DiscretePlant], k0: float, ts: float, label: str
          ) -> DesignGrid:
    """The pooled :class:`DesignGrid` of ``plants`` on their grids ``fs``."""
    gn0 = nominal_double_integrator(k0, ts, 0)
    f_all, r_all, idx = [], [], []
    for i, (f, p) in enumerate(zip(fs, plants)):
        f_all.append(f)
        r_all.append(ss_freqresp(p.ss, f) / gn0.freqresp(f))
        idx.append(np.full(f.size, i))
    f = np.concatenate(f_all)
    return DesignGrid(f_hz=f, theta=2 * np.pi * f * ts, w_rad_s=warped_rad_s(f, ts), ratio=np.concatenate(r_all),
                      plant=np.concatenate(idx), n_plants=len(plants), ts_s=float(ts), label=label)


def design_grid(plants: Sequence[DiscretePlant], k0: float, ts_s: float, f_min_hz: float = 10.0, n_log: int = 1500,
                per_pole: int = 25, factor: int = 1, extra_roots: ArrayLike = ()) -> DesignGrid:
    """Pooled grid resolving every resonance of every plant (:func:`~designer.lti.frequency.resonance_grid`).

    Parameters
    ----------
    plants : sequence of DiscretePlant
        Plants (``.ss``).
    k0 : float
        Nominal gain ``K0``.
    ts_s : float
        Sample time [s].
    f_min_hz : float
        Lowest grid frequency [Hz].
    n_log, per_pole : int
        Log points and points per lightly damped pole.
    factor : int
        Density multiplier (10 for the verification grid).
    extra_roots : array_like of complex
        Further discrete roots whose neighbourhoods are refined (e.g. the poles
        and zeros of a designed shaping filter).
    """
    nyq = 0.5 / ts_s
    extra = np.atleast_1d(np.asarray(extra_roots, complex))
    fs = [resonance_grid(f_min_hz, nyq * (1 - 1e-5), n_log * factor, np.concatenate([p.ss.poles(), extra]), ts_s,
                         per_pole * factor) for p in plants]
    return _grid(fs, plants, k0, ts_s, f"resonance-resolving grid ({n_log * factor} log points from {f_min_hz:g} Hz "
                                       f"+ {per_pole * factor} per resonance)")


def log_design_grid(plants: Sequence[DiscretePlant], k0: float, ts_s: float, f_min_hz: float = 10.0,
                    f_max_hz: float = 13199.0, n: int = 4000) -> DesignGrid:
    """Plain log grid, the same for every plant (the fixed-structure table: 10 Hz - 13.2 kHz by default).

    Parameters
    ----------
    plants : sequence of DiscretePlant
        Plants.
    k0 : float
        Nominal gain ``K0``.
    ts_s : float
        Sample time [s].
    f_min_hz, f_max_hz : float
        Grid ends [Hz].
    n : int
        Points.
    """
    if not 0 < f_min_hz < f_max_hz < 0.5 / ts_s:
        raise SpecError(f"log grid needs 0 < f_min < f_max < Nyquist, got {f_min_hz}, {f_max_hz}")
    f = np.geomspace(f_min_hz, f_max_hz, int(n))
    return _grid([f] * len(plants), plants, k0, ts_s, f"plain log grid ({n} points, {f_min_hz:g}-{f_max_hz:g} Hz)")


def notch_response(theta: ArrayLike, f0_hz: ArrayLike, zeta: ArrayLike, x: ArrayLike, ts_s: float,
                   trig: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Product of matched discrete notches (eq. 3.22, unit DC gain) on ``theta = w Ts``.

    Parameters
    ----------
    theta : array_like, shape (N,)
        Digital frequencies [rad/sample].
    f0_hz, zeta, x : array_like, shape (C,) or (B, C)
        Centres [Hz], numerator dampings and notch coefficients (``x < 1``).
    ts_s : float
        Sample time [s].
    trig : (numpy.ndarray, numpy.ndarray), optional
        ``(cos theta, sin theta)`` precomputed (speed only).

    Returns
    -------
    numpy.ndarray of complex, shape (B, N)
        ``G_s(e^{j theta})``; equal to the response of
        :func:`designer.synthesis.dob.notch.shaping_filter` (matched).
    """
    th = np.asarray(theta, float)[None, :]
    f0, z, xx = (np.atleast_2d(np.asarray(a, float)) for a in (f0_hz, zeta, x))
    f0, z, xx = np.broadcast_arrays(f0, z, xx)
    out = np.ones((f0.shape[0], th.shape[1]), complex)
    if np.any(xx >= 1) or np.any(z >= 1):
        raise SpecError("notch dampings and coefficients must be < 1 (complex poles and zeros)")
    c, s = (np.cos(th), np.sin(th)) if trig is None else (trig[0][None, :], trig[1][None, :])
    for i in range(f0.shape[1]):
        wt = 2 * np.pi * f0[:, i:i + 1] * ts_s

        def quad(d):
            r = np.exp(-d * wt)
            k = 2 * r * np.cos(wt * np.sqrt(1 - d * d))
            return (1 + r * r) * c - k + 1j * (1 - r * r) * s, 1 - k + r * r

        nz, n1 = quad(z[:, i:i + 1])
        dp, d1 = quad(xx[:, i:i + 1])
        out *= (d1 / n1) * nz / dp
    return out


def delta_abs(grid: DesignGrid, gs: ArrayLike, delay: int) -> np.ndarray:
    """``|Delta_bar| = |R e^{j m theta} G_s - 1|`` (eq. 3.19) for a batch of shaping responses.

    Parameters
    ----------
    grid : DesignGrid
        Grid (``R = G_p / G_n0``).
    gs : array_like of complex, shape (B, N) or (N,)
        ``G_s`` on the grid.
    delay : int
        Added delay ``m``.
    """
    g = np.atleast_2d(gs)
    return np.abs(grid.ratio[None, :] * np.exp(1j * delay * grid.theta)[None, :] * g - 1.0)


@dataclass(frozen=True, kw_only=True)
class NotchRange:
    """Range of one notch's response over its parameter box, at every grid point (for the B&B bound).

    Parameters
    ----------
    mag_lo, mag_hi : numpy.ndarray
        Smallest and largest ``|G_s,i|`` (widened by the safety factor).
    ph_lo, ph_hi : numpy.ndarray
        Smallest and largest phase [rad] (widened by the safety angle).
    samples : int
        Parameter samples evaluated.
    """

    mag_lo: np.ndarray = field(repr=False)
    mag_hi: np.ndarray = field(repr=False)
    ph_lo: np.ndarray = field(repr=False)
    ph_hi: np.ndarray = field(repr=False)
    samples: int = 0

    def __post_init__(self) -> None:
        for name in ("mag_lo", "mag_hi", "ph_lo", "ph_hi"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name=name))


def notch_range(theta: ArrayLike, f_mode_hz: float, zeta_box: tuple[float, float], x_box: tuple[float, float],
                centre_box: tuple[float, float], ts_s: float, n_x: int = 9, n_z: int = 2, n_c: int = 9,
                safety_mag: float = 0.03, safety_deg: float = 3.0, chunk: int = 32) -> NotchRange:
    """Envelope of ``G_s,i(e^{j theta})`` over ``zeta in zeta_box``, ``x in x_box``, ``centre in centre_box``.

    The continuous notch's magnitude and phase are monotone in ``x`` and ``zeta``
    (eq. 3.23: ``|G|^2 = (1 + zeta^2 t^2) / (1 + x^2 t^2)`` and phase
    ``-+(atan x t - atan zeta t)`` with ``t = 2 r / |1 - r^2|``, ``r = w / w_0``);
    the matched discrete notch is not monotone in ``x`` when ``x`` is large (its
    phase between the ends of a wide ``x`` range leaves the corners' envelope), so
    ``x`` is sampled on a log lattice and ``zeta`` at its ends. A free centre is sampled with a step of at most
    half the smallest numerator damping (relative), which resolves the deepest
    dip (its width is ``zeta``; the phase features are ``sqrt(x zeta)`` wide),
    and every extreme is widened by ``safety_mag`` (relative) and
    ``safety_deg`` to cover the sampling.

    Parameters
    ----------
    theta : array_like
        Digital frequencies [rad/sample].
    f_mode_hz : float
        Nominal centre [Hz].
    zeta_box, x_box, centre_box : (float, float)
        Ranges of the numerator damping, the notch coefficient and the centre
        factor (equal ends: fixed).
    ts_s : float
        Sample time [s].
    n_x, n_z, n_c : int
        Samples per range (log spaced; 2: the ends). ``zeta`` at its ends (monotone);
        ``x`` on a lattice (not monotone, see above; the tests check random
        interior points of wide boxes against the envelope); ``n_c`` is a
        minimum, raised to resolve the dips.
    safety_mag, safety_deg : float
        Widening of the envelope.
    chunk : int
        Parameter samples evaluated at once.
    """
    th = np.asarray(theta, float)

    def axis(lo_hi, n, log):
        lo, hi = float(lo_hi[0]), float(lo_hi[1])
        if hi <= lo * (1 + 1e-12):
            return np.array([lo])
        return np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)

    if centre_box[1] > centre_box[0]:
        # resolve the narrowest dip: centre step <= zeta_min / 2 (relative), so no dip falls between samples
        n_c = int(min(2001, max(n_c, np.ceil((centre_box[1] - centre_box[0]) / (0.5 * zeta_box[0])) + 1)))
    zs, xs, cs = axis(zeta_box, n_z, True), axis(x_box, n_x, True), axis(centre_box, n_c, False)
    zz, xx, cc = (a.ravel() for a in np.meshgrid(zs, xs, cs, indexing="ij"))
    keep = xx >= zz
    zz, xx, cc = zz[keep], xx[keep], cc[keep]
    mlo = np.full(th.size, np.inf)
    mhi = np.zeros(th.size)
    plo = np.full(th.size, np.inf)
    phi = np.full(th.size, -np.inf)
    for i in range(0, zz.size, chunk):
        g = notch_response(th, (f_mode_hz * cc[i:i + chunk])[:, None], zz[i:i + chunk, None], xx[i:i + chunk, None],
                           ts_s)
        mg, ph = np.abs(g), np.angle(g)
        mlo = np.minimum(mlo, mg.min(axis=0))
        mhi = np.maximum(mhi, mg.max(axis=0))
        plo = np.minimum(plo, ph.min(axis=0))
        phi = np.maximum(phi, ph.max(axis=0))
    sd = np.radians(safety_deg)
    return NotchRange(mag_lo=mlo * (1 - safety_mag), mag_hi=mhi * (1 + safety_mag), ph_lo=plo - sd, ph_hi=phi + sd,
                      samples=int(zz.size))


def delta_upper_bound(grid: DesignGrid, ranges: Sequence[NotchRange], delays: Sequence[int]) -> np.ndarray:
    """Pointwise upper bound of ``|Delta_bar|`` over the notch envelopes ``ranges`` and every delay in ``delays``.

    The farthest point from 1 of the annular sector of :func:`delta_lower_bound`
    (phase range widened by ``[min m, max m] theta``): a corner, or the outer
    arc at angle ``pi`` when the sector reaches it. A point with
    ``|Delta|_ub <= (1 - margin) / max|Q|`` can never bind (eq. 3.20) and is
    dropped from the search.

    Parameters
    ----------
    grid : DesignGrid
        Grid.
    ranges : sequence of NotchRange
        Envelopes of every candidate notch over its box (each box contains the
        notch switched off, ``x = zeta``).
    delays : sequence of int
        Delays.
    """
    rho = np.abs(grid.ratio)
    lo, hi = rho.copy(), rho.copy()
    base = np.angle(grid.ratio)
    plo = base + min(delays) * grid.theta
    phi = base + max(delays) * grid.theta
    for r in ranges:
        lo, hi = lo * r.mag_lo, hi * r.mag_hi
        plo, phi = plo + r.ph_lo, phi + r.ph_hi
    corners = [np.abs(rr * np.exp(1j * pp) - 1.0) for rr in (lo, hi) for pp in (plo, phi)]
    out = np.maximum.reduce(corners)
    hw = 0.5 * (phi - plo)
    pc = np.angle(np.exp(0.5j * (phi + plo)))
    reach_pi = (hw >= np.pi) | (np.pi - np.abs(pc) <= hw)
    return np.where(reach_pi, np.maximum(out, hi + 1.0), out)


def delta_lower_bound(grid: DesignGrid, ranges: Sequence[NotchRange], delay: int) -> np.ndarray:
    """Pointwise lower bound of ``|Delta_bar|`` over every shaping filter whose notches lie in ``ranges``.

    ``R e^{j m theta} G_s`` lies in the annular sector ``rho in [|R| prod lo, |R| prod hi]``,
    ``psi in arg R + m theta + [sum ph_lo, sum ph_hi]``; the bound is the
    distance from 1 to that sector (0 if it contains 1). Notches not in
    ``ranges`` are off (exactly 1).

    Parameters
    ----------
    grid : DesignGrid
        Grid.
    ranges : sequence of NotchRange
        Envelopes of the notches of the structure.
    delay : int
        Added delay ``m``.
    """
    rho = np.abs(grid.ratio)
    lo, hi = rho.copy(), rho.copy()
    plo = np.angle(grid.ratio) + delay * grid.theta
    phi = plo.copy()
    for r in ranges:
        lo, hi = lo * r.mag_lo, hi * r.mag_hi
        plo, phi = plo + r.ph_lo, phi + r.ph_hi
    return sector_distance(lo, hi, plo, phi)


def sector_distance(lo: ArrayLike, hi: ArrayLike, plo: ArrayLike, phi: ArrayLike) -> np.ndarray:
    """Distance from 1 to the annular sector ``rho in [lo, hi]``, ``psi in [plo, phi]`` (elementwise, broadcast).

    Parameters
    ----------
    lo, hi : array_like
        Radii.
    plo, phi : array_like
        Angles [rad] (``phi - plo >= 2 pi``: the whole annulus).
    """
    lo, hi, plo, phi = np.broadcast_arrays(*(np.asarray(a, float) for a in (lo, hi, plo, phi)))
    radial = np.maximum(np.maximum(lo - 1.0, 1.0 - hi), 0.0)
    hw = 0.5 * (phi - plo)
    pc = np.angle(np.exp(0.5j * (phi + plo)))
    full = (hw >= np.pi) | (np.abs(pc) <= hw)
    rays = []
    for psi in (pc - hw, pc + hw):
        cp = np.cos(psi)
        rs = np.clip(cp, lo, hi)
        rays.append(np.sqrt(np.maximum(1 + rs * rs - 2 * rs * cp, 0.0)))
    return np.where(full, radial, np.minimum(rays[0], rays[1]))


def subset_grid(grid: DesignGrid, idx: ArrayLike, label: str = "") -> DesignGrid:
    """The points ``idx`` of ``grid`` (order kept).

    Parameters
    ----------
    grid : DesignGrid
        Grid.
    idx : array_like of int
        Increasing point indices.
    label : str
        Appended to the grid's label.
    """
    i = np.asarray(idx, int)
    return replace(grid, f_hz=grid.f_hz[i], theta=grid.theta[i], w_rad_s=grid.w_rad_s[i], ratio=grid.ratio[i],
                   plant=grid.plant[i], label=grid.label + label)
