"""Figures are rendered once: SVG by default, a PNG only for an oversized SVG or when ``[report] png`` asks."""

from __future__ import annotations

import struct

import pytest

from designer.errors import SpecError
from designer.pipeline.outputs import StageOutput
from designer.pipeline.registry import problem_from_dict
from designer.pipeline.runner import RunResult, run_stages, write_outputs
from designer.report import figures
from designer.report.blocks import Figure, ReportSection
from designer.report.figures import figure, figure_options, to_block
from designer.report.render import render_html, render_markdown


def _fig():
    fig, ax = figure()
    ax[0, 0].plot([0, 1, 2], [0, 1, 4])
    ax[0, 0].set_xlabel("x")
    return fig


def _png_width_px(png: bytes) -> int:
    assert png.startswith(b"\x89PNG")
    return struct.unpack(">I", png[16:20])[0]  # IHDR width


def _problem(report: dict | None = None):
    d = {"schema": 1, "kind": "plant_study", "name": "figs", "stages": ["plant"]}
    if report is not None:
        d["report"] = report
    return problem_from_dict(d)


def _result(blk: Figure, report: dict | None = None) -> RunResult:
    out = StageOutput(section=ReportSection("The stage", (blk,)))
    return RunResult(problem=_problem(report), order=["plant"], outputs={"plant": out}, timings_s={"plant": 0.0})


def test_default_is_one_svg_and_no_png():
    blk = to_block(_fig(), "x", "caption")
    assert blk.png is None and blk.svg is not None and b"<svg" in blk.svg
    assert blk.files == {"figures/x.svg": blk.svg}
    assert blk.markdown_path == "figures/x.svg"


def test_png_when_asked_at_the_dpi():
    with figure_options(dpi=60, png=True):
        blk = to_block(_fig(), "x", "caption")
    assert blk.svg is not None and _png_width_px(blk.png) == round(7.5 * 60)
    assert set(blk.files) == {"figures/x.svg", "figures/x.png"}
    assert blk.markdown_path == "figures/x.png"
    assert to_block(_fig(), "y", "caption").png is None  # the options end with the block


def test_oversized_svg_becomes_a_png(monkeypatch):
    monkeypatch.setattr(figures, "SVG_MAX_BYTES", 100)
    blk = to_block(_fig(), "x", "caption")
    assert blk.svg is None and blk.png.startswith(b"\x89PNG")
    assert blk.files == {"figures/x.png": blk.png} and blk.markdown_path == "figures/x.png"
    assert "data:image/png;base64," in render_html(_result(blk))


def test_a_figure_needs_an_image():
    with pytest.raises(ValueError):
        Figure(name="x", caption="c")


def test_reports_and_files_use_the_svg(tmp_path):
    blk = to_block(_fig(), "x", "the caption")
    res = _result(blk)
    assert "![the caption](figures/x.svg)" in render_markdown(res)
    assert "data:image/svg+xml;base64," in render_html(res) and "data:image/png" not in render_html(res)
    d = write_outputs(res, tmp_path / "run")
    assert (d / "figures" / "x.svg").read_bytes() == blk.svg
    assert not (d / "figures" / "x.png").exists()


def test_report_png_key_is_validated():
    assert _problem().section("report").png is False
    assert _problem({"png": True, "dpi": 60}).section("report").png is True
    for bad in ("yes", 1):
        with pytest.raises(SpecError, match="report.png"):
            _problem({"png": bad})


def test_run_stages_applies_the_report_table():
    """Library callers get ``report.dpi`` and ``report.png`` as the command line does."""
    res = run_stages(_problem({"png": True, "dpi": 60}))
    figs = [b for b in res.outputs["plant"].section.blocks if isinstance(b, Figure)]
    assert figs and all(f.svg is not None and f.png is not None for f in figs)
    assert _png_width_px(figs[0].png) == round(7.5 * 60)
    plain = run_stages(_problem())
    assert all(b.png is None for b in plain.outputs["plant"].section.blocks if isinstance(b, Figure))


def test_mathtext_parsed_once_for_every_parser():
    from matplotlib import mathtext
    from matplotlib.font_manager import FontProperties

    figure()  # the first figure installs the shared cache
    a = mathtext.MathTextParser("path").parse(r"$\mathdefault{10^{3}}$", 72, FontProperties(size=10))
    b = mathtext.MathTextParser("path").parse(r"$\mathdefault{10^{3}}$", 72, FontProperties(size=10))
    assert a is b  # two parsers (two renderers), one parse
    c = mathtext.MathTextParser("path").parse(r"$\mathdefault{10^{3}}$", 72, FontProperties(size=20))
    assert c is not a and c.height > a.height
    fig, ax = figure()
    ax[0, 0].loglog([1, 1e4], [1e-3, 1e2])
    first = to_block(fig, "x", "c").svg
    fig, ax = figure()
    ax[0, 0].loglog([1, 1e4], [1e-3, 1e2])
    assert to_block(fig, "x", "c").svg == first
