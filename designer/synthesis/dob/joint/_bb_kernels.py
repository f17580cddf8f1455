"""numba kernels of the branch and bound in the notch parameters (:mod:`~designer.synthesis.dob.joint.refute`).

* :func:`notch_envelope`: the range of one matched discrete notch (eq. 3.22,
  as :func:`designer.synthesis.dob.joint.evaluate.notch_response`) over a
  sub-box ``zeta in [zl, zh]``, ``x in [xl, xh]`` (``x >= zeta``), centre
  factor in ``[cl, ch]``, at every frequency. Magnitude and phase of the
  continuous notch are monotone in ``x`` and ``zeta`` (eq. 3.23), but the
  matched discrete one strays from that at large ``x``, so both are sampled
  on log lattices (and the diagonal ``x = zeta``, the identity, is added
  when the box holds it); the centre is sampled with a relative
  step of a quarter of ``distance + zeta_lo`` (the distance of the frequency
  from the centre range: the notch's features are ``zeta`` wide at the dip
  and widen away from it), and each extreme is widened by the larger change
  to its neighbouring samples (four times the excess of a quadratic extremum
  between samples) plus a small floor.
* :func:`leaf_top`: for a sub-box of a structure (its notches' envelopes
  multiplied into an annular sector of ``X = R e^{j m theta} G_s`` per
  point), whether any cutoff in ``[f_stop, f_top]`` can meet both limits:
  first the small-gain proof over the whole range at once (``|Q|^2`` is
  unimodal in ``u``, so its minimum over a cutoff range is at an end), then
  the intervals of a geometric ladder of cutoffs from the top down, as in
  :func:`designer.synthesis.dob.joint._kernels.box_top`, with the
  ``|S_DOB|`` proof; ``|Q|`` at the ladder's cutoffs is tabulated once per
  structure.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from designer.synthesis.dob.joint._kernels import _near, _sdob_proof

__all__ = ["notch_envelope", "leaf_top"]

_FLOOR_LOG = 1e-3   # floor widening of ln|G| (0.1 %)
_FLOOR_RAD = 1e-3   # floor widening of arg G [rad]


@njit(cache=True, nogil=True)
def _notch(c, s, wt, z, x):
    r = math.exp(-z * wt)
    k = 2.0 * r * math.cos(wt * math.sqrt(1.0 - z * z))
    nz = complex((1.0 + r * r) * c - k, (1.0 - r * r) * s)
    n1 = 1.0 - k + r * r
    r = math.exp(-x * wt)
    k = 2.0 * r * math.cos(wt * math.sqrt(1.0 - x * x))
    dp = complex((1.0 + r * r) * c - k, (1.0 - r * r) * s)
    d1 = 1.0 - k + r * r
    return (d1 / n1) * nz / dp


@njit(cache=True, nogil=True)
def _centre_range(cth, sth, wt0, z, x, cl, ch, n, lm, ph):  # pragma: no cover
    """``(ln|G| lo, hi, arg G lo, hi)`` over ``n`` centre samples, each extreme widened (module doc)."""
    for i in range(n):
        c = cl + (ch - cl) * i / (n - 1) if n > 1 else cl
        g = _notch(cth, sth, wt0 * c, z, x)
        lm[i] = math.log(abs(g))
        ph[i] = math.atan2(g.imag, g.real)
    m_lo, m_hi = _widened(lm, n)
    p_lo, p_hi = _widened(ph, n)
    return m_lo, m_hi, p_lo, p_hi


@njit(cache=True, nogil=True)
def _widened(arr, n):
    """Smallest and largest of ``arr[:n]``, each widened by the larger change to its neighbouring samples."""
    j_lo, j_hi = 0, 0
    for i in range(1, n):
        if arr[i] < arr[j_lo]:
            j_lo = i
        if arr[i] > arr[j_hi]:
            j_hi = i
    w_lo, w_hi = 0.0, 0.0
    if j_lo > 0:
        w_lo = abs(arr[j_lo] - arr[j_lo - 1])
    if j_lo < n - 1:
        w_lo = max(w_lo, abs(arr[j_lo] - arr[j_lo + 1]))
    if j_hi > 0:
        w_hi = abs(arr[j_hi] - arr[j_hi - 1])
    if j_hi < n - 1:
        w_hi = max(w_hi, abs(arr[j_hi] - arr[j_hi + 1]))
    return arr[j_lo] - w_lo, arr[j_hi] + w_hi


@njit(cache=True, nogil=True)
def _axis(lo, hi, i, n):
    return lo * (hi / lo) ** (i / (n - 1)) if n > 1 else lo


@njit(cache=True, nogil=True)
def _lattice_extremes(v, ok, sgn):  # pragma: no cover
    """``sgn``-extreme of ``v`` over the valid lattice points, widened by the change to its valid neighbours."""
    best, bj, bk = -math.inf, -1, -1
    for j in range(v.shape[0]):
        for k in range(v.shape[1]):
            if ok[j, k] and sgn * v[j, k] > best:
                best, bj, bk = sgn * v[j, k], j, k
    w = 0.0
    for dj, dk in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        j, k = bj + dj, bk + dk
        if 0 <= j < v.shape[0] and 0 <= k < v.shape[1] and ok[j, k]:
            w = max(w, abs(v[j, k] - v[bj, bk]))
    return sgn * (best + w)


@njit(cache=True, nogil=True)
def notch_envelope(theta, f_mode, ts, zl, zh, xl, xh, cl, ch, n_max):  # pragma: no cover
    """``(mag_lo, mag_hi, ph_lo, ph_hi)`` of one notch over a sub-box at every ``theta`` (module doc).

    ``zeta`` and ``x`` are sampled on log lattices (at most 5 samples, steps of 35 % where that suffices,
    the ends included), the centre per lattice point with a relative step of a quarter of ``distance + zeta_j``
    (:func:`_centre_range`); each extreme is widened by the change to its lattice
    neighbours. An empty sub-box (``xh < zl``) gives ``mag_lo = inf`` everywhere (its caller refutes it).
    """
    nt = theta.size
    mlo, mhi = np.empty(nt), np.empty(nt)
    plo, phi = np.empty(nt), np.empty(nt)
    if xh < zl:
        mlo[:], mhi[:], plo[:], phi[:] = np.inf, np.inf, 0.0, 0.0
        return mlo, mhi, plo, phi
    nz = 1 if zh <= zl * (1.0 + 1e-12) else int(min(5.0, max(2.0, math.ceil(math.log(zh / zl) / 0.3) + 1.0)))
    nx = 1 if xh <= xl * (1.0 + 1e-12) else int(min(5.0, max(2.0, math.ceil(math.log(xh / xl) / 0.3) + 1.0)))
    ok = np.zeros((nz, nx), np.bool_)
    for j in range(nz):
        for k in range(nx):
            ok[j, k] = _axis(xl, xh, k, nx) >= _axis(zl, zh, j, nz)
    ident = xl <= zh  # some x = zeta in the box: G = 1
    wt0 = 2.0 * math.pi * f_mode * ts
    lm, ph = np.empty(n_max), np.empty(n_max)
    vals = np.zeros((4, nz, nx))
    for jt in range(nt):
        th = theta[jt]
        fr = th / wt0  # frequency / mode frequency
        if fr < cl:
            d = (cl - fr) / cl
        elif fr > ch:
            d = (fr - ch) / ch
        else:
            d = 0.0
        cth, sth = math.cos(th), math.sin(th)
        for j in range(nz):
            n = 1  # the dip of this row is zeta_j wide
            if ch > cl * (1.0 + 1e-12):
                n = int(min(n_max, max(3.0, math.ceil((ch - cl) / (0.25 * (d + _axis(zl, zh, j, nz)))) + 1.0)))
            for k in range(nx):
                if ok[j, k]:
                    r0, r1, r2, r3 = _centre_range(cth, sth, wt0, _axis(zl, zh, j, nz), _axis(xl, xh, k, nx), cl,
                                                   ch, n, lm, ph)
                    vals[0, j, k], vals[1, j, k], vals[2, j, k], vals[3, j, k] = r0, r1, r2, r3
        a = _lattice_extremes(vals[0], ok, -1.0)
        b = _lattice_extremes(vals[1], ok, 1.0)
        p = _lattice_extremes(vals[2], ok, -1.0)
        q = _lattice_extremes(vals[3], ok, 1.0)
        if ident:
            a, b, p, q = min(a, 0.0), max(b, 0.0), min(p, 0.0), max(q, 0.0)
        mlo[jt], mhi[jt] = math.exp(a - _FLOOR_LOG), math.exp(b + _FLOOR_LOG)
        plo[jt], phi[jt] = p - _FLOOR_RAD, q + _FLOOR_RAD
    return mlo, mhi, plo, phi


@njit(cache=True, nogil=True)
def leaf_top(wn, mt, r_abs, r_arg, uidx, e_mlo, e_mhi, e_plo, e_phi, num, den, u_peak, g_peak, b, s, ladder, qtab,
             j_top, order):  # pragma: no cover
    """Whether a sub-box can meet both limits at a tau-cutoff in ``[ladder[0], ladder[j_top]]`` (module doc).

    ``r_abs``, ``r_arg``: ``|R|`` and ``arg R + m theta`` per point; ``e_*``
    (notches x unique frequencies) the notch envelopes, ``uidx`` each point's
    frequency; ``qtab[j, k] = |Q|`` at the point ``k`` for the cutoff
    ``ladder[j]`` (a geometric ladder from the target). Returns
    ``(j, kind, k)``: ``j = -1`` if refuted, ``kind`` 1 (small gain alone) or
    2 (``|S_DOB|`` proofs used), ``k`` the witness; else ``ladder[j]`` is the
    top of the highest interval not refuted and ``k`` its point nearest to
    the small-gain limit.
    """
    n = wn.size
    lo, hi, plo, phi = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    near = np.empty(n)
    for k in range(n):
        u = uidx[k]
        a, c, p, q = r_abs[k], r_abs[k], r_arg[k], r_arg[k]
        for i in range(e_mlo.shape[0]):
            a *= e_mlo[i, u]
            c *= e_mhi[i, u]
            p += e_plo[i, u]
            q += e_phi[i, u]
        lo[k], hi[k], plo[k], phi[k] = a, c, p, q
        near[k] = _near(a, c, p, q)
    bb = b * (1.0 + 1e-9)
    for i in range(n):  # the whole range at once: min |Q| over it is at an end
        k = order[i]
        if min(qtab[0, k], qtab[j_top, k]) * near[k] > bb:
            return -1, 1, k
    used_sdob = False
    for j in range(j_top, 0, -1):
        found = -1
        for i in range(n):  # the small gain first (table look-ups), then the |S_DOB| proof
            k = order[i]
            if min(qtab[j - 1, k], qtab[j, k]) * near[k] > bb:
                found = i
                break
        if found < 0 and s > 0.0:
            for i in range(n):  # the recent witnesses, then every 4th point (a subset keeps the proof valid)
                if i >= 64 and i % 4:
                    continue
                if _sdob_proof(order[i], ladder[j - 1], ladder[j], wn, mt, lo, hi, plo, phi, num, den, u_peak,
                               g_peak, s):
                    found = i
                    used_sdob = True
                    break
        if found < 0:
            best, kb = -1.0, 0
            for k in range(n):
                r = min(qtab[j - 1, k], qtab[j, k]) * near[k]
                if r > best:
                    best, kb = r, k
            return j, 0, kb
        if found > 0:  # move the witness to the front
            k = order[found]
            for i in range(found, 0, -1):
                order[i] = order[i - 1]
            order[0] = k
    return -1, 2 if used_sdob else 1, order[0]
