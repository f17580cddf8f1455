"""Execute a campaign: serially or on Dask, streaming results into a resumable store.

Execution is not part of the problem (the same campaign runs unchanged on
one machine or on a cluster), so it is set by :class:`ExecutionOptions`:
passed to :func:`run_campaign` from Python, or for a pipeline run (``designer
run``) through :func:`execution`, a context manager the command line opens
around the stages (``--scheduler ADDRESS``, results beside ``--out``).

* ``executor = "dask"`` (default): an embedded
  ``LocalCluster(n_workers=<cores>, threads_per_worker=1, processes=True)``,
  or, with ``scheduler``, a ``Client`` of an existing cluster. The payload is
  scattered to every worker once; runs are submitted one task each and
  collected as they finish (:mod:`designer.campaign.cluster`). A lost
  scheduler, or a cluster without a worker for ``worker_grace_s``, stops the
  campaign with one :class:`~designer.errors.DesignerError` line saying how
  many runs are stored and how to resume.
* ``executor = "serial"``: every run in this process, in order.

Either way, finished rows are buffered and flushed into the
:class:`~designer.campaign.store.ResultStore` every ``flush_rows`` rows or
``flush_s`` seconds, and at the end or on an interruption (Ctrl-C, SIGTERM);
a run already in the store is never run again. Progress (runs done / total,
rate, ETA) is drawn on the pipeline's progress display.
"""

from __future__ import annotations

import contextvars
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import Any, Callable, Iterator, Literal, Protocol, Sequence, TextIO

from designer.campaign.cluster import ClusterLost, collect, dask_client, prepare, quiet_dask
from designer.campaign.evaluate import evaluate_run, warm_up
from designer.campaign.runs import CampaignPayload, RunDescriptor
from designer.campaign.store import ResultStore
from designer.errors import DesignerError, SpecError

__all__ = ["ExecutionOptions", "execution", "current_options", "CampaignExecution", "run_campaign",
           "ProgressDisplay"]


class ProgressDisplay(Protocol):
    """Where the campaign draws its progress line (the pipeline's :class:`~designer.pipeline.progress.Progress`)."""

    enabled: bool
    stream: TextIO


@dataclass(frozen=True, kw_only=True)
class ExecutionOptions:
    """How and where a campaign runs (not part of the problem).

    Parameters
    ----------
    executor : {"dask", "serial"}
        Dask (embedded cluster or ``scheduler``) or this process only.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://host:8786``); ``None``
        starts an embedded local cluster.
    n_workers : int or None
        Worker processes of the embedded cluster (default: ``os.cpu_count()``).
    store_dir : str, Path or None
        Root of the result store when the problem does not set
        ``campaign.results_dir`` (the command line passes ``<out>.campaign``).
    flush_rows : int
        Rows buffered before a part file is written.
    flush_s : float
        Buffered rows are also written when a row finishes this long after
        the last write [s].
    worker_grace_s : float
        Dask: the campaign stops (its stored runs kept) when the cluster has
        had no worker for this long [s].
    debug : bool
        Let Dask's own log lines through (otherwise only errors that stop
        the campaign are shown, as one line).
    quiet_interrupt : bool
        On an interruption, attach the line saying what is stored to the
        exception (``campaign_note``) instead of printing it (the command
        line prints one line itself).
    """

    executor: Literal["dask", "serial"] = "dask"
    scheduler: str | None = None
    n_workers: int | None = None
    store_dir: str | Path | None = None
    flush_rows: int = 16
    flush_s: float = 2.0
    worker_grace_s: float = 60.0
    debug: bool = False
    quiet_interrupt: bool = False

    def __post_init__(self) -> None:
        if self.executor not in ("dask", "serial"):
            raise SpecError(f"executor must be 'dask' or 'serial', got {self.executor!r}")
        if self.n_workers is not None and not 1 <= self.n_workers <= _MAX_WORKERS:
            raise SpecError(f"n_workers must be in [1, {_MAX_WORKERS}], got {self.n_workers}")
        if not 1 <= self.flush_rows <= 1_000_000 or not 0 <= self.flush_s <= 1e6:
            raise SpecError("flush_rows must be in [1, 1e6] and flush_s in [0, 1e6] s")
        if not 0 < self.worker_grace_s <= 86400:
            raise SpecError(f"worker_grace_s must be in (0, 86400] s, got {self.worker_grace_s}")
        if self.scheduler is not None and self.executor != "dask":
            raise SpecError("a scheduler address needs executor = 'dask'")


_MAX_WORKERS = 4096
_OPTIONS: contextvars.ContextVar[ExecutionOptions] = contextvars.ContextVar("designer_campaign_execution",
                                                                              default=ExecutionOptions())


def current_options() -> ExecutionOptions:
    """The options in force (those of the innermost :func:`execution`, else the defaults)."""
    return _OPTIONS.get()


@contextmanager
def execution(**options: Any) -> Iterator[ExecutionOptions]:
    """Set :class:`ExecutionOptions` for the campaigns run inside the block (keywords as its fields).

    Parameters
    ----------
    **options
        Fields of :class:`ExecutionOptions` to change (the others stay as in force).
    """
    token = _OPTIONS.set(replace(current_options(), **options))
    try:
        yield _OPTIONS.get()
    finally:
        _OPTIONS.reset(token)


@dataclass(frozen=True, kw_only=True)
class CampaignExecution:
    """What an execution did.

    Parameters
    ----------
    rows : list of dict
        Every row of the campaign's runs now in the store (resumed and new),
        in the order of the run list.
    n_total : int
        Runs of the campaign.
    n_resumed : int
        Runs found in the store and not run again.
    n_computed : int
        Runs computed by this execution.
    executor : str
        ``"serial"``, ``"dask-local"``, ``"dask-scheduler"`` or ``"none (all resumed)"``.
    n_workers : int
        Worker processes (1 for serial).
    startup_s : float
        Cluster start-up, worker warm-up (imports, compiled kernel) and
        payload transfer [s].
    compute_s : float
        From the first submission to the last result [s].
    store_path : str
        Directory of the result store.
    duplicates : int
        Rows stored twice (ignored; 0 unless two processes shared the store).
    """

    rows: list[dict[str, Any]] = field(repr=False)
    n_total: int
    n_resumed: int
    n_computed: int
    executor: str
    n_workers: int
    startup_s: float
    compute_s: float
    store_path: str
    duplicates: int = 0

    @property
    def runs_per_s(self) -> float:
        """Computed runs per second of compute time (NaN if nothing was computed)."""
        return self.n_computed / self.compute_s if self.n_computed and self.compute_s > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe record (without the rows)."""
        rps = self.runs_per_s
        return {"n_total": self.n_total, "n_resumed": self.n_resumed, "n_computed": self.n_computed,
                "executor": self.executor, "n_workers": self.n_workers, "startup_s": round(self.startup_s, 4),
                "compute_s": round(self.compute_s, 4), "runs_per_s": round(rps, 4) if rps == rps else None,
                "store_path": self.store_path, "duplicates": self.duplicates}


class _Progress:
    """``campaign: runs k/n (r resumed) x runs/s eta t s`` on the pipeline's progress display."""

    def __init__(self, progress: ProgressDisplay | None, total: int, resumed: int):
        self.enabled = bool(progress is not None and getattr(progress, "enabled", False))
        self.stream = getattr(progress, "stream", sys.stderr)
        # the pipeline's live display owns the terminal: the campaign's line goes there as its sub-step
        self._step = getattr(progress, "step", None) if getattr(progress, "mode", None) == "live" else None
        self.label = "campaign"
        self.total, self.resumed, self.done = total, resumed, 0
        self.t0 = time.perf_counter()
        self._last = 0.0

    def note(self, text: str) -> None:
        """Show a status line (e.g. while the cluster starts)."""
        self._show(text)

    def _show(self, text: str) -> None:
        if self._step is not None:
            self._step(f"{self.label}: {text}")
        elif self.enabled:
            self.stream.write(f"\r  {self.label}: {text}\033[K")
            self.stream.flush()

    def start(self) -> None:
        """Start the clock of the rate and the ETA (when the runs begin)."""
        self.t0 = time.perf_counter()
        self.advance(0)

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more runs done and redraw (at most five times a second)."""
        self.done += n
        now = time.perf_counter()
        if not self.enabled or (now - self._last < 0.2 and self.done + self.resumed < self.total):
            return
        self._last = now
        el = now - self.t0
        rate = self.done / el if el > 0 else 0.0
        left = self.total - self.resumed - self.done
        eta = f"eta {left / rate:.0f} s" if rate > 0 else "eta ?"
        res = f" ({self.resumed} resumed)" if self.resumed else ""
        self._show(f"runs {self.resumed + self.done}/{self.total}{res} {rate:.1f} runs/s {eta}")


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into KeyboardInterrupt while running (main thread only), so buffers are flushed.

    A handler the caller installed (the command line's, raising its own
    KeyboardInterrupt subclass) is left in place.
    """
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None):
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class _Buffer:
    """Rows waiting to be written into the store (flushed by count or age)."""

    def __init__(self, store: ResultStore, options: ExecutionOptions):
        self.store, self.opt = store, options
        self.rows: list[dict] = []
        self.t_flush = time.perf_counter()

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if len(self.rows) >= self.opt.flush_rows or time.perf_counter() - self.t_flush >= self.opt.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            self.store.append(self.rows)
            self.rows = []
        self.t_flush = time.perf_counter()


def _run_serial(pending: list[RunDescriptor], payload: CampaignPayload, buf: _Buffer, prog: _Progress) -> None:
    for run in pending:
        buf.add(_checked(run, lambda r=run: evaluate_run(r, payload)))
        prog.advance()


def _checked(run: RunDescriptor, call: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    try:
        return call()
    except (DesignerError, ClusterLost):
        raise
    except Exception as exc:  # noqa: BLE001 - name the run, keep the cause
        raise DesignerError(f"campaign run '{run.run_id}' failed: {type(exc).__name__}: {exc}") from exc


def _stored_rows(store: ResultStore, runs: list[RunDescriptor]) -> tuple[list[dict[str, Any]], int]:
    """The stored rows of ``runs``, in their order, and the number of duplicates; every run must be there."""
    rows, dup = store.read_rows()
    wanted = {r.run_id: i for i, r in enumerate(runs)}
    rows = sorted((r for r in rows if r["run_id"] in wanted), key=lambda r: wanted[r["run_id"]])
    if len(rows) != len(runs):
        missing = sorted(set(wanted) - {r["run_id"] for r in rows})
        raise DesignerError(f"campaign store {store.path} lacks {len(missing)} runs after execution, e.g. "
                            f"{missing[:3]}")
    return rows, dup


def run_campaign(payload: CampaignPayload, runs: Sequence[RunDescriptor], store: ResultStore,
                 options: ExecutionOptions | None = None, progress: ProgressDisplay | None = None,
                 resume: bool = True) -> CampaignExecution:
    """Run every run of ``runs`` not yet in ``store`` and return all rows (module doc).

    Parameters
    ----------
    payload : CampaignPayload
        Scenario, variants and cases.
    runs : sequence of RunDescriptor
        The campaign's runs.
    store : ResultStore
        Where rows stream to (and resumed rows come from).
    options : ExecutionOptions, optional
        Default: :func:`current_options`.
    progress : ProgressDisplay, optional
        The pipeline's progress display.
    resume : bool
        Skip runs found in the store; false clears the store first.

    Returns
    -------
    CampaignExecution

    Raises
    ------
    DesignerError
        If a run fails, or the Dask cluster is lost (its scheduler, or every
        worker for ``worker_grace_s``); rows finished before are kept in the
        store and a rerun resumes.
    KeyboardInterrupt
        On Ctrl-C or SIGTERM, after the buffered rows are written.
    """
    opt = options or current_options()
    runs = list(runs)
    if len({r.run_id for r in runs}) != len(runs):
        raise SpecError("run ids must be unique")
    if not resume:
        store.clear()
    done = store.done_ids()
    pending = [r for r in runs if r.run_id not in done]
    n_resumed = len(runs) - len(pending)
    prog = _Progress(progress, len(runs), n_resumed)
    buf = _Buffer(store, opt)
    clock = {"t0": time.perf_counter(), "startup": 0.0, "compute": 0.0}

    def started() -> None:  # end of start-up, beginning of compute
        clock["startup"] = time.perf_counter() - clock["t0"]
        clock["t0"] = time.perf_counter()
        prog.start()

    executor, n_workers = ("serial", 1) if pending else ("none (all resumed)", 0)
    try:
        with _sigterm_as_interrupt():
            if pending and opt.executor == "serial":
                warm_up()
                started()
                _run_serial(pending, payload, buf, prog)
            elif pending:
                prog.note(f"connecting to {opt.scheduler}" if opt.scheduler else
                          f"starting a local Dask cluster ({opt.n_workers or os.cpu_count() or 1} workers)")
                with quiet_dask(opt.debug), dask_client(opt.scheduler, opt.n_workers) as (client, executor):
                    n_workers = len(client.scheduler_info().get("workers", {})) or (opt.n_workers or 1)
                    pf = prepare(client, payload, opt.worker_grace_s)
                    started()

                    def take(run: RunDescriptor, result: Callable[[], dict[str, Any]]) -> None:
                        buf.add(_checked(run, result))
                        prog.advance()

                    collect(pending, pf, client, opt.worker_grace_s, take)
                    clock["compute"] = time.perf_counter() - clock["t0"]  # cluster shut-down not counted
            if not clock["compute"]:
                clock["compute"] = time.perf_counter() - clock["t0"]
    except ClusterLost as exc:
        buf.flush()
        where = f"the Dask cluster at {opt.scheduler}" if opt.scheduler else "the local Dask cluster"
        raise DesignerError(f"campaign stopped, {where} failed ({exc}); {len(store.done_ids())} of {len(runs)} "
                            f"runs are stored in {store.path}; rerun the same command to resume") from None
    except KeyboardInterrupt as exc:
        buf.flush()
        note = f"campaign: {len(store.done_ids())} of {len(runs)} runs are stored in {store.path} (rerun to resume)"
        if opt.quiet_interrupt:
            exc.campaign_note = note
        else:
            print(f"designer: {note}", file=sys.stderr)
        raise
    finally:
        buf.flush()
    rows, dup = _stored_rows(store, runs)
    return CampaignExecution(rows=rows, n_total=len(runs), n_resumed=n_resumed, n_computed=len(pending),
                             executor=executor, n_workers=n_workers, startup_s=clock["startup"],
                             compute_s=clock["compute"], store_path=str(store.path), duplicates=dup)
