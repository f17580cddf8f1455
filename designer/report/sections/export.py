"""Report section of the ``export`` stage: the quantised coefficients, their re-verification and the loop check.

Reads the :class:`~designer.export.verify.ExportVerification` and, when the
single-spiral stages ran, the :class:`~designer.export.closed_loop.QuantizedLoopCheck`;
nothing is quantised or simulated here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from designer.export.closed_loop import QuantizedLoopCheck
from designer.export.spec import ExportSpec
from designer.export.verify import NUMERICAL_ZERO, ExportVerification
from designer.report.blocks import Block, Certificate, Figure, Table, Text
from designer.report.figures import decimate, figure, line_style, to_block

__all__ = ["blocks", "certificates", "summary_dict", "headline", "no_filters_text", "response_figure",
           "headroom_text"]


def _num(x: float) -> float | None:
    """JSON-safe number (None for a non-finite value)."""
    return float(x) if np.isfinite(x) else None


def _labels(spec: ExportSpec) -> dict[str, str]:
    return {"f64": "float64 (design)", "f32": "float32", "fixed": spec.fixed_label}


def no_filters_text() -> str:
    """The section's text when no earlier stage offers a filter."""
    return ("No stage run before this one offers filters to export (a stage offers them through "
            "export_filters() on its data), so no coefficients.h was written.")


def _checked(mag: np.ndarray, floor_db: float | None) -> np.ndarray:
    """The grid points the re-verification uses (:func:`designer.export.forms.response_errors`)."""
    peak = float(mag.max()) if mag.size else 0.0
    keep = mag > NUMERICAL_ZERO * peak
    if floor_db is not None:
        keep &= mag >= peak * 10 ** (floor_db / 20)
    return keep


def response_figure(ver: ExportVerification) -> Figure:
    """Responses of the exported filters (float64 against float32 and fixed point) and their magnitude errors.

    The error panel draws, in colour, exactly the points the table's check uses (the numerical zeros and,
    with ``export.floor_db``, the points further below each filter's peak are left out); the points left out
    are drawn in light grey, so a variant that departs there is visibly not part of the PASS.

    Parameters
    ----------
    ver : ExportVerification
        The re-verification (grids and responses).
    """
    from matplotlib.lines import Line2D

    fig, ax = figure(1, 2, width_in=10.0, height_in=4.4)
    am, ae = ax[0, 0], ax[0, 1]
    floor = ver.spec.floor_db
    for i, fc in enumerate(ver.filters):
        col = line_style(i)["color"]
        mark = {} if i < 10 else {"marker": "osv^D"[(i // 10 - 1) % 5], "markevery": 0.1, "ms": 3.5}
        mag = np.abs(fc.response)
        nonzero = mag > NUMERICAL_ZERO * mag.max()  # e.g. a zero exactly at Nyquist is not drawn
        used = _checked(mag, floor)
        am.semilogx(*decimate(fc.f_hz, 20 * np.log10(np.where(nonzero, mag, np.nan)), n_bins=250, log=True),
                    lw=1.2, label=f"{fc.name} (float64)", color=col, **mark)
        for vc in fc.variants:
            style = "--" if vc.variant == "fixed" else ":"
            mq = np.where(nonzero, np.abs(vc.response), np.nan)
            am.semilogx(*decimate(fc.f_hz, 20 * np.log10(mq), n_bins=250, log=True), style, color=col, lw=0.9)
            with np.errstate(divide="ignore", invalid="ignore"):
                err = np.abs(20 * np.log10(np.abs(vc.response) / mag))
            err = np.where(np.isfinite(err) & nonzero, np.maximum(err, 1e-14), np.nan)
            f_d, e_in, e_out = decimate(fc.f_hz, np.where(used, err, np.nan), np.where(used, np.nan, err),
                                        n_bins=250, log=True)
            ae.loglog(f_d, e_in, style, color=col, lw=0.9, **mark)
            ae.loglog(f_d, e_out, style, color="0.8", lw=0.7)
    am.set_xlabel("frequency [Hz]")
    am.set_ylabel("magnitude [dB]")
    am.set_title("float64 (solid), fixed point (dashed), float32 (dotted)", fontsize=9)
    ae.axhline(ver.spec.tolerance_db, color="k", lw=0.8, ls="-.")
    ae.set_xlabel("frequency [Hz]")
    ae.set_ylabel("|magnitude error| [dB]")
    ae.set_title("error of the quantised responses (colours as left)", fontsize=9)
    am.legend(fontsize=6, ncol=2)
    styles = [("--", "k", ver.spec.fixed_label), (":", "k", "float32"),
              ("-.", "k", f"tolerance {ver.spec.tolerance_db:g} dB"),
              ("-", "0.8", "left out of the check" + (f" (> {-floor:g} dB below the peak)" if floor is not None
                                                      else " (numerical zeros)"))]
    ae.legend([Line2D([], [], color=c, ls=ls, lw=0.9) for ls, c, _ in styles], [t for _, _, t in styles],
              fontsize=7, loc="lower right")
    floor_txt = (f"points more than {-floor:g} dB below a filter's peak and numerical zeros are left out of the "
                 f"check (light grey)" if floor is not None else "numerical zeros are left out of the check")
    return to_block(fig, "export_quantized_responses",
                    "Frequency responses of the exported filters: the float64 design against its float32 and "
                    f"{ver.spec.fixed_label} coefficients (left), and the magnitude error (right) on the points the "
                    f"re-verification table checks; {floor_txt}.")


def _verification_table(ver: ExportVerification) -> Table:
    spec = ver.spec
    rows = []
    for fc in ver.filters:
        for vc in fc.variants:
            rows.append((fc.name, fc.kind, fc.size, vc.label, f"{vc.max_error_db:.3g}",
                         f"{vc.max_phase_error_deg:.3g}", f"{vc.max_rel_error:.3g}",
                         f"{vc.max_pole_radius:.9f}" if fc.kind == "sos" else "-",
                         "yes" if vc.stable else ("kept on |z| = 1" if vc.stability_kept else "NO"),
                         f"{max(fc.stage_peak_gain):.4g}", "PASS" if vc.passed else "FAIL"))
    return Table(("filter", "form", "stages/taps", "variant", "max |error| [dB]", "max |phase error| [deg]",
                  "max rel. error", "max pole radius", "stable", "peak stage gain", "result"),
                 tuple(rows), f"Re-verification of the quantised coefficients (tolerance {spec.tolerance_db:g} dB, "
                              f"{spec.tolerance_deg:g} deg)")


def _loop_table(loop: QuantizedLoopCheck, spec: ExportSpec) -> Table:
    label = _labels(spec)
    rows = tuple((label[r["variant"]], f"{r['max_pole_radius']:.7f}", f"{r['deterministic_writing_max_tp']:.3e}",
                  f"{r['noisy_max_tp']:.5f}", f"{r['noisy_std_tp']:.5f}", f"{r['max_deviation_tp']:.2e}")
                 for r in loop.rows)
    return Table(("controller", "max closed-loop pole radius", "deterministic writing max |e| [TP]",
                  "noisy writing max |e| [TP]", "noisy writing sigma [TP]", "max |e - e_float64| [TP]"),
                 rows, "Single-spiral simulation repeated with the quantised shaped-DOB controller "
                       "(same reference and disturbance realisation)")


def _headroom_table(ver: ExportVerification) -> Table:
    spec = ver.spec
    rows = []
    for name, sc in ver.headroom.items():
        worst = next((r for r in sc.runs if r.signal == "worst_case"), None)
        imp = next((r for r in sc.runs if r.signal == "impulse"), None)
        rows.append((name, f"{sc.input_range_fs:g}", str(sc.output_shift) if sc.fixed is not None else "-",
                     f"{max(sc.stage_bounds_fs):.3f}" if sc.stage_bounds_fs else "-",
                     f"{worst.stage_peak_fs:.3f}" if worst else "-",
                     f"{imp.error_vs_design:.2e}" if imp else "-", f"{sc.plain_impulse_error:.2e}",
                     "yes" if sc.ok else "REFUSED: " + sc.refused if sc.refused else "NO"))
    return Table(("filter", "input range [FS]", "output shift", "max stage bound [FS]", "worst-case stage peak [FS]",
                  "impulse error (balanced)", "impulse error (plain)", "in coefficients.h"), tuple(rows),
                 f"{spec.fixed_label} coefficients of coefficients.h, balanced for inputs within "
                 f"{spec.input_range_fs:g} of full scale: proven bound on every stage output, bit-exact runs at that "
                 f"range, and the impulse error relative to its peak (balanced, and the plain per-section "
                 f"quantisation of coefficients.json for comparison)")


def blocks(ver: ExportVerification, loop: QuantizedLoopCheck | None = None) -> list[Block]:
    """What was exported and how it was checked, the verification table, the response figure, the loop check.

    Parameters
    ----------
    ver : ExportVerification
        The re-verification of every exported filter.
    loop : QuantizedLoopCheck, optional
        The single-spiral simulation repeated with the quantised controller.
    """
    spec = ver.spec
    floor = "every grid point" if spec.floor_db is None else f"points within {-spec.floor_db:g} dB of the peak"
    text = (f"{len(ver.filters)} filter(s) exported to coefficients.h as {', '.join(spec.variants)} "
            f"(fixed point: CMSIS-DSP {spec.fixed_label}, {spec.word_length_bits}-bit words, post-shift "
            f"{spec.post_shift.replace('_', ' ')}; zeros and poles at z = +-1 "
            f"{'kept exact' if spec.preserve_structure else 'rounded freely'}). Each quantised variant is compared "
            f"with the float64 design on {spec.n_points} log-spaced points from {spec.f_min_hz:g} Hz to Nyquist "
            f"({floor}; numerical zeros of the response excluded). 'peak stage gain' is the largest gain from the "
            f"filter input to any stage output: the headroom a fixed-point implementation must leave.")
    out: list[Block] = [Text(text), _verification_table(ver), response_figure(ver)]
    if ver.headroom:
        out += [Text(headroom_text(ver.spec)), _headroom_table(ver)]
    if loop is not None:
        out.append(_loop_table(loop, spec))
    return out


def headroom_text(spec: ExportSpec) -> str:
    """What the fixed-point coefficients of coefficients.h guarantee (the headroom table's words).

    Parameters
    ----------
    spec : ExportSpec
        The export options (input range, word length).
    """
    return (f"The {spec.fixed_label} coefficients written into coefficients.h are not the plain per-section "
            f"quantisation above (which keeps each section's gain and so wraps once an input drives a high-gain "
            f"stage past full scale): the gain is moved between the sections in powers of two so that, for every "
            f"input within {spec.input_range_fs:g} of full scale, the l1 bound of every stage output plus the "
            f"worst-case truncation error stays below full scale; the cascade then computes H 2^-s with the "
            f"output shift s stated per filter. Each set is run bit-exactly (CMSIS DF1 arithmetic) on an impulse, "
            f"a step and the worst-case sign sequence at that range. A set whose response, or any one section's, "
            f"misses the tolerance, or whose gain is unbounded, is refused and not written.")


def certificates(ver: ExportVerification, loop: QuantizedLoopCheck | None = None) -> list[Certificate]:
    """One certificate per filter and quantised variant, then one per quantised loop (all of the deployed design).

    Parameters
    ----------
    ver : ExportVerification
        The re-verification.
    loop : QuantizedLoopCheck, optional
        The loop check: the quantised loop is stable, its error stays within
        1e-3 TP of the float64 loop's and its sigma within 1 %.
    """
    spec = ver.spec
    out = []
    for fc in ver.filters:
        for vc in fc.variants:
            out.append(Certificate(
                f"export {fc.name} ({vc.label}): response and stability kept",
                vc.passed,
                f"{vc.max_error_db:.3g} dB, {vc.max_phase_error_deg:.3g} deg, max |pole| {vc.max_pole_radius:.6f}",
                f"<= {spec.tolerance_db:g} dB, <= {spec.tolerance_deg:g} deg, |pole| < 1",
                "poles on the unit circle by design stay there" if not vc.stable and vc.stability_kept else "",
                role="deployed"))
    if loop is not None:
        label = _labels(spec)
        base = loop.row("f64")
        for r in loop.rows[1:]:
            ok = (r["max_pole_radius"] < 1 and r["max_deviation_tp"] <= 1e-3
                  and r["noisy_std_tp"] <= 1.01 * base["noisy_std_tp"])
            out.append(Certificate(f"closed loop with {label[r['variant']]} coefficients writes the same spiral",
                                   ok, f"max |e - e_float64| = {r['max_deviation_tp']:.2e} TP, pole radius "
                                       f"{r['max_pole_radius']:.7f}", "<= 1e-3 TP, sigma within 1 %, stable",
                                   role="deployed"))
    return out


def summary_dict(ver: ExportVerification, loop: QuantizedLoopCheck | None = None) -> dict[str, Any]:
    """The ``export.*`` summary keys.

    Parameters
    ----------
    ver : ExportVerification
        The re-verification.
    loop : QuantizedLoopCheck, optional
        The loop check (``export.closed_loop``).
    """
    summ: dict[str, Any] = {}
    for fc in ver.filters:
        qf = ver.quantized[fc.name]
        summ[fc.name] = {"kind": fc.kind, "size": fc.size, "preview_samples": int(qf.preview_samples),
                         "max_stage_gain": _num(max(fc.stage_peak_gain))}
        sc = ver.headroom.get(fc.name)
        if sc is not None:
            summ[fc.name]["header_fixed"] = {
                "input_range_fs": sc.input_range_fs, "output_shift": sc.output_shift, "in_header": sc.ok,
                "max_stage_bound_fs": _num(max(sc.stage_bounds_fs)) if sc.stage_bounds_fs else None,
                "max_error_db": _num(sc.max_error_db), "refused": sc.refused,
                "plain_impulse_error": _num(sc.plain_impulse_error),
                "runs": {r.signal: {"error_vs_design": _num(r.error_vs_design), "overflow_free": r.overflow_free,
                                    "stage_peak_fs": _num(r.stage_peak_fs)} for r in sc.runs}}
        for vc in fc.variants:
            summ[fc.name][vc.label] = {"max_error_db": _num(vc.max_error_db),
                                       "max_phase_error_deg": _num(vc.max_phase_error_deg),
                                       "max_rel_error": _num(vc.max_rel_error),
                                       "max_pole_radius": _num(vc.max_pole_radius), "stable": vc.stable,
                                       "passed": vc.passed}
    loop_summary = {} if loop is None else {
        "closed_loop": {r["variant"]: {k: v for k, v in r.items() if k != "variant"} for r in loop.rows}}
    return {"export": {"n_filters": len(ver.filters), "word_length_bits": ver.spec.word_length_bits,
                       "all_passed": ver.passed, "filters": summ, **loop_summary}}


def headline(ver: ExportVerification, certs: list[Certificate]) -> list[str]:
    """The terminal summary line.

    Parameters
    ----------
    ver : ExportVerification
        The re-verification.
    certs : list of Certificate
        Every certificate of the stage (failed ones are counted).
    """
    spec = ver.spec
    n_fail = sum(1 for c in certs if not c.passed)
    n_ref = sum(1 for sc in ver.headroom.values() if sc.fixed is None)
    return [f"export: {len(ver.filters)} filter(s) -> coefficients.h ({', '.join(spec.variants)}; "
            f"{spec.fixed_label}); "
            + ("all quantised responses within tolerance" if not n_fail else f"{n_fail} check(s) FAILED")
            + (f"; {spec.fixed_label} balanced for inputs within {spec.input_range_fs:g} FS"
               + (f", {n_ref} set(s) refused (see the report)" if n_ref else "") if ver.headroom else "")]
