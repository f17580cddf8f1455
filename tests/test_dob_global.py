"""Global feasibility search of one structure at a fixed cutoff: the violation is the limits', the search is exact.

Oracles: the search's exact ladder cutoff
(:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.evaluate`, both limits at every point), the
evaluator's own ``Delta_bar`` and ``|S_DOB|`` (:meth:`~designer.synthesis.dob.joint.sensitivity.SdobLimit.abs`)
and the Q family's ``|Q|^2`` for an independent value of the violation.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from _dob_helpers import small_structure_problem

from designer.plants import NSS_TS_S
from designer.plants.spec import PlantSpec, build_plant
from designer.report.sections.dob_joint import _global_dict, _global_table, _global_text
from designer.synthesis.dob.joint.feasibility import (
    ViolationProblem,
    global_feasibility,
    global_violation,
)
from designer.synthesis.dob.joint.global_study import global_study
from designer.synthesis.dob.joint.qfamily import q_family
from designer.synthesis.dob.joint.spec import Structure

TS = NSS_TS_S
ST = Structure((0, 1), 3, "binomial3")


@pytest.fixture(scope="module")
def small():
    return small_structure_problem()


def _independent_v(pr, st, p, f_c_hz):
    """max(|Q Delta| / (1 - margin), |S_DOB| / s) - 1 from the evaluator's Delta_bar and S_DOB."""
    ev = pr.ev
    fam = q_family(st.family)
    f_tau = f_c_hz / fam.kappa
    dc = ev.delta(st, p)
    q2 = fam.mag2((ev.grid.w_rad_s / (2 * np.pi * f_tau)) ** 2)
    sg = np.sqrt(q2) * np.abs(dc) / ev.bound
    sd = ev.sdob.abs(ev.sdob_points(st.delay), dc, fam, f_tau) / ev.sdob.s
    return float(np.max(np.maximum(sg, sd)) - 1)


def test_violation_is_that_of_both_limits(small):
    pr = small
    p = pr.ev.params(x=np.array([0.3, 0.2]), z=np.array([0.02, 0.01]), c=np.array([1.01, 0.98]))[0]
    for f in (800.0, 1500.0, 2500.0):
        v = ViolationProblem(pr.ev, ST, f).violation(p[None])[0]
        assert v == pytest.approx(_independent_v(pr, ST, p, f), rel=1e-9, abs=1e-9)


def test_search_vector_round_trip_keeps_zeta_below_x(small):
    vp = ViolationProblem(small.ev, ST, 1500.0)
    rng = np.random.default_rng(3)
    u = vp.lo + rng.uniform(size=(50, vp.lo.size)) * (vp.hi - vp.lo)
    p = vp.params(u)
    assert np.all(p[:, 1, list(ST.modes)] <= p[:, 0, list(ST.modes)])
    back = vp.params(np.array([vp.vector(q) for q in p]))
    assert np.allclose(back, p, rtol=1e-9, atol=1e-10)


def test_exact_cutoff_is_feasible_and_a_higher_one_is_not(small):
    pr = small
    p = pr.ev.params(x=np.array([0.3, 0.2]), z=np.array([0.02, 0.01]))[0]
    fc = float(pr.ev.evaluate(ST, p[None])[1][0])
    assert fc > 0
    assert ViolationProblem(pr.ev, ST, fc).violation(p[None])[0] <= 1e-8
    assert ViolationProblem(pr.ev, ST, 1.5 * fc).violation(p[None])[0] > 0


def test_global_search_is_deterministic_and_exact_on_the_whole_grid(small):
    pr = small
    p0 = pr.ev.params(x=np.array([0.3, 0.2]), z=np.array([0.02, 0.01]))[0]
    fc0 = float(pr.ev.evaluate(ST, p0[None])[1][0])
    vp = ViolationProblem(pr.ev, ST, 1.1 * fc0)
    a = global_violation(vp, seed=4, maxiter=30, popsize=8, starts=[p0])
    b = global_violation(vp, seed=4, maxiter=30, popsize=8, starts=[p0])
    assert a[0] == b[0] and a[1].tobytes() == b[1].tobytes()
    assert a[0] <= vp.violation(p0[None])[0]
    assert a[0] == pytest.approx(_independent_v(pr, ST, a[1], 1.1 * fc0), rel=1e-9, abs=1e-9)


def test_feasible_cutoff_found_meets_both_limits(small):
    pr = small
    p0 = pr.ev.params(x=np.array([0.3, 0.2]), z=np.array([0.02, 0.01]))[0]
    fc0 = float(pr.ev.evaluate(ST, p0[None])[1][0])
    (r,) = global_feasibility(pr.ev, [ST], 3.0 * fc0, seed=2, starts=[p0], maxiter=20, popsize=6, bisect_steps=3)
    assert not r.reached and r.violation > 0
    assert fc0 <= r.feasible_hz < 3.0 * fc0
    assert _independent_v(pr, ST, np.asarray(r.feasible_params), r.feasible_hz) <= 1e-8


def test_global_study_summary_and_words(small):
    """``dob_joint.global.*`` lists every structure tried with its violation and feasible cutoff; the words agree."""
    pr = small
    plant = build_plant(PlantSpec(), TS)
    p0 = pr.ev.params(x=np.array([0.3, 0.2]), z=np.array([0.02, 0.01]))[0]
    fc0 = float(pr.ev.evaluate(ST, p0[None])[1][0])
    spec = replace(pr.spec, global_structures=2, global_maxiter=10, global_bisect_steps=2)
    g = global_study(pr, spec, 2.0 * fc0, [p0], [("nominal", plant.discrete)], plant.nominal_gain, TS)
    assert len(g.searched) == min(2, len(g.screened)) and g.excluded + len(g.screened) == 8
    data = SimpleNamespace(global_search=g, search=SimpleNamespace(nominal=SimpleNamespace(candidates=pr.cands)))
    s = _global_dict(data)
    assert s["n_screened"] == len(g.screened) and len(s["structures"]) == len(g.screened)
    assert s["reached"] == g.reached and s["best_violation"] == pytest.approx(g.best_violation, rel=1e-12)
    assert all((e["violation"] <= 0) or e["feasible_q_cutoff_hz"] < 2.0 * fc0 for e in s["structures"])
    if g.best is not None:
        assert s["best_cases_certified"] == g.certificate.cases_passed and s["cases_total"] == 1
    text = _global_text(data)
    assert f"Global search at f_c = {2.0 * fc0:g} Hz" in text
    assert ("No structure reached it" in text) == (not g.reached)
    assert len(_global_table(data)[0].rows) >= len(g.searched)
