"""DOB design from measured FRD data alone (problems/nss_frd.toml) against the model-based design.

Reference values: the data were made from the NSS Ver.1 sampled plant plus
1 % complex noise (problems/data/make_nss_frd.py), whose flexible modes in
the fitting band are 3, 4.1, 5, 8.2 and 12.3 kHz with zeta 0.005, 0.02,
0.001, 0.02, 0.02 (the NSS benchmark's model). The model-based designs are
:func:`design_dob` on the NSS Ver.1 model with the tables of
problems/nss_spiral.toml (continuous-magnitude fit) and with the tables of
problems/nss_frd.toml (sampled-magnitude fit, as the data require).

Checked against the model: the identified centres and dampings (the 12.3 kHz
mode, whose fitting window reaches the end of the data, has the widest
tolerance); the mode peaks, equal to the model's ``|r| / (2 zeta K0)`` after
the ZOH's sinc attenuation; the notch coefficients x against the model fit
with the same tables (the continuous fit of nss_spiral differs by a modelling
choice, not by the data); the Q cutoffs of both DOBs against the model
designs.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import tol
from designer.errors import SpecError
from designer.pipeline.runner import run_stages
from designer.plants import NSS_TS_S
from designer.plants.spec import build_plant
from designer.pipeline.registry import load_problem
from designer.problem.spec import canonical_json
from designer.synthesis.dob.design import design_dob

ROOT = Path(__file__).resolve().parents[1]
TRUE_MODES = ((3000.0, 0.005, 0.01), (4100.0, 0.02, 1.0), (5000.0, 0.001, 0.03), (8200.0, 0.02, 1.0),
              (12300.0, 0.02, 1.0))  # (f_hz, zeta, |residue| / K0) of NSS Ver.1 in the band


@pytest.fixture(scope="module")
def frd_problem():
    return load_problem(ROOT / "problems" / "nss_frd.toml")


@pytest.fixture(scope="module")
def frd_plant(frd_problem):
    return build_plant(frd_problem.section("plant"), frd_problem.ts_s, frd_problem.base_dir)


@pytest.fixture(scope="module")
def frd_design(frd_problem, frd_plant):
    p = frd_problem
    return design_dob(frd_plant, p.section("shaping"), p.section("dob"), p.section("loop"))


@pytest.fixture(scope="module")
def model_plant():
    sp = load_problem(ROOT / "problems" / "nss_spiral.toml")
    return build_plant(sp.section("plant"), sp.ts_s)


@pytest.fixture(scope="module")
def model_design(model_plant):
    """The shipped model-based design (nss_spiral.toml tables)."""
    sp = load_problem(ROOT / "problems" / "nss_spiral.toml")
    return design_dob(model_plant, sp.section("shaping"), sp.section("dob"), sp.section("loop"))


@pytest.fixture(scope="module")
def model_same_tables(frd_problem, model_plant):
    """The model-based design with the FRD problem's tables (sampled-magnitude fit)."""
    p = frd_problem
    return design_dob(model_plant, p.section("shaping"), p.section("dob"), p.section("loop"))


@pytest.fixture(scope="module")
def frd_run(frd_problem):
    return run_stages(frd_problem)


def test_identified_modes_match_the_true_nss_modes(frd_design):
    ident = frd_design.shaping.identified
    assert len(ident) == len(TRUE_MODES)
    for m, (f, z, res) in zip(ident, TRUE_MODES):
        assert abs(m.f_hz / f - 1) < (1e-3 if f > 12000 else 6e-5), (m.f_hz, f)
        assert abs(m.zeta / z - 1) < (0.035 if f > 12000 else 0.01), (m.zeta, z)
        # mode peak over K0/w^2: |r|/(2 zeta K0) of the model, times the ZOH's |sinc| (sampled data)
        ref = 20 * np.log10(res / (2 * z)) + 20 * np.log10(abs(np.sinc(f * NSS_TS_S)))
        assert m.dominance_db == pytest.approx(ref, abs=0.5)
        assert m.fit_residual < 0.03  # the 1 % noise of the data
        if np.isfinite(m.zeta_half_power):  # half-power cross-check where the peak is prominent
            assert abs(m.zeta_half_power / z - 1) < 0.1


def test_same_notches_as_the_model_based_design(frd_design, model_design):
    fr = [n.f_hz for n in frd_design.shaping.notches]
    fm = [n.f_hz for n in model_design.shaping.notches]
    assert fm == [4100.0, 5000.0, 8200.0, 12300.0]
    assert np.allclose(fr, fm, rtol=1e-3)  # the 3 kHz mode (peak 0 dB over K0/s^2) is not notched by either
    assert frd_design.shaping.selection == "identified from the FRD"


def test_notch_x_and_q_cutoffs_close_to_the_model_design(frd_design, model_design, model_same_tables):
    x = np.array(frd_design.shaping.x)
    assert np.allclose(x, model_same_tables.shaping.x, atol=0.03), (x, model_same_tables.shaping.x)
    for d in (model_design, model_same_tables):
        assert frd_design.q_standard.f_c_hz == pytest.approx(d.q_standard.f_c_hz, rel=0.01)
        assert frd_design.q_shaped.f_c_hz == pytest.approx(d.q_shaped.f_c_hz, rel=0.012)
        assert frd_design.delay.delay_added == d.delay.delay_added == 2
        assert frd_design.delay_standard.delay_added == d.delay_standard.delay_added
    # both bind at the same resonances
    assert frd_design.q_standard.binding_f_hz == pytest.approx(4100.0, rel=0.002)
    assert frd_design.q_shaped.binding_f_hz == pytest.approx(5000.0, rel=0.002)


def test_designed_and_verified_on_the_measured_grid(frd_design, frd_plant):
    f = frd_plant.frd.f_hz
    assert frd_design.basis == "frd"
    assert frd_design.q_robust is None and frd_design.q_standard_robust is None
    assert np.all(np.isin(frd_design.shaping.f_hz, f))
    assert np.all(np.isin(frd_design.delay.f_hz, f))
    for q in (frd_design.q_standard, frd_design.q_shaped):
        assert q.verify_points == q.n_points == f.size and q.verified and q.agrees
    fd, _ = frd_design.small_gain_data["shaped, data"][0]
    assert np.array_equal(fd, f)


def test_data_based_stability_statement(frd_design, frd_problem):
    lspec = frd_problem.section("loop")
    for lc in (frd_design.loop_shaped, frd_design.loop_standard):
        (c,) = lc.cases
        assert c.data_based and np.isnan(c.max_pole_radius)
        n = c.nyquist
        assert n.unstable_poles == 0 and n.stable and n.edges_ok
        assert n.phase_change_deg == pytest.approx(180.0, abs=1.0)
        assert n.delta_measured < 0.02 < n.delta_allowed  # A2 at 50 Hz
        assert n.gain_measured < n.gain_allowed  # A3 at 13.1 kHz
        assert c.small_gain_peak < 1
    m = frd_design.pd.margins
    assert m.phase_margin_deg >= lspec.phase_margin_min_deg and m.gain_margin_db >= lspec.gain_margin_min_db
    assert m.output_sensitivity_peak_db <= lspec.output_sensitivity_peak_max_db + tol(1e-9)


def test_frd_controllers_are_stable_on_the_true_plant(frd_design, model_plant):
    """End to end: the controllers designed from the noisy data close a stable loop around the true model."""
    from designer.lti.loop import closed_loop

    for c in (frd_design.shaped, frd_design.standard):
        assert closed_loop(model_plant.discrete.ss, c.ss()).max_pole_radius() < 1


def test_nyquist_count_equals_the_closed_loop_poles(model_design):
    """The data-based count applied to model responses reproduces the pole count of every case (60 loops)."""
    from designer.lti.loop import closed_loop
    from designer.lti.frequency import SchurResponse, resonance_grid
    from designer.synthesis.dob.nyquist import nyquist_count

    d = model_design
    nyq = 0.5 / NSS_TS_S
    n_unstable = 0
    for ctrl in (d.shaped, d.standard):
        k = ctrl.ss()
        for _, p in d.cases:
            f = resonance_grid(1.0, nyq * (1 - 1e-5), 2000, np.concatenate([p.ss.poles(), d.shaping.gs.poles]),
                               NSS_TS_S, 25)
            nc = nyquist_count(f, SchurResponse(p.ss)(f), ctrl, p.continuous.nominal_gain)
            z = int(np.sum(np.abs(closed_loop(p.ss, k).poles()) > 1))
            assert nc.unstable_poles == z
            assert nc.integer_error < tol(1e-6)
            n_unstable += z > 0
    assert n_unstable == 2  # v1-B1-k+0 and v1-B1-k+10, shaped (2 poles each)


def test_stage_summary_coefficients_and_report(frd_run):
    s = frd_run.summary
    assert s["dob"]["robust"].startswith("n/a (FRD only")
    assert s["dob"]["standard_robust"].startswith("n/a (FRD only")
    assert s["dob"]["basis"] == "frd" and s["shaping"]["basis"] == "frd"
    case = s["loop"]["cases"][0]
    assert case["shaped_max_pole_radius"] == "n/a (FRD only)" and case["shaped_stable"]
    assert case["shaped_nyquist"]["unstable_poles"] == 0 and case["standard_nyquist"]["stable"]
    assert len(s["shaping"]["identified_modes"]) == 5
    assert [m["notched"] for m in s["shaping"]["identified_modes"]] == [False, True, True, True, True]
    json.loads(canonical_json(s))
    c = frd_run.coefficients["dob"]
    assert "standard" not in c  # the deployed design only
    for tag in ("shaped",):
        assert c[tag]["pd"]["form"] == "zpk" and c[tag]["q_gni_inv"]["units"] == {"input": "track", "output": "A"}
    out = frd_run.outputs["dob"]
    assert all(x.passed for x in out.certificates), [x for x in out.certificates if not x.passed]
    names = " ".join(x.name for x in out.certificates)
    assert "Nyquist count on the measured data" in names and "measured grid" in names
    assert "poles inside the unit circle" not in names
    figs = [b.name for b in out.section.blocks if hasattr(b, "png")]
    assert figs == ["dob_shaping_fit", "dob_shaping_filter", "dob_q_bounds", "dob_loop"]
    from designer.report.render import render_markdown

    md = render_markdown(frd_run)
    assert "Not certified without a model" in md and "A1" in md
    assert frd_run.order == ["plant", "dob", "export"]
    assert frd_run.summary["export"]["all_passed"]


def test_model_stages_refuse_frd_only_plants(frd_problem):
    # ilc (and robust_ilc) run after spiral, which refuses a plant without a time-domain model
    with pytest.raises(SpecError, match="spiral study needs a plant model"):
        run_stages(dataclasses.replace(frd_problem, stages=("ilc",)))


def test_frd_only_errors(frd_problem, frd_plant):
    p = frd_problem
    with pytest.raises(SpecError, match="deploy"):
        design_dob(frd_plant, p.section("shaping"), dataclasses.replace(p.section("dob"), deploy="robust"),
                   p.section("loop"))
    with pytest.raises(SpecError, match="fit_response"):
        design_dob(frd_plant, dataclasses.replace(p.section("shaping"), fit_response="continuous"),
                   p.section("dob"), p.section("loop"))
    with pytest.raises(SpecError, match="not a mode identified"):
        design_dob(frd_plant, dataclasses.replace(p.section("shaping"), modes_hz=(4500.0,)), p.section("dob"),
                   p.section("loop"))
