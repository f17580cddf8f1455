"""PD loop around the DOB: crossover maximisation under margin limits (report Fig. 3.3, 3.16, eq. 3.28).

The feedback controller is a PD with a first-order derivative filter::

    G_PD(z) = K_p + K_d (1 - z^-1) / Ts * (1 - beta) / (1 - beta z^-1),   beta = exp(-2 pi f_d Ts)

(a PD suffices since the DOB provides the integral action, report footnote 2).
It closes the loop around the full inner system of Fig. 3.16 (plant, shaping
filter, DOB; the baseline's notches after the PD), whose response ``P`` from
``u*`` to ``m`` (eq. 3.16) and margins are those of
:mod:`~designer.synthesis.dob.margins`; the loop gain is ``L = G_PD P``.
Parametrise the PD by its crossover
``f_x`` and zero ``f_z = K_p / (2 pi K_d) = r f_x``; ``K_p`` then follows from
``|L(f_x)| = 1``. The design problem is

    max f_x   over (f_x, r) in [f_x,min, f_x,max] x [r_min, r_max]
    s.t.      phase margin >= PM_min, gain margin >= GM_min, max |S| <= S_max,
              one gain crossover (optional), closed loop stable (poles)

with the margins evaluated on a grid that resolves every resonance. It is solved by
exhaustive search over a ``(r, f_x)`` grid, candidates taken in decreasing
``f_x`` until one gives a stable closed loop (eigenvalues of the
interconnection, not margins), then refined locally: bisection on ``f_x`` at
a fine set of ``r`` around the winner.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from designer.errors import InfeasibleDesignError, SpecError
from designer.lti.convert import to_zpk
from designer.lti.frequency import SchurResponse, resonance_grid
from designer.lti.loop import closed_loop
from designer.lti.zpk import Zpk
from designer.plants.modal import DiscretePlant
from designer.problem.fields import check_params, param
from designer.synthesis.dob.controller import DobController
from designer.synthesis.dob.margins import Margins, dob_loop, loop_margins
from designer.synthesis.dob.nyquist import NyquistCount
from designer.synthesis.dob.q_cutoff import DobSpec

__all__ = ["LoopSpec", "PdDesign", "CaseLoop", "LoopCheck", "pd_filter", "design_pd", "check_loop"]


@dataclass(frozen=True, kw_only=True)
class LoopSpec:
    """The ``[loop]`` table: PD design around the DOB (Fig. 3.16)."""

    phase_margin_min_deg: float = param(30.0, doc="minimum phase margin", unit="deg", min=0, lt=180)
    gain_margin_min_db: float = param(6.0, doc="minimum gain margin", unit="dB", min=0)
    sensitivity_peak_max_db: float = param(6.0, doc="maximum of |S| = |1/(1 + L)|", unit="dB", gt=0)
    output_sensitivity_peak_max_db: float | None = param(
        None, doc="maximum of the sensitivity at the plant output, |1/(1 + P B)| = |S S_DOB| (output disturbance "
                 "to position; none: no limit)", unit="dB", gt=0)
    crossover_range_hz: tuple[float, ...] = param((100.0, 4000.0), doc="crossover search range", unit="Hz", gt=0,
                                                 max_len=2)
    zero_ratio_range: tuple[float, ...] = param((0.2, 1.0), doc="PD zero / crossover search range", gt=0, max=1e3,
                                               max_len=2)
    derivative_filter_hz: float = param(6000.0, doc="pole f_d of the derivative filter", unit="Hz", gt=0)
    crossover_points: int = param(160, doc="crossover grid of the search", min=5, max=10_000)
    zero_ratio_points: int = param(17, doc="zero-ratio grid of the search", min=2, max=1000)
    grid_points: int = param(2000, doc="log-spaced loop-analysis grid (plus points at each resonance)", min=100,
                            max=200_000)
    single_crossover: bool = param(True, doc="require exactly one gain crossover (gain-stabilised resonances)")
    margins_over: Literal["nominal", "all_cases"] = param(
        "nominal", doc="margin limits imposed on the nominal plant only or on every plant of the set")
    baseline_pd: Literal["same", "redesign"] = param(
        "same", doc="baseline (footnote 6): the shaped design's PD, or a PD designed for the baseline")

    def __post_init__(self) -> None:
        check_params(self)
        for key in ("crossover_range_hz", "zero_ratio_range"):
            v = getattr(self, key)
            if len(v) != 2 or not v[0] < v[1]:
                raise SpecError(f"{key} must be [low, high] with low < high, got {list(v)}", key=key)


def pd_filter(kp: float, kd_s: float, f_d_hz: float, ts_s: float) -> Zpk:
    """``G_PD(z)`` of the module doc.

    Parameters
    ----------
    kp : float
        Proportional gain [input / output unit], e.g. A/track.
    kd_s : float
        Derivative gain [input / output unit x s].
    f_d_hz : float
        Derivative filter pole [Hz].
    ts_s : float
        Sample time [s].
    """
    beta = float(np.exp(-2 * np.pi * f_d_hz * ts_s))
    kdt = kd_s / ts_s * (1 - beta)
    b0 = kp + kdt
    b1 = -(kp * beta + kdt)
    return Zpk([-b1 / b0], [beta], b0, ts_s, "G_PD")


def _feasible(m: Margins, spec: LoopSpec) -> bool:
    if m.n_crossovers == 0 or (spec.single_crossover and m.n_crossovers != 1):
        return False
    out_ok = (spec.output_sensitivity_peak_max_db is None or not np.isfinite(m.output_sensitivity_peak_db)
              or m.output_sensitivity_peak_db <= spec.output_sensitivity_peak_max_db)
    return (m.phase_margin_all_deg >= spec.phase_margin_min_deg and m.gain_margin_db >= spec.gain_margin_min_db
            and m.sensitivity_peak_db <= spec.sensitivity_peak_max_db and out_ok)


def _meets_limits(f: np.ndarray, loop: np.ndarray, inner_db: np.ndarray | None, spec: LoopSpec) -> bool:
    """``_feasible(loop_margins(f, loop, S_DOB), spec)`` without the record: the same expressions of
    :func:`~designer.synthesis.dob.margins.loop_margins` on the same arrays (so the same bits), each limit
    checked as soon as its quantity is known, the cheap ones first (``inner_db`` is ``20 log10 |S_DOB|``).
    """
    ldb = 20 * np.log10(np.abs(loop))
    ix = np.flatnonzero(np.sign(ldb[:-1]) * np.sign(ldb[1:]) < 0)
    if ix.size == 0 or (spec.single_crossover and ix.size != 1):
        return False
    s = -20 * np.log10(np.abs(1 + loop))
    if not float(s[int(np.argmax(s))]) <= spec.sensitivity_peak_max_db:
        return False
    if inner_db is not None and spec.output_sensitivity_peak_max_db is not None:
        sout = s + inner_db
        so = float(sout[int(np.argmax(sout))])
        if np.isfinite(so) and not so <= spec.output_sensitivity_peak_max_db:
            return False
    a0 = np.angle(loop[0])
    ph = np.degrees(np.unwrap(np.angle(loop)) - np.angle(loop[0]) + (a0 - 2 * np.pi if a0 > 0 else a0))
    t = ldb[ix] / (ldb[ix] - ldb[ix + 1])
    pm = 180.0 + ph[ix] + t * (ph[ix + 1] - ph[ix])
    pm = (pm + 180.0) % 360.0 - 180.0
    if not float(np.min(pm)) >= spec.phase_margin_min_deg:
        return False
    k = np.floor((ph + 180.0) / 360.0)
    ip = np.flatnonzero(k[:-1] != k[1:])
    gm = float(np.min(np.abs(0.5 * (ldb[ip] + ldb[ip + 1])))) if ip.size else float("inf")
    return gm >= spec.gain_margin_min_db


@dataclass(frozen=True, kw_only=True)
class PdDesign:
    """The chosen PD and how it was found.

    Parameters
    ----------
    pd : Zpk
        ``G_PD(z)``.
    kp : float
        Proportional gain [input/output unit].
    kd_s : float
        Derivative gain [input/output unit x s].
    derivative_filter_hz : float
        Derivative filter pole [Hz].
    crossover_hz : float
        Crossover (the maximised objective) [Hz].
    zero_ratio : float
        ``f_z / f_x``.
    margins : Margins
        Nominal loop margins.
    n_evaluated : int
        Margin evaluations requested by the search (per plant; a repeated
        request is answered from memory and still counted).
    n_feasible : int
        Grid candidates feasible on the nominal plant.
    rejected_unstable : int
        Candidates with margins met but an unstable closed loop.
    method : str
        Search description.
    """

    pd: Zpk
    kp: float
    kd_s: float
    derivative_filter_hz: float
    crossover_hz: float
    zero_ratio: float
    margins: Margins
    n_evaluated: int
    n_feasible: int
    rejected_unstable: int
    method: str


def _no_pd(label: str, spec: LoopSpec, n_cands: int, rejected: int) -> InfeasibleDesignError:
    return InfeasibleDesignError(
        f"{label}: no PD with crossover in {list(spec.crossover_range_hz)} Hz and zero ratio in "
        f"{list(spec.zero_ratio_range)} meets phase margin >= {spec.phase_margin_min_deg} deg, gain margin >= "
        f"{spec.gain_margin_min_db} dB, |S| <= {spec.sensitivity_peak_max_db} dB and output |S| <= "
        f"{spec.output_sensitivity_peak_max_db} dB with a stable closed loop "
        f"({n_cands} candidates met the margins on the nominal plant, {rejected} of them unstable); relax the "
        f"[loop] limits")


def _refine(passes, feasible, stable, rs: np.ndarray, fxs: np.ndarray, best: tuple) -> tuple:
    """Local refinement of the grid winner ``best = (f_x, r, K_p, margins)``: bisection on f_x at 9 ratios r
    (``passes(f_x, r)`` the verdict of ``feasible(f_x, r)[0]`` without the margin records)."""
    fx, r, kp, ms = best
    step_r = rs[1] / rs[0]
    step_f = fxs[1] / fxs[0]
    f_top = fxs[-1]
    for rr in r * step_r ** np.linspace(-1, 1, 9):
        rr = float(np.clip(rr, rs[0], rs[-1]))
        lo = next((v for v in (fx, fx / step_f) if passes(v, rr)), None)
        if lo is None:
            continue
        hi = min(lo * step_f, f_top)
        while hi > lo and passes(hi, rr):
            lo, hi = hi, min(hi * step_f, f_top)
        for _ in range(25 if hi > lo else 0):
            mid = np.sqrt(lo * hi)
            if passes(mid, rr):
                lo = mid
            else:
                hi = mid
        if lo > best[0]:
            ok, kp2, ms2 = feasible(lo, rr)
            if ok and stable(kp2, lo, rr):
                best = (lo, rr, kp2, ms2)
    return best


def design_pd(f_hz: ArrayLike, outers: Sequence[Callable[[np.ndarray], np.ndarray]], spec: LoopSpec, ts_s: float,
              is_stable: Callable[[Zpk], bool], label: str = "loop",
              inner_sensitivities: Sequence[Callable[[np.ndarray], np.ndarray]] | None = None,
              stability_test: str = "closed-loop poles") -> PdDesign:
    """Maximise the crossover of ``G_PD P`` under the margin limits (module doc).

    Parameters
    ----------
    f_hz : array_like
        Loop-analysis grid [Hz].
    outers : sequence of callable
        ``outer(f) -> P(f)`` for the plants whose margins are constrained
        (nominal first).
    spec : LoopSpec
        Limits and search grids.
    ts_s : float
        Sample time [s].
    is_stable : callable
        ``is_stable(pd)``: closed-loop stability of the nominal loop by its poles.
    label : str
        Name (messages).
    inner_sensitivities : sequence of callable, optional
        ``S_DOB(f)`` per plant (:func:`dob_sensitivity`), for the output-sensitivity limit.
    stability_test : str
        What ``is_stable`` checks, for the method description (default the
        closed-loop poles; the FRD design uses the Nyquist count on the data).

    Raises
    ------
    InfeasibleDesignError
        If no candidate meets the limits with a stable closed loop.
    """
    f = np.asarray(f_hz, float)
    beta = np.exp(-2 * np.pi * spec.derivative_filter_hz * ts_s)
    zi = np.exp(-2j * np.pi * f * ts_s)
    dgrid = (1 - zi) / ts_s * (1 - beta) / (1 - beta * zi)
    p_grid = [o(f) for o in outers]
    s_grid = [s(f) for s in inner_sensitivities] if inner_sensitivities else [None] * len(p_grid)
    s_db = [None if s is None else 20 * np.log10(np.abs(np.asarray(s))) for s in s_grid]
    n_eval = 0
    # Repeated requests (every zero ratio of the grid at one crossover, the grid pass then the stability pass)
    # are answered from memory; plants are evaluated lazily: a candidate fails as soon as one plant fails.
    # Where only the verdict is needed (the grid pass, the bisection) it is taken without the margin records
    # (_meets_limits: the same numbers, each limit checked as soon as its quantity is known).
    p_at: dict[float, complex] = {}
    seen: dict[tuple[float, float, int], Margins] = {}
    verdicts: dict[tuple[float, float, int], bool] = {}

    def gain_at(fx, r):
        zx = np.exp(-2j * np.pi * fx * ts_s)
        cx = 1 + (1 - zx) / ts_s * (1 - beta) / (1 - beta * zx) / (2 * np.pi * r * fx)
        if float(fx) not in p_at:
            p_at[float(fx)] = outers[0](np.array([fx]))[0]
        return 1.0 / abs(cx * p_at[float(fx)])

    def margins_of(fx, r, kp, i):
        key = (float(fx), float(r), i)
        if key not in seen:
            c = kp * (1 + dgrid / (2 * np.pi * r * fx))
            seen[key] = loop_margins(f, c * p_grid[i], s_grid[i])
        return seen[key]

    def meets(fx, r, kp, i):
        key = (float(fx), float(r), i)
        if key in seen:
            return _feasible(seen[key], spec)
        if key not in verdicts:
            c = kp * (1 + dgrid / (2 * np.pi * r * fx))
            verdicts[key] = _meets_limits(f, c * p_grid[i], s_db[i], spec)
        return verdicts[key]

    def feasible(fx, r, n_plants=None, records=True):
        # plants in turn, nominal first; the first one that fails decides (the others are not evaluated)
        nonlocal n_eval
        n = len(p_grid) if n_plants is None else n_plants
        n_eval += n  # counted per request, as the search defines it
        kp = gain_at(fx, r)
        if not records:
            return all(meets(fx, r, kp, i) for i in range(n)), kp, None
        ms = []
        for i in range(n):
            ms.append(margins_of(fx, r, kp, i))
            if not _feasible(ms[-1], spec):
                return False, kp, ms
        return True, kp, ms

    def passes(fx, r, n_plants=None):
        return feasible(fx, r, n_plants, records=False)[0]

    def make_pd(kp, fx, r):
        return pd_filter(kp, kp / (2 * np.pi * r * fx), spec.derivative_filter_hz, ts_s)

    rs = np.geomspace(*spec.zero_ratio_range, spec.zero_ratio_points)
    fxs = np.geomspace(*spec.crossover_range_hz, spec.crossover_points)
    # The grid pass on the nominal plant; the other plants only for the candidates in the order they are
    # taken (the first one feasible on every plant with a stable loop wins, as if the grid were all-plant).
    feas = np.array([[passes(fx, r, 1) for fx in fxs] for r in rs], bool).reshape(rs.size, fxs.size)
    cands = sorted(((fxs[j], rs[i], i, j) for i, j in zip(*np.nonzero(feas))), key=lambda c: (-c[0], c[1]))
    rejected = 0
    for fx, r, i, j in cands:
        ok, kp, ms = feasible(fx, r)
        if not ok:
            continue
        if is_stable(make_pd(kp, fx, r)):
            break
        rejected += 1
    else:
        raise _no_pd(label, spec, len(cands), rejected)
    best = _refine(passes, feasible, lambda kp_, fx_, r_: is_stable(make_pd(kp_, fx_, r_)), rs, fxs,
                   (fx, r, kp, ms))
    fx, r, kp, ms = best
    pd = make_pd(kp, fx, r)
    return PdDesign(pd=pd, kp=float(kp), kd_s=float(kp / (2 * np.pi * r * fx)),
                    derivative_filter_hz=spec.derivative_filter_hz, crossover_hz=float(fx), zero_ratio=float(r),
                    margins=ms[0], n_evaluated=n_eval, n_feasible=int(feas.sum()), rejected_unstable=rejected,
                    method=f"exhaustive {rs.size} x {fxs.size} grid over (zero ratio, crossover), candidates in "
                           f"decreasing crossover checked by {stability_test}, then bisection on the crossover at 9 "
                           f"zero ratios")


@dataclass(frozen=True, kw_only=True)
class CaseLoop:
    """Closed-loop check of one plant case.

    Parameters
    ----------
    case_id : str
        Case name.
    max_pole_radius : float
        Largest closed-loop pole modulus of the interconnection.
    stable : bool
        ``max_pole_radius < 1``.
    margins : Margins
        Loop margins of this case.
    small_gain_peak : float
        ``max |Q Delta|`` of this case on its grid (DOB condition, eq. 3.14/3.20).
    small_gain_f_hz : float
        Where [Hz].
    nyquist : NyquistCount or None
        FRD-only loops: the data-based count of unstable closed-loop poles
        (:func:`~designer.synthesis.dob.nyquist.nyquist_count`); ``stable`` is then
        its verdict and ``max_pole_radius`` is NaN (no model, no poles).
    """

    case_id: str
    max_pole_radius: float
    stable: bool
    margins: Margins
    small_gain_peak: float
    small_gain_f_hz: float
    nyquist: NyquistCount | None = None

    @property
    def data_based(self) -> bool:
        """True if stability comes from the Nyquist count on data, not from poles."""
        return self.nyquist is not None

    def why(self) -> str:
        """One line on a failure (empty when stable)."""
        if self.stable:
            return ""
        if self.nyquist is not None:
            return (f"{self.case_id}: Nyquist count on the measured data {self.nyquist.note()}; small-gain peak "
                    f"|Q Delta| = {self.small_gain_peak:.3g} at {self.small_gain_f_hz:.0f} Hz; loop phase margin "
                    f"{self.margins.phase_margin_deg:.1f} deg, gain margin {self.margins.gain_margin_db:.1f} dB")
        # the small-gain peak does not locate an unstable pole (a case with the same peak can be stable):
        # designer.analysis.instability names the pole and the mode; here only what this record holds
        sg = (f"small-gain peak |Q Delta| = {self.small_gain_peak:.3g} at {self.small_gain_f_hz:.0f} Hz (above 1: "
              f"the small-gain condition does not certify this case)" if self.small_gain_peak >= 1 else
              f"|Q Delta| stays below 1 (peak {self.small_gain_peak:.3g}), so the outer PD loop is the cause")
        return (f"{self.case_id}: closed-loop pole radius {self.max_pole_radius:.7f} >= 1; {sg}; loop phase margin "
                f"{self.margins.phase_margin_deg:.1f} deg, gain margin {self.margins.gain_margin_db:.1f} dB")


@dataclass(frozen=True, kw_only=True)
class LoopCheck:
    """Closed-loop verification over a plant set.

    Parameters
    ----------
    label : str
        Controller name.
    cases : tuple of CaseLoop
        One record per plant (nominal first).
    """

    label: str
    cases: tuple[CaseLoop, ...] = field(default=())

    @property
    def n_stable(self) -> int:
        """Stable cases."""
        return sum(c.stable for c in self.cases)

    @property
    def n_total(self) -> int:
        """Cases checked."""
        return len(self.cases)

    @property
    def unstable(self) -> tuple[CaseLoop, ...]:
        """The failing cases."""
        return tuple(c for c in self.cases if not c.stable)


def check_loop(controller: DobController, plants: Sequence[tuple[str, DiscretePlant]], label: str,
               loop_spec: LoopSpec, dob_spec: DobSpec,
               responses: Sequence[Callable[[np.ndarray], np.ndarray]] | None = None) -> LoopCheck:
    """Poles of ``closed_loop(plant, controller)`` and the margins, for every plant.

    Parameters
    ----------
    controller : DobController
        The controller (``.ss()`` with inputs ``r, m``).
    plants : sequence of (str, DiscretePlant)
        ``(case_id, plant)``.
    label : str
        Name.
    loop_spec : LoopSpec
        Grid size of the margins.
    dob_spec : DobSpec
        Grid sizes of the small-gain check.
    responses : sequence of callable, optional
        ``responses[i](f_hz)``: response of ``plants[i]`` (e.g. a
        :class:`~designer.lti.frequency.CachedResponse` shared with the
        design); default a fresh :class:`~designer.lti.frequency.SchurResponse`.
    """
    ts = controller.ts_s
    nyq = 0.5 / ts
    k_ss = controller.ss()
    gs = to_zpk(controller.shaping) if controller.shaping is not None else None
    notch = controller.notch
    out = []
    for i, (cid, p) in enumerate(plants):
        cl = closed_loop(p.ss, k_ss)
        rad = cl.max_pole_radius()
        poles = p.ss.poles()
        if gs is not None:
            poles = np.concatenate([poles, gs.poles])
        f = resonance_grid(1.0, nyq * (1 - 1e-5), loop_spec.grid_points, poles, ts, dob_spec.resonance_points)
        gp = (responses[i] if responses is not None else SchurResponse(p.ss))(f)
        pside, s_dob, gb = dob_loop(f, gp, controller.q, controller.nominal, gs, notch)
        m = loop_margins(f, controller.pd.freqresp(f) * pside, s_dob)
        sg = np.abs(controller.q.freqresp(f) * (gb / controller.nominal.freqresp(f) - 1))
        k = int(np.argmax(sg))
        out.append(CaseLoop(case_id=cid, max_pole_radius=float(rad), stable=bool(rad < 1.0), margins=m,
                            small_gain_peak=float(sg[k]), small_gain_f_hz=float(f[k])))
    return LoopCheck(label=label, cases=tuple(out))
