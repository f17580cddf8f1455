"""The limits diagnosis of constrained NOILC (designer.synthesis.ilc.noilc.feasibility) against an independent
computation: the smallest error within the current limits is the lifted QP with the change weight at 0, solved
by cvxpy + Clarabel on dense lifted matrices (the diagnosis solves it with a change weight of 1e-6, which the
tolerance covers) of the loop's own realisation (stand-in loop, short trial); the first
trial's standing against the limits is read off its current directly.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from benchmarks._standin import standin_case
from conftest import tol
from designer.plants import NSS_TS_S
from designer.synthesis.ilc.noilc import NoilcSpec, limit_diagnosis, noilc_problem
from designer.synthesis.ilc.noilc.feasibility import PHASES, reference_phases, sample_ranges

N = 300


@pytest.fixture(scope="module")
def case():
    return standin_case(N, current_frac=0.0, step_frac=0.0, band_frac=0.0)


def _lifted_min_error(case, i_max, di_max):
    """min ||e_1 - G v|| s.t. |i_1 + G_i v| <= i_max, |D (i_1 + G_i v)| <= di_max (cvxpy + Clarabel, dense)."""
    import cvxpy as cp

    h = case["model"].ss.impulse(N)  # columns y, i
    g_y, g_i = sla.toeplitz(h[:, 0], np.zeros(N)), sla.toeplitz(h[:, 1], np.zeros(N))
    d1 = np.eye(N) - np.eye(N, k=-1)
    e0, i0 = case["e0"], case["z0"]["i"]
    v = cp.Variable(N)
    i_new = i0 + g_i @ v
    prob = cp.Problem(cp.Minimize(cp.sum_squares(e0 - g_y @ v)),
                      [cp.abs(i_new / i_max) <= 1, cp.abs(d1 @ i_new / di_max) <= 1])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return float(np.sqrt(prob.value))


@pytest.mark.parametrize("frac", [0.8, 1.1])
def test_smallest_error_within_the_limits_matches_the_lifted_qp(case, frac):
    i0 = case["z0"]["i"]
    i_max = frac * float(np.abs(i0).max())
    di_max = 1.1 * float(np.abs(np.diff(i0, prepend=0.0)).max())
    prob = noilc_problem(case["model"], NoilcSpec(change_weight=1e-3, current_max_a=i_max, current_step_max_a=di_max))
    d = limit_diagnosis(prob, case["e0"], case["u0"], i0, case["y_d"], NSS_TS_S)
    assert d.first_within_limits == (frac > 1)
    assert d.first_peak_current_a == float(np.abs(i0).max()) and d.current_max_a == i_max
    assert d.first_l2_tp == pytest.approx(float(np.linalg.norm(case["e0"])), rel=tol(1e-9))
    ref = _lifted_min_error(case, i_max, di_max)
    assert d.min_error_l2_tp == pytest.approx(ref, rel=tol(1e-5))
    if frac > 1:  # the first trial is feasible: the smallest error is at most its error
        assert d.min_error_l2_tp <= d.first_l2_tp and not d.exceed_ranges_s
    else:  # the limit excludes the first trial: it binds at the optimum, where the first trial exceeds it
        assert d.exceed_ranges_s and d.binding_samples > 0
        assert "optimal" in d.status and sum(d.binding_phases.values()) == pytest.approx(1.0)
    assert d.min_error_kkt <= tol(1e-6)


def test_reference_phases_and_ranges():
    """A rest - accelerate - coast - decelerate - rest profile: each phase where it is, ranges of a mask."""
    a = np.r_[np.zeros(10), np.ones(20), np.zeros(30), -np.ones(20), np.zeros(20)]
    v = np.cumsum(a)
    y = np.cumsum(v)
    ph = reference_phases(y)
    assert PHASES[ph[5]] == "at rest" and PHASES[ph[20]] == "accelerating"
    assert PHASES[ph[45]] == "constant velocity" and PHASES[ph[70]] == "decelerating" and PHASES[ph[95]] == "at rest"
    m = np.zeros(100, bool)
    m[[3, 4, 5, 9, 40]] = True
    assert sample_ranges(m, 0.5) == ((1.5, 2.5), (4.5, 4.5), (20.0, 20.0))
    assert sample_ranges(m, 0.5, gap_samples=3) == ((1.5, 4.5), (20.0, 20.0))
