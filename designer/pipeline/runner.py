"""Run a problem's stages, judge the deployed design, and write every output atomically.

The output directory is checked first (:func:`~designer.pipeline.outdir.plan_output`:
only a directory designer wrote is ever replaced). All stages run in memory;
only when every stage has succeeded are the files written, into a temporary
sibling directory that then replaces the output directory; a failure at any
point leaves the previous outputs intact.

The verdict. When every stage has run, the certificates of all stages make
one :class:`Verdict`: the deployed design is verified when none of its
certificates (role ``"deployed"``) failed; failed replica and study checks
are findings. Only then does a stage module's optional
``finalize(ctx, output, verdict) -> StageOutput`` hook run (the export stage
writes ``coefficients.h`` with ``DESIGNER_EXPORT_VERIFIED`` there), and the
runner writes ``verified`` and ``failed_certificates`` into
``coefficients.json``: no file can state the verdict before every stage's
certificates are known. A failed deployed certificate does not stop the run:
its outputs are evidence and are written, marked unverified (the command line
then exits with the certificate code, :mod:`designer.errors`).
"""

from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from designer import __version__
from designer.pipeline.context import RunContext
from designer.pipeline.outdir import OutputTarget, WriteStatus, plan_output, write_tree
from designer.pipeline.outputs import StageOutput, deep_merge
from designer.pipeline.progress import Progress
from designer.pipeline.registry import load_stage, resolve_order
from designer.problem.spec import Problem, canonical_json
from designer.report.blocks import Certificate, Figure
from designer.report.figures import figure_options
from designer.report.render import render_html, render_markdown

__all__ = ["RunResult", "Verdict", "run_stages", "run_problem", "write_outputs", "default_out_dir",
           "certificate_summary"]


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """What the certificates of a whole run say about the deployed design.

    Parameters
    ----------
    certificates : tuple of Certificate
        Every certificate of the run, in stage order.
    """

    certificates: tuple[Certificate, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "certificates", tuple(self.certificates))

    @property
    def deployed(self) -> tuple[Certificate, ...]:
        """The deployed design's certificates."""
        return tuple(c for c in self.certificates if c.role == "deployed")

    @property
    def failed(self) -> tuple[Certificate, ...]:
        """The deployed design's failed certificates."""
        return tuple(c for c in self.deployed if not c.passed)

    @property
    def findings(self) -> tuple[Certificate, ...]:
        """Failed replica and study checks (they do not judge the deployed design)."""
        return tuple(c for c in self.certificates if c.role != "deployed" and not c.passed)

    @property
    def verified(self) -> bool:
        """No certificate of the deployed design failed."""
        return not self.failed

    @property
    def failed_names(self) -> tuple[str, ...]:
        """Names of the failed deployed certificates."""
        return tuple(c.name for c in self.failed)

    def summary(self) -> dict[str, Any]:
        """``certificates`` and ``findings`` of ``summary.json`` (see :func:`certificate_summary`)."""
        deployed = self.deployed
        return {"certificates": {"passed": sum(1 for c in deployed if c.passed), "total": len(deployed),
                                 "failed": list(self.failed_names), "verified": self.verified},
                "findings": [{"name": c.name, "role": c.role, "value": c.value, "limit": c.limit, "reason": c.note}
                             for c in self.findings]}


@dataclass(frozen=True, kw_only=True)
class RunResult:
    """Everything a run produced (before or after writing).

    Parameters
    ----------
    problem : Problem
        The problem that was run.
    order : list of str
        Stages in the order they ran.
    outputs : dict
        ``{stage: StageOutput}``.
    timings_s : dict
        ``{stage: wall time [s]}``.
    summary : dict
        Content of ``summary.json``.
    coefficients : dict
        Content of ``coefficients.json``.
    verdict : Verdict
        The run's certificates judged (default: none).
    out_dir : Path or None
        Where the outputs were written: ``None`` from :func:`run_stages`;
        :func:`run_problem` returns the record with it set.
    """

    problem: Problem
    order: list[str]
    outputs: dict[str, StageOutput]
    timings_s: dict[str, float]
    summary: dict[str, Any] = field(default_factory=dict)
    coefficients: dict[str, Any] = field(default_factory=dict)
    verdict: Verdict = field(default_factory=Verdict)
    out_dir: Path | None = None


def default_out_dir(problem: Problem) -> Path:
    """``reports/<problem name>/`` relative to the current directory.

    Parameters
    ----------
    problem : Problem
        The problem.
    """
    return Path("reports") / problem.name


def run_stages(problem: Problem, progress: Progress | None = None) -> RunResult:
    """Run the problem's stages (and their prerequisites) in order, in memory, then judge them (module doc).

    Parameters
    ----------
    problem : Problem
        The validated problem.
    progress : Progress, optional
        Progress display (default quiet).
    """
    progress = progress or Progress(quiet=True)
    ctx = RunContext(problem=problem, progress=progress)
    order = resolve_order(problem.stages)
    timings: dict[str, float] = {}
    report = problem.section("report")
    for name in order:
        mod = load_stage(name)
        t0 = time.perf_counter()
        with progress.stage(mod.TITLE), figure_options(dpi=report.dpi, png=report.png):
            out = mod.run(ctx)
        if not isinstance(out, StageOutput):
            raise TypeError(f"stage {name} returned {type(out).__name__}, not StageOutput")
        timings[name] = time.perf_counter() - t0
        ctx.results[name] = out
    verdict = Verdict(certificates=tuple(c for n in order for c in ctx.results[n].certificates))
    with figure_options(dpi=report.dpi, png=report.png):
        _finalize(ctx, order, verdict)
    summary: dict = {"problem": {"name": problem.name, "hash": problem.hash(), "kind": problem.kind}}
    coeffs: dict = {
        "designer_version": __version__,
        "problem": problem.normalized(),
        "problem_hash": problem.hash(),
        "ts_s": problem.ts_s,
        "verified": verdict.verified,
        "failed_certificates": list(verdict.failed_names),
    }
    for name in order:
        deep_merge(summary, ctx.results[name].summary)
        deep_merge(coeffs, ctx.results[name].coefficients)
    summary.update(verdict.summary())
    return RunResult(problem=problem, order=order, outputs=dict(ctx.results), timings_s=timings, summary=summary,
                     coefficients=coeffs, verdict=verdict)


def _finalize(ctx: RunContext, order: Sequence[str], verdict: Verdict) -> None:
    """Each stage's ``finalize(ctx, output, verdict)`` hook once the verdict is known (it keeps the certificates)."""
    for name in order:
        hook = getattr(load_stage(name), "finalize", None)
        if hook is None:
            continue
        out = hook(ctx, ctx.results[name], verdict)
        if not isinstance(out, StageOutput):
            raise TypeError(f"stage {name}: finalize returned {type(out).__name__}, not StageOutput")
        if list(out.certificates) != list(ctx.results[name].certificates):
            raise TypeError(f"stage {name}: finalize changed the certificates the verdict was made of")
        ctx.results[name] = out


def certificate_summary(certs: Sequence[Certificate]) -> dict:
    """``certificates`` (the deployed design's: passed, total, failed names, verified) and ``findings`` of a run.

    Parameters
    ----------
    certs : sequence of Certificate
        Every certificate of the run, in stage order.

    Returns
    -------
    dict
        ``{"certificates": {"passed", "total", "failed", "verified"}, "findings": [...]}``; a finding is a
        failed replica or study check with its role, value, limit and reason.
    """
    return Verdict(certificates=tuple(certs)).summary()


def _finite_or_null(obj: Any) -> Any:
    """Metrics that are not finite (an unstable case's margin) become JSON null."""
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def _collect_files(result: RunResult) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    files["coefficients.json"] = canonical_json(result.coefficients).encode()
    files["summary.json"] = canonical_json(_finite_or_null(result.summary)).encode()
    files["timings.json"] = (json.dumps({k: round(v, 4) for k, v in result.timings_s.items()}, indent=2) + "\n").encode()
    for name in result.order:
        out: StageOutput = result.outputs[name]
        for stem, arr in out.arrays.items():
            files[f"arrays/{stem}.npy"] = _npy_bytes(np.asarray(arr))
        for rel, data in out.files.items():
            files[rel] = data if isinstance(data, bytes) else str(data).encode()
        if out.section is not None:
            for blk in out.section.blocks:
                if isinstance(blk, Figure):
                    files.update(blk.files)
    files["report.html"] = render_html(result).encode()
    files["report.md"] = render_markdown(result).encode()
    return files


def write_outputs(result: RunResult, out_dir: str | Path, *, target: OutputTarget | None = None,
                  status: WriteStatus | None = None) -> Path:
    """Write all files of ``result`` into ``out_dir``, atomically.

    The files are rendered in memory, then written to a temporary directory
    beside ``out_dir``, which then replaces it (the old directory is moved
    aside and removed only after the new one is in place; a failure or a
    signal before that moves it back). Only a directory designer wrote (its
    marker lists every file in it) or an empty one is replaced
    (:mod:`designer.pipeline.outdir`). ``result`` itself is not changed (it
    is frozen).

    Parameters
    ----------
    result : RunResult
        What the stages produced.
    out_dir : str or Path
        Output directory (replaced as a whole).
    target : OutputTarget, optional
        The target checked before the stages ran (:func:`~designer.pipeline.outdir.plan_output`);
        default: checked now, as a complete run of ``result.problem``.
    status : WriteStatus, optional
        Filled in as the write progresses (whether the new outputs are in place).

    Raises
    ------
    SpecError
        If ``out_dir`` may not be replaced or written (key ``--out``).
    """
    if target is None:
        target = plan_output(out_dir, problem=result.problem.name, stages=tuple(result.order), complete=True,
                             problem_file=result.problem.file or None)
    files = _collect_files(result)  # everything rendered before touching the disk
    return write_tree(files, target, status)


def run_problem(problem: Problem, out_dir: str | Path | None = None, progress: Progress | None = None) -> RunResult:
    """Run every stage of ``problem`` and write the outputs (see module doc).

    Parameters
    ----------
    problem : Problem
        The validated problem.
    out_dir : str or Path, optional
        Output directory (default ``reports/<name>/``).
    progress : Progress, optional
        Progress display.

    Returns
    -------
    RunResult
        The run, with ``out_dir`` set to where its outputs are.
    """
    out_dir = out_dir or default_out_dir(problem)
    target = plan_output(out_dir, problem=problem.name, stages=tuple(resolve_order(problem.stages)), complete=True,
                         problem_file=problem.file or None)  # before any stage runs
    result = run_stages(problem, progress)
    return replace(result, out_dir=write_outputs(result, out_dir, target=target))
