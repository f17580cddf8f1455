"""Command line: ``designer run``, ``designer check``, ``designer keys``.

Errors are one line on stderr and a distinct exit code per class
(:data:`designer.errors.EXIT_CODES`: 3 bad problem file or arguments, 4
infeasible design, 5 solver failure, 6 failed certificate, 1 anything else;
130 interrupted by Ctrl-C, 143 terminated by SIGTERM); a traceback only with
``--debug``.

Everything that can be checked is checked before the first stage runs: the
problem file, the arguments (``--stages``, ``--scheduler``), the estimated
memory and time of the run (:func:`designer.pipeline.budget.check_budget`,
``--max-hours``), the output directory (:func:`designer.pipeline.outdir.plan_output`:
only a directory designer wrote is replaced; a ``--stages`` subset never
replaces the other stages' outputs) and the campaign results directory.

A run whose deployed design fails a certificate (any stage's certificate of
role ``"deployed"``) still writes its outputs, as evidence, marked unverified
(``DESIGNER_EXPORT_VERIFIED 0`` and the failed names in ``coefficients.h``,
``"verified": false`` in ``coefficients.json``, the verdict at the top of the
report); stderr names every failed certificate, one line each, and the exit
code is 6. ``--allow-uncertified`` accepts such a run: the same outputs and
lines, exit 0 (for studies of a design known to fail; a CI job leaves it out).
"""

from __future__ import annotations

import os

# One BLAS thread unless the user chose otherwise, set before the modules below import numpy: the designs
# multiply many small matrices, for which BLAS threads on a busy machine cost far more than they save (and
# Dask's worker processes inherit the setting).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from dataclasses import dataclass, replace  # noqa: E402
from pathlib import Path  # noqa: E402
from types import FrameType  # noqa: E402
from typing import Iterator  # noqa: E402
from urllib.parse import urlsplit  # noqa: E402

from designer import __version__  # noqa: E402
from designer.campaign.execute import execution  # noqa: E402
from designer.errors import EXIT_CODES, CertificateError, DesignerError, SpecError  # noqa: E402
from designer.pipeline.budget import DEFAULT_MAX_HOURS, check_budget, estimate_run  # noqa: E402
from designer.pipeline.outdir import OutputTarget, WriteStatus, plan_output  # noqa: E402
from designer.pipeline.progress import Progress  # noqa: E402
from designer.pipeline.registry import STAGES, TABLES, load_problem, resolve_order, section_class  # noqa: E402
from designer.pipeline.runner import Verdict, default_out_dir, run_stages, write_outputs  # noqa: E402
from designer.problem.fields import describe_fields, suggest_key  # noqa: E402
from designer.problem.paths import unwritable_reason  # noqa: E402
from designer.problem.spec import Problem  # noqa: E402

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="designer", description="Design, verify and export precision-positioning "
                                "controllers from a TOML problem file.")
    p.add_argument("--version", action="version", version=f"designer {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("problem", help="TOML problem file")
    common.add_argument("--set", dest="overrides", action="append", default=[], metavar="TABLE.KEY=VALUE",
                        help="override a problem-file value (TOML syntax), e.g. --set ilc.trials=4")
    common.add_argument("--debug", action="store_true", help="show a traceback on errors")
    common.add_argument("--max-hours", type=float, default=DEFAULT_MAX_HOURS, metavar="H",
                        help=f"refuse a run estimated to take longer (default {DEFAULT_MAX_HOURS:g} h)")

    r = sub.add_parser("run", parents=[common], help="run every stage and write the outputs")
    r.add_argument("--out", default=None, help="output directory (default reports/<problem name>/)")
    r.add_argument("--quiet", action="store_true", help="no progress display and no final summary")
    r.add_argument("--stages", default=None, help="comma-separated stages to run (with their prerequisites)")
    r.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run campaign stages on this Dask scheduler (default: an embedded local cluster)")
    r.add_argument("--allow-uncertified", action="store_true",
                   help="exit 0 although a certificate of the deployed design failed (the outputs are written "
                        "either way, marked unverified, and the failed certificates are named)")

    sub.add_parser("check", parents=[common], help="validate the problem file only")

    k = sub.add_parser("keys", help="list the valid keys of a problem-file table")
    k.add_argument("table", nargs="?", default=None, help="table name (default: list the tables)")
    k.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    return p


def _exit_code(exc: BaseException) -> int:
    for cls, code in EXIT_CODES.items():
        if isinstance(exc, cls):
            return code
    return 1


def _cmd_keys(args: argparse.Namespace) -> int:
    if args.table is None:
        print("tables: " + ", ".join(TABLES))
        print("top-level keys: schema, kind, name, description, seed, stages")
        return 0
    if args.table not in TABLES:
        print(f"designer: unknown table '{args.table}'; {suggest_key(args.table, list(TABLES))}", file=sys.stderr)
        return 3
    for row in describe_fields(section_class(args.table)):
        unit = f" [{row['unit']}]" if row["unit"] else ""
        rng = f" ({row['range']})" if row["range"] else ""
        ch = f" one of {list(row['choices'])}" if row["choices"] else ""
        print(f"{row['key']}{unit} = {row['default']!r}{rng}{ch}\n    {row['doc']}")
    return 0


#: Schemes of a Dask scheduler address.
_SCHEDULER_SCHEMES = ("tcp", "tls", "ucx", "inproc", "ws", "wss")


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so every cleanup runs (exit 143)."""


@dataclass(kw_only=True)
class _Session:
    """What a run has decided so far (for the message of an interruption)."""

    target: OutputTarget | None = None
    status: WriteStatus | None = None


@contextmanager
def _signals() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt and SIGTERM :class:`_Terminated` once; later ones are ignored while
    the cleanup runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise _Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _stage_names(text: str) -> tuple[str, ...]:
    """The ``--stages`` list, each name checked."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    if not names:
        raise SpecError(f"'{text}' names no stage; valid: {', '.join(STAGES)}", key="--stages")
    for s in names:
        if s not in STAGES:
            raise SpecError(f"unknown stage '{s[:80]}'; {suggest_key(s[:80], list(STAGES))}", key="--stages")
    return names


def _check_scheduler(address: str) -> None:
    """A Dask scheduler address: ``scheme://host:port`` or ``host:port``."""
    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in _SCHEDULER_SCHEMES or (parts.scheme != "inproc" and not (parts.hostname and port)):
        raise SpecError(f"'{address[:80]}' is not a Dask scheduler address; valid: host:port or "
                        f"scheme://host:port with scheme one of {', '.join(_SCHEDULER_SCHEMES)}",
                        key="--scheduler")


def _store_dir(problem: Problem, target: OutputTarget, order: list[str]) -> Path:
    """Where campaign results stream (``campaign.results_dir`` or ``<out>.campaign``), checked now."""
    store = target.requested.parent / f"{target.requested.name}.campaign"
    if "campaign" not in order:
        return store
    rd = problem.section("campaign").results_dir
    root, key = ((Path(rd) if Path(rd).is_absolute() else problem.base_dir / rd), "campaign.results_dir") if rd \
        else (store, "--out")
    root = Path(os.path.abspath(root))
    if root == target.path or target.path in root.parents:
        raise SpecError(f"campaign results in {root} would be inside the output directory {target.path}, which "
                        f"every run replaces; keep them elsewhere", file=problem.file or None, key=key)
    why = unwritable_reason(root)
    if why is not None:
        raise SpecError(f"cannot keep campaign results: {why}", file=problem.file or None, key=key)
    return store


def _prepare(args: argparse.Namespace, problem: Problem, session: _Session) -> tuple[Problem, OutputTarget, Path]:
    """Every check of a run before its first stage: stages, scheduler, budget, output and results directories."""
    complete = True
    if args.stages is not None:
        names = _stage_names(args.stages)
        complete = set(resolve_order(names)) >= set(resolve_order(problem.stages))
        problem = replace(problem, stages=names)
    if args.scheduler is not None:
        _check_scheduler(args.scheduler)
    order = resolve_order(problem.stages)
    check_budget(problem, order, max_hours=args.max_hours)
    out_dir = Path(args.out) if args.out else default_out_dir(problem)
    target = plan_output(out_dir, problem=problem.name, stages=tuple(order), complete=complete,
                         requested_stages=problem.stages, problem_file=problem.file or None)
    session.target = target
    for line in (*target.healed, *([target.note] if target.note else ())):
        print(f"designer: {line}", file=sys.stderr)
    return problem, target, _store_dir(problem, target, order)


def _run(args: argparse.Namespace, session: _Session) -> int:
    if not args.max_hours > 0:
        raise SpecError(f"{args.max_hours} h; valid: > 0", key="--max-hours")
    problem = load_problem(args.problem, args.overrides)
    if args.command == "check":
        est = check_budget(problem, resolve_order(problem.stages), max_hours=args.max_hours)
        print(f"{args.problem}: OK ({problem.kind}, stages: {', '.join(problem.stages)}, hash {problem.hash()[:12]}; "
              f"estimated {est.describe()})")
        return 0
    problem, target, store_dir = _prepare(args, problem, session)
    progress = Progress(quiet=args.quiet, plan=_stage_plan_s(problem))
    t0 = time.perf_counter()
    # campaign results stream beside the outputs (these are written atomically only at the end)
    with execution(scheduler=args.scheduler, store_dir=store_dir, debug=args.debug, quiet_interrupt=True):
        result = run_stages(problem, progress)
    session.status = WriteStatus()
    out = write_outputs(result, target.path, target=target, status=session.status)
    for line in session.status.notes:
        print(f"designer: {line}", file=sys.stderr)
    verdict = result.verdict
    if not args.quiet:
        total = time.perf_counter() - t0
        print(f"designer: {problem.name} done in {total:.1f} s; outputs in {out}/")
        for name in result.order:
            for line in result.outputs[name].headline:
                print(f"  {line}")
        print("  " + _verdict_line(verdict) + f"; report: {out}/report.html")
    header = any("coefficients.h" in result.outputs[n].files for n in result.order)
    return _report_failed(verdict, out, header, args.allow_uncertified)


def _stage_plan_s(problem: Problem) -> list[float]:
    """Expected seconds of each stage in run order (the pre-run estimate), for the progress display's ETA."""
    order = resolve_order(problem.stages)
    est = {c.stage: c.time_s for c in estimate_run(problem, order).stages}
    return [est.get(name, 1.0) for name in order]


def _verdict_line(verdict: Verdict) -> str:
    """The final summary line: the deployed design's certificates and the findings beside them."""
    n_dep, n_fail = len(verdict.deployed), len(verdict.failed)
    line = (f"certificates of the deployed design: {n_dep - n_fail}/{n_dep} passed"
            + (f" (NOT verified: {n_fail} failed)" if n_fail else " (verified)"))
    if verdict.findings:
        line += f"; findings: {len(verdict.findings)} replica/study check(s) failed"
    return line


def _report_failed(verdict: Verdict, out: Path, header: bool, allow: bool) -> int:
    """One stderr line per failed deployed certificate; the exit code (6 unless ``allow``)."""
    if verdict.verified:
        return 0
    for c in verdict.failed:
        print(f"designer: certificate FAILED: {c.name}: {c.value} (limit {c.limit})", file=sys.stderr)
    n = len(verdict.failed)
    what = (f"{n} certificate(s) of the deployed design failed; outputs written to {out}/ marked unverified"
            + (" (coefficients.h: DESIGNER_EXPORT_VERIFIED 0)" if header else ""))
    if allow:
        print(f"designer: warning: {what}; exit 0 (--allow-uncertified)", file=sys.stderr)
        return 0
    print(f"designer: error: {what}", file=sys.stderr)
    return EXIT_CODES[CertificateError]


def _interrupted(exc: KeyboardInterrupt, session: _Session) -> int:
    """One line for Ctrl-C or SIGTERM: what was kept, what was written; exit 130 or 143."""
    how, code = ("terminated (SIGTERM)", 143) if isinstance(exc, _Terminated) else ("interrupted", 130)
    parts = [how]
    note = getattr(exc, "campaign_note", "")
    if note:
        parts.append(note)
    target, status = session.target, session.status
    if status is not None and status.written is not None:
        parts.append(f"the outputs were written to {status.written}/")
    elif target is not None and target.path.exists():
        parts.append(f"previous outputs in {target.path}/ left untouched")
    else:
        parts.append("no outputs written")
    print("designer: " + "; ".join(parts), file=sys.stderr)
    return code


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``designer`` console script.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code.
    """
    args = _parser().parse_args(argv)
    session = _Session()
    with _signals():
        try:
            if args.command == "keys":
                return _cmd_keys(args)
            return _run(args, session)
        except KeyboardInterrupt as exc:
            if args.debug:
                traceback.print_exc()
            return _interrupted(exc, session)
        except DesignerError as exc:
            if args.debug:
                traceback.print_exc()
            print(f"designer: error: {_one_line(exc)}", file=sys.stderr)
            return _exit_code(exc)
        except Exception as exc:  # noqa: BLE001 - the CLI must end in one clear line
            if args.debug:
                traceback.print_exc()
            print(f"designer: internal error: {type(exc).__name__}: {_one_line(exc)} (rerun with --debug for a "
                  f"traceback)", file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())
