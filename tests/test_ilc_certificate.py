"""The deployed ILC design's certificate: eq. 4.9 on a 10x denser grid, the nominal plant held strictly.

* :func:`deployed_convergence_certificate` against numpy on the same responses
  (``max |1 - Q L T_u|`` per case), and its two tolerances: a nominal plant
  with ``rho = 1 + 3e-4`` passes the growth tolerance (1e-3) of the design's
  certificate but fails the strict one; a perturbed case fails only between
  the design grid's points and is caught on the dense grid.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import tol

from designer.errors import SpecError
from designer.synthesis.ilc.certificate import NOMINAL_GUARD, convergence_certificate, deployed_convergence_certificate

TS = 1 / 26400


def _learning(f_hz: np.ndarray) -> np.ndarray:
    return np.full(np.shape(f_hz), 0.5 + 0j)


def _unit_q(f_hz: np.ndarray) -> np.ndarray:
    return np.ones(np.shape(f_hz))


def _cases(nominal_excess: float, perturbed_excess: float, f_hz: np.ndarray) -> dict:
    """``T_u`` such that ``1 - 0.5 T_u`` has modulus ``1 + excess`` in a narrow band near 9 kHz (0.5 elsewhere)."""
    def tu(excess: float) -> np.ndarray:
        bump = np.exp(-0.5 * ((f_hz - 9000.0) / 0.4) ** 2)  # 0.4 Hz wide: between the coarse grid's points
        rho = 0.5 + (0.5 + excess) * bump
        return 2 * (1 - rho * np.exp(1j * 0.0))  # real: 1 - 0.5 T_u = rho
    return {"nominal": (f_hz, tu(nominal_excess)), "p1": (f_hz, tu(perturbed_excess)), "unstable": None}


def test_deployed_certificate_agrees_with_numpy_and_holds_the_nominal_strictly():
    f = np.linspace(8990.0, 9010.0, 20001)  # the bump's peak, 9000 Hz, is a grid point
    cases = _cases(3e-4, 5e-4, f)
    cert = deployed_convergence_certificate(_unit_q, _learning, cases, nominal_id="nominal", margin=0.05,
                                            growth_tolerance=1e-3)
    for cid in ("nominal", "p1"):
        ff, tu = cases[cid]
        rho = np.abs(1 - _unit_q(ff) * _learning(ff) * tu)  # numpy on the same responses
        assert cert.rho_max[cid] == pytest.approx(float(rho.max()), rel=0, abs=tol(1e-10))
    assert cert.rho_max["nominal"] == pytest.approx(1 + 3e-4, abs=tol(1e-9))
    assert not cert.case_passed("nominal") and cert.case_passed("p1") and not cert.passed
    assert cert.tolerance("nominal") == NOMINAL_GUARD and cert.tolerance("p1") == 1e-3 and cert.grid_factor == 10
    assert cert.rho_max["unstable"] == np.inf and not cert.case_passed("unstable")
    # the design's certificate (one growth tolerance for every case) passes the same nominal plant
    loose = convergence_certificate(_unit_q, _learning, cases, 0.05, 1e-3)
    assert loose.case_passed("nominal") and loose.case_passed("p1")


def test_a_violation_between_the_design_grid_points_is_caught_on_the_dense_grid():
    coarse = np.linspace(8990.0, 9010.0, 11) + 1.0  # 2 Hz apart, the bump's peak between two points
    fine = np.linspace(coarse[0], coarse[-1], 10 * (coarse.size - 1) + 1)  # every interval split in 10
    coarse_cases, fine_cases = _cases(0.0, 2e-3, coarse), _cases(0.0, 2e-3, fine)
    on_design = deployed_convergence_certificate(_unit_q, _learning, coarse_cases, nominal_id="nominal",
                                                 margin=0.05, growth_tolerance=1e-3)
    on_dense = deployed_convergence_certificate(_unit_q, _learning, fine_cases, nominal_id="nominal", margin=0.05,
                                                growth_tolerance=1e-3)
    assert on_design.case_passed("p1") and not on_dense.case_passed("p1")
    assert on_dense.case_passed("nominal") and on_dense.case_worst_f_hz["p1"] == pytest.approx(9000.0, abs=0.2)


def test_deployed_certificate_needs_the_nominal_case():
    f = np.linspace(1.0, 100.0, 5)
    with pytest.raises(SpecError, match="nominal"):
        deployed_convergence_certificate(_unit_q, _learning, {"a": (f, np.zeros(5, complex))}, nominal_id="nominal",
                                         margin=0.05, growth_tolerance=1e-3)
