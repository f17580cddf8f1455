"""The spiral-writing campaign through the pipeline with the designed loops (``problems/nss_campaign.toml``, shortened).

Designs the shaped and standard DOB (dob stage), adds Q-cutoff redesigns for a
larger small-gain margin and the ZPET-ILC variants, runs 2 cases x 1 seed
serially and checks the outputs: summary keys, certificates, the results
file, the report section, and that a larger margin gives a lower cutoff.
"""

from __future__ import annotations

import json

import pytest

from _campaign_helpers import ROOT
from conftest import tol


@pytest.mark.slow
def test_nss_campaign_pipeline(tmp_path):
    import pyarrow.parquet as pq

    from designer.campaign.execute import execution
    from designer.pipeline.runner import run_stages, write_outputs
    from designer.pipeline.registry import load_problem

    prob = load_problem(ROOT / "problems" / "nss_campaign.toml",
                        ['campaign.case_ids=["v1-A1-k+0", "v1-C2-k-10"]', "campaign.seeds=1", "campaign.ilc_trials=2",
                         "campaign.q_margins=[0.05, 0.3]", f'campaign.results_dir="{tmp_path / "store"}"',
                         'dob.deploy="robust"'])  # the Q redesign below is checked against the robust cutoff
    with execution(executor="serial"):
        res = run_stages(prob)
    out = write_outputs(res, tmp_path / "out")
    s = json.loads((out / "summary.json").read_text())["campaign"]
    loops = ["shaped", "shaped-qm0.05", "shaped-qm0.3", "standard", "standard-qm0.05", "standard-qm0.3"]
    variants = loops + [f"{v}+zpet_ilc" for v in loops]
    assert s["variants"] == variants and s["n_runs"] == 24 and s["scenario"] == "spiral"
    assert list(res.outputs["campaign"].data.aggregates) == variants  # in the variants' order
    assert "ilc_l2_last_tp" in s["metrics"]["shaped+zpet_ilc"] and "ilc_l2_last_tp" not in s["metrics"]["shaped"]
    assert set(s["worst_per_case"]["ilc_writing_max_last_tp"]) == {v for v in variants if "zpet_ilc" in v}
    assert all(s["all_stable"].values())
    for v in variants:
        m = s["metrics"][v]["writing_max_error_tp"]
        assert 0 < m["mean"] <= m["worst"] < 1.0  # the report's figures: 0.13-0.21 TP
    # the problem file's limits are checked per variant and become certificates
    assert len(s["limits"]) == 2 * len(variants)
    names = [c.name for c in res.outputs["campaign"].certificates]
    assert sum("is stable" in n for n in names) == len(variants)
    # the Q redesign at the dob stage's own margin reproduces its robust cutoff (equivalence), and a larger
    # small-gain margin can only lower the cutoff (report eq. 3.11, 3.19)
    dob = res.outputs["dob"].data
    assert dob.deploy == "robust" and prob.section("dob").margin == 0.05
    q = {v.variant_id: v.design.controller for v in res.outputs["campaign"].data.plan.payload.variants}
    fc = s["q_cutoffs_hz"]
    for name in ("shaped", "standard"):
        deployed = getattr(dob, f"{name}_q_cutoff_hz")
        assert fc[name] == deployed
        assert fc[f"{name}-qm0.05"] == pytest.approx(deployed, rel=tol(1e-6))
        assert fc[f"{name}-qm0.3"] < deployed
        assert q[name].n_states == q[f"{name}-qm0.3"].n_states
    t = pq.read_table(out / "campaign" / "results.parquet")
    assert t.num_rows == 24 and "wall_s" not in t.column_names
    assert t.column("ilc_l2_last_tp").null_count == 12  # absent (null) for the loops without learning
    md = (out / "report.md").read_text()
    assert "Robustness campaign" in md and "figures/campaign_boxplots.svg" in md
    assert (out / "figures" / "campaign_worst_writing_max_error_tp.svg").is_file()
