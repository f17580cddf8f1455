"""Trial model of norm-optimal ILC and its well-scaled (modal) realisation.

The learning input ``u`` enters a stable discrete closed loop that starts
every trial from rest, so one trial is the lifted map (report ch. 4, eq.
4.2 and 4.6 with the trial index ``j``)

    y = G u + (trial-invariant part),   z = G_z u + (...)

with ``G``, ``G_z`` lower-triangular Toeplitz matrices of the impulse
responses. :class:`TrialModel` holds the loop (one input, outputs ``y`` and
the constraint outputs ``z``) in a real modal realisation, block diagonal
with 1x1 and 2x2 blocks and balanced input/output vectors, so that the
structured solvers cost O(n) per sample and the QP data are well scaled
(``numerics.md`` pitfalls 3-4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from designer.errors import SpecError
from designer.lti.statespace import StateSpace

__all__ = ["ModalRealisation", "modal_form", "TrialModel"]

#: Largest eigenvector-basis condition number accepted for the modal form.
MODAL_COND_MAX = 1e8


@dataclass(frozen=True)
class ModalRealisation:
    """``x_{k+1} = A x_k + B v_k``, ``w_k = C x_k + D v_k`` with block-diagonal ``A``.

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
    t : ndarray (n, n)
        Basis: ``x_original = t @ x``.
    cond : float
        Condition number of ``t``.
    form : str
        ``"modal"`` (1x1/2x2 blocks) or ``"dense"`` (one diagonally balanced
        block, the fallback for defective or ill-conditioned eigenbases).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    blocks: np.ndarray
    t: np.ndarray = field(repr=False)
    cond: float = 1.0
    form: str = "modal"

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.b.size)

    def with_outputs(self, c, d) -> "ModalRealisation":
        """Same states and input with other output rows ``(c, d)`` given in these coordinates."""
        return ModalRealisation(self.a, self.b, np.ascontiguousarray(np.atleast_2d(c), float),
                                np.ascontiguousarray(np.atleast_1d(d), float), self.blocks, self.t,
                                self.cond, self.form)

    def simulate(self, v) -> np.ndarray:
        """Outputs (N, p) for the input ``v`` (N,) from zero state."""
        from designer.synthesis.noilc import _kernels as kn

        return kn.simulate(self.a, self.blocks, self.b, self.c, self.d, np.ascontiguousarray(v, float))

    def _pairs(self):
        """``(da, oa, ob, pa)`` of the 1x1/2x2 form (see :mod:`._kernels`); ``None`` for a dense block."""
        if self.form != "modal":
            return None
        cached = self.__dict__.get("_pairs_cache")
        if cached is None:
            n = self.n_states
            da, oa, ob = np.diag(self.a).copy(), np.zeros(n), np.zeros(n)
            pa = np.arange(n, dtype=np.int64)
            for i0, i1 in zip(self.blocks[:-1], self.blocks[1:]):
                if i1 - i0 == 2:
                    pa[i0], pa[i0 + 1] = i0 + 1, i0
                    oa[i0], oa[i0 + 1] = self.a[i0 + 1, i0], self.a[i0, i0 + 1]
                    ob[i0], ob[i0 + 1] = self.a[i0, i0 + 1], self.a[i0 + 1, i0]
            cached = (da, oa, ob, pa)
            object.__setattr__(self, "_pairs_cache", cached)
        return cached

    def factor(self, co, do, weights, rho, kgain, hvv) -> None:
        """Riccati factorisation (:func:`._kernels.factor`) into ``kgain`` (N, n) and ``hvv`` (N,)."""
        from designer.synthesis.noilc import _kernels as kn

        pr = self._pairs()
        if pr is None:
            kn.factor(self.a, self.blocks, self.b, co, do, weights, rho, kgain, hvv)
        else:
            kn.factor_modal(pr[0], pr[1], pr[3], self.b, co, do, weights, rho, kgain, hvv)

    def solve(self, co, do, kgain, hvv, qo, f):
        """LQ solve (:func:`._kernels.solve`): ``(v, w)`` with ``w`` the outputs ``(co, do)`` of ``v``."""
        from designer.synthesis.noilc import _kernels as kn

        qo, f = np.ascontiguousarray(qo, float), np.ascontiguousarray(f, float)
        pr = self._pairs()
        if pr is None:
            return kn.solve(self.a, self.blocks, self.b, co, do, kgain, hvv, qo, f)
        return kn.solve_modal(pr[0], pr[1], pr[2], pr[3], self.b, co, do, kgain, hvv, qo, f)


def _impulse(a, b, c, d, n):
    h = np.empty((n, c.shape[0]))
    h[0] = d
    x = b.copy()
    for k in range(1, n):
        h[k] = c @ x
        x = a @ x
    return h


def modal_form(a, b, c, d, cond_max: float | None = None, check_samples: int = 400) -> ModalRealisation:
    """Real block-diagonal (modal) realisation with balanced blocks, or a balanced dense fallback.

    Parameters
    ----------
    a, b, c, d : array_like
        Discrete single-input system, shapes (n, n), (n,), (p, n), (p,).
    cond_max : float, optional
        Largest accepted condition number of the eigenvector basis (default
        :data:`MODAL_COND_MAX`).
    check_samples : int
        Length of the impulse response compared with the original
        realisation (relative error must stay below ``1e-9``).

    Returns
    -------
    ModalRealisation
        ``form="modal"``: each complex pair ``sigma +- j omega`` becomes
        the block ``[[sigma, omega], [-omega, sigma]]`` (basis ``[Re v,
        Im v]``), each block scaled so that its input and output vectors
        have equal norms. ``form="dense"`` otherwise (diagonal balancing of
        ``A``; same results, O(n^2) per sample).
    """
    import scipy.linalg as sla

    cond_max = MODAL_COND_MAX if cond_max is None else float(cond_max)
    a = np.asarray(a, float)
    b = np.asarray(b, float).ravel()
    c = np.atleast_2d(np.asarray(c, float))
    d = np.atleast_1d(np.asarray(d, float))
    n = a.shape[0]
    h_ref = _impulse(a, b, c, d, check_samples)
    scale = max(np.abs(h_ref).max(), 1e-300)
    try:
        lam, vec = np.linalg.eig(a)
        cols, bounds, used = [], [0], np.zeros(n, bool)
        for i in np.argsort(-np.abs(lam), kind="stable"):
            if used[i]:
                continue
            used[i] = True
            if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
                v = vec[:, i]
                v = np.real(v * np.exp(-1j * np.angle(v[np.argmax(np.abs(v))])))
                cols.append(v / np.linalg.norm(v))
                bounds.append(bounds[-1] + 1)
                continue
            free = np.flatnonzero(~used)
            j = free[np.argmin(np.abs(lam[free] - np.conj(lam[i])))]
            used[j] = True
            v = vec[:, i] if lam[i].imag > 0 else vec[:, j]
            nv = np.linalg.norm(v)
            cols += [v.real / nv, v.imag / nv]
            bounds.append(bounds[-1] + 2)
        t = np.column_stack(cols)
        cond = float(np.linalg.cond(t))
        if not (np.isfinite(cond) and cond <= cond_max):
            raise np.linalg.LinAlgError(f"eigenvector basis condition {cond:.3g}")
        tinv = np.linalg.inv(t)
        am = tinv @ a @ t
        blocks = np.array(bounds, dtype=np.int64)
        mask = np.zeros((n, n), bool)
        for i0, i1 in zip(blocks[:-1], blocks[1:]):
            mask[i0:i1, i0:i1] = True
        off = np.abs(am[~mask]).max() if (~mask).any() else 0.0
        if off > 1e-9 * max(1.0, np.abs(am).max()):
            raise np.linalg.LinAlgError(f"not block diagonal after the transform ({off:.3g})")
        am[~mask] = 0.0
        bm, cm = tinv @ b, c @ t
        for i0, i1 in zip(blocks[:-1], blocks[1:]):
            nb, nc = np.linalg.norm(bm[i0:i1]), np.linalg.norm(cm[:, i0:i1])
            if nb > 0 and nc > 0:
                alpha = np.sqrt(nb / nc)
                t[:, i0:i1] *= alpha
                bm[i0:i1] /= alpha
                cm[:, i0:i1] *= alpha
        form = "modal"
    except np.linalg.LinAlgError:
        am, (dscale, _) = sla.matrix_balance(a, permute=False, separate=True)
        t = np.diag(dscale)
        bm, cm = b / dscale, c * dscale
        blocks = np.array([0, n], dtype=np.int64)
        cond = float(dscale.max() / dscale.min())
        form = "dense"
    out = ModalRealisation(np.ascontiguousarray(am), np.ascontiguousarray(bm), np.ascontiguousarray(cm),
                           np.ascontiguousarray(d), blocks, t, cond, form)
    h = _impulse(out.a, out.b, out.c, out.d, check_samples)
    err = np.abs(h - h_ref).max() / scale
    if err > 1e-9:
        if form == "modal":
            return modal_form(a, b, c, d, cond_max=0.0, check_samples=check_samples)
        raise SpecError(f"could not build a well-scaled realisation (impulse response error {err:.3g})")
    return out


@dataclass(frozen=True)
class TrialModel:
    """One trial of the loop seen from the learning input: ``u -> (y, z_1, ..., z_m)``.

    Parameters
    ----------
    ss : StateSpace
        Discrete, stable, one input (the learning input), outputs ``(y, *z)``.
    n_samples : int
        Samples per trial ``N``.

    Notes
    -----
    Build it with :meth:`from_loop`. The closed loop starts every trial from
    rest (zero state), so trial ``j+1`` differs from trial ``j`` by
    ``G (u_{j+1} - u_j)`` (report eq. 4.6 without the non-repeatable terms).
    """

    ss: StateSpace
    n_samples: int
    modal: ModalRealisation = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if not self.ss.is_discrete:
            raise SpecError("the NOILC trial model needs a discrete loop")
        if self.ss.n_inputs != 1:
            raise SpecError(f"the NOILC trial model has one learning input, got {self.ss.n_inputs}")
        if not self.ss.is_stable():
            raise SpecError(f"the loop must be stable for ILC; max |pole| = {self.ss.max_pole_radius():.6g}")
        n = int(self.n_samples)
        if n != self.n_samples or n < 2:
            raise SpecError(f"n_samples must be an integer >= 2, got {self.n_samples!r}")
        object.__setattr__(self, "n_samples", n)
        object.__setattr__(self, "modal", modal_form(self.ss.a, self.ss.b[:, 0], self.ss.c, self.ss.d[:, 0]))

    @staticmethod
    def from_loop(loop: StateSpace, n_samples: int, u: str = "r", y: str = "y",
                  z: tuple[str, ...] = ("i",)) -> "TrialModel":
        """Select ``u -> (y, *z)`` from a closed loop (e.g. :func:`~designer.simulation.loop.closed_loop`).

        Parameters
        ----------
        loop : StateSpace
            Closed loop with named inputs and outputs.
        n_samples : int
            Samples per trial.
        u : str
            Input carrying the learning signal (``"r"``: ``T_u = r -> y``).
        y : str
            Position output (the error is ``e = y_d - y``).
        z : tuple of str
            Outputs that may be constrained (``"i"``: actuator current).
        """
        z = (z,) if isinstance(z, str) else tuple(z)
        return TrialModel(loop.select(u, [y, *z]), n_samples)

    @property
    def ts_s(self) -> float:
        """Sample time [s]."""
        return self.ss.ts_s

    @property
    def y_name(self) -> str:
        """Name of the position output."""
        return self.ss.output_names[0]

    @property
    def z_names(self) -> tuple[str, ...]:
        """Names of the constraint outputs."""
        return self.ss.output_names[1:]

    def impulse(self, n: int | None = None) -> np.ndarray:
        """Impulse responses ``h[k]`` (n, 1 + m) of ``(y, *z)`` from the modal realisation."""
        n = self.n_samples if n is None else int(n)
        v = np.zeros(n)
        v[0] = 1.0
        return self.modal.simulate(v)

    def simulate(self, u) -> dict[str, np.ndarray]:
        """Outputs ``{name: (N,)}`` for the learning input ``u`` from rest."""
        u = np.asarray(u, float)
        if u.shape != (self.n_samples,):
            raise SpecError(f"u must have shape ({self.n_samples},), got {u.shape}")
        w = self.modal.simulate(u)
        return {name: w[:, i].copy() for i, name in enumerate(self.ss.output_names)}

    def lifted(self, output: str | None = None, max_bytes: float = 2e9) -> np.ndarray:
        """Dense lifted matrix (N, N), lower-triangular Toeplitz, of one output (default ``y``).

        Raises
        ------
        SpecError
            If ``N^2 * 8`` bytes exceed ``max_bytes`` (N = 26 400 needs 5.6 GB:
            use the structured solvers).
        """
        import scipy.linalg as sla

        n = self.n_samples
        if 8.0 * n * n > max_bytes:
            raise SpecError(f"a dense lifted matrix at N = {n} needs {8.0 * n * n / 1e9:.2f} GB "
                            f"(> {max_bytes / 1e9:.2f} GB); use the Riccati or structured solver")
        name = self.y_name if output is None else output
        if name not in self.ss.output_names:
            raise SpecError(f"unknown output '{name}'; available: {list(self.ss.output_names)}")
        h = self.impulse()[:, self.ss.output_names.index(name)]
        return sla.toeplitz(h, np.zeros(n))
