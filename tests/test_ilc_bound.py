"""The learning bound of any certified LTI learning filter (designer.synthesis.ilc.bound, bound_solver)."""

import numpy as np
import pytest
from conftest import tol

from designer.synthesis.ilc.bound import certificate_slack, ideal_error, interpolate_cases, learning_bound, trial_error
from designer.synthesis.ilc.bound_solver import disc_optimum
from designer.synthesis.ilc.certificate import BAND_GAIN

TS = 1 / 26400
M, S = 0.05, certificate_slack(0.05, 1e-3)


def _cases_at_frequencies():
    """Rows of ``T_u`` (nominal first) at a few frequencies: agreeing, spread, thin lens, collapsed, small gain."""
    rng = np.random.default_rng(7)
    rows = [[1.0, 1.02, 0.98],  # nearly equal: x = 1 feasible
            [1.0, 1.3 * np.exp(0.6j), 0.7 * np.exp(-0.5j)],  # spread phases and gains
            [1.0, 1.1 * np.exp(1.4j), 0.9 * np.exp(-1.3j)],  # a thin lens
            [1.0, np.exp(2.0j), np.exp(-2.0j)],  # phases over pi apart: K collapses to O(s)
            [1.0, 0.05 * np.exp(2.5j), 3.0 * np.exp(0.3j)]]  # a small-gain case with a flipped phase
    rows += [[1.0, *(rng.uniform(0.3, 3.0, 4) * np.exp(1j * rng.uniform(-1.5, 1.5, 4)))] for _ in range(3)]
    width = max(len(r) for r in rows)
    return np.array([r + [r[0]] * (width - len(r)) for r in rows], complex)


def _cvxpy_contraction(tu_row):
    import cvxpy as cp

    x = cp.Variable(2)
    cons = []
    for t in tu_row:
        r = t / tu_row[0]
        g = cp.hstack([r.real * x[0] - r.imag * x[1], r.imag * x[0] + r.real * x[1]])  # x r
        cons.append(cp.norm(cp.hstack([1 - g[0], -g[1]])) + M * abs(r) * cp.norm(x) <= 1 + S)
    prob = cp.Problem(cp.Minimize(cp.norm(cp.hstack([1 - x[0], -x[1]]))), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    return prob.value


def test_per_frequency_optimum_matches_cvxpy_clarabel():
    # independent computation: the same convex problem per frequency as an SOC program (cvxpy + Clarabel)
    tu = _cases_at_frequencies()
    opt = disc_optimum(tu, M, S)
    ref = np.array([_cvxpy_contraction(row) for row in tu])
    np.testing.assert_allclose(opt.contraction, ref, atol=tol(1e-6))
    assert np.all(opt.gap <= 1e-6)  # the half-plane lower bound certifies the point found
    assert opt.contraction[0] == 0.0 and opt.contraction[3] > 0.99  # x = 1 feasible; collapsed set


def test_optimum_is_feasible_for_every_case():
    tu = _cases_at_frequencies()
    opt = disc_optimum(tu, M, S)
    g = opt.x[:, None] * tu / tu[:, :1]
    assert np.all(np.abs(1 - g) + M * np.abs(g) <= 1 + S + 1e-9)


def test_certificate_set_lies_inside_the_convex_set():
    # every g the certificate of eq. 4.9 accepts (rho <= 1 + eps; margin m where |g| >= BAND_GAIN) satisfies
    # |1 - g| + m |g| <= 1 + eps + m BAND_GAIN
    rng = np.random.default_rng(3)
    g = rng.uniform(-0.2, 2.2, 200000) + 1j * rng.uniform(-1.2, 1.2, 200000)
    rho, mag = np.abs(1 - g), np.abs(g)
    accepted = (rho <= 1 + 1e-3) & ((mag < BAND_GAIN) | ((1 - rho) >= M * mag))
    assert accepted.sum() > 1000
    assert np.all(rho[accepted] + M * mag[accepted] <= 1 + S + 1e-9)


def _circulant(resp_rfft, n):
    """The ``n x n`` circulant matrix of a real filter given on its ``rfft`` bins."""
    h = np.fft.irfft(resp_rfft, n)
    return np.array([np.roll(h, k) for k in range(n)]).T


def _synthetic_cases(f):
    z = np.exp(2j * np.pi * f * TS)
    nominal = 0.6 / (1 - 0.4 / z) / z
    fast = 0.75 / (1 - 0.25 / z) / z
    slow = 0.45 / (1 - 0.55 / z) / z ** 2
    return {"nominal": (f, nominal), "fast": (f, fast), "slow": (f, slow)}


def test_bound_reduction_matches_a_direct_computation():
    # circular model: e_5 = C^4 e_1 with C the circulant of 1 - F T_u; finite trial: e <- e - W C_T W^T W C_F W^T e
    n = 64
    rng = np.random.default_rng(11)
    e1 = {"nominal": rng.standard_normal(n), "slow": rng.standard_normal(n)}
    cases = _synthetic_cases(np.linspace(0.0, 0.5 / TS, 400))
    b = learning_bound(cases, e1, TS, margin=M, growth_tolerance=1e-3, trials=4)
    f2 = np.fft.rfftfreq(2 * n, TS)
    ids, tu2 = interpolate_cases(cases, f2)
    x2 = disc_optimum(tu2, M, b.slack).x
    c = _circulant(1 - x2[::2], n)
    e5 = np.linalg.matrix_power(c, 4) @ e1["nominal"]
    assert b.reduction_nominal == pytest.approx(1 - np.abs(e5).max() / np.abs(e1["nominal"]).max(), abs=tol(1e-9))
    cf, ct = _circulant(x2 / tu2[:, 0], 2 * n), _circulant(tu2[:, 0], 2 * n)
    w = np.eye(2 * n)[:, :n]
    step = np.eye(n) - w.T @ ct @ w @ w.T @ cf @ w
    e5t = np.linalg.matrix_power(step, 4) @ e1["nominal"]
    assert b.reduction_nominal_trial == pytest.approx(1 - np.abs(e5t).max() / np.abs(e1["nominal"]).max(),
                                                      abs=tol(1e-9))
    np.testing.assert_allclose(trial_error(e1["nominal"], x2 / tu2[:, 0], tu2[:, 0], 4), e5t, atol=tol(1e-9))
    i = ids.index("slow")
    e5s = np.linalg.matrix_power(_circulant(1 - x2[::2] * tu2[::2, i] / tu2[::2, 0], n), 4) @ e1["slow"]
    assert b.reduction_case["slow"] == pytest.approx(1 - np.abs(e5s).max() / np.abs(e1["slow"]).max(),
                                                     abs=tol(1e-9))


def test_one_case_is_learnt_exactly_and_opposite_cases_collapse():
    n = 128
    f = np.linspace(0.0, 0.5 / TS, 300)
    e1 = np.sin(np.arange(n) * 0.3) + 0.1
    alone = learning_bound({"nominal": _synthetic_cases(f)["nominal"]}, {"nominal": e1}, TS, margin=M,
                           growth_tolerance=1e-3)
    assert alone.reduction_nominal == pytest.approx(1.0, abs=tol(1e-9))  # F = 1 / T_u: nothing left
    assert alone.collapse_bands_hz == ()
    _, t = _synthetic_cases(f)["nominal"]
    flipped = learning_bound({"nominal": (f, t), "flipped": (f, -t)}, {"nominal": e1}, TS, margin=M,
                             growth_tolerance=1e-3)
    assert flipped.contraction_ideal.min() > 0.99  # the phases disagree by pi everywhere: F = 0
    assert flipped.collapse_bands_hz[0][0] == 0.0 and flipped.collapse_bands_hz[-1][1] == pytest.approx(0.5 / TS)
    assert flipped.reduction_nominal < 0.05


def test_ideal_error_of_a_constant_factor_scales_the_error():
    e = np.random.default_rng(2).standard_normal(50)
    np.testing.assert_allclose(ideal_error(e, np.full(26, 0.5), 3), e / 8, atol=tol(1e-10))
