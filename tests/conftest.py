"""Shared fixtures and the numerical-tolerance switch.

Long studies are marked ``slow``; CI runs them in a short form unless
``DESIGNER_FULL=1`` asks for the full length.

Two kinds of bound appear in the tests:

* **numerical tolerances**, written ``tol(1e-12)``: they bound a difference
  that is zero in exact arithmetic, between the package's result and an
  independent computation of the same quantity (rounding, a solver's
  convergence), e.g. a realisation's impulse response against the original
  realisation's. Each sits at least 10x above the largest value seen under
  different OpenBLAS kernels and with the oldest and the newest dependency
  versions that ``pyproject.toml`` allows. ``DESIGNER_TOL_SCALE=0.1`` runs the
  tests with every numerical tolerance divided by 10: passing so proves the
  margin; ``benchmarks/tolerance_spread.py`` runs that matrix and prints the
  worst ratio of measured value to tolerance.
* **property thresholds**, plain numbers: what a design must achieve (a
  reduction of at least 80 %, a margin of at least 0.05), agreement with
  published figures to their printed digits, statistics of seeded noise
  against their model, the resolution of a grid or a finite difference.
  They do not scale.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: tiny matrices, 2 shared cores (see designer.cli)

import numpy as np  # noqa: E402
import pytest

FULL = os.environ.get("DESIGNER_FULL") == "1"
TOL_SCALE = float(os.environ.get("DESIGNER_TOL_SCALE", "1"))
if not TOL_SCALE > 0.0:
    raise ValueError(f"DESIGNER_TOL_SCALE must be positive, got {TOL_SCALE!r}")


def tol(value: float) -> float:
    """A numerical tolerance (module doc): ``value`` times ``DESIGNER_TOL_SCALE`` (default 1).

    Parameters
    ----------
    value : float
        The tolerance at scale 1.
    """
    return value * TOL_SCALE


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """Workers for ``-n auto`` (pyproject's addopts): the cores this process may use, at most 4.

    Each worker holds a few plant sets and solver workspaces (about 1 GB), and a
    container may report more processors than it is allowed to run on.

    Parameters
    ----------
    config : pytest.Config
        The test session's configuration.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


@pytest.fixture(scope="session")
def ts_s() -> float:
    """NSS sample time 1/26400 s."""
    from designer.plants import NSS_TS_S

    return NSS_TS_S


@pytest.fixture(scope="session")
def nss_plant():
    """NSS Ver.1, double-integrator rigid body (continuous ModalPlant)."""
    from designer.plants import nss_v1

    return nss_v1("double_integrator")


@pytest.fixture(scope="session")
def nss_discrete(nss_plant, ts_s):
    """Exact ZOH + dead-time model of :func:`nss_plant`."""
    return nss_plant.discretize(ts_s)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
