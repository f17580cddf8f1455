"""Fast closed-loop simulation of a plant and a controller (report Fig. 3.21, 4.6).

The loop is simulated as two state-space parts joined by the plant command,
sample by sample in a numba-compiled kernel::

    y[k]  = C_p x_p[k]                        (plant strictly proper: no feedthrough)
    m[k]  = y[k] + d[k] + n[k]
    o[k]  = C_c x_c[k] + D_c [r[k]; m[k]]     (o[0] = i, the plant command; others monitored)
    i_s   = clip(i, -i_max, i_max)            (optional actuator saturation: the nonlinear path)
    x_c  <- A_c x_c + B_c [r[k]; m[k]]
    x_p  <- A_p x_p + B_p (i_s + w[k])

Both state matrices are stored sparse (CSR): the plant is block diagonal
(modal) and the controller a cascade of second-order blocks, so the cost per
sample is close to one multiply-add per non-zero, the physical limit
(see ``benchmarks/simulator.py``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from designer._arrays import frozen_array
from designer.errors import SpecError
from designer.lti._common import check_same_ts
from designer.lti.statespace import StateSpace

__all__ = ["LoopSimulator", "LoopResponse"]

_KERNEL = None


def _kernel():
    """Compile (once per process; cached on disk) the per-sample loop."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    from numba import njit

    @njit(cache=True, fastmath=False, nogil=True)
    def run(ap_ptr, ap_idx, ap_val, bp, bw, cp_idx, cp_val,
            ac_ptr, ac_idx, ac_val, bc_r, bc_m, cc, dc_r, dc_m,
            r, w, d, n, i_max, xp, xc, y_out, m_out, i_out, o_out):
        n_samples = r.shape[0]
        npl = xp.shape[0]
        nct = xc.shape[0]
        n_o = cc.shape[0]
        xp_new = np.empty(npl)
        xc_new = np.empty(nct)
        for k in range(n_samples):
            y = 0.0
            for j in range(cp_idx.shape[0]):
                y += cp_val[j] * xp[cp_idx[j]]
            m = y + d[k] + n[k]
            rk = r[k]
            for o in range(n_o):
                v = dc_r[o] * rk + dc_m[o] * m
                for j in range(nct):
                    v += cc[o, j] * xc[j]
                o_out[o, k] = v
            i_cmd = o_out[0, k]
            if i_max > 0.0:
                if i_cmd > i_max:
                    i_cmd = i_max
                elif i_cmd < -i_max:
                    i_cmd = -i_max
            for row in range(nct):
                acc = bc_r[row] * rk + bc_m[row] * m
                for p in range(ac_ptr[row], ac_ptr[row + 1]):
                    acc += ac_val[p] * xc[ac_idx[p]]
                xc_new[row] = acc
            wk = w[k]
            for row in range(npl):
                acc = bp[row] * i_cmd + bw[row] * wk
                for p in range(ap_ptr[row], ap_ptr[row + 1]):
                    acc += ap_val[p] * xp[ap_idx[p]]
                xp_new[row] = acc
            for row in range(nct):
                xc[row] = xc_new[row]
            for row in range(npl):
                xp[row] = xp_new[row]
            y_out[k] = y
            m_out[k] = m
            i_out[k] = i_cmd

    _KERNEL = run
    return run


def _csr(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(indptr, indices, data)`` of ``a`` in CSR form, explicit zeros dropped."""
    m = sp.csr_matrix(np.asarray(a, float))
    m.eliminate_zeros()
    return (np.ascontiguousarray(m.indptr, dtype=np.int64), np.ascontiguousarray(m.indices, dtype=np.int64),
            np.ascontiguousarray(m.data, dtype=np.float64))


@dataclass(frozen=True, kw_only=True)
class LoopResponse:
    """Signals of one simulated trial (all length N, sample time ``ts_s``).

    Parameters
    ----------
    y_track : numpy.ndarray
        True head position ``y`` [track] (before the output disturbance).
    m_track : numpy.ndarray
        Measured position ``m = y + d + n`` [track].
    i_a : numpy.ndarray
        Plant command after saturation [A] (``w`` not included).
    monitored : dict
        Other controller outputs by name (e.g. ``u``, ``c``, ``ustar``).
    ts_s : float
        Sample time [s].
    """

    y_track: np.ndarray
    m_track: np.ndarray
    i_a: np.ndarray
    monitored: dict = field(default_factory=dict)
    ts_s: float = 0.0

    def __post_init__(self) -> None:
        # Read-only copies that keep NaN and inf: a diverging loop is reported as it ran.
        for name in ("y_track", "m_track", "i_a"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name=name, finite=False))
        object.__setattr__(self, "monitored", {k: frozen_array(v, name=k, finite=False)
                                               for k, v in self.monitored.items()})

    def error_track(self, reference_track: np.ndarray) -> np.ndarray:
        """True tracking error ``y_d - y`` [track]."""
        return np.asarray(reference_track) - self.y_track


class LoopSimulator:
    """Simulator of one plant and one controller (built once, run per trial).

    Parameters
    ----------
    plant : StateSpace
        Discrete plant, strictly proper (``D = 0``), output position [track];
        one input (the current ``i + w`` [A]) or two inputs ``("i", "w")``
        (e.g. a multirate plant from :func:`~designer.lti.loop.multirate_plant`).
    controller : StateSpace
        Inputs ``("r", "m")``, first output the plant command ``"i"``.
    i_max_a : float, optional
        Actuator current limit [A] (saturation); ``None`` for a linear loop.
    monitor : tuple of str
        Controller outputs to record besides ``i``.
    """

    def __init__(self, plant: StateSpace, controller: StateSpace, i_max_a: float | None = None,
                 monitor: tuple[str, ...] = ()):
        self.ts_s = check_same_ts(plant.ts_s, controller.ts_s, "plant and controller")
        if self.ts_s is None:
            raise SpecError("LoopSimulator needs discrete systems")
        if plant.n_outputs != 1 or not (plant.n_inputs == 1 or plant.input_names == ("i", "w")):
            raise SpecError(f"plant must have one output and input i (or inputs i, w); got "
                            f"{plant.input_names} -> {plant.output_names}")
        if np.any(plant.d != 0):
            raise SpecError("plant must be strictly proper (D = 0) for a loop without algebraic coupling")
        if "i" not in controller.output_names or set(controller.input_names) != {"r", "m"}:
            raise SpecError(f"controller must map (r, m) to i; got inputs {controller.input_names}, "
                            f"outputs {controller.output_names}")
        if i_max_a is not None and not i_max_a > 0:
            raise SpecError(f"i_max_a must be positive, got {i_max_a}")
        self.plant = plant
        self.controller = controller
        self.i_max_a = i_max_a
        self.monitor = tuple(monitor)
        outs = ("i",) + self.monitor
        k = controller.select(inputs=["r", "m"], outputs=list(outs))
        self._ap = _csr(plant.a)
        self._bp = np.ascontiguousarray(plant.b[:, 0])
        self._bw = np.ascontiguousarray(plant.b[:, 1] if plant.n_inputs == 2 else plant.b[:, 0])
        cp = plant.c[0]
        nz = np.flatnonzero(cp)
        self._cp = (np.ascontiguousarray(nz, dtype=np.int64), np.ascontiguousarray(cp[nz]))
        self._ac = _csr(k.a)
        self._bc_r = np.ascontiguousarray(k.b[:, 0])
        self._bc_m = np.ascontiguousarray(k.b[:, 1])
        self._cc = np.ascontiguousarray(k.c)
        self._dc_r = np.ascontiguousarray(k.d[:, 0])
        self._dc_m = np.ascontiguousarray(k.d[:, 1])

    @property
    def fingerprint(self) -> str:
        """Digest of the kernel's matrices, limit and monitored outputs (found once).

        Two simulators with the same fingerprint give the same response to the
        same signals, bit for bit.
        """
        fp = self.__dict__.get("_fingerprint")
        if fp is None:
            digest = hashlib.sha1(repr((self.i_max_a, self.monitor)).encode())
            for x in (*self._ap, self._bp, self._bw, *self._cp, *self._ac, self._bc_r, self._bc_m, self._cc,
                      self._dc_r, self._dc_m):
                digest.update(np.ascontiguousarray(x).tobytes())
            fp = self._fingerprint = digest.hexdigest()
        return fp

    @property
    def nnz_per_sample(self) -> int:
        """Multiply-adds per sample (non-zeros touched), for the cost model."""
        return int(self._ap[2].size + 2 * self._bp.size + self._cp[0].size + self._ac[2].size
                   + 2 * self._bc_r.size + self._cc.size + 2 * self._dc_r.size)

    def run(self, r_track: ArrayLike, w_a: ArrayLike | None = None, d_track: ArrayLike | None = None,
            n_track: ArrayLike | None = None, x0: tuple[np.ndarray, np.ndarray] | None = None) -> LoopResponse:
        """Simulate one trial.

        Parameters
        ----------
        r_track : array_like
            Loop reference (the ZPET / ILC output) [track], length N.
        w_a : array_like, optional
            Input force disturbance [A] (default zeros).
        d_track : array_like, optional
            Output disturbance ``eta + nu`` [track].
        n_track : array_like, optional
            Sensor noise [track].
        x0 : tuple of numpy.ndarray, optional
            Initial ``(plant state, controller state)``, e.g. from :meth:`settle`;
            default zero.
        """
        r = np.ascontiguousarray(r_track, dtype=float)
        if r.ndim != 1:
            raise SpecError("r_track must be 1-D")
        n_s = r.size
        sig = []
        for name, x in (("w_a", w_a), ("d_track", d_track), ("n_track", n_track)):
            if x is None:
                sig.append(np.zeros(n_s))
            else:
                x = np.ascontiguousarray(x, dtype=float)
                if x.shape != r.shape:
                    raise SpecError(f"{name} has shape {x.shape}, expected {r.shape}")
                sig.append(x)
        xp, xc = self._initial(x0)
        y = np.empty(n_s)
        m = np.empty(n_s)
        i = np.empty(n_s)
        o = np.empty((1 + len(self.monitor), n_s))
        _kernel()(*self._ap, self._bp, self._bw, *self._cp, *self._ac, self._bc_r, self._bc_m, self._cc,
                  self._dc_r, self._dc_m, r, sig[0], sig[1], sig[2],
                  float(self.i_max_a or 0.0), xp, xc, y, m, i, o)
        mon = {name: o[1 + k] for k, name in enumerate(self.monitor)}
        self._last_state = (xp, xc)
        return LoopResponse(y_track=y, m_track=m, i_a=i, monitored=mon, ts_s=self.ts_s)

    def _initial(self, x0: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray, np.ndarray]:
        if x0 is None:
            return np.zeros(self.plant.n_states), np.zeros(self.controller.n_states)
        xp, xc = (np.array(x, dtype=float) for x in x0)
        if xp.shape != (self.plant.n_states,) or xc.shape != (self.controller.n_states,):
            raise SpecError(f"x0 must be (plant state of {self.plant.n_states}, controller state of "
                            f"{self.controller.n_states}), got {xp.shape}, {xc.shape}")
        return xp, xc

    def settle(self, d_track: ArrayLike, r_track: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Loop state after running with ``d_track`` (and ``r_track``, default 0) from rest.

        Used to start trials in steady track following of a repeatable
        disturbance (the head follows the disk's runout before the spiral
        begins) instead of switching the runout on at ``t = 0``.

        Parameters
        ----------
        d_track : array_like
            Output disturbance of the pre-roll [track].
        r_track : array_like, optional
            Loop reference of the pre-roll [track] (default zeros).

        Returns
        -------
        tuple of numpy.ndarray
            ``(plant state, controller state)`` at the end of the pre-roll.
        """
        d = np.asarray(d_track, float)
        self.run(np.zeros_like(d) if r_track is None else r_track, d_track=d)
        xp, xc = self._last_state
        return xp.copy(), xc.copy()
