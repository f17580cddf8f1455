"""IEEJ NSS HDD benchmark scoring: the example loop as a known-good reference, and the built-in campaign.

* The benchmark's example loop (PID + notches at Ts/2, multirate hold) is
  stable on all 30 perturbed Ver.1 track-following cases (closed-loop poles).
* Its scores on a few cases are plausible, and the RPE agrees with an
  independent frequency-domain oracle: the repeatable runout is periodic in
  one revolution (220 samples), so in steady state the repeatable error is
  ``-(1 + G_dy) nu`` evaluated at the 220 revolution harmonics (DFT over one
  revolution); the non-repeatable part averages out over the revolutions. The
  scored signal is the benchmark's PES, the measurement ``m = y + eta + nu + n``,
  as the error ``e = -m``, whose repeatable part is that same ``-(1 + G_dy) nu``.
* ``problems/nss_benchmark_score.toml`` runs as a pipeline campaign over the 30 cases.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from _campaign_helpers import ROOT
from conftest import tol


def test_example_loop_is_stable_on_all_30_cases():
    from designer.campaign.evaluate import loop_plant
    from designer.campaign.variants import example_loop
    from designer.plants import NSS_TS_S, nss_v1_cases
    from designer.lti.loop import closed_loop

    design = example_loop(NSS_TS_S)
    cases = nss_v1_cases("mode90")
    radii = [closed_loop(loop_plant(design, c, NSS_TS_S), design.controller).max_pole_radius() for c in cases]
    assert len(radii) == 30 and max(radii) < 1.0


def test_example_loop_rejects_another_sample_rate():
    from designer.campaign.variants import example_loop
    from designer.errors import SpecError

    with pytest.raises(SpecError, match="1/26400"):
        example_loop(1 / 20000)


@pytest.mark.parametrize("case_index", [0, 13, 29])
def test_example_loop_scores_and_rpe_oracle(case_index):
    from designer.campaign.evaluate import disturbance_generator, evaluate_loop, loop_plant
    from designer.campaign.variants import example_loop
    from designer.analysis.nss_score import nss_score
    from designer.plants import NSS_TS_S, nss_v1_cases
    from designer.simulation.engine import LoopSimulator
    from designer.lti.loop import closed_loop

    from _campaign_helpers import score_payload

    revs = 200
    payload = score_payload(n_cases=30, revolutions=revs, variants=("example",))
    sc = payload.scenario
    case = nss_v1_cases("mode90")[case_index]
    design = example_loop(NSS_TS_S)
    m = evaluate_loop(design, case, 5, sc)
    assert m["stable"] and m["max_pole_radius"] < 1
    # plausible for a ~1 kHz track-following loop on the benchmark profile (the full 1000-revolution scores
    # over the 30 cases are in the campaign report)
    assert 4.0 < m["nrpe_3sigma_pct_tp"] < 12.0
    assert 6.0 < m["rpe_pp_pct_tp"] < 20.0
    # oracle for the RPE
    plant = loop_plant(design, case, NSS_TS_S)
    gen = disturbance_generator(sc.disturbances, NSS_TS_S, sc.n_samples, 5)
    nu_rev = gen.repeatable()[:sc.sectors]
    np.testing.assert_allclose(gen.repeatable()[sc.sectors:2 * sc.sectors], nu_rev, atol=tol(1e-12))  # periodic
    loop = closed_loop(plant, design.controller).select(inputs="d", outputs="y")
    z = np.exp(2j * np.pi * np.arange(sc.sectors) / sc.sectors)
    s_d = 1.0 + loop.evaluate(z)[:, 0, 0]
    rpe_pred = -np.real(np.fft.ifft(s_d * np.fft.fft(nu_rev)))
    d = gen.trial(0)
    res = LoopSimulator(plant, design.controller).run(np.zeros(sc.n_samples), d.w_a, d.d_track, d.n_track)
    score = nss_score(-res.m_track, sc.sectors, sc.n_drop)  # the benchmark's PES, m = y + eta + nu + n
    assert score.rpe_pp_pct_tp == m["rpe_pp_pct_tp"]
    sigma_mean = m["nrpe_3sigma_pct_tp"] / 300 / np.sqrt(revs)  # std of a per-sector mean of the NRPE [track]
    band = 6 * sigma_mean  # the max over 220 sectors of that noise stays near 3 sigma
    assert np.max(np.abs(score.rpe_track - rpe_pred)) < band
    assert abs(score.rpe_pp_pct_tp - 100 * np.ptp(rpe_pred)) < 2 * 100 * band


@pytest.mark.slow
def test_builtin_score_campaign_runs_over_the_30_cases(tmp_path):
    from designer.campaign.execute import execution
    from designer.pipeline.runner import run_stages, write_outputs
    from designer.pipeline.registry import load_problem

    prob = load_problem(ROOT / "problems" / "nss_benchmark_score.toml",
                        ['campaign.variants=["example"]', "campaign.revolutions=20",
                         f'campaign.results_dir="{tmp_path / "store"}"', 'stages=["plant", "campaign"]'])
    with execution(executor="serial"):
        res = run_stages(prob)
    out = write_outputs(res, tmp_path / "out")
    s = json.loads((out / "summary.json").read_text())["campaign"]
    assert s["scenario"] == "nss_score" and s["n_runs"] == 30 and s["n_cases"] == 30
    assert s["cases"][0] == "v1-A1-k+0" and s["samples_per_run"] == 264 + 20 * 220
    assert s["all_stable"] == {"example": True}
    nrpe = s["metrics"]["example"]["nrpe_3sigma_pct_tp"]
    assert nrpe["n"] == 30 and 4 < nrpe["mean"] <= nrpe["worst"] < 12
    assert set(s["worst_per_case"]["rpe_pp_pct_tp"]["example"]) == set(s["cases"])
    certs = [c for c in res.outputs["campaign"].certificates]
    assert certs and all(c.passed for c in certs)
    for f in ("campaign/results.parquet", "campaign/execution.json", "figures/campaign_boxplots.svg"):
        assert (out / f).is_file()
    # deterministic outputs: the same problem gives the same results file and summary bytes
    res2 = run_stages(prob)  # all 30 resumed from the store
    assert res2.outputs["campaign"].files["campaign/results.parquet"] == res.outputs["campaign"].files[
        "campaign/results.parquet"]
    assert res2.summary["campaign"] == res.summary["campaign"]
