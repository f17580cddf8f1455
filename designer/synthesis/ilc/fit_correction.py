"""A short FIR correction of a fixed learning filter by the cone program of robust_fir (report eq. 4.9, ``Q_ILC = 1``).

A learning filter ``F0`` found otherwise (the least-squares fit of
:mod:`designer.synthesis.ilc.fit_design`) may leave eq. 4.9 violated at a few
frequencies: where ``|T_u|`` is tiny and the fit's phase is wrong, the nominal
plant's ``|1 - F0 T_u,0|`` exceeds 1, and between the design grid's points a
lightly damped perturbed loop may leave the certificate's set. The applied
filter is ``F = F0 + D`` with a short noncausal FIR
``D(z) = z^p sum_k d_k z^-k``: ``g_i = F T_u,i = F0 T_u,i + D T_u,i`` is
affine in the taps ``d_k`` with the offset ``F0 T_u,i``, so every cone of
:mod:`designer.synthesis.ilc.robust_fir` holds with that offset (the nominal
plant strictly, ``|1 - g| <= 1`` with the exchange's hair of margin; the
perturbed cases with the growth slack). The margin cone carries the
certificate's margin where the filter learns (``|g| >= BAND_GAIN / 2``) and a
token margin elsewhere, where eq. 4.9 asks ``|1 - g| <= 1 + eps`` only (the
exact condition is not convex); a point that ``D`` moves into the learning
band gets the full margin from the next round on. Where the margin is the
certificate's, the cone is ``|1 - g| + m |g| <= 1`` without growth slack
(the normalised margin itself); the slack is allowed elsewhere only.

The constraints are taken on each stable case's design grid and, if given,
its verification grid (the certificate's denser grid), by cutting planes:
the first active set is every ``initial_stride``-th point plus the peaks
where ``F0`` itself violates a cone; each round adds every case's worst
violated peaks on both grids, until none is violated by more than
``violation_tol``. The rows of a point (``T_u`` times the FIR's phases) are
built for the active points only; the violation on the whole grids is
evaluated from ``D``'s response (Horner's rule).

The objective keeps ``F0``'s learning: it minimises the mean of
``|D T_u,i|^2`` over the design grid (the nominal plant plus ``w`` times the
other stable cases' mean) plus the tap energy of ``D``: the smallest change
of every case's ``F T_u`` that restores the certificate.
"""

from __future__ import annotations

import time
import numpy as np

from designer.errors import SpecError
from designer.lti.noncausal import Fir, Noncausal
from designer.lti.noncausal import fir_freqresp as fir_response
from designer.synthesis.ilc.certificate import BAND_GAIN, CaseResponses
from designer.synthesis.ilc.robust_fir import RobustFirSolution, RobustFirSpec, _binding, _Case, _solve, _worst_peaks

__all__ = ["fir_response", "combined_fir", "corrected_learning"]


def combined_fir(base: Noncausal, taps: np.ndarray, preview_samples: int) -> Noncausal:
    """``base + z^p sum_k d_k z^-k`` as one noncausal FIR with ``base``'s preview and length.

    Parameters
    ----------
    base : Noncausal
        An FIR with preview (no anticausal part).
    taps : numpy.ndarray
        ``d_k``.
    preview_samples : int
        ``p`` of the correction (at most ``base``'s; its last tap within ``base``'s support).
    """
    b = np.array(base.causal.taps, float)
    start = base.preview_samples - preview_samples
    if start < 0 or start + len(taps) > b.size:
        raise SpecError(f"a correction of {len(taps)} taps and preview {preview_samples} does not fit in the base "
                        f"FIR ({b.size} taps, preview {base.preview_samples})")
    b[start:start + len(taps)] += taps
    return Noncausal(Fir(b, base.causal.ts_s), base.preview_samples, name=base.name)


def _rows(f_hz: np.ndarray, tu: np.ndarray, spec: RobustFirSpec, ts_s: float) -> np.ndarray:
    k = np.arange(spec.n_taps) - spec.preview_samples
    return np.exp(-2j * np.pi * ts_s * np.outer(f_hz, k)) * tu[:, None]


def _base_response(base: Noncausal, f_hz: np.ndarray) -> np.ndarray:
    return fir_response(base.causal.taps, base.preview_samples, f_hz, base.causal.ts_s)


#: Margin of the points outside the learning band (it keeps the cone's auxiliary variable bounded).
_TOKEN_MARGIN = 1e-3


def _margins(g0: np.ndarray, spec: RobustFirSpec) -> np.ndarray:
    """The certificate's margin where the filter learns (``|g| >= BAND_GAIN / 2``: room for ``D``), a token
    margin elsewhere, where eq. 4.9 asks ``|1 - g| <= 1 + eps`` only."""
    return np.where(np.abs(g0) >= 0.5 * BAND_GAIN, spec.margin, _TOKEN_MARGIN)


def _slacks(margin: np.ndarray, slack: float, spec: RobustFirSpec) -> np.ndarray:
    """The growth slack per point: none where the margin is the certificate's (there ``|1 - g| + m |g| <= 1`` is the
    certificate's normalised margin itself), ``slack`` elsewhere."""
    return np.where(margin >= spec.margin, min(slack, 0.0), slack)


def _violation(g: np.ndarray, margin: np.ndarray, slack: np.ndarray) -> np.ndarray:
    return np.abs(1 - g) + margin * np.abs(g) - (1 + slack)


def _objective(design: list[tuple[np.ndarray, np.ndarray, np.ndarray]], spec: RobustFirSpec,
               ts_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """``(P, c, const)`` of the mean ``|D T_u|^2`` over each case's subsampled design grid (module doc)."""
    n_other = max(1, len(design) - 1)
    p = np.zeros((spec.n_taps, spec.n_taps))
    for i, (f, tu, _) in enumerate(design):
        sel = slice(None, None, spec.subsample)
        rows = _rows(f[sel], tu[sel], spec, ts_s)
        w = (1.0 if i == 0 else spec.robust_weight / n_other) / max(1, rows.shape[0])
        p += 2 * w * np.real(rows.conj().T @ rows)
    p += 2 * spec.tap_weight * np.eye(spec.n_taps)
    return p, np.zeros(spec.n_taps), 0.0


def _active_cases(grids: list[tuple], slacks: list[float], margins: list[np.ndarray], active: list[np.ndarray],
                  spec: RobustFirSpec, ts_s: float) -> list[_Case]:
    """The cone program's cases on the active points only (rows, offset ``F0 T_u``, margins and slacks)."""
    out = []
    for (cid, _, (fa, tua, g0)), slack, m, idx in zip(grids, slacks, margins, active):
        rows = _rows(fa[idx], tua[idx], spec, ts_s)
        out.append(_Case(case_id=cid, slack=_slacks(m[idx], slack, spec), f_hz=fa[idx], q=np.ones(idx.size),
                         rows=rows, rows_ri=np.ascontiguousarray(np.stack([rows.real, rows.imag])), offset=g0[idx],
                         margin=m[idx]))
    return out


def _grids(cases: CaseResponses, verify: CaseResponses | None, base: Noncausal) -> list[tuple]:
    """Per stable case: id, design-grid ``(f, T_u, F0 T_u)`` and the union of design and verification grids."""
    out = []
    for cid, pair in cases.items():
        if pair is None:
            continue
        f, tu = (np.asarray(x) for x in pair)
        extra = None if verify is None else verify.get(cid)
        fa, tua = (f, tu) if extra is None else (np.r_[f, extra[0]], np.r_[tu, extra[1]])
        order = np.argsort(fa, kind="stable")  # one increasing grid: the violation's peaks along frequency
        fa, tua = fa[order], tua[order]
        out.append((cid, (f, tu, _base_response(base, f) * tu), (fa, tua, _base_response(base, fa) * tua)))
    return out


def corrected_learning(base: Noncausal, cases: CaseResponses, ts_s: float, spec: RobustFirSpec, *,
                       verify: CaseResponses | None = None) -> RobustFirSolution:
    """``F0 + D`` with the short FIR ``D`` of the module doc (``Q_ILC = 1``).

    Parameters
    ----------
    base : Noncausal
        ``F0``: an FIR with preview, at least as long as ``D`` on both sides.
    cases : Mapping
        ``{case_id: (f_hz, T_u response)}`` on the design grids, the nominal plant first (``None``: unstable).
    ts_s : float
        Sample time [s].
    spec : RobustFirSpec
        Size of ``D`` and the program's tolerances (``q_band`` unused).
    verify : Mapping, optional
        The same cases on the certificate's denser grids (constraints there too).

    Raises
    ------
    InfeasibleDesignError
        If no correction of this size meets the cones.
    SolverError
        If Clarabel does not reach an optimal status otherwise.
    """
    grids = _grids(cases, verify, base)
    obj = _objective([d for _, d, _ in grids], spec, ts_s)
    slacks = [-spec.violation_tol if i == 0 else spec.slack for i in range(len(grids))]
    margins = [_margins(g0, spec) for _, _, (_, _, g0) in grids]
    active = []
    for (_, _, (fa, _, g0)), slack, m in zip(grids, slacks, margins):
        first = _worst_peaks(_violation(g0, m, _slacks(m, slack, spec)), np.zeros(0, int), spec.add_per_round,
                             spec.violation_tol)
        active.append(np.union1d(np.arange(0, fa.size, spec.initial_stride), first))
    t0, iters, rounds, x = time.perf_counter(), 0, 0, np.zeros(spec.n_taps)
    while True:
        data = _active_cases(grids, slacks, margins, active, spec, ts_s)
        used = list(active)
        sol, status, n_cones = _solve(data, [np.arange(idx.size) for idx in used], spec, obj)
        x = np.asarray(sol.x)[:spec.n_taps]
        iters, rounds = iters + int(sol.iterations), rounds + 1
        viol, added = 0.0, 0
        for i, ((_, _, (fa, tua, g0)), slack) in enumerate(zip(grids, slacks)):
            g = g0 + fir_response(x, spec.preview_samples, fa, ts_s) * tua
            # where D moved a point into the learning band, its margin becomes the certificate's (for good)
            raised = np.maximum(margins[i], _margins(g, spec))
            added += int(np.count_nonzero(raised[active[i]] > margins[i][active[i]]))  # an active cone tightened
            margins[i] = raised
            v = _violation(g, raised, _slacks(raised, slack, spec))
            viol = max(viol, float(v.max()) + min(slack, 0.0))
            pick = _worst_peaks(v, active[i], spec.add_per_round, spec.violation_tol)
            if pick.size:
                active[i] = np.union1d(active[i], pick)
                added += pick.size
        if added == 0 or rounds >= spec.max_rounds:
            break
    case, f_b = _binding(data, [np.arange(idx.size) for idx in used], np.asarray(sol.z))
    return RobustFirSolution(
        learning=combined_fir(base, x, spec.preview_samples), objective=float(sol.obj_val + obj[2]),
        gamma_nominal=float("nan"), gamma_robust=float("nan"), status=status,
        duality_gap=float(abs(sol.obj_val - sol.obj_val_dual)), iterations=iters, rounds=rounds, n_active=n_cones,
        n_design_points=sum(g[2][0].size for g in grids), max_violation=viol, binding_case=case, binding_f_hz=f_b,
        solve_time_s=time.perf_counter() - t0)
