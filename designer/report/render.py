"""Render a run into ``report.html`` (self-contained) and ``report.md``.

Reports only read results; they never solve again. Both open with the
verdict on the deployed design (every failed deployed certificate by name)
and the section "Design at a glance" (:mod:`designer.report.glance`: the
deployed design in one table, its certificates failures first, the failed
replica and study checks, the key numbers beside the published ones); the
stages' sections follow, then every certificate with its role
(:data:`~designer.report.blocks.ROLES`), the time per stage and, as an
appendix, the problem file as given.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

import jinja2

from designer import __version__
from designer.problem.spec import Problem
from designer.report.blocks import ROLE_TEXT, Certificate, Figure, ReportSection, Table, Text
from designer.report.glance import Glance, glance

__all__ = ["render_html", "render_markdown", "verdict_text", "RenderedRun", "RenderedStage"]


class RenderedStage(Protocol):
    """What the report reads of one stage's output (:class:`~designer.pipeline.outputs.StageOutput`)."""

    section: ReportSection | None
    certificates: Sequence[Certificate]
    published: Sequence[tuple]
    files: Mapping[str, bytes | str]


class RenderedRun(Protocol):
    """What the report reads of a run (:class:`~designer.pipeline.runner.RunResult`)."""

    problem: Problem
    order: Sequence[str]
    outputs: Mapping[str, RenderedStage]
    timings_s: Mapping[str, float]
    summary: Mapping[str, Any]


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float) and v != v:
        return "n/a"  # a value the run does not have (an unstable case's margin), never "nan"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _sections(result: RenderedRun) -> list[tuple[str, ReportSection]]:
    out = []
    for name in result.order:
        sec = result.outputs[name].section
        if sec is not None:
            out.append((name, sec))
    return out


def _certs(result: RenderedRun) -> list[Certificate]:
    return [c for n in result.order for c in result.outputs[n].certificates]


def _failed_deployed(certs: Sequence[Certificate]) -> list[Certificate]:
    return [c for c in certs if c.role == "deployed" and not c.passed]


def _findings(certs: Sequence[Certificate]) -> list[Certificate]:
    return [c for c in certs if c.role != "deployed" and not c.passed]


def verdict_text(certs: Sequence[Certificate], header: bool = False) -> str:
    """The report's opening verdict on the deployed design (empty when the run has no deployed certificate).

    Parameters
    ----------
    certs : sequence of Certificate
        Every certificate of the run.
    header : bool
        The run writes ``coefficients.h``.
    """
    deployed = [c for c in certs if c.role == "deployed"]
    if not deployed:
        return ""
    failed, findings = _failed_deployed(certs), _findings(certs)
    if failed:
        text = (f"Deployed design NOT verified: {len(failed)} of its {len(deployed)} certificates failed: "
                + "; ".join(c.name for c in failed)
                + ". The outputs are written as evidence and marked unverified ("
                + ("coefficients.h: DESIGNER_EXPORT_VERIFIED 0; " if header else "")
                + "coefficients.json: verified false).")
    else:
        text = f"Deployed design verified: all {len(deployed)} of its certificates pass."
    if findings:
        text += (f" {len(findings)} replica or study check(s) failed (findings, listed after the certificates); "
                 "they do not judge the deployed design.")
    return text


def _writes_header(result: RenderedRun) -> bool:
    return any("coefficients.h" in result.outputs[n].files for n in result.order)


def _published(result: RenderedRun) -> list[tuple]:
    return [row for n in result.order for row in result.outputs[n].published]


def _glance(result: RenderedRun) -> Glance:
    return glance(getattr(result, "summary", None) or {}, _certs(result), _published(result))


def _problem_text(result: RenderedRun) -> str:
    f = result.problem.file
    if f and Path(f).is_file():
        return Path(f).read_text()
    return json.dumps(result.problem.normalized(), indent=2, sort_keys=True)


def _env() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("designer.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["fmt"] = _fmt
    env.filters["b64"] = lambda b: base64.b64encode(b).decode("ascii")
    env.tests["figure"] = lambda b: isinstance(b, Figure)
    env.tests["table"] = lambda b: isinstance(b, Table)
    env.tests["text"] = lambda b: isinstance(b, Text)
    return env


def render_html(result: RenderedRun) -> str:
    """The self-contained HTML report (figures embedded as data URIs).

    Parameters
    ----------
    result : RenderedRun
        The run.
    """
    spec = result.problem.section("report")
    certs = _certs(result)
    tmpl = _env().get_template("report.html.j2")
    return tmpl.render(
        title=spec.title or f"Design report: {result.problem.name}",
        problem=result.problem,
        problem_text=_problem_text(result),
        problem_hash=result.problem.hash(),
        version=__version__,
        sections=_sections(result),
        certificates=certs,
        verdict=verdict_text(certs, _writes_header(result)),
        verdict_ok=not _failed_deployed(certs),
        glance=_glance(result),
        roles=ROLE_TEXT,
        timings=[(result.outputs[n].section.title if result.outputs[n].section else n, result.timings_s[n])
                 for n in result.order],
        total_time_s=sum(result.timings_s.values()),
    )


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(str(h).replace("|", "\\|") for h in header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(v).replace("|", "\\|") for v in r) + " |")
    return lines


def _md_glance(g: Glance) -> list[str]:
    lines = ["## Design at a glance", ""]
    if g.design:
        lines += _md_table(("deployed design", "value"), g.design) + [""]
    if g.certificates or g.others:
        lines += [f"### Certificates ({len(g.certificates) - g.n_failed} of {len(g.certificates)} of the deployed "
                  f"design pass; failures first)", ""]
        lines += ["Roles: " + "; ".join(f"*{r}*: {t}" for r, t in ROLE_TEXT.items()) + ".", ""]
        lines += _md_table(("check", "role", "result", "value", "limit", "note"),
                           [(c.name, c.role, "PASS" if c.passed else "FAIL", c.value, c.limit, c.note)
                            for c in (*g.certificates, *g.others)]) + [""]
    if g.findings:
        lines += ["### Findings: failed replica and study checks", "",
                  "They do not judge the deployed design.", ""]
        lines += _md_table(("check", "role", "value", "limit", "reason"),
                           [(c.name, c.role, c.value, c.limit, c.note) for c in g.findings]) + [""]
    if g.published:
        lines += ["### Key numbers: the report's published numbers beside this run", ""]
        lines += _md_table(("quantity", "report", "this run", "status", "explanation"), g.published) + [""]
    return lines


def render_markdown(result: RenderedRun) -> str:
    """A Markdown version of the report (figures referenced from ``figures/``).

    Parameters
    ----------
    result : RenderedRun
        The run.
    """
    spec = result.problem.section("report")
    lines = [f"# {spec.title or 'Design report: ' + result.problem.name}", ""]
    lines += [f"designer {__version__}, problem hash `{result.problem.hash()[:16]}`", ""]
    if result.problem.description:
        lines += [result.problem.description, ""]
    certs = _certs(result)
    verdict = verdict_text(certs, _writes_header(result))
    if verdict:
        lines += [f"**{verdict}**", ""]
    lines += _md_glance(_glance(result))
    for _, sec in _sections(result):
        lines += [f"## {sec.title}", ""]
        for blk in sec.blocks:
            if isinstance(blk, Text):
                lines += [blk.text, ""]
            elif isinstance(blk, Table):
                if blk.caption:
                    lines += [f"*{blk.caption}*", ""]
                lines += _md_table(blk.header, blk.rows) + [""]
            elif isinstance(blk, Figure):
                lines += [f"![{blk.caption}]({blk.markdown_path})", "", f"*{blk.caption}*", ""]
    lines += ["## Time per stage", ""]
    lines += _md_table(("stage", "time [s]"), [(n, f"{t:.2f}") for n, t in result.timings_s.items()]) + [""]
    lines += ["## Appendix: the problem as given", "", "```toml", _problem_text(result).rstrip(), "```", ""]
    return "\n".join(lines)
