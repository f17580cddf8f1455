"""Constrained NOILC: structured solvers vs the dense lifted QP (cvxpy + Clarabel), KKT certificates.

Case (``benchmarks/_standin.py``): stand-in PID + notch loop on the NSS Ver.1
double integrator, a time-scaled spiral-writing trial (report 4.1, Fig. 4.5),
limits on the current ``|i| <= i_max``, ``|i_k - i_{k-1}| <= di_max`` and an
error band on the writing region, set so that each kind binds.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from benchmarks._standin import standin_case
from conftest import tol
from designer.errors import InfeasibleDesignError, SolverError
from designer.synthesis.ilc.noilc import (DenseNoilc, NoilcSpec, RiccatiNoilc, StructuredNoilc, noilc_law,
                                      noilc_problem, nominal_trials)

N = 500


def _rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def case():
    c = standin_case(N, current_frac=0.95, step_frac=0.3, band_frac=0.3)
    c["problem"] = noilc_problem(c["model"], c["spec"], band_mask=c["mask"])
    return c


@pytest.fixture(scope="module")
def solutions(case):
    p, e0, u0, z0 = case["problem"], case["e0"], case["u0"], case["z0"]
    return {
        "auto": StructuredNoilc(p).update(e0, u0, z0),
        "ipm": StructuredNoilc(p, method="ipm").update(e0, u0, z0),
        "clarabel": DenseNoilc(p).update(e0, u0, z0),
        "clarabel+polish": DenseNoilc(p, polish=True).update(e0, u0, z0),
    }


def _dense_kkt(case, du, lam):
    """KKT residuals from dense lifted matrices of the loop's own realisation (independent of the modal form)."""
    spec, model = case["spec"], case["model"]
    h = model.ss.impulse(N)  # columns y, i
    g_y = sla.toeplitz(h[:, 0], np.zeros(N))
    g_i = sla.toeplitz(h[:, 1], np.zeros(N))
    d1 = np.eye(N) - np.eye(N, k=-1)
    e0, u0, i0 = case["e0"], case["u0"], case["z0"]["i"]
    mask = case["mask"]
    rows = [(g_y / spec.error_band_track, e0 / spec.error_band_track - 1, e0 / spec.error_band_track + 1, mask),
            (g_i / spec.current_max_a, -1 - i0 / spec.current_max_a, 1 - i0 / spec.current_max_a, None),
            (d1 @ g_i / spec.current_step_max_a, -1 - d1 @ i0 / spec.current_step_max_a,
             1 - d1 @ i0 / spec.current_step_max_a, None)]
    hess = spec.error_weight * g_y.T @ g_y + (spec.change_weight + spec.input_weight) * np.eye(N)
    grad = -spec.error_weight * g_y.T @ e0 + spec.input_weight * u0
    res = hess @ du + grad
    viol, comp, n_act = 0.0, 0.0, 0
    for r, (e, lo, hi, m) in enumerate(rows):
        m = np.ones(N, bool) if m is None else m
        ev = e @ du
        lr = lam[:, r]
        assert np.all(lr[~m] == 0)
        res = res + e.T @ lr
        viol = max(viol, np.max(np.maximum(lo - ev, ev - hi)[m]))
        comp += float(np.sum(np.where(lr > 0, lr * (hi - ev), -lr * (ev - lo))[m]))  # the duality gap
        n_act += int(np.sum(np.minimum(hi - ev, ev - lo)[m] <= tol(1e-6)))
    stat = np.abs(res).max() / (np.abs(hess @ du).max() + np.abs(grad).max())
    j = float(du @ hess @ du + 2 * grad @ du)
    return stat, viol, comp / max(1.0, abs(j)), n_act


def test_every_kind_of_constraint_is_active(solutions):
    act = solutions["auto"].kkt.n_active
    assert set(act) == {"band:y", "amplitude:i", "step:i"}
    assert all(v > 0 for v in act.values()), act


def test_structured_solvers_match_the_dense_lifted_qp(solutions):
    ref = solutions["clarabel+polish"]
    assert ref.polished
    for name in ("auto", "ipm"):
        up = solutions[name]
        assert up.status == "optimal" and up.polished
        assert _rel(up.du, ref.du) <= tol(1e-9), name
        assert up.objective == pytest.approx(ref.objective, rel=tol(1e-10))
    # Raw Clarabel (gap/feasibility tolerances 1e-10, no polish) stops short of the exact
    # optimum along weakly active rows, by an amount that depends on its version; its cost agrees.
    raw = solutions["clarabel"]
    assert _rel(raw.du, ref.du) <= tol(1e-3)  # against the polished optimum, at Clarabel's stopping accuracy
    assert raw.objective == pytest.approx(ref.objective, rel=tol(5e-8))


@pytest.mark.parametrize("name", ["auto", "ipm", "clarabel+polish", "clarabel"])
def test_kkt_conditions_hold(case, solutions, name):
    up = solutions[name]
    stat, viol, comp, n_act = _dense_kkt(case, np.asarray(up.du), np.asarray(up.multipliers))
    kkt_tol = tol(1e-7) if name == "clarabel" else tol(1e-10)
    assert stat <= kkt_tol
    assert viol <= (tol(1e-7) if name == "clarabel" else tol(1e-10))  # fraction of the limit
    assert comp <= kkt_tol
    assert n_act >= 3
    # The solver-independent certificate in the record says the same.
    assert up.kkt.stationarity <= kkt_tol and up.kkt.primal_violation <= max(kkt_tol, tol(1e-7))
    assert up.kkt.complementarity <= kkt_tol


def test_certificate_complementarity_is_the_duality_gap(case, solutions):
    # Raw Clarabel stops with small products on many rows: the record's complementarity must be their sum
    # (the gap, from dense lifted matrices here), not the largest one
    up = solutions["clarabel"]
    _, _, gap, _ = _dense_kkt(case, np.asarray(up.du), np.asarray(up.multipliers))
    assert gap > 0
    assert up.kkt.complementarity == pytest.approx(gap, rel=tol(1e-6))


def test_unconstrained_update_violates_the_limits(case, solutions):
    p = case["problem"]
    free = RiccatiNoilc(p).update(case["e0"], case["u0"], case["z0"])
    assert free.kkt.primal_violation > 1e-3
    assert free.objective < solutions["auto"].objective


def test_constrained_trials_never_increase_the_error(case):
    law = StructuredNoilc(case["problem"])
    res = nominal_trials(case["model"], law, case["y_d"], n_trials=4)
    # From trial 1 on the previous input is feasible, so ||e|| cannot grow (cost = ||e||^2 + Ws||du||^2).
    assert np.all(np.diff(res.e_l2[1:]) <= tol(1e-10) * res.e_l2[1])
    assert res.e_l2[-1] < res.e_l2[0]
    assert np.all(res.z_linf["i"][1:] <= case["spec"].current_max_a * (1 + tol(1e-9)))
    assert all(u.kkt.worst <= tol(1e-9) for u in res.updates)
    assert all(u.status == "optimal" for u in res.updates)


def test_shaped_error_weight_with_constraints():
    c = standin_case(400, current_frac=0.95, step_frac=0.3, band_frac=0.6)
    sos = ((0.2, 0.0, 0.0, 1.0, -0.8, 0.0),)
    spec = NoilcSpec(change_weight=1e-3, error_filter_sos=sos, current_max_a=c["spec"].current_max_a,
                     current_step_max_a=c["spec"].current_step_max_a, error_band_track=c["spec"].error_band_track)
    p = noilc_problem(c["model"], spec, band_mask=c["mask"])
    a = StructuredNoilc(p).update(c["e0"], c["u0"], c["z0"])
    b = DenseNoilc(p, polish=True).update(c["e0"], c["u0"], c["z0"])
    assert sum(a.kkt.n_active.values()) > 0
    assert _rel(a.du, b.du) <= tol(1e-9)
    assert a.kkt.worst <= tol(1e-10)


def test_infeasible_band_raises(case):
    # T_u = r -> y has relative degree 1: the error of sample 0 cannot change, so a band on
    # sample 0 tighter than |e_j(0)| has no feasible update.
    mask = case["mask"].copy()
    mask[0] = True
    p = noilc_problem(case["model"], case["spec"], band_mask=mask)
    e_j = case["e0"].copy()
    e_j[0] = 2.0 * case["spec"].error_band_track
    with pytest.raises(InfeasibleDesignError, match="PrimalInfeasible"):
        StructuredNoilc(p).update(e_j, case["u0"], case["z0"])
    with pytest.raises(InfeasibleDesignError, match="infeasible"):
        DenseNoilc(p).update(e_j, case["u0"], case["z0"])


def test_non_optimal_status_is_an_error(case):
    p, e0, u0, z0 = case["problem"], case["e0"], case["u0"], case["z0"]
    with pytest.raises(SolverError, match="MaxIterations"):
        StructuredNoilc(p, method="ipm", max_iterations=3).update(e0, u0, z0)
    with pytest.warns(UserWarning), pytest.raises(SolverError, match="status"):
        DenseNoilc(p, solver_options={"max_iter": 3}).update(e0, u0, z0)


def test_noilc_law_picks_the_solver(case):
    loop = case["model"]
    from benchmarks._standin import standin_loop

    free = noilc_law(standin_loop(), NoilcSpec(), N)
    limited = noilc_law(standin_loop(), case["spec"], N, band_mask=case["mask"])
    dense = noilc_law(standin_loop(), NoilcSpec(solver="dense"), N)
    assert isinstance(free, RiccatiNoilc) and isinstance(limited, StructuredNoilc)
    assert isinstance(dense, DenseNoilc)
    assert loop.n_samples == N


def test_dense_block_fallback_gives_the_same_update(case, solutions, monkeypatch):
    # Force the fallback realisation (one balanced dense block, generic kernels).
    import designer.synthesis.ilc.noilc.modal as model_mod

    monkeypatch.setattr(model_mod, "MODAL_COND_MAX", 0.0)
    p = noilc_problem(case["model"], case["spec"], band_mask=case["mask"])
    assert p.sys.form == "dense"
    up = StructuredNoilc(p).update(case["e0"], case["u0"], case["z0"])
    assert _rel(up.du, solutions["auto"].du) <= tol(1e-9)
    assert up.kkt.worst <= tol(1e-10)


def test_unpolished_interior_point_passes_the_certificate(case, solutions):
    # The interior point alone (no active-set polish): its Newton solves are refined on the exact residual,
    # so stationarity does not stall at the Riccati solves' rounding floor as the barrier weights grow; its
    # answer passes the solver-independent certificate and is the dense lifted QP's optimum within the
    # accuracy that certificate guarantees (independent solve: cvxpy + Clarabel, polished).
    p = case["problem"]
    law = StructuredNoilc(p, method="ipm", polish=False)
    up = law.update(case["e0"], case["u0"], case["z0"])
    assert up.solver == "structured-ipm" and not up.polished
    assert up.kkt.worst <= 1e-6
    ref = solutions["clarabel+polish"]
    assert np.linalg.norm(up.du - ref.du) <= up.kkt.du_error_bound + ref.kkt.du_error_bound
    assert abs(up.objective - ref.objective) <= up.kkt.duality_gap + ref.kkt.duality_gap
    assert all(h["r_d"] <= tol(1e-6) for h in law.last_history[1:])
