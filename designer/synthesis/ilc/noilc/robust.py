"""Robust norm-optimal ILC: weights chosen so that the update contracts on every plant case.

Norm-optimal ILC learning on the nominal loop diverges on a plant case
where ``Re(T_c / T_n) < 0`` at frequencies it learns (:mod:`.contraction`).
:func:`robust_noilc_design` keeps ``We`` and chooses

* ``F``: a Butterworth low-pass on the error (order from
  ``filter_orders``, cutoff ``f_c``), ``|F|^2 = 1 / (1 + (tan(pi f / fs) /
  tan(pi f_c / fs))^(2 n))`` (scipy's digital design, bilinear with
  prewarping);
* ``Ws``: the change weight;
* ``Wr``: a weight on the learnt input ``u - u_1``, the smallest that gives
  ``max phi_c <= 1 - margin`` on every stable case for the ``(F, Ws)``
  (closed form, :func:`.contraction.required_input_weight`),

minimising the predicted nominal error norm after ``design_trials``
updates. The prediction is the stationary one on the DFT bins of the
nominal first-trial error ``e_1``: after ``j`` updates
``e_j = e_1 (Wr + g phi^j) / (g + Wr)`` with ``g = We |F T_n|^2`` and
``phi = Ws / (g + Ws + Wr)``. The search is a grid over ``(log Ws, log f_c)``
per order, refined by Nelder-Mead from the best point; the certificate is
then checked on a grid ``verify_factor`` times denser with its local maxima
refined between grid points (:func:`.contraction.refine_peaks`; ``Wr``
raised to that grid's requirement if needed) and on the lifted matrices of
a short trial.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize as so
import scipy.signal as sig

from designer.errors import InfeasibleDesignError, SpecError
from designer.lti._common import frozen_array
from designer.lti.statespace import StateSpace
from designer.synthesis.ilc.noilc.contraction import (CaseGrid, ContractionCertificate, LoopResponse, case_grid,
                                                      contraction_factor, input_weight_from_products,
                                                      lifted_contraction, refine_peaks, required_input_weight)
from designer.synthesis.ilc.noilc.spec import NoilcSpec, RobustNoilcSpec

__all__ = ["RobustNoilcDesign", "robust_noilc_design", "butterworth_gain2"]

#: Grid of the search per filter order: points in log Ws and in log f_c.
_GRID_WS, _GRID_FC = 10, 16


def butterworth_gain2(f_hz: np.ndarray, cutoff_hz: float, order: int, ts_s: float) -> np.ndarray:
    """``|F|^2`` of scipy's digital Butterworth low-pass of ``order`` at ``cutoff_hz`` (module doc).

    Parameters
    ----------
    f_hz : ndarray
        Frequencies [Hz] (at most Nyquist).
    cutoff_hz : float
        -3 dB frequency [Hz].
    order : int
        Filter order.
    ts_s : float
        Sample time [s].
    """
    ratio = np.tan(np.pi * np.asarray(f_hz, float) * ts_s) / np.tan(np.pi * cutoff_hz * ts_s)
    return 1.0 / (1.0 + ratio ** (2 * int(order)))


@dataclass(frozen=True, kw_only=True)
class RobustNoilcDesign:
    """The robust NOILC weights, their certificate and the predicted nominal learning (module doc).

    Parameters
    ----------
    spec : NoilcSpec
        The update law's settings: ``change_weight = Ws``, ``input_weight = Wr``
        (the law weighs the learnt input ``u - u_1`` with it) and
        ``error_filter_sos = F``; the rest (limits, solver) as in the base spec.
    filter_order : int
        Order of ``F``.
    cutoff_hz : float
        Cutoff of ``F`` [Hz].
    certificate : ContractionCertificate
        Contraction on every stable case (verification grid and lifted check).
    base_factor : Mapping
        ``{case_id: max phi_c}`` of the base (nominal) weights: above 1 where the nominal NOILC diverges.
    predicted_l2_tp : ndarray (design_trials + 1,)
        Predicted nominal error norm after ``0 .. design_trials`` updates [TP].
    base_predicted_l2_tp : ndarray (design_trials + 1,)
        The same for the base weights [TP].
    evaluations : int
        Weight sets evaluated by the search.
    regridded : bool
        ``Wr`` was raised to the verification grid's requirement.
    """

    spec: NoilcSpec
    filter_order: int
    cutoff_hz: float
    certificate: ContractionCertificate
    base_factor: Mapping[str, float]
    predicted_l2_tp: np.ndarray
    base_predicted_l2_tp: np.ndarray
    evaluations: int
    regridded: bool = False

    def __post_init__(self) -> None:
        for name in ("predicted_l2_tp", "base_predicted_l2_tp"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), name=name))
        object.__setattr__(self, "base_factor", dict(self.base_factor))

    def to_dict(self) -> dict:
        """Summary keys (weights, filter, certificate, predictions)."""
        sp = self.spec
        return {"error_weight": sp.error_weight, "change_weight": sp.change_weight, "input_weight": sp.input_weight,
                "input_weight_on": "u - u_1", "filter_order": self.filter_order, "cutoff_hz": self.cutoff_hz,
                "error_filter_sos": [list(r) for r in sp.error_filter_sos],
                "certificate": self.certificate.to_dict(), "base_factor": dict(self.base_factor),
                "predicted_l2_tp": self.predicted_l2_tp.tolist(),
                "base_predicted_l2_tp": self.base_predicted_l2_tp.tolist(), "evaluations": self.evaluations,
                "regridded": self.regridded}


@dataclass(frozen=True, kw_only=True)
class _Prediction:
    """The nominal first-trial error on its DFT bins: ``|E_k|^2`` with Parseval weights and ``We |T_n|^2``."""

    f_hz: np.ndarray
    power: np.ndarray
    gain: np.ndarray
    n: int

    def l2(self, f2: np.ndarray, ws: float, wr: float, updates: np.ndarray) -> np.ndarray:
        """Predicted l2 after each number of ``updates`` (module doc)."""
        g = self.gain * f2
        phi = ws / (g + ws + wr)
        den = g + wr
        ratio = np.where(den > 0, (wr + g * phi[None, :] ** updates[:, None]) / np.where(den > 0, den, 1.0), 1.0)
        return np.sqrt(np.sum(self.power * ratio ** 2, axis=1) / self.n)


def _prediction(nominal: LoopResponse, e1: np.ndarray, error_weight: float) -> _Prediction:
    e1 = np.asarray(e1, float)
    n = e1.size
    spec = np.fft.rfft(e1)
    power = np.abs(spec) ** 2
    power[1:] *= 2.0
    if n % 2 == 0:
        power[-1] /= 2.0
    f = np.fft.rfftfreq(n, nominal.ts_s)
    return _Prediction(f_hz=f, power=power, gain=error_weight * np.abs(nominal(f)) ** 2, n=n)


class _Search:
    """Evaluates weight sets on the design grids: ``Wr`` in closed form, then the predicted nominal l2.

    The grids of all cases are stacked (``Wr`` is the largest any point
    needs), with ``tan(pi f ts)`` kept so that ``|F|^2`` costs one power per point.
    """

    def __init__(self, grids: Mapping[str, CaseGrid], pred: _Prediction, spec: RobustNoilcSpec, ts_s: float) -> None:
        self.pred, self.spec, self.ts = pred, spec, ts_s
        self.bound = 1.0 - spec.margin
        self.updates = np.array([spec.design_trials])
        gs = list(grids.values())
        cat = (lambda xs: np.concatenate(xs) if xs else np.zeros(0))
        self.grid = CaseGrid(f_hz=cat([g.f_hz for g in gs]), mismatch=cat([g.mismatch for g in gs]),
                             gain=cat([g.gain for g in gs]))
        self.t_grid = np.tan(np.pi * self.grid.f_hz * ts_s)
        self.t_pred = np.tan(np.pi * pred.f_hz * ts_s)
        self.lo = np.log10([spec.change_weight_min, spec.cutoff_min_hz])
        self.hi = np.log10([spec.change_weight_max, spec.cutoff_max_hz])
        self.evaluations = 0

    def _f2(self, t: np.ndarray, fc: float, order: int) -> np.ndarray:
        return 1.0 / (1.0 + (t / np.tan(np.pi * fc * self.ts)) ** (2 * order))

    def _shaped(self, fc: float, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(m |F|^2, g |F|^2)`` on the design grids and ``|F|^2`` on the prediction's bins, of one cutoff."""
        f2 = self._f2(self.t_grid, fc, order)
        return self.grid.mismatch * f2, self.grid.gain * f2, self._f2(self.t_pred, fc, order)

    def weights(self, order: int, log_ws: float, log_fc: float,
                shaped: tuple[np.ndarray, ...] | None = None) -> tuple[float, float, float]:
        """``(Ws, f_c, Wr)`` of a point, ``Wr`` the smallest that certifies every case on the design grids
        (``shaped``: :meth:`_shaped` of its cutoff if known)."""
        ws, fc = 10.0 ** log_ws, 10.0 ** log_fc
        mf2, gf2, _ = self._shaped(fc, order) if shaped is None else shaped
        return ws, fc, input_weight_from_products(mf2, gf2, ws, self.bound)

    def cost(self, order: int, x: np.ndarray, shaped: tuple[np.ndarray, ...] | None = None) -> float:
        """Predicted nominal l2 after ``design_trials`` updates (inf outside the search box)."""
        if np.any(x < self.lo) or np.any(x > self.hi):
            return np.inf
        self.evaluations += 1
        shaped = self._shaped(10.0 ** x[1], order) if shaped is None else shaped
        ws, fc, wr = self.weights(order, *x, shaped=shaped)
        return float(self.pred.l2(shaped[2], ws, wr, self.updates)[0])

    def best(self, order: int) -> tuple[float, np.ndarray]:
        """Grid over ``(log Ws, log f_c)``, then Nelder-Mead from its best point: ``(cost, x)``.

        On the grid every cutoff meets every ``Ws``: its ``|F|^2`` terms are computed once per cutoff.
        """
        lws = np.linspace(self.lo[0], self.hi[0], _GRID_WS)
        lfc = np.linspace(self.lo[1], self.hi[1], _GRID_FC)
        shaped = [self._shaped(10.0 ** b, order) for b in lfc]
        vals = np.array([[self.cost(order, np.array([a, b]), shaped[k]) for k, b in enumerate(lfc)] for a in lws])
        i, k = np.unravel_index(np.argmin(vals), vals.shape)
        x0 = np.array([lws[i], lfc[k]])
        step = np.array([lws[1] - lws[0], lfc[1] - lfc[0]])
        res = so.minimize(lambda x: self.cost(order, x), x0, method="Nelder-Mead",
                          options={"initial_simplex": np.array([x0, x0 + [step[0], 0.0], x0 + [0.0, step[1]]]),
                                   "xatol": 1e-3, "fatol": 1e-6 * vals[i, k], "maxfev": 120})
        return (float(res.fun), res.x) if res.fun <= vals[i, k] else (float(vals[i, k]), x0)


def _certificate(nominal: StateSpace, cases: Mapping[str, StateSpace | None], resp: Mapping[str, LoopResponse],
                 spec: RobustNoilcSpec, we: float, ws: float, wr: float, order: int, fc: float,
                 sos: np.ndarray) -> tuple[ContractionCertificate, float]:
    """The certificate on the verification grids (``Wr`` raised there if needed) and the lifted check."""
    ts, bound = nominal.ts_s, 1.0 - spec.margin
    stable = {c: s for c, s in cases.items() if s is not None}
    def f2_fn(f):
        return butterworth_gain2(f, fc, order, ts)

    grids = {c: refine_peaks(case_grid(resp[""], resp[c], we, spec.n_log * spec.verify_factor), resp[""], resp[c],
                             f2_fn, ws, wr, we) for c in stable}
    f2 = {c: f2_fn(g.f_hz) for c, g in grids.items()}
    # A relative 1e-6 above the requirement: the bound holds at the worst point despite rounding.
    wr = max([wr] + [required_input_weight(g, f2[c], ws, bound) for c, g in grids.items()]) * (1.0 + 1e-6)
    # Raising Wr moves the peaks of phi_c: they are located again for the final weights (and Wr raised
    # once more if a peak found there needs it), so the factor is the supremum for the weights certified.
    grids = {c: refine_peaks(g, resp[""], resp[c], f2_fn, ws, wr, we) for c, g in grids.items()}
    f2 = {c: f2_fn(g.f_hz) for c, g in grids.items()}
    wr = max([wr] + [required_input_weight(g, f2[c], ws, bound) * (1.0 + 1e-6) for c, g in grids.items()])
    factor, worst = {}, {}
    for c, g in grids.items():
        phi = contraction_factor(g, f2[c], ws, wr)
        k = int(np.argmax(phi))
        factor[c], worst[c] = float(phi[k]), float(g.f_hz[k])
    lifted = {}
    n = spec.lifted_samples
    if n:
        imp = np.zeros(n)
        imp[0] = 1.0
        fimp = sig.sosfilt(sos, imp)
        hn = nominal.impulse(n)[:, 0]
        lifted = {c: lifted_contraction(hn, s.impulse(n)[:, 0], fimp, we, ws, wr) for c, s in stable.items()}
    cert = ContractionCertificate(
        passed=all(factor[c] <= bound and lifted.get(c, 0.0) < 1.0 for c in factor), bound=bound, factor=factor,
        worst_f_hz=worst, lifted=lifted, lifted_samples=n, unstable=tuple(c for c, s in cases.items() if s is None),
        n_freq=int(sum(g.f_hz.size for g in grids.values())))
    return cert, wr


def robust_noilc_design(spec: RobustNoilcSpec, base: NoilcSpec, nominal: StateSpace,
                        cases: Mapping[str, StateSpace | None], e1_track: np.ndarray) -> RobustNoilcDesign:
    """Robust NOILC weights for the nominal loop and the plant cases (module doc).

    Parameters
    ----------
    spec : RobustNoilcSpec
        Margin, search ranges and grids.
    base : NoilcSpec
        The nominal NOILC settings (``We``, limits and solver are kept; its
        ``Ws`` and ``F`` are the base of :attr:`RobustNoilcDesign.base_factor`).
    nominal : StateSpace
        SISO discrete loop ``r -> y`` the law learns on.
    cases : Mapping
        ``{case_id: SISO loop r -> y}`` of every plant case to certify, ``None``
        for an unstable closed loop (reported, not certified).
    e1_track : ndarray (N,)
        The nominal first-trial error the law is to learn [track].

    Raises
    ------
    SpecError
        A loop that is not SISO and discrete at the nominal loop's sample time.
    InfeasibleDesignError
        If no weight set in the search box certifies every stable case.
    """
    ts = nominal.ts_s
    for cid, s in [("nominal", nominal), *cases.items()]:
        if s is not None and (s.n_inputs != 1 or s.n_outputs != 1 or s.ts_s != ts):
            raise SpecError(f"robust NOILC design: loop {cid} must be SISO r -> y at ts_s = {ts}")
    we = base.error_weight
    stable = {c: s for c, s in cases.items() if s is not None}
    resp = {"": LoopResponse(nominal), **{c: LoopResponse(s) for c, s in stable.items()}}
    grids = {c: case_grid(resp[""], resp[c], we, spec.n_log) for c in stable}
    pred = _prediction(resp[""], e1_track, we)
    search = _Search(grids, pred, spec, ts)
    found = [(*search.best(order), order) for order in spec.filter_orders]
    cost, x, order = min(found, key=lambda t: t[0])
    if not np.isfinite(cost):
        raise InfeasibleDesignError("robust NOILC design: no weights in the search box certify every stable case")
    ws, fc, wr = search.weights(order, *x)
    sos = sig.butter(order, fc, fs=1.0 / ts, output="sos")
    cert, wr_v = _certificate(nominal, cases, resp, spec, we, ws, wr, order, fc, sos)
    rspec = replace(base, change_weight=float(ws), input_weight=float(wr_v),
                    error_filter_sos=tuple(tuple(float(v) for v in row) for row in sos))
    updates = np.arange(spec.design_trials + 1)
    f2 = butterworth_gain2(pred.f_hz, fc, order, ts)
    base_f2 = _base_gain2(base, pred.f_hz, ts)
    base_factor = {c: float(contraction_factor(g, _base_gain2(base, g.f_hz, ts), base.change_weight, 0.0).max())
                   for c, g in grids.items()}
    return RobustNoilcDesign(spec=rspec, filter_order=int(order), cutoff_hz=float(fc), certificate=cert,
                             base_factor=base_factor, predicted_l2_tp=pred.l2(f2, ws, wr_v, updates),
                             base_predicted_l2_tp=pred.l2(base_f2, base.change_weight, 0.0, updates)
                             if base.input_weight == 0 else np.full(updates.size, np.nan),
                             evaluations=search.evaluations, regridded=bool(wr_v > wr * (1.0 + 1e-6)))


def _base_gain2(base: NoilcSpec, f_hz: np.ndarray, ts_s: float) -> np.ndarray:
    """``|F|^2`` of the base spec's shaping filter (1 without one)."""
    f = base.error_filter(ts_s)
    if f is None:
        return np.ones_like(np.asarray(f_hz, float))
    return np.abs(f.siso_freqresp(f_hz)) ** 2
