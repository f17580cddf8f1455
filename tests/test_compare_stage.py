"""Stage ``noilc_compare`` on the main problem's replica loop, in a short form (3 trials; 2 on each perturbed plant).

Checks: the summary keys ``compare.zpet_ilc.*``, ``compare.noilc.*``, ``compare.noilc_constrained.*``; the
ZPET-ILC numbers are exactly those of the ilc stage (same driver arithmetic, same realisations); NOILC's error
norm does not increase on the nominal model; the constrained law keeps the current within its limits in
simulation with small KKT residuals; the numbers appear in the report; an infeasible constraint set is
reported, not raised.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import tol
from designer.errors import InfeasibleDesignError, SpecError
from designer.pipeline.context import RunContext
from designer.pipeline.registry import STAGES, load_stage
from designer.pipeline.runner import run_stages, write_outputs
from designer.pipeline.registry import load_problem
from designer.pipeline.registry import KINDS

ROOT = Path(__file__).resolve().parents[1]
MAIN = ROOT / "problems" / "nss_spiral.toml"
# On the report's replica loop: its unstable cases exercise the "unstable loop" path.
SHORT = ["ilc.trials=3", "ilc.noisy_trials=3", "compare.trials=3", "compare.noisy_trials=3",
         "compare.final_trials=2", "compare.robust_trials=2", 'dob.deploy="replica"']


@pytest.fixture(scope="module")
def result():
    prob = replace(load_problem(MAIN, SHORT), stages=("noilc_compare",))
    return run_stages(prob)


def _get(d, dotted):
    for k in dotted.split("."):
        d = d[k]
    return d


def test_registration_and_problem_files():
    names = list(STAGES)
    assert names.index("robust_ilc") < names.index("noilc_compare") < names.index("export")
    if "campaign" in names:
        assert names.index("noilc_compare") < names.index("campaign")
    assert "noilc_compare" in KINDS["spiral_study"] and "noilc_compare" in KINDS["ilc_compare"]
    full = load_problem(ROOT / "problems" / "nss_ilc_compare.toml")
    assert full.kind == "ilc_compare" and "noilc_compare" in full.stages
    c = full.section("compare")
    assert c.trials >= 20 and c.robust_trials >= 5 and "noilc_constrained" in c.noisy_variants
    main = load_problem(MAIN)
    for t in ("plant", "shaping", "dob", "loop", "trajectory", "disturbances", "sampling"):
        assert full.section(t) == main.section(t), t  # same plant / DOB settings as the main problem


def test_spec_validation():
    from designer.simulation.compare import CompareSpec

    with pytest.raises(SpecError, match="did you mean 'noilc'"):
        CompareSpec(variants=("noilcc",))
    with pytest.raises(SpecError, match="final_trials"):
        CompareSpec(noisy_trials=3, final_trials=5)
    with pytest.raises(SpecError, match="needs a limit"):
        load_problem(MAIN, ["compare.current_max_frac=0", "compare.current_step_max_frac=0"])
    with pytest.raises(SpecError, match="constraint_signal"):
        load_problem(MAIN, ['compare.constraint_signal="estimated"'])


def test_summary_keys(result):
    s = result.summary
    for dotted in ("compare.zpet_ilc.deterministic.l2_tp", "compare.zpet_ilc.deterministic.final_l2_tp",
                   "compare.zpet_ilc.deterministic.trials_to_within_band", "compare.zpet_ilc.noisy.final_l2_tp",
                   "compare.zpet_ilc.noisy.noise_amplification", "compare.zpet_ilc.peak_current_a",
                   "compare.zpet_ilc.max_current_step_a", "compare.zpet_ilc.update_cost.median_iterations",
                   "compare.zpet_ilc.robust.v1-A1-k+0.final_l2_tp",
                   "compare.noilc.deterministic.final_linf_tp", "compare.noilc.noisy.noise_amplification",
                   "compare.noilc.robust.v1-E2-k+0.final_l2_tp", "compare.noilc.weights.change_weight",
                   "compare.noilc_constrained.deterministic.final_l2_tp", "compare.noilc_constrained.limits.current_max_a",
                   "compare.noilc_constrained.kkt_worst", "compare.noilc_constrained.peak_current_a",
                   "compare.settings.reference_l2_tp"):
        _get(s, dotted)
    assert s["compare"]["zpet_ilc"]["robust"]["v1-B1-k+0"]["status"] == "unstable loop"
    assert len(s["compare"]["settings"]["robust_cases"]) == 10
    amp = s["compare"]["noilc"]["noisy"]["noise_amplification"]
    assert amp == s["compare"]["noilc"]["noisy"]["final_l2_tp"] / s["compare"]["settings"]["reference_l2_tp"]


def test_zpet_ilc_numbers_are_the_ilc_stage_numbers(result):
    s = result.summary
    det, noisy = s["compare"]["zpet_ilc"]["deterministic"], s["compare"]["zpet_ilc"]["noisy"]
    assert det["l2_tp"] == s["ilc"]["deterministic_deployed"]["l2_tp"][:3]
    assert det["linf_tp"] == s["ilc"]["deterministic_deployed"]["linf_tp"][:3]
    assert noisy["l2_tp"] == s["ilc"]["noisy"]["l2_tp"][:3]  # realisation set 0 = the ilc stage's
    # every law starts from the same input: the same first trial
    for v in ("noilc", "noilc_constrained"):
        assert s["compare"][v]["deterministic"]["l2_tp"][0] == det["l2_tp"][0]


def test_noilc_error_norm_non_increasing_on_nominal_model(result):
    s = result.summary["compare"]
    for v in ("noilc", "noilc_constrained"):
        l2 = np.array(s[v]["deterministic"]["l2_tp"])
        assert np.all(np.diff(l2) <= tol(1e-9) * l2[0]), (v, l2)
        assert l2[-1] < 0.2 * l2[0]
    certs = {c.name: c for c in result.outputs["noilc_compare"].certificates}
    assert certs["NOILC: deterministic error norm non-increasing on the nominal model"].passed


def test_constrained_limits_respected_in_simulation(result):
    s = result.summary["compare"]["noilc_constrained"]
    lim = s["limits"]
    runs = result.outputs["noilc_compare"].data["deterministic"]
    r = runs["noilc_constrained"]
    assert r.completed
    spec = result.problem.section("compare")
    assert spec.current_limit_rule == "between"  # the main problem's rule: between trial 1 and the learned peak
    free = runs["noilc"].i_peak_a
    assert lim["current_max_a"] == pytest.approx(free[0] + spec.current_max_frac * (free[1:].max() - free[0]),
                                                 rel=tol(1e-9))
    assert free[0] < lim["current_max_a"] < free[1:].max()  # trial 1 (ZPET input) within, the learned peak beyond
    assert r.i_peak_a[0] <= lim["current_max_a"] and result.summary["compare"]["noilc_constrained"][
        "diagnosis"]["first_within_limits"]
    assert r.i_peak_a[1:].max() <= lim["current_max_a"] * (1 + tol(1e-6))
    assert r.di_max_a[1:].max() <= lim["current_step_max_a"] * (1 + tol(1e-6))
    assert s["kkt_worst"] <= tol(1e-6) and sum(s["n_active_last_update"].values()) > 0
    certs = {c.name: c for c in result.outputs["noilc_compare"].certificates}
    for name in ("constrained NOILC: KKT residuals of every returned update",
                 "constrained NOILC: current limits respected in simulation (deterministic, learned trials)",
                 "constrained NOILC: every nominal-plant update solved"):
        assert certs[name].passed, certs[name]


def test_numbers_in_report_and_summary_json(result, tmp_path):
    out = write_outputs(result, tmp_path / "out")
    s = json.loads((out / "summary.json").read_text())
    md = (out / "report.md").read_text()
    assert "## ZPET-ILC against norm-optimal ILC" in md
    for v in ("zpet_ilc", "noilc", "noilc_constrained"):
        final = s["compare"][v]["deterministic"]["final_l2_tp"]
        assert f"{final:.4g}" in md, v
    assert f"{s['compare']['noilc']['noisy']['noise_amplification']:.3g}" in md
    for fig in ("compare_l2", "compare_current", "compare_robust"):
        assert (out / "figures" / f"{fig}.svg").is_file()
    t = json.loads((out / "noilc_compare_timings.json").read_text())
    assert t["noilc"]["updates"] == 4 and t["noilc"]["update_ms_median"] > 0


def test_infeasible_constraint_set_is_reported(result, monkeypatch):
    """An update that finds the spec's limits infeasible ends that run; the stage reports it and goes on."""
    import designer.synthesis.ilc.noilc as noilc_pkg

    real = noilc_pkg.law_for_problem

    class Infeasible:
        def update(self, e_j, u_j, z_j=None):
            raise InfeasibleDesignError("structured IPM: status PrimalInfeasible (test)")

    def fake(problem, **kw):
        return Infeasible() if problem.spec.current_max_a is not None else real(problem, **kw)

    monkeypatch.setattr(noilc_pkg, "law_for_problem", fake)
    prob = replace(result.problem, sections={**result.problem.sections,
                                             "compare": replace(result.problem.section("compare"), noisy_trials=0,
                                                                robust_trials=0, variants=("noilc_constrained",))})
    ctx = RunContext(problem=prob, results={k: v for k, v in result.outputs.items() if k != "noilc_compare"})
    out = load_stage("noilc_compare").run(ctx)
    c = out.summary["compare"]["noilc_constrained"]
    assert c["status"] == "infeasible" and "PrimalInfeasible" in c["deterministic"]["message"]
    assert c["deterministic"]["trials_completed"] == 1
    certs = {x.name: x for x in out.certificates}
    bad = certs["constrained NOILC: every nominal-plant update solved"]
    assert not bad.passed and "PrimalInfeasible" in bad.note


def test_robust_noilc_converges_on_every_stable_case(result):
    """The robust design beside the nominal one: certified on every stable perturbed plant, and in the trials
    on those plants its error norm does not grow (``compare.noilc_robust.robust.<case>.converging``), where the
    nominal weights are not certified (their contraction factor exceeds 1 on some case; in this short form of one
    update their simulated norm need not grow yet); the robust constrained variant runs on the nominal plant
    within the same limits."""
    s = result.summary["compare"]
    rr = s["noilc_robust"]["robust"]
    stable = [c for c, r in rr.items() if r["status"] != "unstable loop"]
    assert len(rr) == 10 and stable
    assert all(rr[c]["converging"] and rr[c]["status"] == "ok" for c in stable)
    design = s["noilc_robust"]["design"]
    cert = design["certificate"]
    assert cert["passed"] and set(cert["factor"]) == set(stable) and set(cert["unstable"]) == set(rr) - set(stable)
    assert max(cert["factor"].values()) <= cert["bound"] < 1 and max(design["base_factor"].values()) > 1
    assert s["noilc_robust"]["weights"]["input_weight_on"] == "u - u_1"
    rc = s["noilc_robust_constrained"]
    assert rc["kkt_worst"] <= tol(1e-6) and rc["limits"] == s["noilc_constrained"]["limits"]
    assert "noilc_robust_constrained" not in next(r for c, r in result.outputs["noilc_compare"].data["robust"].items()
                                                   if r is not None)  # the robustness study: by name only
    certs = {c.name: c for c in result.outputs["noilc_compare"].certificates}
    assert certs["NOILC (robust): update contracts on every stable perturbed plant (frequency domain and lifted)"
                 ].passed


def test_robust_design_without_weights_is_reported(result, monkeypatch):
    """A robust design that finds no certified weights is a failed study check; the other variants still run."""
    import designer.pipeline.stages.noilc_compare as stage

    def fail(*args, **kwargs):
        raise InfeasibleDesignError("robust NOILC design: no weights in the search box certify every stable case")

    monkeypatch.setattr(stage, "robust_noilc_design", fail)
    prob = replace(result.problem, sections={**result.problem.sections,
                                             "compare": replace(result.problem.section("compare"), noisy_trials=0,
                                                                robust_trials=0, variants=("noilc",))})
    ctx = RunContext(problem=prob, results={k: v for k, v in result.outputs.items() if k != "noilc_compare"})
    out = stage.run(ctx)
    s = out.summary["compare"]
    assert s["noilc_robust"]["status"] == "infeasible" and "no weights" in s["noilc_robust"]["message"]
    assert "noilc" in out.data["deterministic"] and "noilc_robust" not in out.data["deterministic"]
    certs = {c.name: c for c in out.certificates}
    bad = certs["NOILC (robust): weights that contract on every stable perturbed plant"]
    assert not bad.passed and bad.role == "study"


def test_limit_rule_validation():
    """``current_limit_rule = 'between'`` places the limit between the first trial's peak (0) and the learned one (1)."""
    from designer.simulation.compare import CompareSpec

    with pytest.raises(SpecError, match="between the first trial's peak"):
        CompareSpec(current_limit_rule="between", current_max_frac=1.2)
    with pytest.raises(SpecError, match="current_limit_rule"):
        load_problem(MAIN, ['compare.current_limit_rule="learned"'])
    assert CompareSpec(current_limit_rule="between", current_max_frac=0.5, current_step_max_frac=0).current_max_frac


def test_limits_excluding_the_first_trial_are_a_finding(result):
    """Limits below the first trial's peak (rule 'peak', fraction 0.9, a user's choice): the section says so up front
    with the numbers, the study check fails (a finding) and a terminal line names it."""
    from designer.report.sections import compare_limits as cl

    s = result.summary["compare"]
    d = dict(s["noilc_constrained"]["diagnosis"])
    assert d["first_within_limits"] and not cl.diagnosis_headline(s) and cl.exclusion_text(s) is None
    assert f"{d['min_error_l2_tp']:.4g} TP" in cl.diagnosis_sentence(s)
    d.update(current_max_a=0.9 * d["first_peak_current_a"], first_peak_over_limit=1 / 0.9, first_within_limits=False)
    excluded = {"noilc_constrained": {"diagnosis": d}}
    text = cl.exclusion_text(excluded).text
    assert "exclude the first trial" in text and f"{d['first_peak_current_a'] * 1e3:.4g} mA" in text
    cert, = cl.diagnosis_certificates(excluded)
    assert not cert.passed and cert.role == "study" and cert.name == cl.CERTIFICATE
    assert "exclude the first trial" in cl.diagnosis_headline(excluded)[0]
