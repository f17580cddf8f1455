"""The pipeline stage ``dob``: its outputs and its problem-file tables."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import tol
from designer.errors import SpecError
from designer.pipeline.registry import STAGES, resolve_order
from designer.pipeline.runner import run_stages
from designer.pipeline.registry import load_problem, problem_from_dict
from designer.pipeline.registry import KINDS, TABLES
from designer.problem.spec import canonical_json

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def nss_run():
    """The robust deployment: cutoffs certified for all 30 cases, classical PD-loop limits."""
    prob = load_problem(ROOT / "problems" / "nss_spiral.toml",
                        ['dob.deploy="robust"', "loop.output_sensitivity_peak_max_db=1000.0"])
    return run_stages(dataclasses.replace(prob, stages=("dob",)))


@pytest.fixture(scope="module")
def main_run():
    """The main problem with the report's replica forced as the deployed design (nominal cutoffs, 8 dB limit).

    The shipped problem deploys the joint robust optimum (tests/test_dob_deployed.py); forced, the replica
    still runs and its certificates fail where its loop is unstable.
    """
    prob = load_problem(ROOT / "problems" / "nss_spiral.toml", ['dob.deploy="replica"'])
    return run_stages(dataclasses.replace(prob, stages=("dob",)))


def test_main_problem_names_the_unstable_cases(main_run):
    s = main_run.summary
    d = main_run.outputs["dob"].data
    assert d.deploy == "replica" and d.shaped_q_cutoff_hz == d.q_shaped.f_c_hz
    m = d.loop_shaped.cases[0].margins
    assert m.output_sensitivity_peak_db <= 8.0 + tol(1e-9)  # the limit of the shipped problem holds
    assert m.phase_margin_deg >= 30 and m.gain_margin_db >= 6
    n_bad = s["loop"]["total_cases"] - s["loop"]["stable_cases"]
    assert 0 < n_bad <= 3 and s["loop"]["total_cases"] == 30
    failing = [c for c in main_run.outputs["dob"].certificates if not c.passed]
    assert len(failing) == 1 and "every plant" in failing[0].name
    for c in d.loop_shaped.unstable:
        assert c.case_id in failing[0].note and "|Q Delta|" in failing[0].note


def _get(d, dotted):
    for k in dotted.split("."):
        d = d[k]
    return d


def test_registration():
    names = list(STAGES)
    assert names.index("dob") == names.index("plant") + 1
    for kind in ("spiral_study", "plant_study", "ilc_compare"):
        assert "dob" in KINDS[kind] and KINDS[kind].index("dob") > KINDS[kind].index("plant")
    for t in ("shaping", "dob", "loop"):
        assert t in TABLES
    assert resolve_order(["dob"]) == ["plant", "dob"]


def test_summary_keys_and_values(nss_run):
    s = nss_run.summary
    x = _get(s, "shaping.notch_x")
    assert isinstance(x, list) and len(x) == 4
    assert _get(s, "shaping.delay_steps") == 2
    std, sh, rob = (_get(s, f"dob.{k}.q_cutoff_hz") for k in ("standard", "shaped", "robust"))
    assert 200 < std < 700 and sh >= 3 * std and rob < sh
    assert _get(s, "dob.shaped.small_gain_peak") < 1
    assert _get(s, "loop.crossover_hz") > 500
    assert _get(s, "loop.phase_margin_deg") >= 30
    assert _get(s, "loop.stable_cases") == _get(s, "loop.total_cases") == 30
    assert len(_get(s, "loop.cases")) == 30
    canonical_json(s)  # serialisable, no NaN


def test_data_record(nss_run):
    from designer.synthesis.dob.controller import DobController
    from designer.synthesis.dob.result import DobDesign

    d = nss_run.outputs["dob"].data
    assert isinstance(d, DobDesign)
    assert isinstance(d.shaped, DobController) and isinstance(d.standard, DobController)
    assert d.delay.delay_added == 2
    assert d.q_standard.f_c_hz < d.q_shaped.f_c_hz
    assert len(d.loop_shaped.cases) == 30
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.deploy = "nominal"
    # The controllers run with the deployed (robust) cutoffs.
    assert d.shaped_q_cutoff_hz == d.q_robust.f_c_hz
    ss = d.shaped.ss()
    assert ss.input_names == ("r", "m") and ss.output_names == ("i", "u", "c", "ustar")
    assert set(d.export_filters()) >= {"shaped_pd", "shaped_shaping", "shaped_q_gni_inv"}
    assert not any(k.startswith("standard") for k in d.export_filters())  # the baseline is a study


def test_coefficients(nss_run):
    c = nss_run.coefficients["dob"]
    assert "standard" not in c  # the coefficient files describe the deployed design only
    for tag in ("shaped",):
        rec = c[tag]
        for name in ("pd", "q", "q_gni_inv", "q_delay"):
            assert rec[name]["ts_s"] == pytest.approx(1 / 26400, rel=tol(1e-6))
            assert rec[name]["form"] == "zpk" and rec[name]["sos"]["form"] == "sos"
        assert rec["pd"]["units"] == {"input": "track", "output": "A"}
        assert rec["q_gni_inv"]["units"] == {"input": "track", "output": "A"}
    assert c["shaped"]["delay_added_samples"] == 2 and c["shaped"]["delay_total_samples"] == 3
    assert c["shaped"]["shaping"]["form"] == "sos"
    assert [n["f_hz"] for n in c["notches"]] == [4100.0, 5000.0, 8200.0, 12300.0]
    # The shaping SOS reproduces the designed filter.
    d = nss_run.outputs["dob"].data
    from designer.lti.sos import Sos

    sos = Sos(np.array(c["shaped"]["shaping"]["sections"]), c["shaped"]["shaping"]["ts_s"],
              c["shaped"]["shaping"]["delay_samples"])
    f = np.geomspace(10, 13000, 50)
    assert sos.freqresp(f) == pytest.approx(d.shaping.gs.freqresp(f), rel=tol(1e-9))
    canonical_json(nss_run.coefficients)


def test_certificates_and_published(nss_run):
    out = nss_run.outputs["dob"]
    assert out.certificates and all(c.passed for c in out.certificates), [c for c in out.certificates
                                                                          if not c.passed]
    names = " ".join(c.name for c in out.certificates)
    assert "grid search" in names and "KKT" in names and "10x grid" in names and "every plant" in names
    rows = {r[0]: r for r in out.published}
    assert rows["notch coefficients x"][1] == [0.403, 0.316, 0.364]
    assert rows["standard DOB Q cutoff [Hz]"][1] == 320.0
    assert rows["shaped DOB Q cutoff [Hz]"][1] == 2000.0
    assert rows["added delay m (eq. 3.27)"][1:3] == (2, 2)
    d = out.data
    assert rows["standard DOB Q cutoff [Hz]"][2] == round(d.q_standard.f_c_hz, 1)
    assert rows["shaped DOB Q cutoff [Hz]"][2] == round(d.q_shaped.f_c_hz, 1)
    assert np.allclose(rows["notch coefficients x"][2], [0.407, 0.287, 0.402], atol=0.002)


def test_report_section_renders(nss_run):
    from designer.report.render import render_markdown

    md = render_markdown(nss_run)
    assert "Fig. 3.8" in md and "Fig. 3.12" in md and "Fig. 3.10" in md and "Fig. 3.11" in md
    assert "320" in md and "2000" in md
    assert f"{nss_run.outputs['dob'].data.q_shaped.f_c_hz:.1f}" in md
    figs = [b.name for b in nss_run.outputs["dob"].section.blocks if hasattr(b, "png")]
    assert figs == ["dob_shaping_fit", "dob_shaping_filter", "dob_q_bounds", "dob_loop", "dob_nyquist",
                    "dob_gang_of_four"]


def test_fea_problem_runs():
    prob = load_problem(ROOT / "problems" / "servo_writer_fea.toml")
    assert prob.kind == "plant_study" and "dob" in prob.stages
    res = run_stages(dataclasses.replace(prob, stages=("dob",)))
    c = res.coefficients["dob"]["shaped"]
    assert c["pd"]["units"] == {"input": "deg", "output": "A"}
    s = res.summary
    assert s["loop"]["gain_unit"] == "A/deg"
    assert s["loop"]["stable_cases"] == s["loop"]["total_cases"] == 1
    assert s["dob"]["shaped"]["q_cutoff_hz"] > s["dob"]["standard"]["q_cutoff_hz"]
    assert all(c.passed for c in res.outputs["dob"].certificates)
    json.loads(canonical_json(s))


def test_problem_file_errors():
    base = {"schema": 1, "kind": "plant_study", "plant": {"catalogue": "nss_v1"}}
    with pytest.raises(SpecError, match="shaping.fit_band.*missing unit"):
        problem_from_dict({**base, "shaping": {"fit_band": [1000.0, 13000.0]}})
    with pytest.raises(SpecError, match=r"dob.margin.*out of range"):
        problem_from_dict({**base, "dob": {"margin": 1.5}})
    with pytest.raises(SpecError, match=r"shaping.fit_band_hz\[1\].*Nyquist"):
        problem_from_dict({**base, "shaping": {"fit_band_hz": [1000.0, 14000.0]}})
    with pytest.raises(SpecError, match="dob.deploi.*did you mean 'deploy'"):
        problem_from_dict({**base, "dob": {"deploi": "robust"}})
