"""The deployed search's global step: the population kernel is the violation, the step is deterministic and seeded.

Oracles: the numpy violation of
:class:`~designer.synthesis.dob.joint.feasibility.ViolationProblem` (the
evaluator's notch response, ``|Q Delta|`` and ``|S_DOB|``) for the kernel;
the search's exact ladder cutoff on the whole grid
(:meth:`~designer.synthesis.dob.joint.evaluator.StructureEvaluator.evaluate`)
for the designs the step returns; the local optimum that seeds it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _dob_helpers import small_structure_problem

from designer.errors import SpecError
from designer.synthesis.dob.joint.feasibility import ViolationProblem, start_points
from designer.synthesis.dob.joint.global_step import PopulationViolation, global_step, step_structures
from designer.synthesis.dob.joint.global_study import design_params
from designer.synthesis.dob.joint.robust import robust_optimum
from designer.synthesis.dob.joint.spec import DobJointSpec, Structure

ONE = Structure((0,), 3, "binomial3")
MAXITER, POP, SLACK = 60, 8, 0.005


@pytest.fixture(scope="module")
def small():
    """The small problem after its branch and bound, and the local optimum of one notch (the seed)."""
    pr = small_structure_problem()
    opt = robust_optimum(pr, max_optimised=10, polish=0)
    local = pr.optimise(ONE, ipopt=False, n_starts=1, sweeps=1)
    return pr, opt, local, design_params(pr, local)


def _step(small, target_hz, maxiter=MAXITER, first=False):
    pr, opt, local, p0 = small
    return global_step(pr, opt.records, local, p0, target_hz, 3, 1, maxiter, POP, SLACK, first=first)


def test_population_kernel_is_the_violation(small):
    pr = small[0]
    st = Structure((0, 1), 3, "binomial3")
    vp = ViolationProblem(pr.ev, st, 1500.0)
    rng = np.random.default_rng(3)
    u = vp.lo + rng.random((12, vp.lo.size)) * (vp.hi - vp.lo)
    for idx in (np.arange(pr.ev.grid.size), start_points(pr.ev)):
        ref = vp.violation(vp.params(u), idx if idx.size < pr.ev.grid.size else None)
        got = PopulationViolation(vp, idx)(u)
        assert got == pytest.approx(ref, rel=1e-9, abs=1e-9)
        # with a threshold: the exact value below it, a value at or above it otherwise (the early exit)
        thr = np.full(u.shape[0], float(np.median(ref)))
        early = PopulationViolation(vp, idx)(u, thr)
        below = ref < thr
        assert early[below] == pytest.approx(ref[below], rel=1e-9, abs=1e-9)
        assert np.all(early[~below] >= thr[~below] * (1 - 1e-12) - 1e-12)
        assert np.all(early[~below] <= ref[~below] + 1e-9)


def test_step_is_deterministic(small):
    target = 1.3 * small[2].q_cutoff_hz
    a, b = _step(small, target), _step(small, target)
    assert [(r.structure, r.violation, r.generations, r.evaluations, r.cutoff_hz) for r in a.runs] == \
        [(r.structure, r.violation, r.generations, r.evaluations, r.cutoff_hz) for r in b.runs]
    assert [(c.structure, c.notches, c.q_cutoff_hz) for c in a.candidates] == \
        [(c.structure, c.notches, c.q_cutoff_hz) for c in b.candidates]


def test_seeded_step_never_worse_than_its_seed(small):
    pr, _, local, _ = small
    for target in (0.9 * local.q_cutoff_hz, 1.1 * local.q_cutoff_hz, 1.3 * local.q_cutoff_hz):
        g = _step(small, target)
        assert g.runs
        for r in g.runs:
            assert r.violation <= r.seed_violation + 1e-9
        # the seed holds at 0.9 x its cutoff: the step returns designs, none with a lower exact cutoff
        if target < local.q_cutoff_hz:
            assert all(r.reached for r in g.runs)
        if g.candidates:
            best = max(c.q_cutoff_hz for c in g.candidates)
            assert best >= min(target, local.q_cutoff_hz) * (1 - 1e-9)
            for c in g.candidates:  # both limits hold at each design's cutoff at every grid point
                v = ViolationProblem(pr.ev, c.structure, c.q_cutoff_hz).violation(design_params(pr, c)[None])[0]
                assert v <= 1e-9


def test_early_stop(small):
    local = small[2]
    # a seed with slack at the target: no generation at all
    easy = _step(small, 0.9 * local.q_cutoff_hz)
    seeded = [r for r in easy.runs if r.seed_violation < -SLACK]
    assert seeded and all(r.generations == 0 for r in seeded)
    # a structure that reaches a higher target stops there, whatever the budget of generations
    hard = _step(small, 1.3 * local.q_cutoff_hz)
    longer = _step(small, 1.3 * local.q_cutoff_hz, maxiter=3 * MAXITER)
    reached = [r for r in hard.runs if r.reached]
    assert reached
    for r in reached:
        assert r.violation < -SLACK and r.generations < MAXITER
    assert [(r.violation, r.generations) for r in hard.runs if r.reached] == \
        [(r.violation, r.generations) for r in longer.runs if r.reached]
    # first: the step stops at the first structure that reaches the target
    one = _step(small, 1.3 * local.q_cutoff_hz, first=True)
    assert one.runs[-1].reached and sum(r.reached for r in one.runs) == 1


def test_step_structures_are_the_notch_set_and_its_supersets(small):
    pr, opt, local, p0 = small
    rows = step_structures(pr, opt.records, local.structure, 1000.0, 10, [p0])
    assert rows
    for st, _ in rows:
        assert set(local.structure.modes) <= set(st.modes) and len(st.modes) <= len(local.structure.modes) + 1
    assert [v for _, v in rows] == sorted(v for _, v in rows)
    # a target above every structure's cutoff bound leaves none
    top = max(r.cutoff_bound_hz for r in opt.records)
    assert step_structures(pr, opt.records, local.structure, 1.01 * top, 10, [p0]) == []


@pytest.mark.parametrize("key, value", [("deploy_global_slack", 0.5), ("deploy_global_structures", 0),
                                        ("deploy_global_maxiter", 0), ("deploy_global_target_hz", -1.0),
                                        ("deploy_global_popsize", 0)])
def test_step_settings_are_validated(key, value):
    with pytest.raises(SpecError):
        replace(DobJointSpec(), **{key: value})
