"""Fixed-point coefficients with headroom: section gain balancing for a declared input range.

The plain quantisation (:func:`~designer.export.quantize.quantize_sos`)
keeps each section's gain, so a cascade with a large gain from its input to
some stage (a model inverse such as ``G_ZPET``) wraps in ``q31`` long before
its input reaches the CMSIS-recommended range. Here the gain is moved between
the sections in powers of two so that, for every input with
``|x[n]| <= input_range_fs`` (full scale 1), every stage output of the
bit-exact CMSIS DF1 arithmetic stays inside ``[-1, 1)``:

* ``n_k = ||h_1..k||_1``, the l1 norm of the impulse response from the input
  to stage ``k`` (the smallest bound on ``|y_k|`` valid for every input);
* stage ``k`` is scaled by ``2^-e_k`` overall, ``e_k = floor(log2(x_max n_k)) + 1``
  (so its worst-case output lies in ``[1/2, 1)``); section ``k``'s numerator
  carries ``2^-(e_k - e_(k-1))``;
* after rounding, the bound ``x_max ||h^q_1..k||_1`` plus the worst-case
  truncation error (:func:`~designer.export.fixedpoint.truncation_bound`)
  is checked below one LSB under 1; where it is not, ``e_k`` grows by one.

The cascade then computes ``H(z) 2^-output_shift`` with
``output_shift = e_N``: firmware multiplies its output by
``2^output_shift`` (a left shift, or a right shift when negative) to get the
design's output. An FIR is scaled as one stage. A filter with a pole on the
unit circle has no finite l1 gain and is refused, as is a set of coefficients
whose response (of the whole filter, or of any one section against its own
float64 section) misses the export tolerance: the reason is carried in the
record and written into ``coefficients.h`` instead of the integers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from designer.export.fixedpoint import (cascade_outputs, df1_stages, fir_filter_fixed, from_fixed, to_fixed,
                                        truncation_bound, truncation_bounds)
from designer.export.forms import firmware_sos, response_errors
from designer.export.quantize import quantize_fir, quantize_sos
from designer.export.records import FixedFir, FixedSos, QuantizedFilter, section_pole_radius
from designer.export.spec import ExportSpec
from designer.lti.frequency import log_grid
from designer.lti.noncausal import Fir
from designer.lti.sos import Sos

__all__ = ["RangeRun", "ScaledFixed", "scale_filter", "scale_all", "l1_horizon", "MAX_HORIZON_SAMPLES",
           "CHECK_SAMPLES"]

#: Longest impulse response summed for an l1 norm [samples]; slower decays are refused.
MAX_HORIZON_SAMPLES = 1 << 20
#: Length of each bit-exact check signal [samples].
CHECK_SAMPLES = 2048
#: Relative size under which the impulse-response tail is neglected in an l1 norm.
_TAIL = 1e-13


@dataclass(frozen=True, kw_only=True)
class RangeRun:
    """One bit-exact run of the scaled coefficients at the declared input range.

    Parameters
    ----------
    signal : str
        ``"impulse"``, ``"step"`` or ``"worst_case"`` (the sign sequence that
        drives the final output to its l1 bound).
    peak_fs : float
        Largest |output| of the float64 design, scaled by ``2^-output_shift`` [full scale].
    stage_peak_fs : float
        Largest |stage output| of the bit-exact run over every stage [full scale].
    error_fs : float
        Largest |bit-exact - exact arithmetic with the same coefficients| [full scale].
    error_vs_design : float
        Largest |bit-exact - float64 design| relative to ``peak_fs`` [-].
    overflow_free : bool
        ``error_fs`` within the truncation bound (no wrap or saturation occurred).
    """

    signal: str
    peak_fs: float
    stage_peak_fs: float
    error_fs: float
    error_vs_design: float
    overflow_free: bool


@dataclass(frozen=True, kw_only=True)
class ScaledFixed:
    """Fixed-point coefficients balanced for a declared input range, or the reason they are refused.

    Parameters
    ----------
    name : str
        Export name.
    fixed : FixedSos, FixedFir or None
        The integers ``coefficients.h`` writes (``None`` when refused).
    input_range_fs : float
        Declared input range: ``|x[n]| <= input_range_fs`` [full scale].
    output_shift : int
        The cascade computes ``H 2^-output_shift``.
    stage_order : tuple of int
        Stage ``k`` of ``fixed`` is section ``stage_order[k]`` of the
        firmware form (:func:`~designer.export.forms.firmware_sos`); chosen
        among the designed order and the pole-radius orders for the smallest
        truncation-noise bound.
    stage_exponents : tuple of int
        ``e_k`` of every stage (cumulative scaling ``2^-e_k`` up to stage ``k``).
    stage_bounds_fs : tuple of float
        Guaranteed bound on |stage ``k`` output| for inputs within the range [full scale].
    max_error_db, max_phase_error_deg : float
        Response error of ``2^output_shift`` times the scaled coefficients
        against the float64 design [dB], [deg].
    worst_section_error_db : float
        Largest magnitude error of one quantised section against its float64 section [dB].
    runs : tuple of RangeRun
        The bit-exact runs at the range.
    plain_impulse_error : float
        For comparison, the plain quantisation (no balancing, as in
        ``coefficients.json``) on an impulse of height ``input_range_fs``:
        largest |bit-exact - float64 design| relative to the peak [-]
        (beyond a few LSB it wrapped).
    refused : str
        Why no fixed-point coefficients are offered ("" when they are).
    """

    name: str
    fixed: FixedSos | FixedFir | None
    input_range_fs: float
    output_shift: int = 0
    stage_order: tuple[int, ...] = ()
    stage_exponents: tuple[int, ...] = ()
    stage_bounds_fs: tuple[float, ...] = ()
    max_error_db: float = 0.0
    max_phase_error_deg: float = 0.0
    worst_section_error_db: float = 0.0
    runs: tuple[RangeRun, ...] = field(default=(), compare=False)
    plain_impulse_error: float = 0.0
    refused: str = ""

    @property
    def ok(self) -> bool:
        """Coefficients offered and every bit-exact run free of overflow."""
        return self.fixed is not None and not self.refused and all(r.overflow_free for r in self.runs)


def l1_horizon(sections: np.ndarray) -> int | None:
    """Samples after which every section's impulse response has decayed below ``1e-13`` (None: too slow).

    Parameters
    ----------
    sections : numpy.ndarray, shape (n, 6)
        Rows ``[b0, b1, b2, 1, a1, a2]``.
    """
    r = max((max(abs(p) for p in np.roots(row[3:])) if np.any(row[4:] != 0) else 0.0) for row in sections)
    if r >= 1.0:
        return None
    if r == 0.0:
        return 64
    n = int(np.ceil(2.0 * np.log(_TAIL) / np.log(r))) + 64 * sections.shape[0]
    return n if n <= MAX_HORIZON_SAMPLES else None


def _partial_l1(sections: np.ndarray, n: int) -> tuple[list[float], list[np.ndarray]]:
    """l1 norms and impulse responses from the input to every stage output (float64)."""
    h = np.zeros(n)
    h[0] = 1.0
    stages = cascade_outputs(np.asarray(sections, float).reshape(-1, 6), h)
    resp = list(stages)
    return [float(np.sum(np.abs(r))) for r in resp], resp


def _exponent(bound: float) -> int:
    """Smallest ``e`` with ``bound 2^-e < 1`` (``bound`` > 0)."""
    return int(np.floor(np.log2(bound))) + 1


def _quantize_scaled(form: Sos, exps: list[int], spec: ExportSpec, preview: int) -> FixedSos:
    prev, rows = 0, []
    for row, e in zip(np.asarray(form.sections, float), exps):
        r = row.copy()
        r[:3] *= 2.0 ** -(e - prev)
        rows.append(r)
        prev = e
    return quantize_sos(Sos(np.array(rows), form.ts_s, form.delay_samples, form.name), spec.word_length_bits,
                        spec.post_shift, spec.preserve_structure, preview)


def _proven_bounds(fixed: FixedSos, x_max: float, n: int) -> list[float]:
    """Bound on every stage output: signal part plus the truncation bound of the stages up to it."""
    norms, _ = _partial_l1(fixed.float_sections(), n)
    return [x_max * nk + tb for nk, tb in zip(norms, truncation_bounds(fixed, n))]


def _balance(form: Sos, spec: ExportSpec, preview: int, x_max: float,
             n: int) -> tuple[FixedSos, list[int], list[float]] | None:
    """Balanced cascade, stage exponents and proven bounds; None when the truncation noise alone reaches full scale."""
    norms, _ = _partial_l1(np.asarray(form.sections, float), n)
    exps = [_exponent(x_max * nk) if nk > 0 else 0 for nk in norms]  # a zero stage keeps its scale
    lsb = 2.0 ** -(spec.word_length_bits - 1)
    for _ in range(8):
        fixed = _quantize_scaled(form, exps, spec, preview)
        bounds = _proven_bounds(fixed, x_max, n)
        over = [k for k, b in enumerate(bounds) if not b < 1.0 - lsb]
        if not over:
            return fixed, exps, bounds
        for k in over:
            exps[k] += 1
    return None  # each pass halves the signal part of the bounds: what remains is truncation noise


def _check_signals(impulse: np.ndarray, x_max: float, n_check: int) -> dict[str, np.ndarray]:
    h = impulse[:n_check]
    x_imp = np.zeros(n_check)
    x_imp[0] = x_max
    worst = x_max * np.where(h[::-1] >= 0, 1.0, -1.0)
    return {"impulse": x_imp, "step": np.full(n_check, x_max), "worst_case": worst}


def _sos_runs(fixed: FixedSos, form: Sos, output_shift: int, x_max: float, n: int) -> tuple[RangeRun, ...]:
    w = fixed.word_length_bits
    _, resp = _partial_l1(np.asarray(form.sections, float), min(n, CHECK_SAMPLES))
    n_check = min(n, CHECK_SAMPLES)
    tb = truncation_bound(fixed, n_check)
    causal = Sos(form.sections, form.ts_s)
    eq = Sos(fixed.float_sections(), form.ts_s)
    runs = []
    for label, x in _check_signals(resp[-1], x_max, n_check).items():
        x_int = to_fixed(x, w)
        xv = from_fixed(x_int, w)
        stages = df1_stages(fixed, x_int)
        y_bit = from_fixed(stages[-1], w)
        y_design = causal.filter(xv) * 2.0 ** -output_shift
        peak = float(np.max(np.abs(y_design)))
        err = float(np.max(np.abs(y_bit - eq.filter(xv))))
        runs.append(RangeRun(signal=label, peak_fs=peak,
                             stage_peak_fs=float(max(np.max(np.abs(from_fixed(s, w))) for s in stages)),
                             error_fs=err, error_vs_design=float(np.max(np.abs(y_bit - y_design)) / peak) if peak
                             else 0.0, overflow_free=err <= tb * (1 + 1e-9) + 1e-15))
    return tuple(runs)


def _plain_impulse_error(qf: QuantizedFilter, x_max: float) -> float:
    """Relative error of the plain quantisation's bit-exact impulse response at height ``x_max``."""
    w = qf.fixed.word_length_bits
    x = np.zeros(CHECK_SAMPLES)
    x[0] = x_max
    xi = to_fixed(x, w)
    if isinstance(qf.fixed, FixedSos):
        y = from_fixed(df1_stages(qf.fixed, xi)[-1], w)
        y64 = Sos(qf.form.sections, qf.ts_s).filter(from_fixed(xi, w))
    else:
        y = from_fixed(fir_filter_fixed(qf.fixed, xi[: 4 * qf.fixed.taps.size]), w)
        y64 = np.convolve(from_fixed(xi[: y.size], w), np.asarray(qf.form.taps, float))[: y.size]
    peak = float(np.max(np.abs(y64)))
    return float(np.max(np.abs(y - y64)) / peak) if peak else 0.0


def _section_errors(fixed: FixedSos, form: Sos, exps: list[int], spec: ExportSpec,
                    f_hz: np.ndarray) -> tuple[float, int]:
    """Largest magnitude error of one quantised section against its float64 section [dB], and that section."""
    worst, where, prev = 0.0, 0, 0
    for k, (row, qrow) in enumerate(zip(np.asarray(form.sections, float), fixed.float_sections())):
        h = Sos(row, form.ts_s).freqresp(f_hz)
        hq = Sos(qrow, form.ts_s).freqresp(f_hz) * 2.0 ** (exps[k] - prev)
        prev = exps[k]
        err = response_errors(h, hq, spec.floor_db)[0]
        if err > worst:
            worst, where = err, k
    return worst, where


def _orders(sections: np.ndarray) -> list[tuple[int, ...]]:
    """Candidate stage orders: as designed, and by pole radius ascending and descending (stable sorts)."""
    rad = [section_pole_radius(float(r[4]), float(r[5])) for r in sections]
    out: list[tuple[int, ...]] = []
    for order in (tuple(range(len(rad))), tuple(np.argsort(rad, kind="stable").tolist()),
                  tuple(np.argsort(-np.array(rad), kind="stable").tolist())):
        if order not in out:
            out.append(order)
    return out


def _best_order(form: Sos, spec: ExportSpec, preview: int, x_max: float,
                n: int) -> tuple[tuple[int, ...], Sos, FixedSos, list[int], list[float]] | None:
    """The candidate order whose balanced cascade has the smallest truncation-noise bound at the design's scale."""
    best = None
    for order in _orders(np.asarray(form.sections, float)):
        f = Sos(np.asarray(form.sections)[list(order)], form.ts_s, form.delay_samples, form.name)
        balanced = _balance(f, spec, preview, x_max, n)
        if balanced is None:
            continue
        fixed, exps, bounds = balanced
        noise = truncation_bound(fixed, min(n, CHECK_SAMPLES)) * 2.0 ** exps[-1]
        if best is None or noise < best[0]:
            best = (noise, order, f, fixed, exps, bounds)
    return None if best is None else best[1:]


def _scale_sos(qf: QuantizedFilter, spec: ExportSpec, x_max: float, f_hz: np.ndarray) -> ScaledFixed:
    form = firmware_sos(qf.form)
    n = l1_horizon(np.asarray(form.sections, float))
    if n is None:
        return ScaledFixed(name=qf.name, fixed=None, input_range_fs=x_max,
                           refused="a pole on or too near the unit circle: the gain from the input to a stage "
                                   "is unbounded, so no input range is free of overflow")
    best = _best_order(form, spec, qf.preview_samples, x_max, n)
    if best is None:
        return ScaledFixed(name=qf.name, fixed=None, input_range_fs=x_max,
                           refused=f"the worst-case {spec.fixed_label} truncation noise through the later stages "
                                   f"alone reaches full scale in every stage order: {spec.word_length_bits}-bit "
                                   f"arithmetic cannot run this cascade")
    order, form, fixed, exps, bounds = best
    e_out = exps[-1]
    h = form.freqresp(f_hz)
    hq = Sos(fixed.float_sections(), form.ts_s, form.delay_samples).freqresp(f_hz) * 2.0 ** e_out
    err_db, err_deg, _ = response_errors(h, hq, spec.floor_db)
    sec_db, sec_k = _section_errors(fixed, form, exps, spec, f_hz)
    runs = _sos_runs(fixed, form, e_out, x_max, n)
    noise = max(r.error_vs_design for r in runs)
    noise_max = 10 ** (spec.tolerance_db / 20) - 1  # the export tolerance as a relative error
    refused = ""
    if sec_db > spec.tolerance_db:
        refused = (f"{fixed.fixed_label} design section {order[sec_k]} misses its float64 section by {sec_db:.3g} dB "
                   f"(> {spec.tolerance_db:g} dB): its coefficients need more than {spec.word_length_bits} bits")
    elif err_db > spec.tolerance_db or err_deg > spec.tolerance_deg:
        refused = (f"the {fixed.fixed_label} response misses the design by {err_db:.3g} dB, {err_deg:.3g} deg "
                   f"(> {spec.tolerance_db:g} dB, {spec.tolerance_deg:g} deg)")
    elif noise > noise_max:
        refused = (f"the {fixed.fixed_label} arithmetic (truncation noise through the later stages) errs by "
                   f"{100 * noise:.3g} % of the output peak at the declared range (> {100 * noise_max:.3g} %, the "
                   f"{spec.tolerance_db:g} dB tolerance)")
    return ScaledFixed(name=qf.name, fixed=None if refused else fixed, input_range_fs=x_max, output_shift=e_out,
                       stage_order=order, stage_exponents=tuple(exps), stage_bounds_fs=tuple(bounds),
                       max_error_db=err_db, max_phase_error_deg=err_deg, worst_section_error_db=sec_db, runs=runs,
                       plain_impulse_error=_plain_impulse_error(qf, x_max), refused=refused)


def _scale_fir(qf: QuantizedFilter, spec: ExportSpec, x_max: float, f_hz: np.ndarray) -> ScaledFixed:
    form: Fir = qf.form
    taps = np.asarray(form.taps, float)
    e = _exponent(x_max * float(np.sum(np.abs(taps))))
    lsb = 2.0 ** -(spec.word_length_bits - 1)
    while True:
        fixed = quantize_fir(Fir(taps * 2.0 ** -e, form.ts_s, 0, form.name), spec.word_length_bits,
                             spec.preserve_structure, qf.preview_samples)
        if fixed.shift:  # CMSIS arm_fir_q31 / _q15 take plain Q(W-1) taps: no shift
            e += fixed.shift
            continue
        qtaps = np.asarray(fixed.equivalent.taps, float)
        bound = x_max * float(np.sum(np.abs(qtaps))) + lsb
        if bound < 1.0 - lsb:
            break
        e += 1
    err_db, err_deg, _ = response_errors(form.freqresp(f_hz), Fir(qtaps, form.ts_s).freqresp(f_hz) * 2.0 ** e,
                                         spec.floor_db)
    runs = []
    for label, x in _check_signals(taps, x_max, CHECK_SAMPLES).items():
        x = x[: max(4 * taps.size, 64)]
        x_int = to_fixed(x, spec.word_length_bits)
        xv = from_fixed(x_int, spec.word_length_bits)
        y_bit = from_fixed(fir_filter_fixed(fixed, x_int), spec.word_length_bits)
        y_design = np.convolve(xv, taps)[: xv.size] * 2.0 ** -e
        peak = float(np.max(np.abs(y_design)))
        err = float(np.max(np.abs(y_bit - np.convolve(xv, qtaps)[: xv.size])))
        runs.append(RangeRun(signal=label, peak_fs=peak, stage_peak_fs=float(np.max(np.abs(y_bit))), error_fs=err,
                             error_vs_design=float(np.max(np.abs(y_bit - y_design)) / peak) if peak else 0.0,
                             overflow_free=err <= lsb))
    refused = ""
    if err_db > spec.tolerance_db or err_deg > spec.tolerance_deg:
        refused = (f"the {fixed.fixed_label} taps miss the design by {err_db:.3g} dB, {err_deg:.3g} deg "
                   f"(> {spec.tolerance_db:g} dB, {spec.tolerance_deg:g} deg)")
    return ScaledFixed(name=qf.name, fixed=None if refused else fixed, input_range_fs=x_max, output_shift=e,
                       stage_exponents=(e,), stage_bounds_fs=(bound,), max_error_db=err_db,
                       max_phase_error_deg=err_deg, worst_section_error_db=err_db, runs=tuple(runs),
                       plain_impulse_error=_plain_impulse_error(qf, x_max), refused=refused)


def scale_filter(qf: QuantizedFilter, spec: ExportSpec | None = None) -> ScaledFixed:
    """Headroom-balanced fixed-point coefficients of one exported filter (module doc).

    Parameters
    ----------
    qf : QuantizedFilter
        The filter (its float64 DSP form is scaled and quantised again).
    spec : ExportSpec, optional
        Word length, post-shift mode, tolerances, ``input_range_fs``.

    Returns
    -------
    ScaledFixed
        The integers, output shift, proven stage bounds and bit-exact runs, or the refusal.
    """
    spec = spec or ExportSpec()
    x_max = spec.input_range_fs
    f_hz = log_grid(min(spec.f_min_hz, 0.25 / qf.ts_s), 0.5 / qf.ts_s, min(spec.n_points, 1000))
    if qf.kind == "sos":
        return _scale_sos(qf, spec, x_max, f_hz)
    return _scale_fir(qf, spec, x_max, f_hz)


def scale_all(filters: Mapping[str, QuantizedFilter], spec: ExportSpec | None = None) -> dict[str, ScaledFixed]:
    """:func:`scale_filter` of every filter, sorted by name.

    Parameters
    ----------
    filters : dict
        ``{name: QuantizedFilter}``.
    spec : ExportSpec, optional
        The export options.
    """
    spec = spec or ExportSpec()
    return {name: scale_filter(filters[name], spec) for name in sorted(filters)}
