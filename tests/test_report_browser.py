"""The HTML report in a real browser: every figure renders, nothing fails to load.

Headless Chromium is driven over ``--remote-debugging-pipe`` (the DevTools
protocol as NUL-separated JSON on file descriptors 3 and 4) by the small
client below, so no Python package beyond the standard library is needed.
The page is loaded from disk; the test collects console errors, uncaught
exceptions, log entries of level error (Chromium reports a failed resource
load there), failed network requests and any request that leaves the page
(the report must be self-contained), then checks each ``<img>`` after
``decode()``: complete with ``naturalWidth > 0``.

Skipped where Chromium is absent (Debian: ``apt-get install -y chromium``;
another binary can be named in ``$CHROMIUM``).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import re
import select
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install -y chromium); "
                             "set $CHROMIUM to use another binary")

# As root on this machine Chromium needs --no-sandbox; the networking flags stop its background
# connections (refused here); a fresh profile per run.
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--remote-debugging-pipe"]
TIMEOUT_S = 60.0  # hang guard for one protocol exchange, not a performance limit

_TRAMPOLINE = ("import os, sys; r, w = int(sys.argv[1]), int(sys.argv[2]); os.dup2(r, 3); os.dup2(w, 4); "
               "os.close(r); os.close(w); os.execv(sys.argv[3], sys.argv[3:])")

_IMAGES_JS = """(async () => {
  const imgs = Array.from(document.images);
  await Promise.all(imgs.map(i => i.decode().catch(() => null)));
  return imgs.map(i => ({alt: i.alt.slice(0, 80), src: i.currentSrc.slice(0, 40), complete: i.complete,
                         width: i.naturalWidth, height: i.naturalHeight}));
})()"""


class Browser:
    """Minimal DevTools-protocol client of one headless Chromium process."""

    def __init__(self, profile_dir: Path):
        cmd_r, cmd_w = os.pipe()  # we write commands, Chromium reads them on fd 3
        res_r, res_w = os.pipe()  # Chromium writes replies on fd 4
        # Move the child's ends above 4 so that putting them on 3 and 4 cannot clobber one with the other;
        # a Python trampoline does that and execs Chromium (no preexec_fn, no shell fd limits).
        child_r, child_w = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10), fcntl.fcntl(res_w, fcntl.F_DUPFD, 10)
        os.close(cmd_r)
        os.close(res_w)
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _TRAMPOLINE, str(child_r), str(child_w),
             CHROMIUM, *FLAGS, f"--user-data-dir={profile_dir}", "about:blank"],
            pass_fds=(child_r, child_w), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE)
        os.close(child_r)
        os.close(child_w)
        self.w, self.r = cmd_w, res_r
        self.buf = b""
        self.next_id = 0
        self.events: list[dict] = []

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from Chromium")
            ready, _, _ = select.select([self.r], [], [], left)
            if ready:
                chunk = os.read(self.r, 1 << 16)
                if not chunk:
                    err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                    raise RuntimeError(f"Chromium closed the DevTools pipe; its stderr:\n{err[-3000:]}")
                self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send a command and return its result (events meanwhile are kept in ``events``)."""
        self.next_id += 1
        mid = self.next_id
        msg = {"id": mid, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            m = self._read_message(deadline)
            if m.get("id") == mid:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            if "method" in m:
                self.events.append(m)

    def wait_event(self, method: str, session: str) -> dict:
        """Block until event ``method`` arrives in ``session``."""
        for e in self.events:
            if e["method"] == method and e.get("sessionId") == session:
                return e
        deadline = time.monotonic() + TIMEOUT_S
        while True:
            m = self._read_message(deadline)
            if "method" in m:
                self.events.append(m)
                if m["method"] == method and m.get("sessionId") == session:
                    return m

    def close(self):
        try:
            self.send("Browser.close")
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self.w, self.r):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.proc.stderr:
            self.proc.stderr.close()


def inspect_page(html: Path, profile_dir: Path) -> dict:
    """Load ``html`` in headless Chromium; return its images and every load problem seen.

    Returns
    -------
    dict
        ``images``: list of ``{alt, src, complete, width, height}``;
        ``problems``: list of strings (console errors, exceptions, failed or
        external requests).
    """
    url = html.resolve().as_uri()
    b = Browser(profile_dir)
    try:
        target = b.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = b.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            b.send(f"{domain}.enable", session=session)
        nav = b.send("Page.navigate", {"url": url}, session=session)
        if nav.get("errorText"):
            raise RuntimeError(f"navigation failed: {nav['errorText']}")
        b.wait_event("Page.loadEventFired", session)
        images = b.send("Runtime.evaluate", {"expression": _IMAGES_JS, "awaitPromise": True,
                                             "returnByValue": True}, session=session)["result"]["value"]
    finally:
        b.close()
    problems = []
    for e in b.events:
        m, p = e["method"], e.get("params", {})
        if m == "Runtime.exceptionThrown":
            det = p["exceptionDetails"]
            problems.append(f"exception: {det.get('text')} {det.get('exception', {}).get('description', '')}")
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            problems.append(f"console.{p['type']}: {[a.get('value') for a in p.get('args', [])]}")
        elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
            problems.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif m == "Network.loadingFailed":
            problems.append(f"failed request: {p.get('errorText')}")
        elif m == "Network.requestWillBeSent":
            u = p["request"]["url"]
            if not (u.startswith("data:") or u == url):
                problems.append(f"request outside the page: {u[:120]}")
    return {"images": images, "problems": problems}


def _assert_renders(page: dict, min_images: int):
    assert page["problems"] == []
    imgs = page["images"]
    assert len(imgs) >= min_images
    bad = [i for i in imgs if not (i["complete"] and i["width"] > 0 and i["height"] > 0)]
    assert bad == [], f"figures that did not render: {bad}"


@pytest.fixture(scope="module")
def nss_report(tmp_path_factory) -> Path:
    """``report.html`` of the main study, as ``designer run problems/nss_spiral.toml`` writes it."""
    from designer.pipeline.runner import run_problem
    from designer.pipeline.registry import load_problem

    out = tmp_path_factory.mktemp("nss") / "report"
    run_problem(load_problem(Path(__file__).resolve().parents[1] / "problems" / "nss_spiral.toml"), out)
    return out / "report.html"


@needs_chromium
def test_nss_report_figures_render(nss_report, tmp_path):
    n_figures = nss_report.read_text().count("<figure>")
    assert n_figures >= 3
    page = inspect_page(nss_report, tmp_path / "profile")
    _assert_renders(page, n_figures)
    assert len(page["images"]) == n_figures


_GLANCE_JS = """(() => {
  const g = document.getElementById("at-a-glance");
  const h2 = Array.from(document.querySelectorAll("h2")).map(h => h.textContent.trim());
  const rows = g ? Array.from(g.querySelectorAll("table.glance th")).map(th => th.textContent.trim()) : [];
  const top = g ? g.getBoundingClientRect().top + window.scrollY : -1;
  const sec = document.querySelector("h2[id^=sec-]");
  return {h2: h2, rows: rows, top: top, first_section_top: sec ? sec.getBoundingClientRect().top + window.scrollY : -1,
          text: document.body.innerText};
})()"""


def evaluate(html: Path, profile_dir: Path, expression: str) -> dict:
    """The value of ``expression`` in the loaded page (headless Chromium)."""
    b = Browser(profile_dir)
    try:
        target = b.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = b.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        b.send("Page.enable", session=session)
        b.send("Page.navigate", {"url": html.resolve().as_uri()}, session=session)
        b.wait_event("Page.loadEventFired", session)
        return b.send("Runtime.evaluate", {"expression": expression, "returnByValue": True},
                      session=session)["result"]["value"]
    finally:
        b.close()


@needs_chromium
def test_nss_report_opens_with_the_design_at_a_glance(nss_report, tmp_path):
    page = evaluate(nss_report, tmp_path / "profile", _GLANCE_JS)
    assert page["h2"][0] == "Design at a glance" and page["h2"][-1] == "Appendix: the problem as given"
    assert 0 < page["top"] < page["first_section_top"]
    for row in ("DOB structure", "Q family and cutoff", "nominal-model delay", "PD crossover",
                "loop at the PD output (worst over the cases)",
                "loop at the plant input and output (worst over the cases)", "ILC learning model",
                "Q_ILC bandwidth and taps", "ILC preview"):
        assert row in page["rows"], row
    assert not re.search(r"\bnan\b", page["text"], re.IGNORECASE)


def test_nss_report_has_no_nan_and_vector_figures(nss_report):
    html = nss_report.read_text()
    svgs = [base64.b64decode(m).decode() for m in re.findall(r'src="data:image/svg\+xml;base64,([^"]+)"', html)]
    assert len(svgs) == html.count("<figure>")  # every figure is vector
    for text in (re.sub(r'src="data:[^"]+"', "", html), *svgs):
        assert not re.search(r"\bnan\b", text, re.IGNORECASE)
    assert len(html) < 4_000_000
    for name in ("dob_nyquist", "dob_gang_of_four"):
        assert (nss_report.parent / "figures" / f"{name}.svg").is_file()
    # the robust-ILC section's disturbance estimate matches nu on the pre-rolled trials
    m = re.search(r"max \|nu_hat - nu\| = ([0-9.e+-]+) track \(max \|nu\| ([0-9.e+-]+) track\)", html)
    assert m is not None and float(m.group(1)) < 1e-3 * float(m.group(2))


@needs_chromium
def test_export_section_figure_renders(tmp_path):
    """A report with the export stage's section (table, certificates, figure), from constructed filters."""
    from test_export_filters import dob_filters
    from test_export_stage import _run

    from designer.pipeline.runner import RunResult, write_outputs

    prob, ctx, out = _run(dob_filters())
    result = RunResult(problem=prob, order=["dob", "export"], outputs=dict(ctx.results),
                       timings_s={"dob": 0.0, "export": 0.0})
    d = write_outputs(result, tmp_path / "run")
    page = inspect_page(d / "report.html", tmp_path / "profile")
    _assert_renders(page, 1)
    assert any(i["alt"].startswith("Frequency responses of the exported filters") for i in page["images"])


@needs_chromium
def test_the_check_catches_a_broken_page(tmp_path):
    """Negative control: a corrupt data-URI image, a missing file and a script error are all reported."""
    html = tmp_path / "broken.html"
    html.write_text('<!DOCTYPE html><html><head><meta charset="utf-8"><title>x</title></head><body>'
                    '<img alt="corrupt" src="data:image/png;base64,iVBORw0KGgoAAAA">'
                    '<img alt="missing" src="no_such_figure.png">'
                    '<script>console.error("boom"); undefined_function();</script></body></html>')
    page = inspect_page(html, tmp_path / "profile")
    text = "\n".join(page["problems"])
    assert "boom" in text and "undefined_function" in text
    assert "no_such_figure.png" in text
    assert [i["width"] for i in page["images"]] == [0, 0]
