"""A small campaign on a local Dask cluster gives the same rows and aggregates as the same runs done serially.

The cluster is started here and reached by its address (the ``--scheduler``
path); the embedded-cluster path is exercised by the resume test and the
command-line test.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from _campaign_helpers import comparable, runs_of, score_payload, spiral_payload


@pytest.fixture(scope="module")
def cluster():
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as c:
        yield c


def _same(a: dict, b: dict) -> bool:
    """Rows equal value for value (NaN equal to NaN)."""
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, float) and isinstance(y, float) and np.isnan(x) and np.isnan(y):
            continue
        if x != y:
            return False
    return True


def _both(payload, runs, tmp_path, address):
    from designer.campaign.execute import ExecutionOptions, run_campaign
    from designer.campaign.store import ResultStore

    serial = run_campaign(payload, runs, ResultStore(tmp_path / "serial", payload.fingerprint),
                          ExecutionOptions(executor="serial"))
    dask = run_campaign(payload, runs, ResultStore(tmp_path / "dask", payload.fingerprint),
                        ExecutionOptions(scheduler=address, flush_rows=3))
    return serial, dask


@pytest.mark.slow
def test_score_campaign_on_dask_equals_serial(cluster, tmp_path):
    from designer.analysis.campaign import ResultTable, aggregate, worst_per_case

    payload = score_payload(n_cases=4, revolutions=30)
    runs = runs_of(payload, seeds=(3, 4))
    serial, dask = _both(payload, runs, tmp_path, cluster.scheduler_address)
    assert (serial.n_computed, dask.n_computed, dask.n_total) == (16, 16, 16)
    assert dask.executor == "dask-scheduler" and dask.n_workers == 2
    a, b = comparable(serial.rows), comparable(dask.rows)
    assert a.keys() == b.keys() == {r.run_id for r in runs}
    assert all(_same(a[k], b[k]) for k in a)  # bit for bit
    workers = {r["worker"] for r in dask.rows}
    assert all(not w.endswith(f":{os.getpid()}") for w in workers)  # really computed elsewhere
    ta, tb = ResultTable.from_rows(serial.rows), ResultTable.from_rows(dask.rows)
    assert aggregate(ta) == aggregate(tb)
    assert worst_per_case(ta, "nrpe_3sigma_pct_tp") == worst_per_case(tb, "nrpe_3sigma_pct_tp")
    agg = aggregate(ta)
    assert set(agg) == {"example", "dob"} and all(agg[v]["stable"].mean == 1.0 for v in agg)


@pytest.mark.slow
def test_spiral_campaign_with_learning_on_dask_equals_serial(cluster, tmp_path):
    """Spiral scenario: ZPET feedforward and ZPET-ILC records (Noncausal, Zpk) travel to the workers."""
    from designer.analysis.campaign import ResultTable, aggregate

    payload = spiral_payload(n_cases=2, ilc_trials=2)
    runs = runs_of(payload, seeds=(0,))
    serial, dask = _both(payload, runs, tmp_path, cluster.scheduler_address)
    a, b = comparable(serial.rows), comparable(dask.rows)
    assert a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    agg = aggregate(ResultTable.from_rows(dask.rows))
    assert "ilc_l2_last_tp" in agg["dob+zpet_ilc"] and "ilc_l2_last_tp" not in agg["dob"]
    # trial 1 of the learning run is the ZPET-only spiral: same writing-region error
    lrn = {r["case"]: r for r in dask.rows if r["variant"] == "dob+zpet_ilc"}
    for r in dask.rows:
        if r["variant"] == "dob":
            assert lrn[r["case"]]["writing_max_error_tp"] == r["writing_max_error_tp"]
            assert 0 < r["writing_std_error_tp"] < r["writing_max_error_tp"] < 1.0
