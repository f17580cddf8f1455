"""The deployed loop as a servo engineer reads it: Nyquist per plant case, the gang of four, plant-side margins.

Every plant case is evaluated on the grid its loop check used
(:func:`~designer.synthesis.dob.pd.check_loop`: the log grid plus points at
each resonance), so the figures and the loop tables show the same loop. Two
break points are drawn:

- at the PD output, ``L = G_PD P`` with ``P`` the plant seen through the DOB
  (:func:`~designer.synthesis.dob.margins.outer_plant`): the loop of the
  margins in the loop tables;
- at the plant input or output (one loop for a SISO plant): with the
  controller written ``i = A r - B m`` and the shaping filter ahead of the
  plant, ``L_p = G_s B G_p`` and ``1/(1 + L_p) = S S_DOB``
  (:func:`~designer.synthesis.dob.margins.dob_sensitivity`). The gang of four
  of that loop: ``S_o = S S_DOB``, ``T_o = 1 - S_o``, ``P S_o = G_p S_o`` and
  ``C S_o = T_o / G_p`` (``C = G_s B``, from position to coil current).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.lti._common import frozen_array
from designer.lti.convert import to_zpk
from designer.lti.frequency import SchurResponse, resonance_grid
from designer.plants.spec import PlantModel
from designer.report.blocks import Figure
from designer.report.figures import decimate, figure, to_block
from designer.synthesis.dob.margins import dob_loop
from designer.synthesis.dob.pd import LoopCheck, LoopSpec
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.dob.result import DobDesign

__all__ = ["CaseResponse", "PlantSideMargins", "case_responses", "plant_side_margins", "fig_nyquist",
           "fig_gang_of_four"]


@dataclass(frozen=True, kw_only=True)
class CaseResponse:
    """The deployed loop of one plant case on its loop-check grid.

    Parameters
    ----------
    case_id : str
        Plant case.
    stable : bool
        The loop check's verdict (closed-loop poles).
    f_hz : ndarray
        Frequencies [Hz].
    gp : ndarray of complex
        Plant ``G_p`` [output unit per input unit].
    loop_pd : ndarray of complex
        ``L = G_PD P``, broken at the PD output.
    s_out : ndarray of complex
        ``S S_DOB``, the sensitivity at the plant output (and input).
    """

    case_id: str
    stable: bool
    f_hz: np.ndarray
    gp: np.ndarray
    loop_pd: np.ndarray
    s_out: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "f_hz", frozen_array(self.f_hz))
        for k in ("gp", "loop_pd", "s_out"):
            object.__setattr__(self, k, frozen_array(getattr(self, k), dtype=complex))

    @property
    def loop_plant(self) -> np.ndarray:
        """``L_p = 1/(S S_DOB) - 1``, the loop broken at the plant input or output."""
        return 1.0 / self.s_out - 1.0


def _deployed_check(d: DobDesign) -> LoopCheck:
    return d.joint.loop if d.joint is not None else d.loop_shaped


#: The last evaluation, kept for the next call with the same records (the summary keys and the figures of
#: one stage ask for the same responses).
_LAST: list = []


def case_responses(d: DobDesign, plant: PlantModel, lspec: LoopSpec, dspec: DobSpec) -> list[CaseResponse]:
    """The deployed controller's loop on every plant case (empty for an FRD-only plant).

    Parameters
    ----------
    d : DobDesign
        The design (``d.shaped`` is the deployed controller).
    plant : PlantModel
        The plant and its cases.
    lspec : LoopSpec
        Grid of the loop check.
    dspec : DobSpec
        Resonance points of the grid.
    """
    if not plant.has_model:
        return []
    key = (d, plant, lspec.grid_points, dspec.resonance_points)
    if _LAST and all(a is b for a, b in zip(_LAST[0][:2], key[:2])) and _LAST[0][2:] == key[2:]:
        return list(_LAST[1])
    out = _evaluate(d, plant, lspec, dspec)
    _LAST[:] = [key, tuple(out)]
    return out


def _evaluate(d: DobDesign, plant: PlantModel, lspec: LoopSpec, dspec: DobSpec) -> list[CaseResponse]:
    c = d.shaped
    ts = plant.ts_s
    gs = to_zpk(c.shaping) if c.shaping is not None else None
    verdict = {k.case_id: k.stable for k in _deployed_check(d).cases}
    out = []
    for cid, p in plant.case_models():
        poles = p.ss.poles()
        if gs is not None:
            poles = np.concatenate([poles, gs.poles])
        f = resonance_grid(1.0, 0.5 / ts * (1 - 1e-5), lspec.grid_points, poles, ts, dspec.resonance_points)
        gp = SchurResponse(p.ss)(f)
        pside, s_dob, _ = dob_loop(f, gp, c.q, c.nominal, gs, c.notch)
        lpd = c.pd.freqresp(f) * pside
        out.append(CaseResponse(case_id=cid, stable=verdict.get(cid, True), f_hz=f, gp=gp, loop_pd=lpd,
                                s_out=s_dob / (1.0 + lpd)))
    return out


@dataclass(frozen=True, kw_only=True)
class PlantSideMargins:
    """Margins of the loop broken at the plant input or output.

    With the DOB in the loop, ``L_p`` keeps a low-frequency integrator and its phase is not the textbook
    ``-180 deg`` plus lead, so the margins are taken as distances from -1: the phase distance of ``L_p`` from
    -180 deg at every gain crossover, the gain distance from 0 dB at every -180 deg crossing.

    Parameters
    ----------
    phase_margin_deg : float
        Smallest ``180 - |angle L_p|`` over the gain crossovers [deg] (NaN if none).
    gain_margin_db : float
        Smallest ``|20 log10 |L_p||`` over the -180 deg crossings [dB] (inf if none).
    sensitivity_peak_db : float
        ``max 20 log10 |S S_DOB|`` [dB].
    sensitivity_peak_f_hz : float
        Where [Hz].
    """

    phase_margin_deg: float
    gain_margin_db: float
    sensitivity_peak_db: float
    sensitivity_peak_f_hz: float


def _plant_side(c: CaseResponse) -> PlantSideMargins:
    L, f = c.loop_plant, c.f_hz
    ldb = 20 * np.log10(np.abs(L))
    ix = np.flatnonzero(np.sign(ldb[:-1]) * np.sign(ldb[1:]) < 0)
    pm = [180.0 - abs(np.degrees(np.angle(L[i] + (L[i + 1] - L[i]) * ldb[i] / (ldb[i] - ldb[i + 1])))) for i in ix]
    neg = np.flatnonzero((np.sign(L.imag[:-1]) != np.sign(L.imag[1:])) & (L.real[:-1] < 0) & (L.real[1:] < 0))
    gm = [abs(0.5 * (ldb[i] + ldb[i + 1])) for i in neg]
    sdb = 20 * np.log10(np.abs(c.s_out))
    k = int(np.argmax(sdb))
    return PlantSideMargins(phase_margin_deg=float(min(pm)) if pm else float("nan"),
                            gain_margin_db=float(min(gm)) if gm else float("inf"),
                            sensitivity_peak_db=float(sdb[k]), sensitivity_peak_f_hz=float(f[k]))


def plant_side_margins(cases: list[CaseResponse]) -> list[PlantSideMargins]:
    """Margins of the loop broken at the plant input or output, per case (:class:`PlantSideMargins`).

    Parameters
    ----------
    cases : list of CaseResponse
        From :func:`case_responses`.
    """
    return [_plant_side(c) for c in cases]


def _unstable_style(i: int) -> dict:
    return {"color": ("tab:red", "tab:purple", "tab:orange", "tab:brown")[i % 4], "lw": 1.4,
            "ls": ("-", "--", ":", "-.")[(i // 4) % 4]}


def fig_nyquist(cases: list[CaseResponse], lspec: LoopSpec) -> Figure:
    """Nyquist plot of ``L = G_PD P`` per case around -1, the unstable cases marked.

    Parameters
    ----------
    cases : list of CaseResponse
        From :func:`case_responses`.
    lspec : LoopSpec
        The ``[loop]`` limits (the |S| limit circle).
    """
    fig, ax = figure(1, 2, width_in=9.0, height_in=4.4)
    s_max = 10 ** (lspec.sensitivity_peak_max_db / 20)
    th = np.linspace(0, 2 * np.pi, 361)
    n_bad = 0
    for a, half in zip(ax[0], (3.0, 1.2)):
        for c in cases:
            f, L = decimate(c.f_hz, c.loop_pd, n_bins=400, log=True)
            L = L[np.abs(L) < 50 * half]  # the low-frequency branch leaves the view
            if c.stable:
                a.plot(L.real, L.imag, color="0.55", lw=0.6, alpha=0.8)
                a.plot(L.real, -L.imag, color="0.75", lw=0.4, alpha=0.6)
        for c in cases:
            if not c.stable:
                st = _unstable_style(n_bad)
                n_bad += 1
                f, L = decimate(c.f_hz, c.loop_pd, n_bins=400, log=True)
                L = L[np.abs(L) < 50 * half]
                a.plot(L.real, L.imag, label=f"{c.case_id}: unstable" if half == 3.0 else None, **st)
        a.plot(-1 + np.cos(th) / s_max, np.sin(th) / s_max, "k--", lw=0.8,
               label=f"|S| = {lspec.sensitivity_peak_max_db:g} dB limit" if half == 3.0 else None)
        a.plot(np.cos(th), np.sin(th), color="tab:blue", lw=0.6, ls=":",
               label="|L| = 1" if half == 3.0 else None)
        a.plot([-1], [0], "k+", ms=10, mew=1.5)
        a.set_xlim(-1 - half, -1 + half)
        a.set_ylim(-half, half)
        a.set_aspect("equal")
        a.set_xlabel("Re L")
        a.set_ylabel("Im L")
    n_bad = sum(not c.stable for c in cases)
    ax[0, 0].plot([], [], color="0.55", lw=0.6, label=f"{len(cases) - n_bad} stable cases (grey; light: f < 0)")
    ax[0, 0].legend(fontsize=7, loc="upper left")
    ax[0, 0].set_title("around -1", fontsize=9)
    ax[0, 1].set_title("close to -1", fontsize=9)
    bad = [c.case_id for c in cases if not c.stable]
    return to_block(fig, "dob_nyquist", "Nyquist plot of the deployed loop L = G_PD P (broken at the PD output, the "
                    f"loop of the margin tables) on each of the {len(cases)} plant cases, positive frequencies "
                    "(negative ones lighter); dashed: the circle |1 + L| = 1/S_max of the |S| limit. "
                    + (f"Unstable cases (closed-loop poles, the loop check): {', '.join(bad)}." if bad else
                       "Every case is stable (closed-loop poles, the loop check)."))


def fig_gang_of_four(cases: list[CaseResponse], lspec: LoopSpec, unit: tuple[str, str]) -> Figure:
    """``|S_o|``, ``|T_o|``, ``|P S_o|``, ``|C S_o|`` at the plant output for every case, with the limits.

    Parameters
    ----------
    cases : list of CaseResponse
        From :func:`case_responses` (the first is the nominal plant).
    lspec : LoopSpec
        The ``[loop]`` limits.
    unit : tuple of str
        ``(input unit, output unit)`` of the plant.
    """
    iu, ou = unit
    fig, ax = figure(2, 2, width_in=9.0, height_in=6.0, sharex=True)
    panels = (("S_o = S S_DOB", lambda c: c.s_out, "[dB]"), ("T_o = 1 - S_o", lambda c: 1 - c.s_out, "[dB]"),
              ("P S_o", lambda c: c.gp * c.s_out, f"[dB {ou}/{iu}]"),
              ("C S_o", lambda c: (1 - c.s_out) / c.gp, f"[dB {iu}/{ou}]"))
    for a, (name, fn, u) in zip(ax.ravel(), panels):
        order = [*range(1, len(cases)), 0]  # the nominal plant drawn last, on top
        for k in order:
            c = cases[k]
            f, h = decimate(c.f_hz, fn(c), n_bins=300 if k == 0 or not c.stable else 120, log=True)
            kw = ({"color": "tab:red", "lw": 1.2} if not c.stable else
                  {"color": "k", "lw": 1.2} if k == 0 else {"color": "0.6", "lw": 0.5})
            a.semilogx(f, 20 * np.log10(np.abs(h)), **kw)
        a.set_ylabel(f"|{name}| {u}")
        a.set_title(name, fontsize=9)
    ax[0, 0].axhline(lspec.sensitivity_peak_max_db, color="k", ls="--", lw=0.8,
                     label=f"|S| limit of the PD loop, {lspec.sensitivity_peak_max_db:g} dB")
    if lspec.output_sensitivity_peak_max_db is not None:
        ax[0, 0].axhline(lspec.output_sensitivity_peak_max_db, color="tab:blue", ls="--", lw=0.8,
                         label=f"|S S_DOB| limit {lspec.output_sensitivity_peak_max_db:g} dB")
    ax[0, 0].plot([], [], color="k", lw=1.2, label=f"nominal ({cases[0].case_id})")
    ax[0, 0].plot([], [], color="0.6", lw=0.5, label="other stable cases")
    if any(not c.stable for c in cases):
        ax[0, 0].plot([], [], color="tab:red", lw=1.2, label="unstable cases")
    ax[0, 0].legend(fontsize=7)
    for a in ax[1]:
        a.set_xlabel("frequency [Hz]")
    return to_block(fig, "dob_gang_of_four", "Gang of four of the deployed loop at the plant output (equal to the "
                    "plant input for this SISO loop): sensitivity S_o = 1/(1 + G_s B G_p) = S S_DOB (output "
                    "disturbance to position), complementary sensitivity T_o (sensor noise to position), P S_o (force "
                    "disturbance to position) and C S_o (sensor noise to coil current, C = G_s B), on every plant case; "
                    "black: the nominal plant; dashed: the [loop] limits.")
