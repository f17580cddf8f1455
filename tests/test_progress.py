"""The progress display: plain timestamped lines for a log, the live display, quiet, interruptions."""

from __future__ import annotations

import io
import re

import pytest

from designer.pipeline import progress as progress_mod
from designer.pipeline.progress import Progress, format_duration


class _Clock:
    """A clock the test moves by hand."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


_STAMP = re.compile(r"^\[\d\d:\d\d:\d\d\] designer: ")


def test_plain_lines_when_the_stream_is_not_a_terminal():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, plan=[10.0, 30.0], clock=clock)
    assert p.mode == "plain" and not p.enabled
    with p.stage("First"):
        p.step("sub-step a")
        clock.t += 12.0
    with p.stage("Second"):
        task = p.task(4, "trials")
        for _ in range(4):
            clock.t += 6.0
            task.advance()
    lines = buf.getvalue().splitlines()
    assert lines and all(_STAMP.match(ln) for ln in lines)
    assert "\r" not in buf.getvalue() and "\033" not in buf.getvalue()
    text = [_STAMP.sub("", ln) for ln in lines]
    assert text[0].startswith("stage 1/2 start: First (run eta 40 s)")
    assert "stage 1/2: sub-step a" in text
    assert "stage 1/2 done: First: 12 s (run eta 36 s)" in text  # the second stage rescaled by 12/10
    assert "stage 2/2 start: Second" in text[3]
    assert any(t.startswith("stage 2/2: trials 4/4") for t in text)
    assert text[-1] == "stage 2/2 done: Second: 24 s"


def test_plain_lines_are_rate_limited():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, clock=clock)
    with p.stage("Only"):
        task = p.task(100, "points")
        for _ in range(99):
            clock.t += 0.1  # 9.9 s in all: the first unit, then one line 5 s later
            task.advance()
        task.advance()  # the last unit always gets its line
    counts = [ln for ln in buf.getvalue().splitlines() if "points" in ln]
    assert len(counts) == 3 and counts[-1].endswith("points 100/100")


def test_plain_heartbeat_of_a_silent_stage():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, plan=[60.0], clock=clock)
    with p.stage("Slow"):
        p.step("searching")
        clock.t += progress_mod.PLAIN_HEARTBEAT_S + 1
        p._tick()  # what the background ticker does every second
    text = buf.getvalue()
    assert "stage running (searching): 16 s elapsed, run eta 44 s" in text


@pytest.mark.parametrize("exc", [KeyboardInterrupt, type("_Terminated", (KeyboardInterrupt,), {})])
def test_an_interrupted_stage_says_so(exc):
    for live in (False, True):
        buf, clock = io.StringIO(), _Clock()
        p = Progress(stream=buf, live=live, clock=clock)
        with pytest.raises(exc):
            with p.stage("Interrupted one"):
                clock.t += 3.25
                raise exc
        out = buf.getvalue()
        assert "interrupted after 3.2 s: Interrupted one" in out or "interrupted after 3.3 s" in out
        assert "done" not in out and "Interrupted one: 3.25 s" not in out


def test_a_failed_stage_says_so():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, clock=clock)
    with pytest.raises(ValueError):
        with p.stage("Broken"):
            clock.t += 1.0
            raise ValueError("x")
    assert "failed after 1.0 s: Broken" in buf.getvalue()


def test_quiet_prints_nothing():
    buf = io.StringIO()
    p = Progress(quiet=True, stream=buf, plan=[1.0])
    with p.stage("A"):
        p.step("b")
        p.task(3, "c").advance(3)
    with pytest.raises(KeyboardInterrupt):
        with p.stage("B"):
            raise KeyboardInterrupt
    assert buf.getvalue() == ""


def test_live_display_keeps_one_line_per_finished_stage():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, live=True, plan=[1.0, 1.0], clock=clock)
    assert p.enabled
    with p.stage("Alpha"):
        p.step("inner")
        t = p.task(2, "trials")
        t.advance(2)
        clock.t += 2.0
    with p.stage("Beta"):
        clock.t += 1.0
    out = buf.getvalue()
    assert "Alpha: 2.00 s" in out and "Beta: 1.00 s" in out
    assert "stage 1/2 Alpha - inner" in out


def test_format_duration():
    assert format_duration(3.21) == "3.2 s"
    assert format_duration(42.4) == "42 s"
    assert format_duration(185) == "3 min 05 s"
    assert format_duration(3720) == "1 h 02 min"


def test_eta_follows_a_counted_task_once_a_tenth_is_done():
    buf, clock = io.StringIO(), _Clock()
    p = Progress(stream=buf, plan=[100.0], clock=clock)
    with p.stage("Counted"):
        clock.t += 50.0  # a long set-up before the task: not part of its rate
        task = p.task(10, "trials")
        clock.t += 1.0
        task.advance()  # a tenth in 1 s: 9 s left, not the set-up's 50 s scaled
        assert p._status()[1] == "run eta 9.0 s"
        clock.t += 1.0
        task.advance()
        assert p._status()[1] == "run eta 8.0 s"


def test_cli_run_writes_plain_stage_lines_to_a_log(tmp_path, capsys):
    from pathlib import Path

    from designer.cli import main

    problem = Path(__file__).resolve().parents[1] / "problems" / "nss_spiral.toml"
    assert main(["run", str(problem), "--stages", "plant", "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err.splitlines()
    stage = [ln for ln in err if _STAMP.match(ln)]
    assert " start: " in stage[0] and " done: " in stage[-1], err  # a heartbeat between them on a busy machine
    assert sum(" start: " in ln for ln in stage) == 1 and sum(" done: " in ln for ln in stage) == 1, err


def test_campaign_line_goes_to_the_live_display_not_the_terminal():
    """Under the pipeline's live display the campaign's run count is its sub-step (no second line drawn)."""
    import io
    import types

    from designer.campaign.execute import _Progress

    steps: list[str] = []
    stream = io.StringIO()
    live = types.SimpleNamespace(mode="live", enabled=True, stream=stream, step=steps.append)
    p = _Progress(live, total=4, resumed=1)
    p.note("starting workers")
    p.start()
    p.advance(3)
    assert stream.getvalue() == ""
    assert steps[0] == "campaign: starting workers" and steps[-1].startswith("campaign: runs 4/4 (1 resumed)")
