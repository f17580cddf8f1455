"""Shared fixtures. Long studies are marked ``slow``; CI runs them in a short
form unless ``DESIGNER_FULL=1`` asks for the full length."""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: tiny matrices, 2 shared cores (see designer.cli)

import numpy as np  # noqa: E402
import pytest

FULL = os.environ.get("DESIGNER_FULL") == "1"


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
