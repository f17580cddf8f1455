"""The deployed DOB: the joint robust optimum under the small-gain and |S_DOB| limits (the main problem).

Oracles: the NSS benchmark's published Ver.1 parameters (mode table, gain
Kp = 0.9512 / (1e-3 2.54e-7), 10 us input dead time, 26.4 kHz, the 30-case
perturbation rules) discretised here with scipy (ZOH with the fractional
input delay by the augmented matrix exponential), the controller rebuilt from
``coefficients.json`` alone and closed with python-control's
``interconnect``; the notch and Q responses of scipy.signal; exhaustive
evaluation of a small box against the search's bound.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.signal as sig

from conftest import tol
from designer.pipeline.registry import load_problem
from designer.pipeline.runner import run_stages
from designer.plants import NSS_TS_S
from designer.plants.spec import PlantSpec, build_plant
from designer.synthesis.dob.controller import nominal_double_integrator
from designer.synthesis.dob.joint.certify import certify_design
from designer.synthesis.dob.joint.evaluate import design_grid, log_design_grid
from designer.synthesis.dob.joint.qfamily import q_family
from designer.synthesis.dob.joint.robust import robust_optimum
from designer.synthesis.dob.joint.search import StructureProblem, fixed_design
from designer.synthesis.dob.joint.spec import DobJointSpec, Structure, candidate_modes
from designer.synthesis.dob.notch import Notch
from designer.synthesis.dob.relax import smallest_feasible

ROOT = Path(__file__).resolve().parents[1]
TS = NSS_TS_S

# NSS benchmark Ver.1 (published): (f_hz, zeta, g) of modes 2..7; rigid body Kp / s^2.
_KP = 0.9512 / (1e-3 * 2.54e-7)
_MODES = [(4100.0, 0.02, -1.0), (8200.0, 0.02, 1.0), (12300.0, 0.02, -1.0), (16400.0, 0.02, 1.0),
          (3000.0, 0.005, 0.01), (5000.0, 0.001, 0.03)]
_FREQ_SETS = {"A": (0, 0, 0, 0, 0, 0), "B": (15, 15, 10, 10, 5, 5), "C": (-15, -15, -10, -10, -5, -5),
              "D": (15, -15, -10, 10, 5, 5), "E": (-15, 15, 10, -10, -5, -5)}


def _benchmark_cases():
    """The 30 Ver.1 cases from the published rules: ``(case_id, (A, B, C) discrete with the delay state)``."""
    out = []
    for name, pct in _FREQ_SETS.items():
        for gset in (1, 2):
            for dk, lab in ((0.0, "k+0"), (0.10, "k+10"), (-0.10, "k-10")):
                blocks = [(0.0, 0.0, 1.0)] + [(f * (1 + p / 100), z, g * (-1 if gset == 2 and i >= 4 else 1))
                                              for i, ((f, z, g), p) in enumerate(zip(_MODES, pct))]
                n = 2 * len(blocks)
                a, b, c = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
                for k, (f, z, g) in enumerate(blocks):
                    w = 2 * np.pi * f
                    a[2 * k:2 * k + 2, 2 * k:2 * k + 2] = [[0.0, 1.0], [-w * w, -2 * z * w]]
                    b[2 * k + 1, 0] = 1.0
                    c[0, 2 * k] = _KP * g * (1 + dk)
                out.append((f"v1-{name}{gset}-{lab}", _zoh_with_delay(a, b, c, TS, 10e-6)))
    return out


def _zoh_with_delay(a, b, c, ts, tau):
    """ZOH of ``(A, B, C)`` with an input delay ``0 < tau < Ts``; state ``[x; u[k-1]]``."""
    n = a.shape[0]

    def phi_gamma(t):
        m = np.zeros((n + 1, n + 1))
        m[:n, :n], m[:n, n:] = a * t, b * t
        e = sla.expm(m)
        return e[:n, :n], e[:n, n:]

    p_short, g0 = phi_gamma(ts - tau)
    p_tau, g_tau = phi_gamma(tau)
    phi = p_short @ p_tau
    g1 = p_short @ g_tau
    ad = np.block([[phi, g1], [np.zeros((1, n)), np.zeros((1, 1))]])
    bd = np.vstack([g0, [[1.0]]])
    cd = np.hstack([c, [[0.0]]])
    return ad, bd, cd


def _tf(rec):
    """Numerator and denominator in powers of z (descending) of a coefficient-file filter record."""
    s = rec["sos"] if rec.get("form") == "zpk" else rec
    sections = np.asarray(s["sections"], float)
    num, den = sig.sos2tf(sections) if sections.size else (np.array([1.0]), np.array([1.0]))
    k = max(num.size, den.size)
    num, den = np.pad(num, (k - num.size, 0)), np.pad(den, (k - den.size, 0))  # same length: pad leading powers
    return num, np.concatenate([den, np.zeros(int(s.get("delay_samples", 0)))])


@pytest.fixture(scope="module")
def main_dob():
    prob = load_problem(ROOT / "problems" / "nss_spiral.toml")
    return run_stages(dataclasses.replace(prob, stages=("dob",)))


def test_deployed_loop_from_coefficients_is_stable_on_every_case(main_dob):
    """Controller from coefficients.json alone, plants from the published parameters: all 30 loops stable."""
    import control as ct

    rec = main_dob.coefficients["dob"]["shaped"]
    ts = TS
    blocks = {name: ct.ss(ct.tf(*_tf(rec[name]), ts)) for name in ("pd", "q_gni_inv", "q_delay", "shaping")}
    pd = ct.ss(blocks["pd"], inputs="e", outputs="ustar", name="pd")
    qg = ct.ss(blocks["q_gni_inv"], inputs="m", outputs="c1", name="qg")
    qd = ct.ss(blocks["q_delay"], inputs="u", outputs="c2", name="qd")
    gs = ct.ss(blocks["shaping"], inputs="u", outputs="i", name="gs")
    neg = ct.summing_junction(inputs=["-m"], output="e", name="err")
    usum = ct.summing_junction(inputs=["ustar", "-c1", "c2", "d"], output="u", name="usum")  # d: an input
    cases = _benchmark_cases()
    assert len(cases) == 30
    radii = []
    for cid, (a, b, c) in cases:
        plant = ct.ss(a, b, c, 0, ts, inputs="i", outputs="m", name="plant")
        cl = ct.interconnect([plant, pd, qg, qd, gs, neg, usum], inplist=["d"], outlist=["m"], check_unused=False)
        radii.append(float(np.max(np.abs(np.linalg.eigvals(cl.A)))))
    assert max(radii) < 1.0, dict(zip([c for c, _ in cases], radii))


def test_deployed_record_and_roles(main_dob):
    out = main_dob.outputs["dob"]
    d = out.data
    assert d.deploy == "joint" and d.joint is not None and d.replica is not None
    assert d.shaped is d.joint.controller and d.replica is not d.shaped
    j = d.joint
    assert j.loop.n_stable == j.loop.n_total == 30
    assert j.small_gain.max_peak < 1.0 and max(j.s_dob_peak_db) <= j.s_dob_max_db + 1e-6
    deployed = [c for c in out.certificates if c.role == "deployed"]
    assert deployed and all(c.passed for c in deployed), [c.name for c in deployed if not c.passed]
    # the replica's failing closed-loop check is a finding, never a deployed certificate
    replica_fail = [c for c in out.certificates if c.role == "replica" and not c.passed]
    assert any("every plant" in c.name for c in replica_fail)
    s = main_dob.summary["dob"]["deployed"]
    assert s["design"] == "joint" and s["stable_cases"] == 30
    assert main_dob.coefficients["dob"]["shaped"]["q_cutoff_hz"] == pytest.approx(j.design.q_cutoff_hz)


def test_deployed_margins_met_on_every_case(main_dob):
    j = main_dob.outputs["dob"].data.joint
    ls = main_dob.outputs["dob"].data.pd  # replica PD: the deployed one is j.pd
    assert ls is not j.pd
    for c in j.loop.cases:
        m = c.margins
        assert m.phase_margin_all_deg >= 30.0 and m.gain_margin_db >= 6.0
        assert m.sensitivity_peak_db <= 6.0 + 1e-9 and m.output_sensitivity_peak_db <= 8.0 + 1e-9


# ------------------------------------------------------------------ the search's pieces on small instances
@pytest.fixture(scope="module")
def small():
    plant = build_plant(PlantSpec(), TS)
    spec = DobJointSpec(candidate_modes_hz=(4100.0, 5000.0), q_families=("binomial3",), delay_steps_range=(2, 3),
                        max_notches=2, centre_range=0.05, zeta_max=0.1)
    cands = candidate_modes(plant, spec)
    grid = design_grid([plant.discrete], plant.nominal_gain, TS, 100.0, 300, 15)
    return plant, spec, cands, grid


def test_bound_never_below_exhaustive_cutoff(small):
    """The tightened box bound (both limits) is >= the best cutoff of a dense sample of the box."""
    plant, spec, cands, grid = small
    pr = StructureProblem(grid, cands, spec, True, True, 40, None, "small", 1, s_dob_max_db=7.0)
    rng = np.random.default_rng(3)
    for st in (Structure((0,), 2, "binomial3"), Structure((0, 1), 3, "binomial3")):
        _, fub = pr.bounds.tightened(st, 1, 10.0, float(pr.bounds.structure_bound(st.modes, ["binomial3"],
                                                                                    [st.delay])[1][0, 0]))
        ev = pr.ev
        n = 400
        p = ev.params(b=n)
        for i in st.modes:
            z = np.exp(rng.uniform(np.log(ev.zeta[i]), np.log(spec.zeta_max), n))
            x = np.exp(rng.uniform(np.log(z), np.log(spec.x_max)))
            p[:, 0, i], p[:, 1, i] = x, z
            p[:, 2, i] = rng.uniform(1 - spec.centre_range, 1 + spec.centre_range, n)
        fc = ev.evaluate(st, p)[1]
        assert np.max(fc) > 0 and fub >= np.max(fc) * (1 - 1e-9)


def test_closing_pass_leaves_no_structure_open(small):
    """With a budget of one optimisation the closing pass optimises every structure its bound does not prune."""
    plant, spec, cands, grid = small
    pr = StructureProblem(grid, cands, spec, True, True, 40, None, "small", 1, s_dob_max_db=7.0)
    base = robust_optimum(pr, max_optimised=1, floor_hz=10.0, polish=0)
    pr = StructureProblem(grid, cands, spec, True, True, 40, None, "small", 1, s_dob_max_db=7.0)
    full = robust_optimum(pr, max_optimised=1, floor_hz=10.0, polish=0, close=True)
    assert base.n_open > 0
    assert full.n_open == 0 and full.covered
    assert full.best.objective >= base.best.objective
    closed = [r for r in full.records if r.closing]
    assert closed and all(r.status == "optimised" and np.isfinite(r.objective) for r in closed)
    # a closing value is a design of its structure: never above the structure's valid bound
    assert all(r.objective <= r.bound + 1e-9 for r in closed)


def test_bound_binding_point_is_where_the_box_bound_binds(small):
    """The binding point of a box bound: its cutoff is the small-gain bound and |Q| |Delta|_lb = 1 - margin there."""
    plant, spec, cands, grid = small
    pr = StructureProblem(grid, cands, spec, True, True, 40, None, "small", 1, s_dob_max_db=7.0)
    st = Structure((0, 1), 3, "binomial3")
    plant_i, f_hz, fc_ub, d_lb = pr.bounds.binding_point(st)
    fub = float(pr.bounds.structure_bound(st.modes, ["binomial3"], [st.delay])[1][0, 0])
    assert fc_ub == pytest.approx(fub, rel=tol(1e-9)) and plant_i == 0 and f_hz in set(pr.bounds.grid.f_hz)
    k = int(np.flatnonzero(pr.bounds.grid.f_hz == f_hz)[0])
    # binomial3: |Q|^2 = (1 + 9 u) / (1 + u)^3 at u = (W tau)^2, W the warped frequency of the point
    u = (pr.bounds.grid.w_rad_s[k] / (2 * np.pi * fc_ub / q_family("binomial3").kappa)) ** 2
    assert np.sqrt((1 + 9 * u) / (1 + u) ** 3) * d_lb == pytest.approx(1 - spec.margin, rel=tol(1e-9))


def test_sdob_cutoff_is_feasible_and_tight(small):
    """The evaluator's cutoff meets |S_DOB| <= s at every point (scipy's filters), and 1 % above it does not."""
    plant, spec, cands, grid = small
    pr = StructureProblem(grid, cands, spec, True, True, 40, None, "small", 1, s_dob_max_db=5.0)
    st = Structure((0, 1), 2, "binomial3")
    p = pr.ev.params(x=np.array([0.6, 0.05]), z=np.array([0.05, 0.001]))[0]
    d = pr.ev.design(st, p, "t", "fixed")
    assert d.binding == "S_DOB" and d.q_cutoff_hz > 100

    def sdob_peak(fc):
        tau = 1 / (2 * np.pi * fc)
        qz, qp, qk = sig.bilinear_zpk([-1 / (3 * tau)], [-1 / tau] * 3, 3 / tau ** 2, 1 / TS)
        w = 2 * np.pi * grid.f_hz * TS
        _, q = sig.freqz_zpk(qz, qp, qk, worN=w)
        g = np.ones_like(q)
        for n in d.notches:
            wn = 2 * np.pi * n.f_hz
            zz, pp = np.roots([1, 2 * n.zeta * wn, wn * wn]), np.roots([1, 2 * n.x * wn, wn * wn])
            zd, pd_ = np.exp(zz * TS), np.exp(pp * TS)
            k = np.prod(1 - pd_) / np.prod(1 - zd)
            _, h = sig.freqz_zpk(zd, pd_, k.real, worN=w)
            g = g * h
        gn = nominal_double_integrator(plant.nominal_gain, TS, st.delay).freqresp(grid.f_hz)
        from designer.lti.frequency import ss_freqresp

        dl = ss_freqresp(plant.discrete.ss, grid.f_hz) * g / gn - 1
        e = np.exp(-1j * (1 + st.delay) * w)
        return np.max(np.abs((1 - q * e) / (1 + q * e * dl)))

    assert 20 * np.log10(sdob_peak(d.tau_cutoff_hz)) <= 5.0 + 1e-6
    assert 20 * np.log10(sdob_peak(d.tau_cutoff_hz * 1.01)) > 5.0


def test_dense_certificate_catches_a_failure_between_grid_points():
    """The report's three notches sized on a plain log grid pass there but fail on the 10x resonance grid."""
    plant = build_plant(PlantSpec(), TS)
    spec = DobJointSpec(margin=0.0)
    notches = [Notch(4100.0, 0.02, 0.41), Notch(8200.0, 0.02, 0.29), Notch(12300.0, 0.02, 0.37)]
    g_log = log_design_grid([plant.discrete], plant.nominal_gain, TS, 10.0, 13199.0, 4000)
    d = fixed_design(g_log, notches, 2, "binomial3", spec, "log grid", margin=0.0)
    assert d.design_peak <= 1.0 + 1e-9
    cert = certify_design(d, [(plant.name, plant.discrete)], plant.nominal_gain, TS, spec)
    assert not cert.cases[0].passed and abs(cert.cases[0].peak_f_hz - 5000.0) < 20


def test_smallest_feasible_bisection():
    x = smallest_feasible(lambda t: t >= 3.7, 0.0, 30.0)
    assert 3.7 <= x <= 3.7 * 1.011
    assert smallest_feasible(lambda t: False, 0.0, 30.0) is None


# ------------------------------------------------------------------ which limit sets the deployed cutoff
def _q_delta_sdob(rec_case, design, k0, f_tau, f_hz):
    """``(|Q Delta_bar|, |S_DOB|)`` at ``f_hz`` from scipy: the published plant, bilinear Q, matched notches."""
    a, b, c = rec_case
    z = np.exp(2j * np.pi * f_hz * TS)
    gp = np.array([(c @ np.linalg.solve(zk * np.eye(a.shape[0]) - a, b))[0, 0] for zk in z])
    tau = 1 / (2 * np.pi * f_tau)
    qz, qp, qk = sig.bilinear_zpk([-1 / (3 * tau)], [-1 / tau] * 3, 3 / tau ** 2, 1 / TS)
    _, q = sig.freqz_zpk(qz, qp, qk, worN=2 * np.pi * f_hz * TS)
    g = np.ones_like(q)
    for n in design.notches:
        wn = 2 * np.pi * n.f_hz
        zd = np.exp(np.roots([1, 2 * n.zeta * wn, wn * wn]) * TS)
        pd_ = np.exp(np.roots([1, 2 * n.x * wn, wn * wn]) * TS)
        _, h = sig.freqz_zpk(zd, pd_, (np.prod(1 - pd_) / np.prod(1 - zd)).real, worN=2 * np.pi * f_hz * TS)
        g = g * h
    gn = nominal_double_integrator(k0, TS, design.delay_steps).freqresp(f_hz)
    dl = gp * g / gn - 1
    e = np.exp(-1j * (1 + design.delay_steps) * 2 * np.pi * f_hz * TS)
    return np.abs(q * dl), np.abs((1 - q * e) / (1 + q * e * dl))


def test_binding_constraint_is_computed_where_it_binds(main_dob):
    """The named limit, case and frequency of the deployed cutoff, re-evaluated from the published plant."""
    from designer.synthesis.dob.roles import CUTOFF_STEP, binding_role

    j = main_dob.outputs["dob"].data.joint
    des = j.design
    b = binding_role(j.roles)
    assert b is not None and b.active and b.violated_above
    assert b.name.startswith("small-gain") == (des.binding == "small-gain")
    others = [r for r in j.roles if r.grid == b.grid and r.name != b.name]
    assert others and all(r.slack > 0 and not r.violated_above for r in others)
    s = main_dob.summary["dob"]["deployed"]
    assert s["binding_constraint"]["case_id"] == b.case_id and s["binding_constraint"]["key"] == b.key
    if des.family != "binomial3":
        pytest.skip("the scipy oracle builds the binomial3 family only")
    plants = dict(_benchmark_cases())
    k0 = main_dob.outputs["dob"].data.shaped.nominal.k0
    f = np.array([b.f_hz])
    pick = 0 if b.name.startswith("small-gain") else 1
    at = _q_delta_sdob(plants[b.case_id], des, k0, des.tau_cutoff_hz, f)[pick][0]
    up = _q_delta_sdob(plants[b.case_id], des, k0, des.tau_cutoff_hz * (1 + CUTOFF_STEP), f)[pick][0]
    conv = (lambda v: v) if pick == 0 else (lambda v: 20 * np.log10(v))
    # the named case and frequency carry the named value: the limit is reached there, and a higher cutoff
    # raises it there
    assert conv(at) == pytest.approx(b.value, abs=tol(1e-4) * max(1.0, abs(b.limit)))
    assert conv(at) >= b.limit - tol(1e-3) * max(1.0, abs(b.limit)) and conv(up) > conv(at)
    for r in j.loop_roles:  # every [loop] limit met, each with its worst case named
        assert r.slack >= -tol(1e-9) and r.case_id in plants


def test_summary_keys_of_the_deployed_loop(main_dob):
    """``dob.deployed.*`` and ``loop.*`` describe the deployed loop; the replica's loop is under ``loop.replica``."""
    s, d = main_dob.summary, main_dob.outputs["dob"].data
    dep = s["dob"]["deployed"]
    assert dep["design"] == "joint" and dep["shaped_q_cutoff_hz"] == pytest.approx(d.joint.design.q_cutoff_hz)
    assert dep["cases_certified"] == dep["cases_total"] == 30 and dep["unstable"] == []
    assert s["loop"]["stable_cases"] == s["loop"]["total_cases"] == 30
    assert s["loop"]["kp"] == d.joint.pd.kp and s["loop"]["design"] == "deployed (joint)"
    rep = s["loop"]["replica"]
    assert rep["stable_cases"] == d.loop_shaped.n_stable < 30
    assert {r["case_id"] for r in s["dob"]["replica"]["unstable"]} == {c.case_id for c in d.loop_shaped.unstable}


def test_box_around_the_deployed_design_is_not_refuted_at_its_cutoff(main_dob):
    """The branch and bound never refutes a box holding the deployed design at the deployed cutoff."""
    from designer.synthesis.dob.joint.refute import BoxRefuter
    from designer.synthesis.dob.joint.robust import joint_problem

    prob = load_problem(ROOT / "problems" / "nss_spiral.toml")
    d = main_dob.outputs["dob"].data
    plant, dspec = main_dob.outputs["plant"].data, prob.section("dob")
    spec = dataclasses.replace(prob.section("dob_joint"), margin=dspec.margin)
    pr = joint_problem(plant, spec, prob.section("shaping"),
                       dspec.sensitivity_peak_max_db - dspec.sensitivity_guard_db, d.cases)
    des = d.joint.design
    st = des.structure
    ref = BoxRefuter(pr.bounds, dspec.sensitivity_peak_max_db)
    root = ref.root_box(st.modes)
    box = root.copy()
    for n, (i, notch) in enumerate(zip(st.modes, des.notches)):
        c = notch.f_hz / pr.ev.f_mode[i]
        box[n] = [[notch.x / 1.001, notch.x * 1.001], [notch.zeta / 1.001, notch.zeta * 1.001],
                  [c - 1e-4, c + 1e-4]]
    box = np.clip(box, root[:, :, :1], root[:, :, 1:])
    fub = float(pr.bounds.structure_bound(st.modes, [st.family], [st.delay])[1][0, 0])
    for b in (box, root):
        r = ref.refute(st, des.q_cutoff_hz * (1 - 1e-6), fub, max_leaves=3, box=b)
        assert not r.refuted and r.bound_hz >= des.q_cutoff_hz * (1 - 1e-6)
