"""numba kernels of the DOB search under both limits: the small-gain bound and the DOB's own sensitivity.

With ``X = R e^{j m theta} G_s`` at a grid point (``R = G_p / G_n0``),
``Delta_bar = X - 1`` (eq. 3.19), ``w = Q e^{-j M theta}`` (``M = 1 + m``:
the ZOH step and the added delay) and ``Q`` the bilinear Q filter of
tau-cutoff ``f`` (``Q = N(j v) / D(j v)``, ``v = W / (2 pi f)``, ``W`` the
warped frequency), a design is feasible at ``f`` if at every point

    |Q Delta_bar| <= b                                   (eq. 3.20, b = 1 - margin)
    |S_DOB| = |1 - w| / |1 + w Delta_bar| <= s            (the inner loop's sensitivity)

* :func:`ladder_cutoff`: a feasible value of one design, ``f_start`` or a
  value of the geometric ladder ``exp(log_ref + j log_rho)`` below it,
  found by galloping down and bisecting between the first feasible and the
  last infeasible ladder value (the largest feasible one where feasibility
  changes once between them; each value checked exactly at every point, a
  check stops at the first violated point, recent violators first);
* :func:`box_top`: for a box of designs, given per point the annular sector
  ``|X| in [lo, hi]``, ``arg X in [plo, phi]`` that contains ``X`` for every
  design of the box, the upper end of the highest cutoff interval
  ``[f_b / rho, f_b]`` (from ``f_top`` down) on which no point **proves**
  infeasibility: a valid upper bound of the largest feasible cutoff of the box.

Proof of infeasibility at a point over a cutoff interval: ``|Q|`` is
unimodal in ``v`` (its range over the interval is that of the ends, or the
family's peak if inside) and ``arg N``, ``arg D`` both increase with ``v``
(Hurwitz polynomials, checked by
:func:`designer.synthesis.dob.joint.sensitivity.family_coefficients`), so
``arg Q`` lies between ``arg N(v_lo) - arg D(v_hi)`` and
``arg N(v_hi) - arg D(v_lo)`` and ``w`` in an annular sector. The interval is infeasible at the point if
``min|Q| dist(1, X-sector) > b`` (small gain) or
``dist(1, w-sector) > s max|Q| (far(c0, X-sector) + dc)``, where
``1 + w Delta_bar = w (X - c(w))``, ``c(w) = 1 - 1/w``, ``c0 = c(w0)`` at one end
and ``dc >= |c(w) - c0|`` over the sector; ``far`` is the largest distance
from a point to an annular sector (a corner or the outer arc opposite it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["ladder_cutoff", "box_top", "sdob_abs"]


@njit(cache=True, nogil=True)
def _horner(c, x):
    acc = complex(c[0], 0.0)
    for i in range(1, c.size):
        acc = acc * x + c[i]
    return acc


@njit(cache=True, nogil=True)
def _q(num, den, v):
    x = complex(0.0, v)
    return _horner(num, x) / _horner(den, x)


@njit(cache=True, nogil=True)
def _violates(k, f, wn, cm, sm, d_re, d_im, num, den, b, s):
    # with Q = N / D: |Q Delta| <= b  <=>  |N Delta|^2 <= b^2 |D|^2 and
    # |1 - w| <= s |1 + w Delta|  <=>  |D - N e|^2 <= s^2 |D + N e Delta|^2  (e = e^{-j M theta})
    x = complex(0.0, wn[k] / f)
    n = _horner(num, x)
    dd = _horner(den, x)
    d = complex(d_re[k], d_im[k])
    nd = n * d
    a2 = dd.real * dd.real + dd.imag * dd.imag
    if nd.real * nd.real + nd.imag * nd.imag > b * b * (1.0 + 2e-9) * a2:
        return True
    ne = n * complex(cm[k], -sm[k])
    u = dd - ne
    v = dd + ne * d
    return u.real * u.real + u.imag * u.imag > s * s * (v.real * v.real + v.imag * v.imag)


@njit(cache=True, nogil=True)
def _first_violation(f, wn, cm, sm, d_re, d_im, num, den, b, s, hint):
    for i in range(hint.size):
        k = hint[i]
        if k >= 0 and _violates(k, f, wn, cm, sm, d_re, d_im, num, den, b, s):
            return k
    for k in range(wn.size):
        if _violates(k, f, wn, cm, sm, d_re, d_im, num, den, b, s):
            return k
    return -1


@njit(cache=True, nogil=True)
def ladder_cutoff(wn, cm, sm, d_re, d_im, num, den, b, s, f_start, log_ref, log_rho, f_min):  # pragma: no cover
    """A feasible tau-cutoff of one design: ``f_start`` if feasible, else a ladder value below it (module doc).

    Galloping down the ladder (1, 2, 4, ... steps) to the first feasible
    value, then bisection on the ladder index between it and the last
    infeasible one; every value returned is checked at every point. Returns
    ``(f, k)``: the cutoff (0 if none above ``f_min``) and a point violated
    at the ladder value just above it (-1 if ``f = f_start``).
    """
    hint = np.full(8, -1, np.int64)
    k = _first_violation(f_start, wn, cm, sm, d_re, d_im, num, den, b, s, hint)
    if k < 0:
        return f_start, -1
    hint[0] = k
    n_hint = 1
    j_top = math.floor((math.log(f_start) - log_ref) / log_rho - 1e-9)
    j_bad, step = j_top + 1, 1
    j_ok = -1
    k_bad = k
    while True:
        j = j_bad - step
        f = math.exp(log_ref + j * log_rho)
        if f < f_min:
            j = math.ceil((math.log(f_min) - log_ref) / log_rho)
            if j >= j_bad:
                return 0.0, k_bad
            f = math.exp(log_ref + j * log_rho)
            k2 = _first_violation(f, wn, cm, sm, d_re, d_im, num, den, b, s, hint)
            if k2 >= 0:
                return 0.0, k2
            j_ok = j
            break
        k2 = _first_violation(f, wn, cm, sm, d_re, d_im, num, den, b, s, hint)
        if k2 < 0:
            j_ok = j
            break
        j_bad, k_bad = j, k2
        hint[n_hint % 8] = k2
        n_hint += 1
        step *= 2
    while j_bad - j_ok > 1:
        j = (j_bad + j_ok) // 2
        k2 = _first_violation(math.exp(log_ref + j * log_rho), wn, cm, sm, d_re, d_im, num, den, b, s, hint)
        if k2 < 0:
            j_ok = j
        else:
            j_bad, k_bad = j, k2
            hint[n_hint % 8] = k2
            n_hint += 1
    return math.exp(log_ref + j_ok * log_rho), k_bad


@njit(cache=True, nogil=True)
def sdob_abs(wn, cm, sm, d_re, d_im, num, den, f):  # pragma: no cover
    """``|S_DOB|`` at every point for tau-cutoff ``f``."""
    out = np.empty(wn.size)
    for k in range(wn.size):
        q = _q(num, den, wn[k] / f)
        w = q * complex(cm[k], -sm[k])
        out[k] = abs(1.0 - w) / abs(1.0 + w * complex(d_re[k], d_im[k]))
    return out


@njit(cache=True, nogil=True)
def _wrap(a):
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


@njit(cache=True, nogil=True)
def _near(lo, hi, plo, phi):
    """Distance from 1 to the annular sector (as :func:`designer.synthesis.dob.joint.evaluate.sector_distance`)."""
    radial = max(max(lo - 1.0, 1.0 - hi), 0.0)
    hw = 0.5 * (phi - plo)
    pc = _wrap(0.5 * (phi + plo))
    if hw >= math.pi or abs(pc) <= hw:
        return radial
    best = 1e300
    for psi in (pc - hw, pc + hw):
        cp = math.cos(psi)
        rs = min(max(cp, lo), hi)
        best = min(best, math.sqrt(max(1.0 + rs * rs - 2.0 * rs * cp, 0.0)))
    return best


@njit(cache=True, nogil=True)
def _far(c, lo, hi, plo, phi):
    """Largest distance from the point ``c`` to the annular sector."""
    rc = abs(c)
    g = math.atan2(c.imag, c.real)
    hw = 0.5 * (phi - plo)
    pc = 0.5 * (phi + plo)
    if hw >= math.pi or abs(_wrap(g + math.pi - pc)) <= hw:
        cmin = -1.0
    else:
        cmin = min(math.cos(plo - g), math.cos(phi - g))
    d2 = max(lo * lo + rc * rc - 2.0 * lo * rc * cmin, hi * hi + rc * rc - 2.0 * hi * rc * cmin)
    return math.sqrt(max(d2, 0.0))


@njit(cache=True, nogil=True)
def _interval_infeasible(k, fa, fb, wn, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, b, s):
    v_lo, v_hi = wn[k] / fb, wn[k] / fa
    q1, q2 = _q(num, den, v_lo), _q(num, den, v_hi)
    if min(abs(q1), abs(q2)) * _near(lo[k], hi[k], plo[k], phi[k]) > b:
        return True
    return _sdob_interval(k, v_lo, v_hi, q1, q2, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, s)


@njit(cache=True, nogil=True)
def _sdob_proof(k, fa, fb, wn, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, s):
    """Whether no cutoff in ``[fa, fb]`` meets ``|S_DOB| <= 1/s`` at point ``k`` (the second proof alone)."""
    v_lo, v_hi = wn[k] / fb, wn[k] / fa
    return _sdob_interval(k, v_lo, v_hi, _q(num, den, v_lo), _q(num, den, v_hi), mt, lo, hi, plo, phi, num, den,
                          u_peak, g_peak, s)


@njit(cache=True, nogil=True)
def _sdob_interval(k, v_lo, v_hi, q1, q2, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, s):
    """:func:`_sdob_proof` with ``v = w_k / f`` at the interval's ends and ``Q`` there given."""
    m1, m2 = abs(q1), abs(q2)
    qlo, qhi = min(m1, m2), max(m1, m2)
    if v_lo * v_lo <= u_peak <= v_hi * v_hi:
        qhi = math.sqrt(g_peak)
    if s <= 0.0 or qlo <= 0.0:
        return False
    # arg N and arg D both increase with v (Hurwitz): arg Q over the interval lies within these ends
    n1, n2 = _horner(num, complex(0.0, v_lo)), _horner(num, complex(0.0, v_hi))
    d1, d2 = _horner(den, complex(0.0, v_lo)), _horner(den, complex(0.0, v_hi))
    an1 = math.atan2(n1.imag, n1.real)
    an2 = an1 + _wrap(math.atan2(n2.imag, n2.real) - an1)
    ad1 = math.atan2(d1.imag, d1.real)
    ad2 = ad1 + _wrap(math.atan2(d2.imag, d2.real) - ad1)
    amin, amax = an1 - ad2 - mt[k], an2 - ad1 - mt[k]
    lhs = _near(qlo, qhi, amin, amax)
    if lhs <= 0.0 or amax < amin:
        return False
    w0 = q1 * complex(math.cos(mt[k]), -math.sin(mt[k]))
    c0 = 1.0 - 1.0 / w0
    dc = (1.0 / qlo - 1.0 / qhi) + (amax - amin) / qlo
    return lhs > s * qhi * (_far(c0, lo[k], hi[k], plo[k], phi[k]) + dc)


@njit(cache=True, nogil=True)
def box_top(wn, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, b, s, f_top, log_rho, f_stop, order
            ):  # pragma: no cover
    """Upper end of the highest cutoff interval not proved infeasible, from ``f_top`` down (module doc).

    Returns ``(f_ub, proofs)``: 0 if every interval down to ``f_stop`` is
    infeasible; ``order`` (point indices) is tried first and reordered in
    place so that the points that prove infeasibility move to the front.
    """
    rho = math.exp(log_rho)
    fb = f_top
    n = order.size
    proofs = 0
    while fb > f_stop:
        fa = fb / rho
        found = -1
        for i in range(n):
            k = order[i]
            if _interval_infeasible(k, fa, fb, wn, mt, lo, hi, plo, phi, num, den, u_peak, g_peak, b, s):
                found = i
                break
        if found < 0:
            return fb, proofs
        proofs += 1
        if found > 0:  # move the witness to the front
            k = order[found]
            for i in range(found, 0, -1):
                order[i] = order[i - 1]
            order[0] = k
        fb = fa
    return 0.0, proofs
