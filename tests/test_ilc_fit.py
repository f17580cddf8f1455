"""Long FIR learning filter fitted to the learning bound's optimum (designer.synthesis.ilc.fit_design)."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import tol

from designer.synthesis.ilc.certificate import convergence_certificate
from designer.synthesis.ilc.fit_design import (FitSpec, accepted, fir_matrix, fit_fir, largest_certified_scale,
                                               robust_fit_design)
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.spec import IlcSpec

TS = 1 / 26400


def _loop(f_hz, delay, gain=1.0, pole=0.0):
    """``T(z) = gain z^-delay (1 - pole) / (1 - pole z^-1)`` on ``f_hz``."""
    z = np.exp(2j * np.pi * np.asarray(f_hz) * TS)
    return gain * z ** -delay * (1 - pole) / (1 - pole / z)


def test_fit_matches_a_direct_weighted_least_squares_solve():
    # reference: numpy lstsq (QR/SVD) on the stacked real system sqrt(w) [Re A; Im A] f = sqrt(w) [Re t; Im t]
    rng = np.random.default_rng(3)
    f = np.linspace(0.0, 0.5 / TS, 200)
    target = rng.normal(size=f.size) + 1j * rng.normal(size=f.size)
    w = rng.uniform(0.1, 2.0, f.size)
    taps = fit_fir(f, target, w, 15, 7, TS)
    a = fir_matrix(f, 15, 7, TS)
    sw = np.sqrt(w)[:, None]
    ref = np.linalg.lstsq(np.vstack([sw * a.real, sw * a.imag]),
                          np.r_[sw[:, 0] * target.real, sw[:, 0] * target.imag], rcond=None)[0]
    np.testing.assert_allclose(taps, ref, rtol=0, atol=tol(1e-9) * np.max(np.abs(ref)))


def test_fir_matrix_is_the_noncausal_fir_response():
    from designer.lti.noncausal import Fir, Noncausal

    f = np.linspace(0.0, 0.5 / TS, 50)
    taps = np.arange(9.0) - 3.0
    np.testing.assert_allclose(fir_matrix(f, 9, 4, TS) @ taps, Noncausal(Fir(taps, TS), 4).freqresp(f),
                               atol=tol(1e-10))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_accepted_set_is_star_shaped_and_the_scale_is_the_largest(seed):
    # property: alpha g is accepted for every alpha below the largest certified scale, and not just above it
    rng = np.random.default_rng(seed)
    gs = [0.9 * (rng.uniform(0, 1.2, 400) * np.exp(1j * rng.uniform(-1.6, 1.6, 400))) for _ in range(3)]
    a = largest_certified_scale(gs, 0.05, 1e-3)
    for s in np.linspace(0.0, a, 7):
        assert all(np.all(accepted(s * g, 0.05, 1e-3)) for g in gs)
    if a < 1:
        assert not all(np.all(accepted(min(1.0, a + 1e-6) * g, 0.05, 1e-3)) for g in gs)


def _loops():
    f = np.r_[np.linspace(1.0, 0.5 / TS, 3000)]
    cases = {"nominal": (f, _loop(f, 2, 1.0, 0.3)), "low": (f, _loop(f, 2, 0.7, 0.4)),
             "high": (f, _loop(f, 2, 1.3, 0.2)), "unstable": None}
    return IlcLoops(ts_s=TS, cases=cases)


def test_realised_filter_stays_in_the_certificates_set_on_every_case():
    loops = _loops()
    spec = IlcSpec(learning_model="robust_fit")
    d = robust_fit_design(spec, loops, FitSpec(n_taps=41, preview_samples=20))
    assert 0 < d.alpha <= 1 and d.all_certified and d.cases_stable == 3
    for cid, pair in loops.cases.items():
        if pair is None:
            continue
        f, tu = pair
        assert np.all(accepted(d.learning.freqresp(f) * tu, spec.convergence_margin, spec.growth_tolerance)), cid
        assert d.certificate.case_passed(cid)
    # on a grid ten times denser (smooth loops: the fit grid's points and the certificate's agree between them)
    fd = np.linspace(1.0, 0.5 / TS, 30000)
    dense = {"nominal": (fd, _loop(fd, 2, 1.0, 0.3)), "low": (fd, _loop(fd, 2, 0.7, 0.4)),
             "high": (fd, _loop(fd, 2, 1.3, 0.2))}
    cert = convergence_certificate(lambda x: np.ones_like(np.asarray(x, float)), d.learning.freqresp, dense,
                                   spec.convergence_margin, spec.growth_tolerance)
    assert cert.passed, (cert.rho_max, cert.case_margin)


def test_fit_design_is_deterministic_and_learns():
    loops = _loops()
    spec, fit = IlcSpec(learning_model="robust_fit"), FitSpec(n_taps=41, preview_samples=20)
    a, b = robust_fit_design(spec, loops, fit), robust_fit_design(replace(spec), loops, replace(fit))
    assert np.array_equal(a.learning.causal.taps, b.learning.causal.taps)
    f, tu = loops.cases["nominal"]
    low = f < 2000.0
    assert np.max(np.abs(1 - a.learning.freqresp(f[low]) * tu[low])) < 0.5  # it learns the low band


def test_horner_response_matches_the_noncausal_fir():
    from designer.lti.noncausal import Fir, Noncausal
    from designer.synthesis.ilc.fit_design import fir_response

    rng = np.random.default_rng(5)
    taps = rng.normal(size=251)
    f = np.sort(rng.uniform(0.0, 0.5 / TS, 300))
    direct = np.exp(-1j * np.outer(2 * np.pi * f * TS, np.arange(taps.size) - 125)) @ taps   # the definition
    np.testing.assert_allclose(fir_response(taps, 125, f, TS), direct, rtol=0, atol=tol(1e-10) * np.sum(np.abs(taps)))
    np.testing.assert_allclose(Noncausal(Fir(taps, TS), 125).freqresp(f), direct,
                               rtol=0, atol=tol(1e-10) * np.sum(np.abs(taps)))
