"""The smallest-error QP of the limits diagnosis goes straight to the interior point (designer.synthesis.ilc.noilc.feasibility).

Checked against the path it replaces (the structured law's default: active-set
rounds first, the interior point when they fail): where those rounds fail the
diagnosis is the same to the last bit (the same interior point from the same
unconstrained update); where they succeed, both answers are certified optima of
the same strictly convex QP and agree to the solver's tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks._standin import standin_case
from conftest import tol
from designer.plants import NSS_TS_S
from designer.synthesis.ilc.noilc import NoilcSpec, feasibility, limit_diagnosis, noilc_problem
from designer.synthesis.ilc.noilc.ipm import StructuredNoilc

N = 300


class _DefaultPath(StructuredNoilc):
    """The law as the diagnosis built it before: the default method whatever is asked for."""

    def __init__(self, problem, method="auto", **kw):
        super().__init__(problem, **kw)


@pytest.fixture(scope="module")
def case():
    return standin_case(N, current_frac=0.0, step_frac=0.0, band_frac=0.0)


@pytest.mark.parametrize("frac", [0.8, 1.1])
def test_diagnosis_equals_the_default_path(case, frac, monkeypatch):
    i0 = case["z0"]["i"]
    prob = noilc_problem(case["model"], NoilcSpec(change_weight=1e-3, current_max_a=frac * float(np.abs(i0).max()),
                                                  current_step_max_a=1.1 * float(np.abs(np.diff(i0, prepend=0.0)).max())))
    got = limit_diagnosis(prob, case["e0"], case["u0"], i0, case["y_d"], NSS_TS_S).to_dict()
    monkeypatch.setattr(feasibility, "StructuredNoilc", _DefaultPath)
    want = limit_diagnosis(prob, case["e0"], case["u0"], i0, case["y_d"], NSS_TS_S).to_dict()
    assert got["status"].startswith("structured-ipm")
    if want["status"] == got["status"]:
        assert got == want
    else:
        for key in ("min_error_l2_tp", "first_l2_tp"):
            assert got[key] == pytest.approx(want[key], rel=tol(1e-6))
