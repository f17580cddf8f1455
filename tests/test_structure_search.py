"""Joint DOB structure / Q-filter search (report eq. 3.9-3.10, 3.19-3.27).

Reference values: an independent script on NSS Ver.1 (ZOH at
1/26400 s with the 10 us dead time, bilinear (3 tau s + 1)/(tau s + 1)^3,
cutoff 1/(2 pi tau), bound < 1 on a plain log grid 10 Hz - 13.2 kHz):
standard DOB about 515 Hz (binds at the 4.1 kHz mode), the report's three
notches x = (0.41, 0.29, 0.37) with m = 2 about 1.5 kHz (binds at the 5 kHz
mode), plus a 5 kHz notch x4 = 0.02-0.05 about 3.2 kHz (binds just below
5 kHz). Oracles: :func:`designer.synthesis.dob.q_cutoff.cutoff_closed_form`,
:func:`designer.synthesis.dob.shaping.shaping_filter` (matched) and
:func:`designer.synthesis.dob.controller.q_filter`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import tol
from designer.errors import SpecError
from designer.plants import NSS_TS_S
from designer.plants.spec import PlantSpec, build_plant
from designer.synthesis.dob.controller import Q_FAMILIES, nominal_double_integrator, q_filter
from designer.synthesis.dob.notch import Notch, shaping_filter
from designer.synthesis.dob.q_cutoff import cutoff_closed_form
from designer.synthesis.dob.joint.evaluate import (delta_abs, delta_lower_bound, delta_upper_bound, design_grid,
                                               log_design_grid, notch_range, notch_response)
from designer.synthesis.dob.joint.qfamily import max_tau_cutoff, q_family, warped_rad_s
from designer.synthesis.dob.joint.certify import certify_design
from designer.synthesis.dob.joint.search import StructureProblem, fixed_design
from designer.synthesis.dob.joint.spec import DobJointSpec, Structure, candidate_modes

TS = NSS_TS_S
REPORT = [Notch(4100.0, 0.02, 0.41), Notch(8200.0, 0.02, 0.29), Notch(12300.0, 0.02, 0.37)]


@pytest.fixture(scope="module")
def plant():
    return build_plant(PlantSpec(), TS)


@pytest.fixture(scope="module")
def cases(plant):
    return plant.case_models()


@pytest.fixture(scope="module")
def grid(plant):
    return design_grid([plant.discrete], plant.nominal_gain, TS)


# ----------------------------------------------------------------- Q families
@pytest.mark.parametrize("name", sorted(Q_FAMILIES))
def test_q_family_filter_properties(name):
    q = q_filter(1500.0, TS, name)
    assert q.dcgain() == pytest.approx(1.0, rel=tol(1e-9))
    assert np.sum(np.abs(q.zeros + 1) < tol(1e-6)) == 2  # bilinear double zero at z = -1 (relative degree 2)
    assert np.max(np.abs(q.poles)) < 1
    fam = q_family(name)
    f = np.geomspace(1.0, 13000.0, 300)
    u = (warped_rad_s(f, TS) / (2 * np.pi * 1500.0)) ** 2
    assert fam.mag2(u) == pytest.approx(np.abs(q.freqresp(f)) ** 2, rel=tol(1e-9))
    assert fam.g_peak == pytest.approx(np.max(fam.mag2(np.geomspace(1e-3, 1e3, 200001))), rel=1e-6)


def test_equivalent_cutoff_same_rejection_bandwidth():
    """f_c = kappa / (2 pi tau): every family's |1 - Q| crosses 0 dB where binomial3's does (continuous)."""
    assert q_family("binomial3").kappa == 1.0
    w = np.geomspace(0.1, 10, 200001)

    def crossing(name, kappa):
        num, den = Q_FAMILIES[name]
        x = 1j * w * kappa  # j w tau with f_c = 1 (rad/s units): f_tau = f_c / kappa, tau = kappa
        s = np.abs(1 - np.polyval(num, x) / np.polyval(den, x))
        return w[np.flatnonzero(s >= 1)[0]]

    ref = crossing("binomial3", 1.0)
    for name in Q_FAMILIES:
        assert crossing(name, q_family(name).kappa) == pytest.approx(ref, rel=1e-4)


def test_unknown_family_is_an_error():
    with pytest.raises(SpecError, match="unknown Q family"):
        q_filter(1000.0, TS, "chebyshev9")
    with pytest.raises(SpecError, match="q_families"):
        DobJointSpec(q_families=("binomial3", "nope"))
    with pytest.raises(SpecError, match="delay_steps_range"):
        DobJointSpec(delay_steps_range=(3, 1))


# ------------------------------------------------------------- fast evaluation
def test_closed_form_matches_q_cutoff_and_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(10):
        f = np.sort(rng.uniform(5, 13000, 80))
        d = rng.uniform(0.0, 1.3, 80) * (f / 1000.0) ** rng.uniform(0, 2)
        w = warped_rad_s(f, TS)
        ref = cutoff_closed_form(f, d, TS, 0.05, 11000.0)
        assert max_tau_cutoff(w, d, q_family("binomial3"), 0.95, 11000.0)[0] == pytest.approx(ref, rel=tol(1e-9))
        scan = np.geomspace(1, 11000, 20001)
        for name in ("binomial4", "butterworth3"):
            fam = q_family(name)
            got = max_tau_cutoff(w, d, fam, 0.95, 11000.0)[0]
            ok = np.all(np.sqrt(fam.mag2((w[None, :] / (2 * np.pi * scan[:, None])) ** 2)) * d <= 0.95, axis=1)
            best = scan[ok].max() if ok.any() else 0.0
            assert best <= got * (1 + tol(1e-9)) and got <= best * (scan[1] / scan[0]) * (1 + tol(1e-9))


def test_notch_response_equals_matched_shaping_filter(grid):
    notches = [Notch(4100.0 * 1.07, 0.05, 0.4), Notch(5000.0, 0.001, 0.03), Notch(12300.0 * 0.93, 0.02, 0.8)]
    gz = shaping_filter(notches, TS)[1]
    g = notch_response(grid.theta, [n.f_hz for n in notches], [n.zeta for n in notches], [n.x for n in notches], TS)
    assert g[0] == pytest.approx(gz.freqresp(grid.f_hz), rel=tol(1e-9))


def test_fixed_design_equals_filter_based_bound(plant, grid):
    d = fixed_design(grid, REPORT, 2, "binomial3", DobJointSpec(), "report")
    gz = shaping_filter(REPORT, TS)[1]
    n2 = nominal_double_integrator(plant.nominal_gain, TS, 2)
    dd = np.abs(plant.discrete_freqresp(grid.f_hz) * gz.freqresp(grid.f_hz) / n2.freqresp(grid.f_hz) - 1)
    assert d.tau_cutoff_hz == pytest.approx(cutoff_closed_form(grid.f_hz, dd, TS, 0.05, 0.9 * 13200), rel=tol(1e-8))
    assert d.design_peak == pytest.approx(0.95, abs=tol(1e-9))


def test_issue_table_reproduced_on_the_plain_log_grid(plant, grid):
    """The reference table within 5 % on its grid; the resolved grid is lower for the three notches."""
    spec = DobJointSpec()
    g_log = log_design_grid([plant.discrete], plant.nominal_gain, TS, 10.0, 13199.0, 4000)
    std = fixed_design(g_log, [], 0, "binomial3", spec, "std", margin=0.0)
    three = fixed_design(g_log, REPORT, 2, "binomial3", spec, "3", margin=0.0)
    assert std.q_cutoff_hz == pytest.approx(515, rel=0.05) and abs(std.binding_f_hz - 4100) < 50
    assert three.q_cutoff_hz == pytest.approx(1500, rel=0.05) and abs(three.binding_f_hz - 5000) < 30
    for x4 in (0.02, 0.03, 0.05):
        four = fixed_design(g_log, REPORT + [Notch(5000.0, 0.001, x4)], 2, "binomial3", spec, "4", margin=0.0)
        assert four.q_cutoff_hz == pytest.approx(3200, rel=0.05)
        assert 4500 < four.binding_f_hz < 5000
    three_res = fixed_design(grid, REPORT, 2, "binomial3", spec, "3", margin=0.0)
    assert three_res.q_cutoff_hz == pytest.approx(1390, rel=0.02)  # the DOB engineer's resolved-grid value
    assert three_res.q_cutoff_hz < 0.95 * three.q_cutoff_hz  # the log grid misses the top of the 10 Hz wide peak


# --------------------------------------------------------------------- bounds
def test_envelope_and_delta_bounds_hold(plant, grid):
    rng = np.random.default_rng(11)
    boxes = {4100.0: ((0.02, 0.3), (0.02, 0.9), (0.9, 1.1)), 5000.0: ((0.001, 0.05), (0.001, 0.5), (0.95, 1.05))}
    ranges = {f: notch_range(grid.theta, f, *b, TS) for f, b in boxes.items()}
    for _ in range(40):
        pars = []
        for f, (zb, xb, cb) in boxes.items():
            z = np.exp(rng.uniform(*np.log(zb)))
            x = np.exp(rng.uniform(np.log(max(z, xb[0])), np.log(xb[1])))
            pars.append((f * rng.uniform(*cb), z, x))
        for (fc, z, x), r in zip(pars, ranges.values()):
            g = notch_response(grid.theta, [fc], [z], [x], TS)[0]
            assert np.all(np.abs(g) >= r.mag_lo) and np.all(np.abs(g) <= r.mag_hi)
            assert np.all(np.angle(g) >= r.ph_lo) and np.all(np.angle(g) <= r.ph_hi)
        gs = notch_response(grid.theta, [p[0] for p in pars], [p[1] for p in pars], [p[2] for p in pars], TS)
        for m in (1, 3):
            d = delta_abs(grid, gs, m)[0]
            assert np.all(delta_lower_bound(grid, list(ranges.values()), m) <= d + 1e-12)
            assert np.all(delta_upper_bound(grid, list(ranges.values()), [1, 3]) >= d - 1e-12)


def test_envelope_holds_where_the_discrete_notch_is_not_monotone_in_x():
    """A wide x range (up to 0.9): the matched notch's phase between the ends leaves the corners' envelope.

    Random interior points of the box stay inside the lattice envelope; the
    corners-only envelope (``n_x = 2``) is left by more than its 3 degree widening.
    """
    rng = np.random.default_rng(5)
    th = np.linspace(0.01, 0.999 * np.pi, 3000)
    zb, xb, cb = (0.001, 0.1), (0.001, 0.9), (0.95, 1.05)
    env, corners = notch_range(th, 5000.0, zb, xb, cb, TS), notch_range(th, 5000.0, zb, xb, cb, TS, n_x=2)
    z = np.exp(rng.uniform(*np.log(zb), 4000))
    x = np.exp(rng.uniform(np.log(xb[0]), np.log(xb[1]), 4000))
    keep = x >= z
    g = notch_response(th, (5000.0 * rng.uniform(*cb, 4000))[keep, None], z[keep, None], x[keep, None], TS)
    ph, mg = np.angle(g), np.abs(g)
    assert np.all(ph >= env.ph_lo) and np.all(ph <= env.ph_hi)
    assert np.all(mg >= env.mag_lo) and np.all(mg <= env.mag_hi)
    assert max(np.max(ph - corners.ph_hi), np.max(corners.ph_lo - ph)) > 0.01


# --------------------------------------------------------------------- search
def _spec(**kw):
    base = dict(candidate_modes_hz=(4100.0, 5000.0, 8200.0, 12300.0), q_families=("binomial3",),
                delay_steps_range=(2, 3), max_notches=4, width_caps=(0.05, 0.9), polish_structures=1)
    base.update(kw)
    return DobJointSpec(**base)


@pytest.fixture(scope="module")
def nominal(plant, grid):
    spec = _spec()
    pr = StructureProblem(grid, candidate_modes(plant, spec), spec, n_working=spec.working_points)
    return pr, pr.search(polish=spec.polish_structures)


def test_nominal_search_reaches_target_and_is_certified(nominal, plant, cases):
    pr, r = nominal
    assert r.covered
    assert r.best.q_cutoff_hz >= 3000.0  # the target (6x the standard DOB)
    assert r.best.design_peak <= 0.95 + tol(1e-9)
    cert = certify_design(r.best, cases[:1], plant.nominal_gain, TS, pr.spec)
    assert cert.cases[0].points >= 9 * pr.full_grid.size
    assert cert.max_peak < 1.0
    # each optimised record's bound is above what it reached (the bound is valid)
    for rec in r.records:
        if rec.status == "optimised":
            assert rec.objective <= rec.bound + tol(1e-9)


def test_search_never_worse_than_the_report(nominal):
    pr, r = nominal
    assert r.reference is not None
    assert r.best.objective >= r.reference.objective
    # the report's structure itself, optimised, is at least the report's fixed design
    st = Structure(r.reference.structure.modes, 2, "binomial3")
    assert pr.optimise(st).objective >= r.reference.objective - tol(1e-12)


@pytest.mark.parametrize("margin", [0.0, 0.15])
def test_never_worse_than_the_report_without_costs(plant, grid, margin):
    spec = _spec(margin=margin, notch_cost=0.0, phase_cost_per_deg=0.0, delay_cost=0.0, delay_steps_range=(2, 2),
                 max_notches=3, candidate_modes_hz=(4100.0, 8200.0, 12300.0), polish_structures=0)
    pr = StructureProblem(grid, candidate_modes(plant, spec), spec, n_working=spec.working_points)
    r = pr.search()
    assert r.best.q_cutoff_hz >= r.reference.q_cutoff_hz * (1 - tol(1e-12))
    assert r.per_count[3].q_cutoff_hz >= r.reference.q_cutoff_hz * (1 - tol(1e-12))


def test_width_curve_is_monotone(nominal):
    pr, r = nominal
    lo, hi = pr.width_curve(r.best.structure, (0.05, 0.9))
    assert max(n.x for n in lo.notches) <= 0.05 + tol(1e-12)
    assert hi.q_cutoff_hz >= lo.q_cutoff_hz * (1 - tol(1e-9))


def test_robust_search_certified_on_every_plant(plant, cases):
    sub = [cases[i] for i in (0, 4, 8, 14, 19, 24, 29)]  # A1, B1 k+10, C1 k-10, C2, D2, E1, E2 ...
    spec = _spec(delay_steps_range=(3, 4), max_notches=4, polish_structures=1, robust_grid_points=500)
    g = design_grid([p for _, p in sub], plant.nominal_gain, TS, spec.grid_f_min_hz, spec.robust_grid_points,
                    spec.resonance_points)
    pr = StructureProblem(g, candidate_modes(plant, spec), spec, True, True, spec.robust_working_points,
                          label="robust", bound_stride=spec.robust_bound_point_stride)
    r = pr.search(ipopt=False, polish=1)
    assert r.covered and r.n_plants == len(sub)
    assert r.best.objective >= r.reference.objective
    cert = certify_design(r.best, sub, plant.nominal_gain, TS, spec)
    assert cert.cases_passed == len(sub)
    assert cert.max_peak < 1.0


def test_spec_table_and_stage_registered():
    from designer.pipeline.registry import STAGES
    from designer.pipeline.registry import load_problem
    from designer.pipeline.registry import TABLES

    order = list(STAGES)
    assert order.index("disturbances") < order.index("dob_joint") < order.index("spiral")
    assert TABLES["dob_joint"] == "designer.synthesis.dob.joint.spec:DobJointSpec"
    p = load_problem("problems/nss_dob_joint.toml")
    assert "dob_joint" in p.stages and p.section("dob_joint").robust
    assert replace(p.section("dob_joint"), margin=0.1).margin == 0.1
