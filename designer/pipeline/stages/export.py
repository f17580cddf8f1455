"""Stage ``export``: DSP-ready coefficients (``coefficients.h``) and their re-verification.

Generic: it exports every filter offered by an earlier stage whose ``data``
has ``export_filters()`` (a method, or an attribute holding the dict)
returning ``{name: Zpk | Sos | Fir | Noncausal}``; the exported name is
``<stage>_<name>``. Each filter is rounded to float32 and quantised to the
CMSIS-DSP fixed-point format of the ``[export]`` table, re-verified against
the float64 design (:func:`~designer.export.verify.verify_quantized`) and
written into ``coefficients.h``, with its fixed-point coefficients balanced
for the declared input range (:mod:`designer.export.headroom`) and the
interconnection, units and design choice in its comments
(:func:`header_notes`); the plain quantisation's integers go into
``coefficients.json`` under ``export``, and every exported filter into
``coefficients.mat`` for MATLAB (:mod:`designer.export.matfile`). When the single-spiral stages ran,
the spiral is simulated again with the quantised shaped-DOB controller
(:func:`~designer.export.closed_loop.resimulate_quantized`). The words and
figures are :mod:`designer.report.sections.export`.

``coefficients.h`` says whether the whole run's deployed design is verified
(``DESIGNER_EXPORT_VERIFIED``, and the names of the failed certificates when
it is not), so :func:`run` cannot write it: it is rendered by
:func:`finalize`, which the runner calls with the
:class:`~designer.pipeline.runner.Verdict` of every stage's certificates.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

from designer import __version__
from designer.errors import DesignerError
from designer.export.cheader import render_header
from designer.export.closed_loop import QuantizedLoopCheck, resimulate_quantized
from designer.export.coefficients import quantized_record
from designer.export.matfile import render_mat
from designer.export.notes import HeaderNotes, design_lines, filter_notes, interconnection_lines
from designer.export.quantize import Filter
from designer.export.spec import ExportSpec
from designer.export.verify import verify_quantized
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.pipeline.runner import Verdict
from designer.report.blocks import ReportSection, Text
from designer.report.sections import export as report

NAME = "export"
TITLE = "DSP export: float32 and fixed-point coefficients"
REQUIRES: tuple[str, ...] = ()  # generic: reads whatever earlier stages offer

#: Stages whose results the closed-loop re-simulation needs.
_LOOP_STAGES = ("plant", "dob", "trajectory", "disturbances", "spiral")


def collect_filters(results: Mapping[str, StageOutput]) -> dict[str, Filter]:
    """``{"<stage>_<name>": filter}`` from every earlier stage's ``data.export_filters``.

    Parameters
    ----------
    results : dict
        ``{stage: StageOutput}`` in run order (``RunContext.results``).

    Raises
    ------
    DesignerError
        If ``export_filters`` gives something other than a dict with string keys.
    """
    out: dict[str, Filter] = {}
    for stage, res in results.items():
        if stage == NAME:
            continue
        provider = getattr(res.data, "export_filters", None)
        if provider is None:
            continue
        filters = provider() if callable(provider) else provider
        if not isinstance(filters, dict) or not all(isinstance(k, str) for k in filters):
            raise DesignerError(f"stage '{stage}': export_filters must give {{name: filter}}, "
                                f"got {type(filters).__name__}")
        for name, f in filters.items():
            out[f"{stage}_{name}"] = f
    return out


def _loop_check(ctx: RunContext, spec: ExportSpec) -> QuantizedLoopCheck | None:
    """The single-spiral simulation repeated with the quantised shaped-DOB controller (if those stages ran)."""
    if not all(k in ctx.results for k in _LOOP_STAGES):
        return None
    tr = ctx.data("trajectory")
    variants = tuple(v for v in ("f32", "fixed") if v in spec.variants)
    return resimulate_quantized(ctx.data("dob").shaped, ctx.data("plant").discrete.ss, ctx.data("spiral").u1_shaped,
                                tr.pos_track, tr.writing_mask, ctx.data("disturbances").trial(0), spec, variants)


def header_notes(ctx: RunContext, names: list[str]) -> HeaderNotes:
    """Units and descriptions (from the earlier stages' coefficient records), interconnection and design choice.

    Parameters
    ----------
    ctx : RunContext
        The run.
    names : list of str
        Export names.
    """
    coeffs = {stage: res.coefficients for stage, res in ctx.results.items() if stage != NAME}
    design: tuple[str, ...] = ()
    dob = ctx.results["dob"].data if "dob" in ctx.results else None
    if dob is not None and hasattr(dob, "deploy"):
        design = design_lines(str(dob.deploy), getattr(dob, "shaped_q_cutoff_hz", None))
    return HeaderNotes(filters=filter_notes(coeffs, names), interconnection=interconnection_lines(names),
                       design=design)


def run(ctx: RunContext) -> StageOutput:
    """Quantise, re-verify and write ``coefficients.h`` for every offered filter.

    Parameters
    ----------
    ctx : RunContext
        The run; its ``[export]`` table and the earlier stages' results.

    Returns
    -------
    StageOutput
        ``coefficients["export"]``, ``files["coefficients.mat"]``, summary,
        certificates (one per filter and quantised variant), the report
        section and, as ``data``, the
        :class:`~designer.export.verify.ExportVerification`; ``coefficients.h``
        is added by :func:`finalize`.
    """
    prob = ctx.problem
    spec = prob.section("export")
    filters = collect_filters(ctx.results)
    if not filters:
        return StageOutput(summary={"export": {"n_filters": 0}},
                           section=ReportSection(TITLE, (Text(report.no_filters_text()),)),
                           headline=["export: no filters offered; coefficients.h not written"])
    ver = verify_quantized(filters, spec)
    loop = _loop_check(ctx, spec)
    certs = report.certificates(ver, loop)
    coeffs = {"export": {"word_length_bits": spec.word_length_bits, "post_shift": spec.post_shift,
                         "filters": {n: quantized_record(qf) for n, qf in ver.quantized.items()}}}
    notes = header_notes(ctx, list(ver.quantized))
    return StageOutput(
        files={"coefficients.mat": render_mat(ver.quantized, ver.headroom, notes.filters)},
        summary=report.summary_dict(ver, loop),
        coefficients=coeffs,
        section=ReportSection(TITLE, tuple(report.blocks(ver, loop))),
        certificates=certs,
        headline=report.headline(ver, certs),
        data=ver,
    )


def finalize(ctx: RunContext, out: StageOutput, verdict: Verdict) -> StageOutput:
    """``out`` with ``coefficients.h``, verified only if no deployed certificate of the run failed.

    Parameters
    ----------
    ctx : RunContext
        The run (problem name, hash and ``[export]`` table).
    out : StageOutput
        What :func:`run` returned (no header when no filter was offered).
    verdict : Verdict
        Every stage's certificates, judged.
    """
    ver = out.data
    if ver is None:
        return out
    prob = ctx.problem
    header = render_header(ver.quantized, prob.section("export"), prob.name, prob.hash(), __version__,
                           verified=verdict.verified, failed=verdict.failed_names,
                           notes=header_notes(ctx, list(ver.quantized)), scaled=ver.headroom)
    return replace(out, files={**out.files, "coefficients.h": header.encode("ascii")})
