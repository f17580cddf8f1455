"""Progress of a run, for a person at a terminal and for a log file.

Three modes, chosen from the stream unless the caller says otherwise:

- ``live`` (stderr is a terminal): a tqdm display of the run (stage k of n,
  its title, its current sub-step, elapsed time and an overall ETA) and of the
  stage's counted task (trials, spirals), redrawn twice a second so that a
  stage without counted work still shows its clock; each finished stage stays
  on screen as one line with its time.
- ``plain`` (stderr redirected: ``2>log``, CI): timestamped lines, one when a
  stage starts and one when it ends, and sub-step or task lines at most every
  few seconds (a stage silent longer than that gets a line with its elapsed
  time and the ETA), so a log shows where a run is without control characters.
- ``quiet`` (``--quiet``): nothing.

The overall ETA comes from the stages' expected shares of the run (the
pre-run estimate, :func:`designer.pipeline.budget.estimate_run`, handed in as
``plan``), rescaled by how long the finished stages really took against their
estimate; within a stage a counted task's fraction refines it. A stage that
ends by KeyboardInterrupt (Ctrl-C, or SIGTERM raised as one) reports
"interrupted after X s", one that raises "failed after X s", never a finishing
time.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Literal, Sequence, TextIO

__all__ = ["Progress", "format_duration"]

#: Shortest interval between two sub-step or task lines of the plain mode [s].
PLAIN_INTERVAL_S = 5.0
#: A plain-mode stage silent this long gets a line with its elapsed time and the ETA [s].
PLAIN_HEARTBEAT_S = 15.0
#: Redraw interval of the live display [s].
LIVE_REFRESH_S = 0.5


def format_duration(t_s: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min`` for progress lines.

    Parameters
    ----------
    t_s : float
        Duration [s].
    """
    t = max(float(t_s), 0.0)
    if t < 60:
        return f"{t:.0f} s" if t >= 10 else f"{t:.1f} s"
    if t < 3600:
        return f"{int(t // 60)} min {int(t % 60):02d} s"
    return f"{int(t // 3600)} h {int(t % 3600 // 60):02d} min"


def _columns() -> int:
    """Width of the live display: the terminal's, 100 where it reports none."""
    cols = shutil.get_terminal_size((100, 24)).columns
    return cols if cols >= 40 else 100


class _Eta:
    """Overall remaining time from the stages' expected durations, rescaled by the finished stages."""

    def __init__(self, expected_s: Sequence[float]):
        self.expected = [max(float(e), 1e-3) for e in expected_s]
        self.actual: list[float] = []

    def remaining_s(self, index: int, elapsed_s: float, fraction: float | None,
                    task_elapsed_s: float = 0.0) -> float | None:
        """Seconds left in the run, inside stage ``index`` after ``elapsed_s`` (None without a plan).

        A counted task's own rate (``fraction`` done in ``task_elapsed_s``) replaces the stage's expected time
        once a tenth of it is done; before that its first units say little.
        """
        if not self.expected or index >= len(self.expected):
            return None
        done_est = sum(self.expected[:len(self.actual)])
        scale = sum(self.actual) / done_est if self.actual and done_est > 0 else 1.0
        later = sum(self.expected[index + 1:]) * scale
        if fraction is not None and fraction >= 0.1:
            current = task_elapsed_s * (1.0 - fraction) / fraction
        else:
            current = max(self.expected[index] * scale - elapsed_s, 0.0)
        return current + later


class Progress:
    """Stage, sub-step and task progress on stderr (module doc).

    Parameters
    ----------
    quiet : bool
        Print nothing.
    stream : file, optional
        Output stream (default ``sys.stderr``).
    plan : sequence of float, optional
        Expected duration of each stage in run order [s] (only their ratios
        matter); without it there is no overall ETA.
    live : bool, optional
        Force the live display (True) or the plain lines (False); default:
        live when ``stream`` is a terminal.
    clock : callable, optional
        Monotonic clock [s] (tests).
    """

    def __init__(self, quiet: bool = False, stream: TextIO | None = None, *, plan: Sequence[float] = (),
                 live: bool | None = None, clock: Callable[[], float] = time.monotonic):
        self.stream = stream or sys.stderr
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.mode: Literal["quiet", "live", "plain"] = \
            "quiet" if quiet else ("live" if (tty if live is None else live) else "plain")
        #: A terminal display is drawn (the campaign draws its own status line only then).
        self.enabled = self.mode == "live"
        self._clock = clock
        self._eta = _Eta(plan)
        self._n_planned = len(plan)
        self._index = -1
        self._title = ""
        self._step = ""
        self._t_stage = 0.0
        self._t_line = 0.0
        self._t_sub = -float("inf")
        self._task: _Task | None = None
        self._lock = threading.RLock()
        self._bar: Any = None
        self._stop: threading.Event | None = None

    # -- lines ------------------------------------------------------------------------------------------------

    def _line(self, text: str) -> None:
        """One permanent line: timestamped in plain mode, above the bars in live mode."""
        if self.mode == "quiet":
            return
        with self._lock:
            if self.mode == "plain":
                self.stream.write(f"[{time.strftime('%H:%M:%S')}] designer: {text}\n")
                self.stream.flush()
                self._t_line = self._clock()
            else:
                from tqdm import tqdm

                tqdm.write(f"  {text}", file=self.stream)

    def _stage_tag(self) -> str:
        n = max(self._n_planned, self._index + 1)
        return f"stage {self._index + 1}/{n}" if n > 1 else "stage"

    def _status(self) -> tuple[float, str]:
        """Elapsed time of the current stage and the ETA text."""
        elapsed = self._clock() - self._t_stage
        task = self._task
        frac = task.done / task.total if task is not None else None
        t_task = self._clock() - task.t0 if task is not None else 0.0
        left = self._eta.remaining_s(self._index, elapsed, frac, t_task)
        return elapsed, ("" if left is None else f"run eta {format_duration(left)}")

    def _tick(self, force: bool = False) -> None:
        """Redraw the live display, or write a plain heartbeat when the log has been silent too long."""
        with self._lock:
            elapsed, eta = self._status()
            if self.mode == "live" and self._bar is not None:
                step = f" - {self._step}" if self._step else ""
                self._bar.set_description_str(f"{self._stage_tag()} {self._title}{step}"[:90], refresh=False)
                self._bar.unit = f" {format_duration(elapsed)}" + (f", {eta}" if eta else "")  # shown after the bar
                if self._eta.expected and self._index < len(self._eta.expected):
                    self._bar.n = min(self._index + (self._fraction(elapsed)), float(self._n_planned))
                self._bar.refresh()
            elif self.mode == "plain" and (force or self._clock() - self._t_line >= PLAIN_HEARTBEAT_S):
                step = f" ({self._step})" if self._step else ""
                self._line(f"{self._stage_tag()} running{step}: {format_duration(elapsed)} elapsed"
                           + (f", {eta}" if eta else ""))

    def _fraction(self, elapsed: float) -> float:
        """Fraction of the current stage done, for the overall bar (a task's count, else the expected time)."""
        if self._task is not None:
            return min(self._task.done / self._task.total, 0.99)
        est = self._eta.expected[self._index]
        done_est = sum(self._eta.expected[:len(self._eta.actual)])
        scale = sum(self._eta.actual) / done_est if self._eta.actual and done_est > 0 else 1.0
        return min(elapsed / (est * scale), 0.95)

    def _ticker(self, stop: threading.Event) -> None:
        period = LIVE_REFRESH_S if self.mode == "live" else 1.0
        while not stop.wait(period):
            self._tick()

    # -- public -----------------------------------------------------------------------------------------------

    @contextmanager
    def stage(self, title: str) -> Iterator[None]:
        """Announce a stage, show it while it runs and report how it ended.

        Parameters
        ----------
        title : str
            The stage's title.
        """
        self._index += 1
        self._title, self._step, self._task = title, "", None
        self._t_stage = self._clock()
        if self.mode == "quiet":
            yield
            self._eta.actual.append(self._clock() - self._t_stage)
            return
        self._start_display(title)
        outcome = "interrupted"
        try:
            yield
            outcome = "done"
        except KeyboardInterrupt:
            raise
        except BaseException:
            outcome = "failed"
            raise
        finally:
            elapsed = self._clock() - self._t_stage
            self._stop_display()
            if outcome == "done":
                self._eta.actual.append(elapsed)
                left = self._eta.remaining_s(self._index + 1, 0.0, None) if \
                    self._index + 1 < len(self._eta.expected) else None
                tail = f" (run eta {format_duration(left)})" if left is not None and self.mode == "plain" else ""
                self._line(f"{self._stage_tag()} done: {title}: {format_duration(elapsed)}{tail}"
                           if self.mode == "plain" else f"{title}: {elapsed:.2f} s")
            else:
                self._line(f"{self._stage_tag()} {outcome} after {elapsed:.1f} s: {title}")

    def _start_display(self, title: str) -> None:
        if self.mode == "plain":
            _, eta = self._status()
            self._line(f"{self._stage_tag()} start: {title}" + (f" ({eta})" if eta else ""))
        else:
            from tqdm import tqdm

            with self._lock:
                self._bar = tqdm(total=max(self._n_planned, 1), file=self.stream, position=0, leave=False,
                                 ncols=_columns(), unit="", bar_format="{desc} |{bar:20}|{unit}")
                self._tick()
        self._stop = threading.Event()
        threading.Thread(target=self._ticker, args=(self._stop,), daemon=True, name="designer-progress").start()

    def _stop_display(self) -> None:
        if self._stop is not None:
            self._stop.set()
            self._stop = None
        with self._lock:
            self._close_task_bar()
            if self._bar is not None:
                self._bar.close()
                self._bar = None

    def _close_task_bar(self) -> None:
        if self._task is not None and self._task.bar is not None:
            self._task.bar.close()
            self._task.bar = None

    def step(self, text: str) -> None:
        """Name the stage's current sub-step (shown live; a plain line at most every few seconds).

        Parameters
        ----------
        text : str
            What the stage is doing now.
        """
        if self.mode == "quiet":
            return
        with self._lock:
            self._step = text
            if self.mode == "live":
                self._tick()
            elif self._clock() - self._t_sub >= PLAIN_INTERVAL_S:
                self._t_sub = self._clock()
                self._line(f"{self._stage_tag()}: {text}")

    def task(self, total: int, label: str) -> _Task:
        """A counted task (trials, sweep points) of the current stage.

        Parameters
        ----------
        total : int
            Units of work.
        label : str
            What is counted.
        """
        with self._lock:
            self._close_task_bar()
            task = _Task(self, int(total), label)
            self._task = task
            if self.mode == "live":
                from tqdm import tqdm

                task.bar = tqdm(total=task.total, desc=f"  {label}", file=self.stream, position=1, leave=False,
                                ncols=_columns(), mininterval=LIVE_REFRESH_S)
        return task

    def _advanced(self, task: _Task, n: int) -> None:
        if self.mode == "quiet" or task is not self._task:
            return
        with self._lock:
            if self.mode == "live":
                if task.bar is not None:
                    task.bar.update(n)
            elif self._clock() - self._t_sub >= PLAIN_INTERVAL_S or task.done >= task.total:
                self._t_sub = self._clock()
                _, eta = self._status()
                self._line(f"{self._stage_tag()}: {task.label} {task.done}/{task.total}"
                           + (f", {eta}" if eta else ""))


class _Task:
    """A counted task of a :class:`Progress` display."""

    def __init__(self, progress: Progress, total: int, label: str):
        self.p = progress
        self.total = max(total, 1)
        self.done = 0
        self.label = label
        self.t0 = progress._clock()
        self.bar: Any = None

    def advance(self, n: int = 1) -> None:
        """Mark ``n`` more units done.

        Parameters
        ----------
        n : int
            Units finished since the last call.
        """
        self.done = min(self.done + n, self.total)
        self.p._advanced(self, n)
