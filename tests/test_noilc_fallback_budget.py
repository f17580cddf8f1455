"""The PIQP fallback's budget: an update that neither the structured solver nor PIQP solves within it fails fast.

Case (``benchmarks/_standin.py``): the tight error band (2 % of the unconstrained update's largest error) whose
structured answer fails its certificate (``tests/test_noilc_certificate.py``). With the fallback's iteration limit
below what PIQP needs, the update raises :class:`~designer.errors.SolverError` quoting both failures (the
structured certificate and PIQP's status with its limit) instead of running on, and once the law has spent
its budget every later update that needs the fallback fails at once; the budget is
``FALLBACK_ITERATION_RATIO`` times the spec's ``max_iterations`` unless given, and an invalid one is refused.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from benchmarks._standin import standin_case
from designer.errors import SolverError, SpecError
from designer.synthesis.ilc.noilc import StructuredNoilc, noilc_problem, solve_piqp
from designer.synthesis.ilc.noilc.ipm import FALLBACK_ITERATION_RATIO

N = 2000


@pytest.fixture(scope="module")
def tight():
    c = standin_case(N, current_frac=0.95, step_frac=0.3, band_frac=0.02)
    return c, noilc_problem(c["model"], c["spec"], band_mask=c["mask"])


def test_fallback_over_its_budget_reports_both_failures(tight):
    c, p = tight
    law = StructuredNoilc(p, fallback_max_iterations=3)
    with pytest.raises(SolverError) as exc:
        law.update(c["e0"], c["u0"], c["z0"])
    msg = str(exc.value)
    assert "InaccurateSolution" in msg and "PIQP fallback" in msg and "MAX_ITER" in msg.upper()
    assert "after 3 iterations (limit 3)" in msg and law.fallback_iterations == 3
    # the budget is the law's over its updates (one run): spent, the next failing update raises at once
    with pytest.raises(SolverError, match="budget of 3 PIQP iterations is spent"):
        law.update(c["e0"], c["u0"], c["z0"])


def test_fallback_budget_defaults_to_the_spec_iteration_limit(tight):
    c, p = tight
    assert StructuredNoilc(p).fallback_max_iterations == int(FALLBACK_ITERATION_RATIO * p.spec.max_iterations)
    q = noilc_problem(c["model"], replace(c["spec"], max_iterations=40), band_mask=c["mask"])
    assert StructuredNoilc(q).fallback_max_iterations == 100
    with pytest.raises(SpecError):
        StructuredNoilc(p, fallback_max_iterations=0)


def test_piqp_refuses_an_invalid_iteration_limit(tight):
    c, p = tight
    lo, hi = StructuredNoilc(p)._drop_fixed_rows(*p.bounds(c["e0"], c["z0"]))
    with pytest.raises(SpecError, match="max_iter"):
        solve_piqp(p, p.target(c["e0"]), c["u0"], lo, hi, {"max_iter": 0})
