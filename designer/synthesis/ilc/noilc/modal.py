"""Well-scaled block-diagonal realisation of a single-input system: the form the NOILC solvers work on.

:func:`modal_form` realises ``(A, B, C, D)`` on the block-diagonal Schur form
(:func:`.schur.block_diagonal_schur`): 1x1 and 2x2 blocks, and small
upper-triangular blocks for clusters of repeated, defective or nearly
repeated eigenvalues (the shaped DOB loop has a double pole at ``z = 0``),
with balanced input/output vectors and the blocks that neither the input
excites nor the outputs see dropped. On it the structured solvers cost O(n)
per sample for the dynamics and the QP data are well scaled: similar
magnitudes in every state, so that the Riccati recursions do not lose
digits to the basis. :class:`ModalRealisation` holds it and picks the
kernels of its form (:mod:`._kernels`, :mod:`._modal_kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import scipy.linalg as sla

from designer.errors import SpecError
from designer.lti._common import frozen_array
from designer.synthesis.ilc.noilc import _kernels as kn
from designer.synthesis.ilc.noilc import _modal_kernels as mk
from designer.synthesis.ilc.noilc.balance import balanced_basis
from designer.synthesis.ilc.noilc.schur import COUPLING_MAX, block_diagonal_schur

__all__ = ["MODAL_COND_MAX", "IMPULSE_RTOL", "MINIMAL_RTOL", "ModalRealisation", "modal_form"]

#: Largest condition number of the block-diagonalising transformation accepted (else: dense fallback).
MODAL_COND_MAX = 1e8
#: Largest relative impulse-response error of a realisation against the original one.
IMPULSE_RTOL = 1e-9
#: Largest summed impulse-response contribution (relative, per output) of the blocks dropped as non-minimal.
MINIMAL_RTOL = 1e-12


@dataclass(frozen=True, kw_only=True)
class ModalRealisation:
    """``x_{k+1} = A x_k + B v_k``, ``w_k = C x_k + D v_k`` with block-diagonal ``A`` (arrays read-only).

    Parameters
    ----------
    a : ndarray (n, n)
        Block diagonal; block ``b`` spans ``blocks[b]:blocks[b+1]``.
    b : ndarray (n,)
        Input vector (single input).
    c : ndarray (p, n)
        Output rows.
    d : ndarray (p,)
        Feedthrough.
    blocks : ndarray of int64 (n_blocks + 1,)
        Block boundaries.
    t : ndarray (n + n_removed, n)
        Basis: ``x_original = t @ x`` (on the kept, minimal part).
    cond : float
        Condition number of ``t``.
    form : str
        ``"modal"`` (1x1/2x2 blocks), ``"block"`` (some larger upper
        quasi-triangular block: a cluster of repeated, defective or nearly
        repeated eigenvalues) or ``"dense"`` (one diagonally balanced
        block, the fallback).
    impulse_error : float
        Largest impulse-response difference from the original realisation
        over the checked samples, relative to the largest response sample.
    couplings : ndarray
        2-norms of the Sylvester solutions of the accepted splits
        (:class:`.schur.BlockSchur`).
    coupling_max : float
        Coupling bound the realisation was built with.
    n_removed : int
        States of the original realisation dropped as non-minimal (blocks
        that the input does not excite or the outputs do not see); ``t``
        then has ``n_states + n_removed`` rows.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    blocks: np.ndarray
    t: np.ndarray = field(repr=False)
    cond: float = 1.0
    form: str = "modal"
    impulse_error: float = 0.0
    couplings: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    coupling_max: float = COUPLING_MAX
    n_removed: int = 0

    def __post_init__(self) -> None:
        for name in ("a", "b", "c", "d", "t", "couplings"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name=name))
        object.__setattr__(self, "blocks", frozen_array(self.blocks, dtype=np.int64, name="blocks"))

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.b.size)

    def with_outputs(self, c: np.ndarray, d: np.ndarray) -> ModalRealisation:
        """Same states and input with other output rows ``(c, d)`` given in these coordinates.

        Parameters
        ----------
        c : array_like (p, n)
            Output rows.
        d : array_like (p,)
            Feedthrough.
        """
        return replace(self, c=np.ascontiguousarray(np.atleast_2d(c), float),
                       d=np.ascontiguousarray(np.atleast_1d(d), float))

    @property
    def block_sizes(self) -> np.ndarray:
        """Sizes of the diagonal blocks of ``a``."""
        return np.diff(self.blocks)

    def simulate(self, v: np.ndarray) -> np.ndarray:
        """Outputs (N, p) for the input ``v`` (N,) from zero state.

        Parameters
        ----------
        v : array_like (N,)
            Input.
        """
        return kn.simulate(self.a, self.blocks, self.b, self.c, self.d, np.ascontiguousarray(v, float))

    @cached_property
    def _pairs(self) -> tuple[np.ndarray, ...] | None:
        """``(da, oa, ob, pa)`` of the 1x1/2x2 form (see :mod:`._modal_kernels`); ``None`` unless ``"modal"``."""
        if self.form != "modal":
            return None
        n = self.n_states
        da, oa, ob = np.diag(self.a).copy(), np.zeros(n), np.zeros(n)
        pa = np.arange(n, dtype=np.int64)
        for i0, i1 in zip(self.blocks[:-1], self.blocks[1:]):
            if i1 - i0 == 2:
                pa[i0], pa[i0 + 1] = i0 + 1, i0
                oa[i0], oa[i0 + 1] = self.a[i0 + 1, i0], self.a[i0, i0 + 1]
                ob[i0], ob[i0 + 1] = self.a[i0, i0 + 1], self.a[i0 + 1, i0]
        return da, oa, ob, pa

    @cached_property
    def _ell(self) -> tuple[np.ndarray, ...] | None:
        """``(da, ci, cv, ri, rv)`` of the small-block form (:mod:`._modal_kernels`); ``None`` unless ``"block"``."""
        if self.form != "block":
            return None
        n = self.n_states
        a = self.a
        cols, rows = [[] for _ in range(n)], [[] for _ in range(n)]
        for i0, i1 in zip(self.blocks[:-1], self.blocks[1:]):
            for i in range(i0, i1):
                for j in range(i0, i1):
                    if i != j and a[i, j] != 0.0:
                        rows[i].append((j, a[i, j]))
                        cols[j].append((i, a[i, j]))
        width = max(1, max(len(x) for x in cols + rows))
        ci, ri = np.tile(np.arange(n, dtype=np.int64), (width, 1)), np.tile(np.arange(n, dtype=np.int64), (width, 1))
        cv, rv = np.zeros((width, n)), np.zeros((width, n))
        for i in range(n):
            for q, (j, val) in enumerate(cols[i]):
                ci[q, i], cv[q, i] = j, val
            for q, (j, val) in enumerate(rows[i]):
                ri[q, i], rv[q, i] = j, val
        return np.diag(a).copy(), ci, cv, ri, rv

    def factor(self, co: np.ndarray, do: np.ndarray, weights: np.ndarray, rho: float, kgain: np.ndarray,
               hvv: np.ndarray) -> None:
        """Riccati factorisation (:func:`._kernels.factor`) into ``kgain`` (N, n) and ``hvv`` (N,).

        Parameters
        ----------
        co, do : ndarray (m, n), (m,)
            Output rows of the LQ problem in these coordinates.
        weights : ndarray (N, m)
            Per-sample output weights.
        rho : float
            Input weight.
        kgain, hvv : ndarray (N, n), (N,)
            Filled with the gains and ``Hvv_k``.
        """
        pr = self._pairs
        if pr is not None:
            mk.factor_modal(pr[0], pr[1], pr[3], self.b, co, do, weights, rho, kgain, hvv)
            return
        el = self._ell
        if el is not None:
            mk.factor_ell(el[0], el[1], el[2], self.b, co, do, weights, rho, kgain, hvv)
        else:
            kn.factor(self.a, self.blocks, self.b, co, do, weights, rho, kgain, hvv)

    def solve(self, co: np.ndarray, do: np.ndarray, kgain: np.ndarray, hvv: np.ndarray, qo: np.ndarray,
              f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """LQ solve (:func:`._kernels.solve`): ``(v, w)`` with ``w`` the outputs ``(co, do)`` of ``v``.

        Parameters
        ----------
        co, do : ndarray (m, n), (m,)
            Output rows of the factorisation.
        kgain, hvv : ndarray (N, n), (N,)
            The factorisation (:meth:`factor`).
        qo : array_like (N, m)
            Linear term on the outputs.
        f : array_like (N,)
            Linear term on the input.
        """
        qo, f = np.ascontiguousarray(qo, float), np.ascontiguousarray(f, float)
        pr = self._pairs
        if pr is not None:
            return mk.solve_modal(pr[0], pr[1], pr[2], pr[3], self.b, co, do, kgain, hvv, qo, f)
        el = self._ell
        if el is not None:
            return mk.solve_ell(el[0], el[1], el[2], el[3], el[4], self.b, co, do, kgain, hvv, qo, f)
        return kn.solve(self.a, self.blocks, self.b, co, do, kgain, hvv, qo, f)


def modal_form(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, cond_max: float | None = None,
               check_samples: int = 400, coupling_max: float | None = None,
               minimal: bool = True) -> ModalRealisation:
    """Real block-diagonal realisation with balanced blocks (block Schur form), or a balanced dense fallback.

    A form with a block larger than 2x2 is built again in square-root balanced
    coordinates (:func:`.balance.balanced_basis`: a defective cluster of equal
    poles, as a Q filter's, splits there) and replaced when its blocks are
    smaller and its impulse response matches the original realisation's.

    Parameters
    ----------
    a, b, c, d : array_like
        Discrete single-input system, shapes (n, n), (n,), (p, n), (p,).
    cond_max : float, optional
        Largest accepted condition number of the block-diagonalising
        transformation (default :data:`MODAL_COND_MAX`).
    check_samples : int
        Length of the impulse response compared with the original
        realisation (relative error must stay below :data:`IMPULSE_RTOL`).
    coupling_max : float, optional
        Largest Sylvester coupling accepted when a cluster of eigenvalues is
        split off (default :data:`.schur.COUPLING_MAX`, see
        :func:`.schur.block_diagonal_schur`); if the transformation exceeds
        ``cond_max`` or misses the impulse-response check, clusters are
        merged further (``coupling_max`` divided by 100 per retry, down to
        the orthogonal Schur form).
    minimal : bool
        Drop the blocks whose impulse-response contribution to every output
        is below :data:`MINIMAL_RTOL` of that output's largest response
        (modes that the input does not excite or the outputs do not see;
        the response is unchanged to that tolerance). Default true. False
        keeps every state: the balanced coordinates are then used only if
        they keep every state too.

    Returns
    -------
    ModalRealisation
        ``form="modal"``: blocks of size 1 and 2 (each complex pair ``sigma
        +- j omega`` as ``[[sigma, omega], [-omega, sigma]]`` unless it is
        nearly defective); ``form="block"``: some block is larger (a
        repeated, defective or nearly repeated cluster, upper
        quasi-triangular); each block scaled so that its input and output
        vectors have equal norms. ``form="dense"`` if no block form passes
        (diagonal balancing of ``A``, all states; same results, O(n^2) per
        sample). ``cond`` is the condition number of the Schur/Sylvester
        transformation (before the diagonal scalings, which are exact),
        ``impulse_error`` the relative impulse-response error of the
        realisation, ``n_removed`` the number of dropped states.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float).ravel()
    c = np.atleast_2d(np.asarray(c, float))
    d = np.atleast_1d(np.asarray(d, float))
    real = _modal_form(a, b, c, d, cond_max, check_samples, coupling_max, minimal)
    if real.form == "modal":
        return real
    return _balanced_if_finer(real, a, b, c, d, cond_max, check_samples, coupling_max, minimal)


def _balanced_if_finer(real: ModalRealisation, a, b, c, d, cond_max, check_samples: int, coupling_max,
                       minimal: bool) -> ModalRealisation:
    """The realisation built in balanced coordinates (:mod:`.balance`) if its blocks are smaller, else ``real``."""
    basis = balanced_basis(a, b, c)
    if basis is None:
        return real
    tb, tb_inv = basis
    if not minimal and tb.shape[1] < a.shape[0]:
        return real  # the balanced basis leaves out states of (numerically) zero Hankel singular value
    at = tb_inv @ a @ tb
    if _spectral_radius(at) > _spectral_radius(a) + 1e-6:
        return real  # an ill-conditioned basis: the similarity did not keep the poles
    try:
        alt = _modal_form(at, tb_inv @ b, c @ tb, d, cond_max, check_samples, coupling_max, minimal)
    except SpecError:
        return real
    if np.max(np.diff(alt.blocks)) >= np.max(np.diff(real.blocks)):
        return real
    h_ref = _impulse(a, b, c, d, check_samples)
    err = float(np.abs(_impulse(alt.a, alt.b, alt.c, alt.d, check_samples) - h_ref).max()
                / max(np.abs(h_ref).max(), 1e-300))
    if not err <= IMPULSE_RTOL:
        return real
    return replace(alt, t=tb @ alt.t, cond=alt.cond * float(np.linalg.cond(tb)), impulse_error=err,
                   n_removed=alt.n_removed + a.shape[0] - tb.shape[1])


def _modal_form(a, b, c, d, cond_max, check_samples: int, coupling_max, minimal: bool) -> ModalRealisation:
    """:func:`modal_form` in the coordinates given."""
    cond_max = MODAL_COND_MAX if cond_max is None else float(cond_max)
    xmax = COUPLING_MAX if coupling_max is None else float(coupling_max)
    h_ref = _impulse(a, b, c, d, check_samples)
    scale = max(np.abs(h_ref).max(), 1e-300)
    h_out = np.maximum(np.abs(h_ref[1:]).max(axis=0) if check_samples > 1 else 0.0, 1e-12 * scale)
    ref = _Reference(h=h_ref, scale=scale, h_out=h_out, check_samples=check_samples)
    while cond_max >= 1.0 and a.shape[0] > 0:
        real = _block_form(a, b, c, d, xmax, cond_max, minimal, ref)
        if real is not None:
            return real
        if xmax <= 0.0:
            break
        xmax = xmax / 100.0 if xmax > 1.0 else 0.0
    return _dense_form(a, b, c, d, xmax, ref)


@dataclass(frozen=True, kw_only=True)
class _Reference:
    """Impulse response of the original realisation that every candidate must reproduce."""

    h: np.ndarray
    scale: float
    h_out: np.ndarray
    check_samples: int

    def error(self, a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
        """Largest impulse-response difference of ``(a, b, c, d)``, relative to the largest response sample."""
        h = _impulse(a, b, c, d, self.check_samples)
        return float(np.abs(h - self.h).max() / self.scale)


def _block_form(a, b, c, d, xmax: float, cond_max: float, minimal: bool, ref: _Reference) -> ModalRealisation | None:
    """The block Schur realisation at coupling bound ``xmax``, or ``None`` if it fails ``cond_max`` or the check."""
    n = a.shape[0]
    try:
        bs = block_diagonal_schur(a, xmax)
    except (np.linalg.LinAlgError, ValueError):
        return None
    cond = float(np.linalg.cond(bs.t))
    if not (np.isfinite(cond) and cond <= cond_max):
        return None
    am, t, tinv, blocks = bs.a.copy(), bs.t.copy(), bs.t_inv.copy(), bs.blocks.copy()
    _normalise_blocks(am, t, tinv, blocks)
    bm, cm = tinv @ b, c @ t
    keep = np.ones(n, bool)
    if minimal:
        drop = _negligible_blocks(am, bm, cm, blocks, ref.h_out, MINIMAL_RTOL, max(ref.check_samples, 2000))
        for q in np.flatnonzero(drop):
            keep[blocks[q]:blocks[q + 1]] = False
        if not keep.any():
            keep[blocks[0]:blocks[1]] = True
            drop[0] = False
        sizes = np.diff(blocks)[~drop]
        am, bm, cm, t = am[np.ix_(keep, keep)], bm[keep], cm[:, keep], t[:, keep]
        blocks = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    _balance_blocks(t, bm, cm, blocks)
    err = ref.error(am, bm, cm, d)
    if err > IMPULSE_RTOL:
        return None
    form = "modal" if np.diff(blocks).max() <= 2 else "block"
    return ModalRealisation(a=np.ascontiguousarray(am), b=np.ascontiguousarray(bm), c=np.ascontiguousarray(cm),
                            d=np.ascontiguousarray(d), blocks=blocks, t=t, cond=cond, form=form, impulse_error=err,
                            couplings=bs.couplings, coupling_max=xmax, n_removed=int(n - keep.sum()))


def _dense_form(a, b, c, d, xmax: float, ref: _Reference) -> ModalRealisation:
    """The fallback: one diagonally balanced block, all states."""
    n = a.shape[0]
    am, (dscale, _) = sla.matrix_balance(a, permute=False, separate=True)
    t = np.diag(dscale)
    bm, cm = b / dscale, c * dscale
    blocks = np.array([0, n], dtype=np.int64)
    cond = float(dscale.max() / dscale.min()) if n else 1.0
    err = ref.error(am, bm, cm, d)
    if err > IMPULSE_RTOL:
        raise SpecError(f"could not build a well-scaled realisation (impulse response error {err:.3g})")
    return ModalRealisation(a=np.ascontiguousarray(am), b=np.ascontiguousarray(bm), c=np.ascontiguousarray(cm),
                            d=np.ascontiguousarray(d), blocks=blocks, t=t, cond=cond, form="dense", impulse_error=err,
                            couplings=np.zeros(0), coupling_max=xmax, n_removed=0)


def _impulse(a, b, c, d, n: int) -> np.ndarray:
    h = np.empty((n, c.shape[0]))
    h[0] = d
    x = b.copy()
    for k in range(1, n):
        h[k] = c @ x
        x = a @ x
    return h


def _normalise_blocks(ab, t, t_inv, blocks) -> None:
    """Scale 2x2 complex blocks to ``[[sigma, omega], [-omega, sigma]]`` when that is well conditioned."""
    for i0, i1 in zip(blocks[:-1], blocks[1:]):
        if i1 - i0 != 2:
            continue
        p, q_, r = ab[i0, i0 + 1], ab[i0 + 1, i0], ab[i0, i0] - ab[i0 + 1, i0 + 1]
        if p * q_ >= 0.0 or r != 0.0:
            continue  # real eigenvalues, or not in standard form
        ratio = np.sqrt(abs(q_ / p))
        if not 1e-2 <= ratio <= 1e2:
            continue  # nearly defective: leave it alone
        sgn = 1.0 if p > 0 else -1.0
        s = np.array([1.0, sgn * ratio])
        ab[i0:i1, i0:i1] = ab[i0:i1, i0:i1] * s[None, :] / s[:, None]
        t[:, i0:i1] *= s
        t_inv[i0:i1] /= s[:, None]


def _balance_blocks(t, bm, cm, blocks) -> None:
    """Scale each block so that its input and output vectors have equal norms (in place)."""
    for i0, i1 in zip(blocks[:-1], blocks[1:]):
        nb, nc = np.linalg.norm(bm[i0:i1]), np.linalg.norm(cm[:, i0:i1])
        if nb > 0 and nc > 0:
            alpha = np.sqrt(nb / nc)
            t[:, i0:i1] *= alpha
            bm[i0:i1] /= alpha
            cm[:, i0:i1] *= alpha


def _spectral_radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0


def _negligible_blocks(am, bm, cm, blocks, h_scale, rtol, horizon) -> np.ndarray:
    """Blocks whose whole impulse-response contribution stays below ``rtol`` of every output's scale.

    For block ``b`` and output ``o`` the bound is ``|c_bo| |b_b| max_{k <= K} |A_b^k|_F``, valid
    for every ``k`` when ``|A_b^K|_F < 1`` (then every power is bounded by that maximum). Blocks
    are dropped smallest bound first while the sum of the bounds stays below ``rtol`` (an
    uncontrollable or unobservable mode of ``v -> w``: a pole of the loop cancelled from the
    learning input, e.g. the DOB's internal modes).
    """
    nb = blocks.size - 1
    bound = np.full((nb, cm.shape[0]), np.inf)
    for q, (i0, i1) in enumerate(zip(blocks[:-1], blocks[1:])):
        bb = np.linalg.norm(bm[i0:i1])
        cc = np.linalg.norm(cm[:, i0:i1], axis=1)
        rough = bb * cc / h_scale
        if rough.max() > 1e3 * rtol:
            continue
        ab = am[i0:i1, i0:i1]
        if _spectral_radius(ab) >= 1.0:
            continue  # its powers do not decay: never negligible
        p = np.eye(i1 - i0)
        g = 1.0
        for _ in range(horizon):
            p = ab @ p
            g = max(g, float(np.sqrt(np.sum(p * p))))  # Frobenius >= 2-norm
        if np.sqrt(np.sum(p * p)) < 1.0:
            bound[q] = rough * g
    drop = np.zeros(nb, bool)
    total = np.zeros(cm.shape[0])
    for q in np.argsort(bound.max(axis=1), kind="stable"):
        if not np.all(np.isfinite(bound[q])) or np.any(total + bound[q] > rtol):
            break
        total += bound[q]
        drop[q] = True
    return drop
