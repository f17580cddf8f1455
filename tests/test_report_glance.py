"""The report's first section ("Design at a glance"), its order, and the figure helpers (fast: no stage runs)."""

from __future__ import annotations

import re

import numpy as np

from designer.pipeline.outputs import StageOutput
from designer.pipeline.runner import RunResult
from designer.pipeline.registry import problem_from_dict
from designer.report.blocks import Certificate, ReportSection, Text
from designer.report.figures import decimate, figure, line_style, to_block
from designer.report.glance import design_rows, glance, published_status
from designer.report.render import render_html, render_markdown

SUMMARY = {
    "dob": {"deployed": {"design": "joint", "structure": "{4100, 5000} Hz, m = 5, binomial3", "q_family": "binomial3",
                         "q_cutoff_hz": 2789.4, "shaped_delay_total_samples": 6, "delay_added_samples": 5,
                         "notches": [{"f_hz": 3690.2}, {"f_hz": 4944.0}]}},
    "loop": {"crossover_hz": 397.2, "kp": 3.262e-4, "gain_unit": "A/track", "worst_phase_margin_deg": 40.6,
             "worst_gain_margin_db": 8.6, "max_sensitivity_peak_db": 6.0, "plant_worst_phase_margin_deg": 26.3,
             "plant_worst_gain_margin_db": 6.5, "max_output_sensitivity_peak_db": 7.76, "stable_cases": 29,
             "total_cases": 30, "unstable_cases": ["v1-B1-k+0"]},
    "ilc": {"convergence": {"learning_model": "robust_fir", "cases_passed": 30, "cases_total": 30,
                            "rho_max": 1.0002, "worst_case": "v1-B2-k+10"},
            "q": {"bandwidth_hz": 1836.0, "taps": 15}},
    "export": {"filters": {"ilc_learning": {"preview_samples": 30}, "ilc_q_ilc": {"preview_samples": 7}}},
}


def _cert(name: str, passed: bool, role: str = "deployed") -> Certificate:
    return Certificate(name, passed, "v", "l", note=f"why {name}" if not passed else "", role=role)


def _run(summary: dict | None = None) -> RunResult:
    prob = problem_from_dict({"schema": 1, "kind": "plant_study", "name": "glance", "stages": ["plant"]})
    certs = [_cert("first passes", True), _cert("second fails", False), _cert("replica fails", False, "replica"),
             _cert("study passes", True, "study")]
    out = StageOutput(section=ReportSection("The stage", (Text("body"),)), certificates=certs,
                      published=[("cutoff [Hz]", 2000.0, 2125.0, "why"), ("x", [1.0, 2.0], [1.0, 3.0], ""),
                                 ("label", "a", "b", "")])
    return RunResult(problem=prob, order=["plant"], outputs={"plant": out}, timings_s={"plant": 0.0},
                     summary=summary or {})


def test_design_rows_read_the_summary_keys():
    rows = dict(design_rows(SUMMARY))
    assert rows["DOB structure"].startswith("{4100, 5000} Hz, m = 5, binomial3; notch centres 3690, 4944 Hz")
    assert rows["Q family and cutoff"] == "binomial3; 2789 Hz cutoff"
    assert rows["nominal-model delay"] == "6 samples in G_n (5 added)"
    assert rows["loop at the PD output (worst over the cases)"] == \
        "40.6 deg phase margin; 8.6 dB gain margin; 6.00 dB peak |S|"
    assert rows["loop at the plant input and output (worst over the cases)"] == \
        "26.3 deg phase margin; 6.5 dB gain margin; 7.76 dB peak |S S_DOB|"
    assert rows["closed loop"] == "29/30 plant cases stable (unstable: v1-B1-k+0)"
    assert rows["Q_ILC bandwidth and taps"] == "1836 Hz; 15 taps"
    assert rows["ILC preview"] == "L: 30 samples; Q_ILC: 7 samples"
    assert design_rows({}) == ()  # a run without these stages shows no design rows


def test_certificates_failures_first_and_findings_apart():
    g = glance({}, _run().outputs["plant"].certificates, [])
    assert [c.name for c in g.certificates] == ["second fails", "first passes"]
    assert [c.name for c in g.others] == ["replica fails", "study passes"]
    assert [c.name for c in g.findings] == ["replica fails"] and g.n_failed == 1


def test_published_status():
    assert published_status(2000.0, 2125.0) == "close"
    assert published_status(320.0, 502.8).startswith("differs")
    assert published_status([1.0, 2.0], [1.0, 3.0]).startswith("differs")
    assert published_status("4.6 / 0.12", "4.2 / 0.10") == "not comparable"


def test_at_a_glance_opens_both_reports_and_the_problem_closes_them():
    res = _run(SUMMARY)
    html = render_html(res)
    i_glance, i_sec = html.index('<section id="at-a-glance">'), html.index('<h2 id="sec-plant">')
    assert html.index('class="verdict fail"') < i_glance < html.index("<nav>") < i_sec
    assert html.index("second fails") < i_glance  # named in the verdict
    assert i_glance < html.index("second fails", i_glance) < html.index("first passes") < i_sec
    assert i_glance < html.index('id="findings"') < html.index('id="published"') < i_sec
    assert html.index('<h2 id="problem">Appendix: the problem as given</h2>') > html.index('<h2 id="timing">')
    assert "<td>close</td>" not in html and ">close</td>" in html
    md = render_markdown(res)
    lines = md.splitlines()
    h2 = [ln for ln in lines if ln.startswith("## ")]
    assert h2[0] == "## Design at a glance" and h2[1] == "## The stage" and h2[-1] == "## Appendix: the problem as given"
    assert md.index("| second fails | deployed | FAIL |") < md.index("| first passes | deployed | PASS |")
    assert "| cutoff [Hz] | 2000 | 2125 | close | why |" in md


def test_no_nan_in_a_report_with_missing_numbers():
    summary = {"loop": {"crossover_hz": float("nan"), "worst_phase_margin_deg": None, "total_cases": 3,
                        "stable_cases": 3}}
    for text in (render_html(_run(summary)), render_markdown(_run(summary))):
        assert not re.search(r"\bnan\b", text, re.IGNORECASE)


def test_decimate_keeps_the_extremes():
    x = np.logspace(0, 4, 50_000)
    y = np.sin(x / 7.0) + np.exp(-((x - 4000.0) / 2.0) ** 2) * 5.0  # a narrow peak
    xd, yd = decimate(x, y, n_bins=400, log=True)
    assert xd.size <= 3 * 400 + 1 and xd[0] == x[0] and xd[-1] == x[-1]
    assert yd.max() == y.max() and yd.min() == y.min()
    assert np.all(np.diff(xd) > 0)
    short = np.arange(10.0)
    assert decimate(short, short)[0] is not None and decimate(short, short)[0].size == 10


def test_line_styles_distinct_beyond_ten_colours():
    styles = [tuple(sorted(line_style(i).items())) for i in range(40)]
    assert len(set(styles)) == 40


def test_figures_are_svg_and_png():
    fig, ax = figure()
    ax[0, 0].plot([0, 1], [0, 1])
    blk = to_block(fig, "x", "caption", dpi=60, png=True)
    assert blk.png.startswith(b"\x89PNG") and blk.svg is not None and b"<svg" in blk.svg
    html_img = render_html(_run())
    assert "data:image/png" not in html_img or "data:image/svg+xml" in html_img  # no figure in this run


def test_nu_hat_drift_recovers_the_initial_state_ramp():
    from designer.report.sections.robust_ilc import nu_hat_drift

    ts = 1 / 26400.0
    t = np.arange(8000) * ts
    nu = 0.15 * np.sin(2 * np.pi * 120 * t)
    a, b, res = nu_hat_drift(nu + 0.1428 + 37.7 * t, nu, ts)
    assert abs(a - 0.1428) < 1e-9 and abs(b - 37.7) < 1e-7 and res < 1e-9


def test_table_cells_without_a_value_read_n_a():
    from designer.report.blocks import Table

    prob = problem_from_dict({"schema": 1, "kind": "plant_study", "name": "cells", "stages": ["plant"]})
    out = StageOutput(section=ReportSection("S", (Table(("a", "b"), ((float("nan"), float("inf")),)),)))
    res = RunResult(problem=prob, order=["plant"], outputs={"plant": out}, timings_s={"plant": 0.0})
    for text in (render_html(res), render_markdown(res)):
        assert "n/a" in text and not re.search(r"\bnan\b", text, re.IGNORECASE)
