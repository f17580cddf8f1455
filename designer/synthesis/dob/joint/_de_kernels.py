"""numba kernel of the deployed search's global step: the violation of a population, with an early exit.

A design of the population is given by its notches' biquad coefficients
(the matched discrete notch of eq. 3.22, as
:func:`designer.synthesis.dob.joint.evaluate.notch_response`): per notch
``(a_n, k_n, b_n, a_d, k_d, b_d)`` with, at ``theta``,

    N = a_n cos(theta) - k_n + j b_n sin(theta),   D = a_d cos(theta) - k_d + j b_d sin(theta)

(``a = 1 + r^2``, ``k = 2 r cos(w_t sqrt(1 - d^2))``, ``b = 1 - r^2``,
``r = exp(-d w_t)``; ``d`` the numerator damping for ``N``, the notch
coefficient ``x`` for ``D``) and one real DC factor, so that
``G_s = gain prod N / D``. At each point, with ``Delta_bar = R e^{j m theta} G_s - 1``
and ``w = Q e^{-j M theta}``, the squared normalised violation is

    h^2 = max(|Q|^2 |Delta_bar|^2 / b^2,  |1 - w|^2 / (s^2 |1 + w Delta_bar|^2))

(:class:`~designer.synthesis.dob.joint.feasibility.ViolationProblem`:
``v = sqrt(max h^2) - 1``). A differential evolution keeps a trial only if it
beats its parent, so the evaluation of a trial stops at the first point whose
``h^2`` reaches the parent's value (points ``hint`` first: where the
population's designs bind); the value returned then is a lower bound of the
trial's, at or above the threshold, which is all the selection needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["population_h2"]


@njit(cache=True, nogil=True)
def _h2(k, g, rot_re, rot_im, qz_re, qz_im, a2, b2):
    dc = complex(rot_re[k], rot_im[k]) * g - 1.0
    sg = a2[k] * (dc.real * dc.real + dc.imag * dc.imag)
    den = 1.0 + complex(qz_re[k], qz_im[k]) * dc
    sd = b2[k] / (den.real * den.real + den.imag * den.imag)
    return sg if sg > sd else sd


@njit(cache=True, nogil=True)
def _gs(u, coef, gain, cth, sth, g_re, g_im, stamp, tag):
    """``G_s`` at the distinct frequency ``u``, computed once per design (``stamp[u] == tag``: known)."""
    if stamp[u] == tag:
        return complex(g_re[u], g_im[u])
    c, s = cth[u], sth[u]
    g = complex(gain, 0.0)
    for i in range(coef.shape[0]):
        g = g * complex(coef[i, 0] * c - coef[i, 1], coef[i, 2] * s) / complex(coef[i, 3] * c - coef[i, 4],
                                                                               coef[i, 5] * s)
    g_re[u], g_im[u], stamp[u] = g.real, g.imag, tag
    return g


@njit(cache=True, nogil=True)
def population_h2(coef, gain, uidx, cth, sth, rot_re, rot_im, qz_re, qz_im, a2, b2, hint, thr2, out_h2, out_k
                  ):  # pragma: no cover
    """Largest ``h^2`` of every design (module doc), or a value ``>= thr2[b]`` at the first point reaching it.

    ``coef`` (B, k, 6) and ``gain`` (B,) describe the designs; ``uidx`` (n,) maps each point to its distinct
    frequency (``cth``, ``sth``: their cosines and sines; the plants of a set share most frequencies, so
    ``G_s`` is computed once per design and frequency); the other point arrays are (n,); ``hint`` point
    indices are checked first (negative: unused). Writes ``out_h2[b]`` and the point ``out_k[b]`` where it
    is reached.
    """
    n_pts = uidx.size
    g_re, g_im = np.empty(cth.size), np.empty(cth.size)
    stamp = np.full(cth.size, -1, np.int64)
    for b in range(coef.shape[0]):
        cb = coef[b]
        best, kbest = -1.0, -1
        thr = thr2[b]
        stop = False
        for i in range(hint.size):
            k = hint[i]
            if k < 0:
                continue
            g = _gs(uidx[k], cb, gain[b], cth, sth, g_re, g_im, stamp, b)
            h = _h2(k, g, rot_re, rot_im, qz_re, qz_im, a2, b2)
            if h > best:
                best, kbest = h, k
                if best >= thr:
                    stop = True
                    break
        if not stop:
            for k in range(n_pts):
                g = _gs(uidx[k], cb, gain[b], cth, sth, g_re, g_im, stamp, b)
                h = _h2(k, g, rot_re, rot_im, qz_re, qz_im, a2, b2)
                if h > best:
                    best, kbest = h, k
                    if best >= thr:
                        break
        out_h2[b], out_k[b] = best, kbest
