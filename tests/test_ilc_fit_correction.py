"""Short FIR correction of a fixed learning filter (designer.synthesis.ilc.fit_correction) and its use by robust_fit."""

import numpy as np
import pytest
from conftest import tol

from designer.lti.noncausal import Fir, Noncausal
from designer.synthesis.ilc.certificate import convergence_certificate
from designer.synthesis.ilc.fit_correction import combined_fir, corrected_learning
from designer.synthesis.ilc.fit_design import NOMINAL_GUARD, FitSpec, robust_fit_design
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.robust_fir import RobustFirSpec
from designer.synthesis.ilc.spec import IlcSpec

TS = 1 / 26400
MARGIN, EPS = 0.05, 1e-3


def _loop(f_hz, delay, gain=1.0, pole=0.0):
    """``T(z) = gain z^-delay (1 - pole) / (1 - pole z^-1)`` on ``f_hz``."""
    z = np.exp(2j * np.pi * np.asarray(f_hz) * TS)
    return gain * z ** -delay * (1 - pole) / (1 - pole / z)


def _cases(n):
    f = np.linspace(1.0, 0.5 / TS, n)
    return {"nominal": (f, _loop(f, 2, 1.0, 0.3)), "low": (f, _loop(f, 2, 0.7, 0.4)),
            "high": (f, _loop(f, 2, 1.3, 0.2))}


def _base():
    """A learning filter that breaks eq. 4.9: the nominal inverse with one sample of advance too many (a phase lead
    that grows with frequency: ``|1 - F T_u| > 1`` above a quarter of the sampling rate)."""
    taps = np.zeros(21)
    taps[7] = 0.9  # advance 3 at preview 10
    taps[8] = -0.3 * 0.9
    return Noncausal(Fir(taps / 0.7, TS), 10)


def _spec(**kw):
    return RobustFirSpec(n_taps=9, preview_samples=4, margin=MARGIN + 0.001, slack=0.9 * EPS, tap_weight=1e-6,
                         initial_stride=1 << 30, add_per_round=20, max_rounds=20, f_min_hz=0.0, **kw)


def _cone_excess(learning, cases, spec):
    """Largest excess over the correction's cones per case (the nominal strict, margins as the program sets them)."""
    out = {}
    for i, (cid, (f, tu)) in enumerate(cases.items()):
        g0 = _base().freqresp(f) * tu
        m = np.where(np.abs(g0) >= 0.025, spec.margin, 1e-3)
        g = learning.freqresp(f) * tu
        slack = np.where(m >= spec.margin, 0.0, 0.0 if i == 0 else spec.slack)
        out[cid] = float(np.max(np.abs(1 - g) + m * np.abs(g) - 1 - slack))
    return out


def test_combined_fir_is_the_sum_of_both_responses():
    rng = np.random.default_rng(4)
    base = Noncausal(Fir(rng.normal(size=31), TS), 15)
    d = rng.normal(size=7)
    f = np.linspace(0.0, 0.5 / TS, 40)
    np.testing.assert_allclose(combined_fir(base, d, 3).freqresp(f),
                               base.freqresp(f) + Noncausal(Fir(d, TS), 3).freqresp(f), atol=tol(1e-10))


def test_correction_holds_every_cone_on_both_grids():
    # property: the returned F satisfies every cone of the program on the design and the denser grid within 1e-7,
    # although the base violates them; the certificate (nominal strict) passes on the denser grid
    # (the cutting planes stop at violation_tol: 1e-8 here)
    design, dense = _cases(400), _cases(4000)
    spec = _spec(violation_tol=1e-8)
    assert max(_cone_excess(_base(), dense, spec).values()) > 1e-2  # the base fails
    sol = corrected_learning(_base(), design, TS, spec, verify=dense)
    assert sol.status == "Solved" and sol.max_violation <= 1e-7  # active cones: to the solver's accuracy
    for grid in (design, dense):
        assert max(_cone_excess(sol.learning, grid, spec).values()) <= 1e-7
    cert = convergence_certificate(lambda x: np.ones_like(np.asarray(x, float)), sol.learning.freqresp, dense,
                                   MARGIN, EPS)
    assert cert.passed and cert.rho_max["nominal"] <= 1 + 1e-9, (cert.rho_max, cert.case_margin)


def _cvxpy_correction(cases, spec):
    """The same program without cutting planes: every cone on every point, in cvxpy (Clarabel)."""
    import cvxpy as cp

    k = np.arange(spec.n_taps) - spec.preview_samples
    d = cp.Variable(spec.n_taps)
    cons, obj = [], 0
    for i, (f, tu) in enumerate(cases.values()):
        rows = np.exp(-2j * np.pi * TS * np.outer(f, k)) * tu[:, None]
        g0 = _base().freqresp(f) * tu
        m = np.where(np.abs(g0) >= 0.025, spec.margin, 1e-3)
        gr, gi = g0.real + rows.real @ d, g0.imag + rows.imag @ d
        slack = -spec.violation_tol if i == 0 else spec.slack
        slack = np.where(m >= spec.margin, min(slack, 0.0), slack)  # no growth slack where the margin is asked
        one_minus = cp.norm(cp.vstack([1 - gr, -gi]), axis=0)
        mag = cp.norm(cp.vstack([gr, gi]), axis=0)
        cons.append(one_minus + cp.multiply(m, mag) <= 1 + slack)
        w = (1.0 if i == 0 else spec.robust_weight / (len(cases) - 1)) / f[::spec.subsample].size
        sub = rows[::spec.subsample]
        obj = obj + w * cp.sum_squares(cp.hstack([sub.real @ d, sub.imag @ d]))
    prob = cp.Problem(cp.Minimize(obj + spec.tap_weight * cp.sum_squares(d)), cons)
    prob.solve(solver="CLARABEL")
    return np.asarray(d.value), prob.value


def test_correction_matches_an_independent_cvxpy_program():
    # the base learns at every point of this case (|F0 T_u| >= BAND_GAIN / 2): the margins are fixed from the start
    cases = _cases(300)
    spec = _spec()
    assert all(np.min(np.abs(_base().freqresp(f) * tu)) >= 0.025 for f, tu in cases.values())
    sol = corrected_learning(_base(), cases, TS, spec)
    d_ref, obj_ref = _cvxpy_correction(cases, spec)
    d = np.asarray(sol.learning.causal.taps) - np.asarray(_base().causal.taps)
    d = d[10 - spec.preview_samples:10 - spec.preview_samples + spec.n_taps]
    # the cutting planes leave violations below violation_tol (1e-6), so the optimum may sit that much outside
    assert sol.objective == pytest.approx(obj_ref, rel=tol(1e-3), abs=tol(1e-8))
    np.testing.assert_allclose(d, d_ref, atol=tol(1e-3) * max(1.0, np.max(np.abs(d_ref))))


def test_robust_fit_design_is_certified_on_the_denser_grid_and_deterministic():
    design, dense = _cases(3000), _cases(30000)
    loops = IlcLoops(ts_s=TS, cases={**design, "unstable": None})
    spec, fit = IlcSpec(learning_model="robust_fit"), FitSpec(n_taps=41, preview_samples=20, correction_taps=15,
                                                              correction_preview_samples=7)
    a = robust_fit_design(spec, loops, fit, verify=dense)
    b = robust_fit_design(spec, loops, fit, verify=dense)
    assert np.array_equal(a.learning.causal.taps, b.learning.causal.taps)
    assert a.correction is not None and a.correction_taps == 15 and a.all_certified and a.cases_stable == 3
    assert a.verify_certificate.passed and a.verify_certificate.rho_max["nominal"] <= 1 + NOMINAL_GUARD
