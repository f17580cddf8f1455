"""NOILC at the report's full trial length N = 26 400 (1 s at 26.4 kHz), where a dense G needs 5.6 GB.

Checks: the O(N) unconstrained update and the structured constrained update
run at full length with optimality certificates; the active-set path and
the interior-point path give the same update; the reference at full length
is PIQP on the sparse state-space QP (``designer.synthesis.ilc.noilc.sparse_qp``),
which agrees with the structured update within the sum of the two
certified bounds on ``||du - du*||``.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks._standin import standin_case
from conftest import tol
from designer.synthesis.ilc.noilc import RiccatiNoilc, StructuredNoilc, noilc_problem, nominal_trials, solve_piqp

N = 26400


@pytest.fixture(scope="module")
def case():
    c = standin_case(N)
    c["problem"] = noilc_problem(c["model"], c["spec"], band_mask=c["mask"])
    return c


def test_full_length_unconstrained_update(case):
    law = RiccatiNoilc(noilc_problem(case["model"], case["spec_free"]))
    up = law.update(case["e0"], case["u0"])
    assert up.kkt.stationarity <= tol(1e-12)
    e1 = case["y_d"] - case["model"].simulate(up.u_next)["y"]
    assert np.allclose(up.e_pred, e1, rtol=0, atol=tol(1e-9) * np.abs(case["e0"]).max())
    assert np.linalg.norm(e1) < 0.1 * np.linalg.norm(case["e0"])


def test_full_length_constrained_update(case):
    up = StructuredNoilc(case["problem"]).update(case["e0"], case["u0"], case["z0"])
    assert up.status == "optimal" and up.polished
    assert up.kkt.stationarity <= tol(1e-10)
    assert up.kkt.primal_violation <= tol(1e-10)
    assert up.kkt.complementarity <= tol(1e-12)
    assert all(v > 0 for v in up.kkt.n_active.values()), dict(up.kkt.n_active)
    i1 = case["model"].simulate(up.u_next)["i"]
    assert np.abs(i1).max() <= case["spec"].current_max_a * (1 + tol(1e-8))  # simulated trial vs the QP's limit


@pytest.mark.slow
def test_full_length_trials_active_set_equals_interior_point(case):
    p = case["problem"]
    auto = StructuredNoilc(p)
    res = nominal_trials(case["model"], auto, case["y_d"], n_trials=3)
    assert np.all(np.diff(res.e_l2[1:]) <= tol(1e-10) * res.e_l2[1])
    # Re-solve the last update with the interior point only.
    last = res.updates[-1]
    u_prev = np.asarray(last.u_next) - np.asarray(last.du)
    out = case["model"].simulate(u_prev)
    ipm = StructuredNoilc(p, method="ipm").update(case["y_d"] - out["y"], u_prev, {"i": out["i"]})
    assert ipm.solver == "structured-ipm"
    assert np.linalg.norm(ipm.du - last.du) <= tol(1e-9) * np.linalg.norm(last.du)


@pytest.mark.slow
def test_full_length_reference_is_piqp_on_the_sparse_qp(case):
    p = case["problem"]
    law = StructuredNoilc(p)
    up = law.update(case["e0"], case["u0"], case["z0"])
    lo, hi = law._drop_fixed_rows(*p.bounds(case["e0"], case["z0"]))
    sol = solve_piqp(p, p.target(case["e0"]), case["u0"], lo, hi)
    ref = p.make_update(case["e0"], case["u0"], case["z0"], sol.du, sol.lam, solver="piqp", status=sol.status,
                        iterations=sol.iterations, solve_time_s=0.0, bounds=(lo, hi))
    assert ref.kkt.worst <= 1e-6 and up.kkt.worst <= 1e-6
    assert np.linalg.norm(up.du - ref.du) <= up.kkt.du_error_bound + ref.kkt.du_error_bound
    assert abs(up.objective - ref.objective) <= up.kkt.duality_gap + ref.kkt.duality_gap


@pytest.mark.slow
@pytest.mark.xfail(reason="open defect: at full length the tight-band interior point jams (short steps, the "
                          "primal residual stalls above the band) and reaches its iteration limit; the "
                          "PIQP fallback is slow", strict=False)
def test_full_length_tight_error_band_is_solved_and_certified():
    """A band of 2 % of the unconstrained update's largest error at N = 26 400: whichever path answers (the
    structured solver, or PIQP when the structured answer fails its certificate), the update is certified and
    the band holds on the model."""
    c = standin_case(N, current_frac=0.95, step_frac=0.3, band_frac=0.02)
    p = noilc_problem(c["model"], c["spec"], band_mask=c["mask"])
    up = StructuredNoilc(p).update(c["e0"], c["u0"], c["z0"])
    assert up.kkt.worst <= 1e-6 and up.kkt.n_active["band:y"] > 0
    e_max = c["spec"].error_band_track
    assert np.abs(np.asarray(up.e_pred)[c["mask"]]).max() <= e_max * (1 + tol(1e-6))
