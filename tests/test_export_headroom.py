"""Fixed point with headroom (designer.export.headroom), firmware forms, header notes and coefficients.mat.

The compiled check builds ``coefficients.h`` with ``gcc -std=c99 -Wall
-Wextra -pedantic -Werror`` and runs the scalar CMSIS DF1 ``q31`` recursion
over every stage at the declared input range (impulse, step and the sign
sequence that drives the output to its l1 bound): the C output equals the
Python bit-exact model sample for sample, and matches the float64 design
within the worst-case truncation bound plus the coefficient-rounding error.
"""

from __future__ import annotations

import io
import shutil
import subprocess

import numpy as np
import pytest
import scipy.io

from conftest import tol
from designer.errors import SpecError
from designer.export.cheader import render_header
from designer.export.fixedpoint import df1_filter, df1_stages, from_fixed, to_fixed, truncation_bound
from designer.export.forms import firmware_sos, leading_delays
from designer.export.headroom import scale_all, scale_filter
from designer.export.matfile import render_mat
from designer.export.notes import FilterNote, HeaderNotes, filter_notes, interconnection_lines
from designer.export.quantize import quantize_all
from designer.export.spec import ExportSpec
from designer.lti import Sos, Zpk
from designer.lti.convert import to_sos
from test_export_filters import TS_S, dob_filters

GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not found: the header compile tests need a C compiler")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]


def high_gain() -> Zpk:
    """A model-inverse-like lead of unit DC gain whose gain rises to ~10^4 at Nyquist (4 sections' worth)."""
    z = np.array([0.97, 0.95, 0.9, 0.85, 0.8, 0.7])
    p = np.array([0.3, 0.2, 0.1, 0.0, -0.1, 0.05])
    k = np.prod(1 - p) / np.prod(1 - z)
    return Zpk(z, p, k, TS_S, "lead")


def _filters() -> dict:
    f = dob_filters()
    return {"lead": high_gain(), "q": f["q"], "q_gni_inv": f["q_gni_inv"], "notch": f["notch"],
            "zphase": f["zphase"], "gni": f["gni"]}


@pytest.fixture(scope="module")
def scaled32():
    spec = ExportSpec()
    qfs = quantize_all(_filters(), spec)
    return qfs, scale_all(qfs, spec)


def _impulse_error(fixed, form: Sos, x_max: float, shift: int = 0) -> float:
    """|bit-exact - float64 design| / peak for an impulse of height x_max."""
    x = np.zeros(1024)
    x[0] = x_max
    y = from_fixed(df1_filter(fixed, to_fixed(x, fixed.word_length_bits), apply_delay=False), fixed.word_length_bits)
    y64 = Sos(form.sections, form.ts_s).filter(x) * 2.0 ** -shift
    return float(np.max(np.abs(y - y64)) / np.max(np.abs(y64)))


def test_plain_q31_overflows_at_the_cmsis_range_and_the_balanced_one_does_not(scaled32):
    qfs, sc = scaled32
    qf = qfs["lead"]
    assert _impulse_error(qf.fixed, qf.form, 0.25) > 0.1  # the plain quantisation wraps
    s = sc["lead"]
    assert s.ok and s.output_shift > 0 and s.runs
    fw = firmware_sos(qf.form)
    assert _impulse_error(s.fixed, fw, 0.25, s.output_shift) < 1e-6
    for r in s.runs:
        assert r.overflow_free and r.stage_peak_fs < 1.0 and r.error_vs_design < 1e-6


def test_stage_bounds_are_proven_and_reached_by_the_worst_case_input(scaled32):
    """Every stage's bound < 1; the worst-case sign sequence drives the last stage near its bound."""
    _, sc = scaled32
    for name in ("lead", "q", "q_gni_inv", "notch"):
        s = sc[name]
        assert all(b < 1.0 for b in s.stage_bounds_fs) and all(b >= 0.5 - 1e-9 for b in s.stage_bounds_fs)
        worst = next(r for r in s.runs if r.signal == "worst_case")
        assert worst.stage_peak_fs <= max(s.stage_bounds_fs)
        assert worst.peak_fs > 0.95 * s.stage_bounds_fs[-1]


def test_output_shift_restores_the_design_response(scaled32):
    qfs, sc = scaled32
    f_hz = np.geomspace(1.0, 13000.0, 400)
    for name in ("lead", "q", "notch"):
        s, qf = sc[name], qfs[name]
        h = qf.form.freqresp(f_hz)
        hq = s.fixed.equivalent.freqresp(f_hz) * 2.0 ** s.output_shift
        assert np.max(np.abs(hq - h) / np.abs(h)) < 1e-5, name  # coefficient rounding of a 10^4-gain cascade
        assert s.max_error_db < 1e-4


def test_refusals_name_their_reason():
    filters = {k: v for k, v in _filters().items() if k != "lead"}  # its plain q15 first section cannot be held
    qfs = quantize_all(filters, ExportSpec(word_length_bits=16))
    sc = scale_all(qfs, ExportSpec(word_length_bits=16))
    assert sc["gni"].fixed is None and "unit circle" in sc["gni"].refused  # double integrator: unbounded l1 gain
    assert sc["zphase"].fixed is None and "q15 taps miss the design" in sc["zphase"].refused
    assert sc["q"].ok  # balancing keeps the q15 Q filter within tolerance
    header = render_header(qfs, ExportSpec(word_length_bits=16), scaled=sc)
    assert "#define GNI_Q15_AVAILABLE 0" in header and "/* q15 refused: a pole on or too near the unit" in header
    assert "int16_t gni_q15[" not in header


def test_q15_section_check_refuses_a_section_the_word_cannot_hold():
    """A section with a tiny numerator next to a large one: q15 rounds it past the tolerance."""
    sec = np.array([[1.0, -1.999, 0.9995, 1.0, -1.9, 0.9025], [0.5, 0.1, 0.0, 1.0, 0.0, 0.0]])
    qf = quantize_all({"t": Sos(sec, TS_S)}, ExportSpec(word_length_bits=16))["t"]
    s = scale_filter(qf, ExportSpec(word_length_bits=16))
    assert s.fixed is None and s.refused.startswith("q15 design section 0 misses its float64 section")
    assert s.worst_section_error_db > 0.1


def test_firmware_form_moves_leading_zeros_into_the_delay_line():
    q_delay = dob_filters()["q"].delay(3)
    form = to_sos(q_delay)
    fw = firmware_sos(form)
    assert sum(leading_delays(form.sections)) == 3 and fw.delay_samples == form.delay_samples + 3
    assert np.all(fw.sections[:, 0] != 0)
    f_hz = np.geomspace(1.0, 13000.0, 300)
    np.testing.assert_allclose(fw.freqresp(f_hz), form.freqresp(f_hz), rtol=tol(1e-8), atol=tol(1e-11))


def test_input_range_is_validated_and_used():
    with pytest.raises(SpecError):
        ExportSpec(input_range_fs=0.0)
    with pytest.raises(SpecError):
        ExportSpec(input_range_fs=1.5)
    qf = quantize_all({"lead": high_gain()}, ExportSpec())["lead"]
    wide = scale_filter(qf, ExportSpec(input_range_fs=1.0))
    narrow = scale_filter(qf, ExportSpec(input_range_fs=0.25))
    assert wide.output_shift == narrow.output_shift + 2  # 4x the range: two more bits of headroom


# ------------------------------------------------------------------ compiled
_CASCADE_C = r"""
#include <stdio.h>
#include <stdint.h>
#include "coefficients.h"
#include "signal.h"

/* One stage of CMSIS arm_biquad_cascade_df1_q31, scalar path. */
static void stage_q31(const int32_t *c, int post_shift, int32_t *buf, int n)
{
    int32_t x1 = 0, x2 = 0, y1 = 0, y2 = 0;
    uint32_t lshift = 31u - (uint32_t)post_shift;
    int i;
    for (i = 0; i < n; i++) {
        int32_t xn = buf[i];
        int64_t acc = (int64_t)c[0] * xn + (int64_t)c[1] * x1 + (int64_t)c[2] * x2
                    + (int64_t)c[3] * y1 + (int64_t)c[4] * y2;
        int32_t yn = (int32_t)(acc >> lshift);
        x2 = x1; x1 = xn; y2 = y1; y1 = yn;
        buf[i] = yn;
    }
}

static int32_t buf[N_SAMPLES];

int main(void)
{
    int s, i, k;
    for (s = 0; s < N_SIGNALS; s++) {
        for (i = 0; i < N_SAMPLES; i++) buf[i] = x_in[s][i];
        for (k = 0; k < LEAD_NSTAGES; k++) stage_q31(lead_q31[k], lead_q31_postshift[k], buf, N_SAMPLES);
        for (i = 0; i < N_SAMPLES; i++) printf("%d %ld\n", s, (long)buf[i]);
    }
    printf("shift %d\n", LEAD_Q31_OUTPUT_SHIFT);
    printf("state %d\n", LEAD_DF1_STATE_LEN);
    return 0;
}
"""


@needs_gcc
def test_compiled_header_runs_bit_exactly_at_the_declared_range(tmp_path, scaled32):
    qfs, sc = scaled32
    s, qf = sc["lead"], qfs["lead"]
    n = 600
    fw = firmware_sos(qf.form)
    h = Sos(fw.sections, TS_S).filter(np.r_[1.0, np.zeros(n - 1)])
    signals = [np.r_[0.25, np.zeros(n - 1)], np.full(n, 0.25), -0.25 * np.where(h[::-1] >= 0, 1.0, -1.0)]
    x_int = [to_fixed(x) for x in signals]
    sig_h = "\n".join([f"#define N_SAMPLES {n}", f"#define N_SIGNALS {len(signals)}",
                       f"static const int32_t x_in[N_SIGNALS][N_SAMPLES] = {{"]
                      + ["    {" + ", ".join(str(int(v)) for v in xi) + "}," for xi in x_int] + ["};", ""])
    (tmp_path / "coefficients.h").write_text(render_header(qfs, ExportSpec(), scaled=sc, verified=True))
    (tmp_path / "signal.h").write_text(sig_h)
    (tmp_path / "main.c").write_text(_CASCADE_C)
    cc = subprocess.run([GCC, *CFLAGS, "-o", str(tmp_path / "main"), str(tmp_path / "main.c")], capture_output=True,
                        text=True, cwd=tmp_path)
    assert cc.returncode == 0, f"gcc failed:\n{cc.stderr}"
    out = subprocess.run([str(tmp_path / "main")], check=True, capture_output=True, text=True, timeout=60).stdout
    lines = out.splitlines()
    assert lines[-2] == f"shift {s.output_shift}" and lines[-1] == f"state {4 * qf.form.n_sections}"
    bound = truncation_bound(s.fixed, n)
    imp = np.r_[1.0, np.zeros(n - 1)]
    coef_err = np.sum(np.abs(s.fixed.equivalent.filter(imp)[:n] - fw.filter(imp)[:n] * 2.0 ** -s.output_shift))
    for k, (x, xi) in enumerate(zip(signals, x_int)):
        y_c = np.array([int(l.split()[1]) for l in lines if l.startswith(f"{k} ")], dtype=np.int64)
        np.testing.assert_array_equal(y_c, df1_filter(s.fixed, xi, apply_delay=False))
        y64 = Sos(fw.sections, TS_S).filter(from_fixed(xi)) * 2.0 ** -s.output_shift
        assert np.max(np.abs(from_fixed(y_c) - y64)) <= bound * (1 + tol(1e-7)) + 0.25 * coef_err + tol(1e-10)
        assert max(np.max(np.abs(st)) for st in df1_stages(s.fixed, xi)) < 2 ** 31 - 1


# ------------------------------------------------------------- notes and mat
def test_filter_notes_match_stage_records():
    coeffs = {"dob": {"dob": {"shaped": {"pd": {"form": "zpk", "units": {"input": "track", "output": "A"},
                                                "description": "G_PD"}}}},
              "spiral": {"feedforward": {"zpet": {"form": "sos", "units": {"input": "track", "output": "track"}},
                                         "zpet_standard": {"form": "sos", "units": {"input": "x", "output": "y"}}}}}
    notes = filter_notes(coeffs, ["dob_shaped_pd", "spiral_zpet", "ilc_learning"])
    assert notes["dob_shaped_pd"] == FilterNote(description="G_PD", input_unit="track", output_unit="A")
    assert notes["spiral_zpet"].input_unit == "track" and "ilc_learning" not in notes


def test_interconnection_names_signals_signs_and_order():
    names = ["dob_shaped_pd", "dob_shaped_q_gni_inv", "dob_shaped_q_delay", "dob_shaped_shaping", "spiral_zpet",
             "ilc_learning", "ilc_q_ilc"]
    text = "\n".join(interconnection_lines(names))
    assert "e = r[k] - m[k]" in text and "c = c1 - c2;  u = u* - c" in text
    assert "c1 = dob_shaped_q_gni_inv(m[k])" in text and "i = dob_shaped_shaping(u)" in text
    assert "DOB_SHAPED_Q_DELAY_DELAY_SAMPLES" in text and "r_(j+1) = r_j + ilc_q_ilc(ilc_learning(e_j))" in text
    assert interconnection_lines(["lead"]) == ()
    header = render_header({"dob_shaped_pd": dob_filters()["q"]},
                           notes=HeaderNotes(interconnection=("a = b",), design=("deploy = nominal",)))
    assert " * HOW THE FILTERS CONNECT" in header and " *   deploy = nominal" in header


def test_mat_file_loads_and_is_deterministic(scaled32):
    qfs, sc = scaled32
    notes = {"q": FilterNote(description="Q filter", input_unit="A", output_unit="A")}
    data = render_mat(qfs, sc, notes)
    assert data == render_mat(qfs, sc, notes) and data.startswith(b"MATLAB 5.0 MAT-file, written by designer")
    m = scipy.io.loadmat(io.BytesIO(data), squeeze_me=True, struct_as_record=False)
    q = m["filters"].q
    assert q.Ts == TS_S and q.input_unit == "A" and q.description == "Q filter"
    np.testing.assert_array_equal(np.atleast_2d(q.sos), qfs["q"].form.sections)
    np.testing.assert_array_equal(np.atleast_2d(q.fixed_coefficients), sc["q"].fixed.cmsis_coefficients())
    assert q.fixed_output_shift == sc["q"].output_shift
    f_hz = np.geomspace(1.0, 10000.0, 50)
    zz = np.exp(2j * np.pi * f_hz * TS_S)
    h = np.polyval(q.num, zz) / np.polyval(q.den, zz)
    np.testing.assert_allclose(h, qfs["q"].form.freqresp(f_hz), rtol=tol(1e-8))
    assert m["filters"].gni.fixed_refused.startswith("a pole on")
    assert np.size(m["filters"].zphase.taps) == 21 and m["filters"].zphase.preview_samples == 10


def test_loop_check_uses_the_header_coefficients():
    """quantized_controller('fixed') carries the balanced fixed point of coefficients.h, times 2^output_shift."""
    from designer.export.closed_loop import header_fixed_copy, quantized_controller
    from designer.synthesis.dob.controller import DobController, nominal_double_integrator, q_filter
    from test_export_filters import NSS_K0

    spec = ExportSpec()
    pd = Zpk([0.968], [0.24], 0.00345, TS_S, "G_PD")
    ctrl = DobController(pd=pd, q=q_filter(2000.0, TS_S), nominal=nominal_double_integrator(NSS_K0, TS_S, 2),
                         label="shaped")
    fq = quantized_controller(ctrl, spec, "fixed")
    f_hz = np.geomspace(1.0, 13000.0, 300)
    expect = header_fixed_copy(pd, spec)
    np.testing.assert_array_equal(fq.pd.freqresp(f_hz), expect.freqresp(f_hz))
    assert np.max(np.abs(fq.pd.freqresp(f_hz) / pd.freqresp(f_hz) - 1)) < 1e-6
    qf = quantize_all({"pd": pd}, spec)["pd"]
    assert scale_filter(qf, spec).output_shift < 0  # a low-gain filter is amplified into the word


def test_stage_order_puts_the_resonant_section_first_and_q15_refuses_the_noise():
    """FIR sections then a pole pair at radius 0.985: truncation noise injected before the pole is amplified by
    its DC gain, so the order by descending pole radius wins; q15 cannot hold it and is refused with the reason."""
    secs = np.array([[1.0, -1.6, 0.8, 1.0, 0.0, 0.0]] * 6 + [[1.0, 0.0, 0.0, 1.0, -1.97, 0.9702]])
    s32 = scale_filter(quantize_all({"t": Sos(secs, TS_S)}, ExportSpec())["t"], ExportSpec())
    assert s32.ok and s32.stage_order[0] == 6 and sorted(s32.stage_order) == list(range(7))
    assert max(r.error_vs_design for r in s32.runs) < 1e-4
    spec16 = ExportSpec(word_length_bits=16)
    s16 = scale_filter(quantize_all({"t": Sos(secs, TS_S)}, spec16)["t"], spec16)
    assert s16.fixed is None and s16.refused.startswith("q15 design section 6")
