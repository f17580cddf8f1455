"""The Q_ILC search with its bandwidth table and per-grid cosines (designer.synthesis.ilc.q_design).

Checked against the computation they replace: the bandwidth of each
candidate bisected on the spot and ``q_ilc_response`` evaluated from the
frequencies for every candidate. The same operations run on the same
numbers, so the results are equal, not merely close.
"""

from __future__ import annotations

import numpy as np

from designer.synthesis.ilc import q_design
from designer.synthesis.ilc.certificate import convergence_certificate, rho_and_margin
from designer.synthesis.ilc.filters import REPORT_Q_BETAS, q_bandwidth_hz, q_ilc_response
from designer.synthesis.ilc.q_design import QDesign, widest_certified_q

TS_S = 1 / 26400


def _cases() -> dict:
    """Loops whose resonance (a different one per case) keeps the widest ``Q_ILC`` from certifying them."""
    f = np.geomspace(1.0, 0.5 / TS_S, 700)
    out = {}
    for k, (f_r, depth) in enumerate([(None, 0.0), (6000.0, 0.6), (11500.0, 1.5), (11500.0, 2.5)]):
        t = 1.0 / (1.0 + 1j * f / 9000.0)
        if f_r is not None:
            t = t * (1.0 - depth * np.exp(-((f - f_r) / (0.08 * f_r)) ** 2) * np.exp(1.2j))
        out[f"case{k}"] = (f, t)
    out["unstable"] = None
    return out


def _reference(l_fn, cases, ts_s, margin, growth_tolerance=0.0, max_pairs=8, n_grid=40):
    """The search as it was: bandwidth bisected and ``Q`` evaluated from ``f_hz`` for each candidate."""
    lts = [(pair[0], l_fn(pair[0]) * pair[1]) for pair in cases.values() if pair is not None]

    def feasible(betas):
        for f, lt in lts:
            r, m, _, _ = rho_and_margin(q_ilc_response(betas, f, ts_s), lt)
            if r > 1 + growth_tolerance + 1e-12 or m < margin:  # the rule of q_design, guard included
                return False
        return True

    best, count = None, 0
    for fz in q_design._candidates(ts_s, max_pairs, n_grid):
        betas = tuple(float(np.cos(2 * np.pi * x * ts_s)) for x in fz)
        count += 1
        bw = q_bandwidth_hz(betas, ts_s)
        if best is not None and bw <= best[0]:
            continue
        if feasible(betas):
            best = (bw, betas)
    if best is None:
        return None
    bw, betas = best
    cert = convergence_certificate(lambda f: q_ilc_response(betas, f, ts_s), l_fn, cases, margin, growth_tolerance)
    return QDesign(betas=betas, bandwidth_hz=bw, certificate=cert, certified_set="perturbed", n_evaluated=count,
                   report_betas_bandwidth_hz=q_bandwidth_hz(REPORT_Q_BETAS, ts_s))


def _ones(f_hz):
    return np.ones(np.asarray(f_hz).size, complex)


def test_grid_response_is_bitwise_the_closed_form():
    f = np.linspace(0.0, 0.5 / TS_S, 1001)
    grid = q_design._QGrid(f, TS_S)
    for betas in [(), (-0.3,), REPORT_Q_BETAS, (0.2, -0.5, -0.9, 0.7)]:
        assert grid.response(betas).tobytes() == q_ilc_response(betas, f, TS_S).tobytes()


def test_candidate_table_is_the_bisected_bandwidths_in_order():
    table = q_design._candidate_table(TS_S, 3, 6)
    fzs = list(q_design._candidates(TS_S, 3, 6))
    assert len(table) == len(fzs)
    for (betas, bw), fz in zip(table, fzs):
        want = tuple(float(np.cos(2 * np.pi * x * TS_S)) for x in fz)
        assert betas == want
        assert bw == q_bandwidth_hz(want, TS_S)


def test_widest_certified_q_equals_the_search_it_replaces():
    cases = _cases()
    for margin, eps, n_grid in [(0.1, 0.0, 12), (0.3, 1e-3, 8), (0.05, 0.0, 40)]:
        got = widest_certified_q(_ones, cases, TS_S, margin, eps, max_pairs=4, n_grid=n_grid)
        want = _reference(_ones, cases, TS_S, margin, eps, max_pairs=4, n_grid=n_grid)
        assert (got is None) == (want is None)
        if got is None:
            continue
        assert got.betas == want.betas and got.bandwidth_hz == want.bandwidth_hz
        assert got.n_evaluated == want.n_evaluated
        assert got.report_betas_bandwidth_hz == want.report_betas_bandwidth_hz
        assert repr(got.certificate) == repr(want.certificate)
    # the resonances make the search pick zero pairs (not the widest candidate, eq. 4.10 alone)
    got = widest_certified_q(_ones, cases, TS_S, 0.1, 0.0, max_pairs=4, n_grid=12)
    assert got is not None and len(got.betas) > 0
