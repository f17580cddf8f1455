"""Robust FIR learning filter by a second-order cone program (designer.synthesis.ilc.robust_fir, fir_design)."""

import numpy as np
import pytest
from conftest import tol

from designer.errors import InfeasibleDesignError, SpecError
from designer.synthesis.ilc.certificate import convergence_certificate
from designer.synthesis.ilc.filters import q_ilc_response
from designer.synthesis.ilc.fir_design import stop_band_betas
from designer.synthesis.ilc.robust_fir import RobustFirSpec, SpectralWeight, robust_fir_learning, spectral_weight

TS = 1 / 26400


def _delay_loop(f_hz, delay, gain=1.0, pole=0.0):
    """``T(z) = gain z^-delay (1 - pole) / (1 - pole z^-1)`` on ``f_hz``."""
    z = np.exp(2j * np.pi * np.asarray(f_hz) * TS)
    return gain * z ** -delay * (1 - pole) / (1 - pole / z)


def _grid(n=1500):
    return np.linspace(1.0, 0.5 / TS, n)


def test_pure_delay_is_inverted_exactly():
    # reference value: with Q = 1 the band is every frequency and T = z^-3 has the exact FIR inverse L = z^3
    # (preview 3), the unique L with |1 - L T| = 0, so gamma_0 = 0
    f = _grid()
    cases = {"nominal": (f, _delay_loop(f, 3))}
    spec = RobustFirSpec(n_taps=9, preview_samples=4, initial_stride=20, tap_weight=1e-10)  # no tap penalty
    sol = robust_fir_learning(cases, lambda x: np.ones_like(np.asarray(x, float)), TS, spec)
    assert sol.status == "Solved"
    assert sol.gamma_nominal < tol(1e-4)  # the tiny tap and auxiliary weights bias the optimum slightly
    expect = np.zeros(9)
    expect[1] = 1.0  # advance 3 = tap index preview - 3
    np.testing.assert_allclose(sol.learning.causal.taps, expect, atol=tol(1e-3))


def test_robust_design_certifies_every_case_on_a_denser_grid():
    # three loops with gain and pole spread: the program's constraints hold on its grid, and eq. 4.9 (the
    # certificate) on a grid ten times denser
    f = _grid(3000)
    cases = {"nominal": (f, _delay_loop(f, 2, 1.0, 0.3)), "low": (f, _delay_loop(f, 2, 0.7, 0.4)),
             "high": (f, _delay_loop(f, 2, 1.3, 0.2))}
    betas = stop_band_betas(0.6, 2, TS)

    def q_fn(x):
        return q_ilc_response(betas, x, TS)

    spec = RobustFirSpec(n_taps=21, preview_samples=10, slack=2e-4)
    sol = robust_fir_learning(cases, q_fn, TS, spec)
    assert sol.status == "Solved" and sol.duality_gap < tol(1e-6)
    assert sol.max_violation <= 1e-6
    assert sol.n_active <= sol.n_design_points  # the exchange keeps a share of the grid's cones
    fd = _grid(30000)
    dense = {"nominal": (fd, _delay_loop(fd, 2, 1.0, 0.3)), "low": (fd, _delay_loop(fd, 2, 0.7, 0.4)),
             "high": (fd, _delay_loop(fd, 2, 1.3, 0.2))}
    cert = convergence_certificate(q_fn, sol.learning.freqresp, dense, 0.05, 1e-3)
    assert cert.passed, (cert.rho_max, cert.case_margin)
    # gamma bounds hold where Q = 1 on every case (|1 - L T| <= gamma where Q >= q_band, up to the Q factor)
    for cid, (fc, tu) in cases.items():
        q = q_fn(fc)
        band = (q >= spec.q_band) & (fc >= spec.f_min_hz)
        gam = sol.gamma_nominal if cid == "nominal" else sol.gamma_robust
        rho = np.abs(1 - q * sol.learning.freqresp(fc) * tu)
        assert np.all(rho[band] <= 1 - q[band] * (1 - gam) + 5e-3)
    # the nominal plant alone learns at least as fast as with the perturbed cases to respect
    alone = robust_fir_learning({"nominal": cases["nominal"]}, q_fn, TS, spec)
    assert alone.objective <= sol.objective + tol(1e-6)
    # and it is held to the strict eq. 4.9: no growth at all on its grid
    assert np.max(np.abs(1 - q_fn(f) * alone.learning.freqresp(f) * cases["nominal"][1])) <= 1 + tol(1e-8)


def test_stop_band_betas_place_the_zeros_in_the_stop_band():
    assert stop_band_betas(1.0, 3, TS) == ()
    b = stop_band_betas(0.5, 2, TS)
    fz = np.arccos(b) / (2 * np.pi * TS)
    assert np.all((fz > 0.5 * 13200) & (fz < 13200))
    assert np.all(q_ilc_response(b, fz, TS) < 1e-20)


def test_no_preview_on_a_delayed_loop_is_infeasible_with_a_clear_error():
    # Re(z^-1 L) has mean 0 for a causal FIR L, so |1 - Q L z^-1| <= 1 strictly on the nominal plant is impossible
    f = _grid(600)
    with pytest.raises(InfeasibleDesignError, match="preview"):
        robust_fir_learning({"n": (f, _delay_loop(f, 1))}, lambda x: q_ilc_response((), x, TS), TS,
                            RobustFirSpec(n_taps=7, preview_samples=0))


@pytest.mark.parametrize("taps,preview", [(5, 2), (7, 3)])
def test_filter_shape_follows_the_spec(taps, preview):
    f = _grid(600)
    sol = robust_fir_learning({"n": (f, _delay_loop(f, 1))}, lambda x: q_ilc_response((), x, TS), TS,
                              RobustFirSpec(n_taps=taps, preview_samples=preview))
    assert sol.learning.causal.taps.size == taps and sol.learning.preview_samples == preview
    assert not sol.learning.is_offline


def test_lifted_norm_end_effect_and_interior_block():
    # The finite-trial map I - Q L T_u (zero padding at the trial's ends) is not a section of the Toeplitz
    # operator of 1 - Q L T_u: at the end, L's preview reads past the recorded error. Its norm there does
    # not shrink as the trial grows and its top singular vector sits in the last samples, while the interior
    # block's norm is the frequency-domain bound max |1 - Q L T_u| (independent computation: the symbol on
    # a dense grid) to the truncation of a finite section.
    from designer.synthesis.ilc.certificate import (
        lifted_convergence_norms,
        lifted_end_effect,
    )
    from designer.synthesis.ilc.filters import q_ilc

    f = _grid(3000)
    cases = {"nominal": (f, _delay_loop(f, 2, 1.0, 0.3))}
    betas = stop_band_betas(0.6, 2, TS)
    sol = robust_fir_learning(cases, lambda x: q_ilc_response(betas, x, TS), TS,
                              RobustFirSpec(n_taps=21, preview_samples=10))
    q, lrn = q_ilc(betas, TS), sol.learning
    bound = float(np.max(np.abs(1 - q_ilc_response(betas, f, TS) * lrn.freqresp(f) * cases["nominal"][1])))
    trim = 2 * (q.preview_samples + lrn.preview_samples)
    full, inner = [], []
    for n in (200, 400):
        h = np.r_[0.0, 0.0, 0.7 * 0.3 ** np.arange(n - 2)]  # impulse response of the loop: 0.7 z^-2 / (1 - 0.3 z^-1)
        full.append(lifted_convergence_norms(q, lrn, {"c": h}, n)["c"])
        inner.append(lifted_convergence_norms(q, lrn, {"c": h}, n, trim=trim)["c"])
    assert bound <= 1 + tol(1e-8)
    assert min(full) > 1.05 * bound  # the end block exceeds the frequency-domain bound ...
    assert abs(full[1] - full[0]) <= tol(1e-6) * full[0]  # ... by the same amount for any trial length
    assert max(inner) <= bound + tol(1e-6)
    assert inner[1] >= bound - 1e-2
    h = np.r_[0.0, 0.0, 0.7 * 0.3 ** np.arange(198)]
    assert lifted_end_effect(q, lrn, h, 200, trim) >= 0.9


def test_residual_bands_split_the_rms_by_band():
    # reference values: two sines in different bands, the second left after learning; the bands' RMS add in
    # quadrature to the time-domain RMS (Parseval), each sine's RMS is amplitude / sqrt(2)
    from designer.synthesis.ilc.residual import residual_bands

    n = 2640
    t = np.arange(n) * TS
    low, high = np.sin(2 * np.pi * 100 * t), 0.1 * np.sin(2 * np.pi * 3000 * t)
    bands = residual_bands(low + high, high, TS, (0, 200, 1000, 5000, 13200), np.array([50.0, 3000.0]),
                           np.array([0.1, 0.9]))
    first = np.array([b.first_rms_tp for b in bands])
    last = np.array([b.last_rms_tp for b in bands])
    assert np.sqrt(np.sum(first ** 2)) == pytest.approx(np.sqrt(np.mean((low + high) ** 2)), rel=tol(1e-9))
    np.testing.assert_allclose(first[[0, 2]], [1 / np.sqrt(2), 0.1 / np.sqrt(2)], rtol=tol(1e-9))
    np.testing.assert_allclose(last[[0, 2]], [0.0, 0.1 / np.sqrt(2)], atol=tol(1e-9))
    assert bands[0].rho_max == 0.1 and bands[2].rho_max == 0.9 and np.isnan(bands[1].rho_max)


def test_flat_weight_per_hz_on_a_uniform_grid_is_the_grid_mean():
    # equivalence: on a uniform grid a flat density per Hz weighs every point alike, as the plain mean does
    # (Q = 1: no point is dropped, the grid stays uniform)
    f = _grid(1200)
    cases = {"nominal": (f, _delay_loop(f, 2, 1.0, 0.3)), "low": (f, _delay_loop(f, 2, 0.8, 0.4))}

    def q_fn(x):
        return np.ones_like(np.asarray(x, float))

    spec = RobustFirSpec(n_taps=15, preview_samples=7, initial_stride=40)
    flat = SpectralWeight(f_hz=np.array([0.0, 0.5 / TS]), density=np.array([3.0, 3.0]))
    plain = robust_fir_learning(cases, q_fn, TS, spec)
    weighted = robust_fir_learning(cases, q_fn, TS, spec, flat)
    np.testing.assert_allclose(weighted.learning.causal.taps, plain.learning.causal.taps, atol=tol(1e-6))
    assert weighted.objective == pytest.approx(plain.objective, abs=tol(1e-8))


def test_spectral_weight_of_an_error_is_its_smoothed_power_with_a_floor():
    e = np.sin(2 * np.pi * 1000.0 * TS * np.arange(2640))  # 1 kHz, on a bin of the 10 Hz grid
    w = spectral_weight(e, TS, smooth_hz=50.0, floor=1e-3)
    assert w.f_hz[np.argmax(w.density)] == pytest.approx(1000.0, abs=30.0)
    assert w.density.min() == pytest.approx(1e-3 * np.mean(w.density - w.density.min()), rel=tol(1e-9))
    with pytest.raises(SpecError):
        SpectralWeight(f_hz=np.array([0.0, 1.0]), density=np.array([1.0, -1.0]))
