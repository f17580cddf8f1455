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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from designer.lti._common import frozen_array
from designer.lti.convert import to_zpk
from designer.lti.frequency import SchurResponse, resonance_grid
from designer.plants.modal import DiscretePlant
from designer.plants.spec import PlantModel
from designer.report.blocks import Figure
from designer.report.figures import decimate, figure, to_block
from designer.synthesis.dob.controller import DobController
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


#: The last evaluations (deployed, replica), kept for the next call with the same records (the summary keys and the figures of
#: one stage ask for the same responses).
_LAST: list = []


def case_responses(d: DobDesign, plant: PlantModel, lspec: LoopSpec, dspec: DobSpec,
                   which: str = "deployed") -> list[CaseResponse]:
    """The deployed (or the replica's) loop on every plant case (empty for an FRD-only plant).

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
    which : {"deployed", "replica"}
        The deployed controller (``d.shaped``, its loop check) or the report's replica beside it
        (``d.replica`` and ``d.loop_shaped``; empty when the replica is the deployed design).
    """
    if not plant.has_model or (which == "replica" and (d.joint is None or d.replica is None)):
        return []
    key = (d, plant, lspec.grid_points, dspec.resonance_points, which)
    for k, v in _LAST:
        if all(a is b for a, b in zip(k[:2], key[:2])) and k[2:] == key[2:]:
            return list(v)
    cases = d.cases or tuple(plant.case_models())  # the discretised cases the design verified
    if which == "replica":
        out = _evaluate(d.replica, d.loop_shaped, cases, plant.ts_s, lspec, dspec)
    else:
        out = _evaluate(d.shaped, _deployed_check(d), cases, plant.ts_s, lspec, dspec)
    _LAST[:] = [*(e for e in _LAST if e[0][0] is d), (key, tuple(out))][-2:]
    return out


def _evaluate(c: DobController, check: LoopCheck, cases: Sequence[tuple[str, DiscretePlant]], ts: float,
              lspec: LoopSpec, dspec: DobSpec) -> list[CaseResponse]:
    gs = to_zpk(c.shaping) if c.shaping is not None else None
    verdict = {k.case_id: k.stable for k in check.cases}
    out = []
    for cid, p in cases:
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


def _in_view(c: CaseResponse, centre: complex, half: float, n_bins: int) -> np.ndarray:
    """The loop thinned for drawing, NaN outside a box around the view (so the line breaks there)."""
    _, L = decimate(c.f_hz, c.loop_pd, n_bins=n_bins, log=True)
    return np.where(np.abs(L - centre) < 3.0 * half, L, np.nan + 0j)


#: The two views: around -1 (the margins) and around the origin (the resonance loops).
_VIEWS = ((-1.0 + 0j, 3.0, "around -1"), (0j, 0.6, "around the origin: the resonance loops"))


def fig_nyquist(cases: list[CaseResponse], lspec: LoopSpec, which: str = "deployed") -> Figure:
    """Nyquist plot of ``L = G_PD P`` per case around -1 and around the origin, the unstable cases marked.

    Parameters
    ----------
    cases : list of CaseResponse
        From :func:`case_responses`.
    lspec : LoopSpec
        The ``[loop]`` limits (the |S| limit circle).
    which : {"deployed", "replica"}
        Whose loop (names the file and the caption).
    """
    fig, ax = figure(1, 2, width_in=9.0, height_in=4.4)
    s_max = 10 ** (lspec.sensitivity_peak_max_db / 20)
    th = np.linspace(0, 2 * np.pi, 361)
    for a, (centre, half, title) in zip(ax[0], _VIEWS):
        first = a is ax[0, 0]
        for c in cases:
            if c.stable:
                L = _in_view(c, centre, half, 150)
                a.plot(L.real, L.imag, color="0.55", lw=0.6, alpha=0.8)
                a.plot(L.real, -L.imag, color="0.75", lw=0.4, alpha=0.6)
        for k, c in enumerate(c for c in cases if not c.stable):
            L = _in_view(c, centre, half, 400)
            a.plot(L.real, L.imag, label=f"{c.case_id}: unstable" if first else None, **_unstable_style(k))
        a.plot(-1 + np.cos(th) / s_max, np.sin(th) / s_max, "k--", lw=0.8,
               label=f"|S| = {lspec.sensitivity_peak_max_db:g} dB limit" if first else None)
        a.plot(np.cos(th), np.sin(th), color="tab:blue", lw=0.6, ls=":", label="|L| = 1" if first else None)
        a.plot([-1], [0], "k+", ms=10, mew=1.5)
        a.set_xlim(centre.real - half, centre.real + half)
        a.set_ylim(centre.imag - half, centre.imag + half)
        a.set_aspect("equal")
        a.set_xlabel("Re L")
        a.set_ylabel("Im L")
        a.set_title(title, fontsize=9)
    n_bad = sum(not c.stable for c in cases)
    ax[0, 0].plot([], [], color="0.55", lw=0.6, label=f"{len(cases) - n_bad} stable cases (grey; light: f < 0)")
    ax[0, 0].legend(fontsize=7, loc="upper left")
    bad = [c.case_id for c in cases if not c.stable]
    name, who = ("dob_nyquist", "the deployed loop") if which == "deployed" else \
        ("dob_nyquist_replica", "the report's replica (shown beside the deployed design)")
    return to_block(fig, name, f"Nyquist plot of {who}, L = G_PD P (broken at the PD output, the "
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
            f, h = decimate(c.f_hz, fn(c), n_bins=300 if k == 0 or not c.stable else 50, log=True)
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
