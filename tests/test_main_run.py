"""The main job end to end, in a short form: every file, determinism, the quantised re-verification.

The full-length study is the same command without the ``--set`` overrides
(``DESIGNER_FULL=1`` runs it here).
"""

import json
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import FULL
from designer.cli import main

ROOT = Path(__file__).resolve().parents[1]
MAIN = ROOT / "problems" / "nss_spiral.toml"
SHORT = [] if FULL else ["--set", "ilc.trials=5", "--set", "ilc.noisy_trials=3", "--set", "robust_ilc.spirals=9",
                         "--set", "robust_ilc.final_trials=2", "--set", "spiral.n_seeds=2"]


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("main")
    outs = []
    for k in range(2):
        out = base / f"run{k}"
        assert main(["run", str(MAIN), "--out", str(out), "--quiet", "--allow-uncertified", *SHORT]) == 0
        outs.append(out)
    return outs


def _files(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): p.read_bytes() for p in d.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_every_output_file(two_runs):
    f = _files(two_runs[0])
    for name in ("coefficients.json", "coefficients.h", "summary.json", "report.html", "report.md", "timings.json",
                 "arrays/ilc_learned_input_track.npy"):
        assert name in f, name
    coeffs = json.loads(f["coefficients.json"])
    assert coeffs["problem_hash"] and coeffs["designer_version"] and coeffs["problem"]["name"] == "nss_spiral"
    for key in ("dob", "feedforward", "ilc", "export"):
        assert key in coeffs, key
    assert coeffs["feedforward"]["zpet"]["preview_samples"] >= 1
    assert coeffs["ilc"]["q_ilc"]["form"] == "fir"
    u = np.load(two_runs[0] / "arrays" / "ilc_learned_input_track.npy")
    assert u.shape == (26400,) and np.all(np.isfinite(u))
    s = json.loads(f["summary.json"])
    for dotted in ("shaping.notch_x", "shaping.delay_steps", "dob.standard.q_cutoff_hz", "dob.shaped.q_cutoff_hz",
                   "dob.shaped.small_gain_peak", "dob.robust.q_cutoff_hz", "loop.crossover_hz",
                   "loop.phase_margin_deg", "loop.stable_cases", "loop.total_cases",
                   "spiral.deterministic.max_error_tp", "spiral.deterministic.writing_max_error_tp",
                   "spiral.noisy.standard.max_error_tp", "spiral.noisy.shaped.max_error_tp",
                   "spiral.noisy.standard.std_error_tp", "spiral.noisy.shaped.std_error_tp",
                   "ilc.deterministic.linf_tp", "ilc.deterministic.l2_tp", "ilc.noisy.linf_tp",
                   "ilc.convergence.margin", "ilc.convergence.cases_passed", "ilc.convergence.cases_total",
                   "ilc.robust.averaging.l2_tp", "ilc.robust.error_estimation.linf_tp",
                   "ilc.robust.disturbance_estimation.l2_tp", "ilc.robust.nonrepetitive_only.linf_tp",
                   "export.closed_loop.fixed.max_deviation_tp"):
        node = s
        for k in dotted.split("."):
            node = node[k]
    assert s["spiral"]["deterministic"]["writing_max_error_tp"] < 1e-3
    header = f["coefficients.h"].decode()
    assert "#ifndef" in header and "int32_t" in header and "double" in header and "float" in header


@pytest.mark.slow
def test_deterministic_bytes(two_runs):
    a, b = _files(two_runs[0]), _files(two_runs[1])
    for name in ("coefficients.json", "coefficients.h", "summary.json", "arrays/ilc_learned_input_track.npy"):
        assert a[name] == b[name], name


@pytest.mark.slow
def test_report_has_every_section_and_figure(two_runs):
    html = (two_runs[0] / "report.html").read_text()
    for title in ("Plant and nominal model", "Reference trajectory", "Disturbance profile",
                  "ZPET feedforward and single-spiral writing", "Iterative learning control",
                  "Robust ILC", "DSP export", "Certificates", "beside this run", "Time per stage"):
        assert title in html, title
    imgs = re.findall(r'<img alt="[^"]*" src="data:image/(?:png|svg\+xml);base64,([A-Za-z0-9+/=]+)"', html)
    assert len(imgs) >= 15
    assert "http://" not in html and "https://" not in html  # self-contained


@pytest.mark.slow
def test_quantised_coefficients_reverified_in_closed_loop(two_runs):
    s = json.loads((two_runs[0] / "summary.json").read_text())
    cl = s["export"]["closed_loop"]
    for v in ("f32", "fixed"):
        assert cl[v]["max_pole_radius"] < 1
        assert cl[v]["max_deviation_tp"] < 1e-3
    md = (two_runs[0] / "report.md").read_text()
    assert "quantised shaped-DOB controller" in md


@pytest.mark.slow
def test_ilc_certificate_says_where_the_largest_error_sits(two_runs):
    from designer.trajectory import TrajectorySpec, build_trajectory

    s = json.loads((two_runs[0] / "summary.json").read_text())
    md = (two_runs[0] / "report.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| deterministic ILC: max-error reduction"))
    m = re.search(r"trial 5: max \\\|e\\\| ([0-9.e+-]+) TP at t = ([0-9.]+) s \((\w+)\); in the writing region "
                  r"([0-9.e+-]+) TP", row)
    assert m, row
    e_max, t, phase, e_writing = float(m[1]), float(m[2]), m[3], float(m[4])
    # The same numbers as the per-trial norms; the phase is the trajectory's phase at that time.
    assert e_max == pytest.approx(s["ilc"]["deterministic"]["linf_tp"][4], rel=2e-3)
    assert e_writing <= e_max
    tr = build_trajectory(TrajectorySpec(), 1.0 / 26400)
    t0, t1 = tr.phases[phase]
    assert t0 - 1e-4 <= t < t1 + 1e-4  # t is printed to 0.1 ms
