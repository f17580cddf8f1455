"""Figures of the ``dob`` report section (report Fig. 3.8, 3.10, 3.11, 3.12 and the loop margins).

Reports only read results: every figure is drawn from the design record and
the plant responses; nothing is solved again.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from designer.lti.convert import to_zpk
from designer.lti.frequency import resonance_grid, ss_freqresp
from designer.plants.spec import PlantModel
from designer.report.blocks import Figure
from designer.report.figures import bode_axes, figure, to_block
from designer.synthesis.dob.controller import q_filter
from designer.synthesis.dob.margins import Margins, outer_plant
from designer.synthesis.dob.notch import Notch, shaping_filter
from designer.synthesis.dob.pd import LoopSpec
from designer.synthesis.dob.q_cutoff import DobSpec
from designer.synthesis.dob.result import DobDesign, SmallGainData
from designer.synthesis.dob.shaping import frd_grid

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn
    from matplotlib.axes import Axes

__all__ = ["fig_shaping", "fig_filter", "fig_q", "fig_loop"]


def _phase_deg(h: np.ndarray, centre_deg: float = -180.0) -> np.ndarray:
    """Unwrapped phase [deg], the first point within 180 deg of ``centre_deg`` (-180: as ``loop_margins``)."""
    ph = np.degrees(np.unwrap(np.angle(h)))
    return ph - 360.0 * np.round((ph[0] - centre_deg) / 360.0)


def _plant_on_grid(plant: PlantModel, ts: float, f_lo: float, n_log: int, extra_poles: ArrayLike = (),
                   per_pole: int = 25) -> tuple[np.ndarray, np.ndarray, str]:
    """``(f, G_p(f), label)``: the model on a resonance grid, or FRD data on its measured points."""
    nyq = 0.5 / ts
    if not plant.has_model:
        f = frd_grid(plant.frd, f_lo, nyq, ts)
        return f, plant.discrete_freqresp(f), "plant G_p (measured FRD)"
    poles = plant.discrete.ss.poles()
    if len(extra_poles):
        poles = np.concatenate([poles, extra_poles])
    f = resonance_grid(f_lo, nyq * (1 - 1e-5), n_log, poles, ts, per_pole)
    return f, ss_freqresp(plant.discrete.ss, f), "plant G_p"


def fig_shaping(d: DobDesign, plant: PlantModel, ts: float) -> Figure:
    """Plant, nominal model, shaped plant and the initial-guess shaping (report Fig. 3.10).

    Parameters
    ----------
    d : DobDesign
        The design record.
    plant : PlantModel
        The plant.
    ts : float
        Sample time [s].
    """
    f, gp, gp_label = _plant_on_grid(plant, ts, 100.0, 1500)
    gs = d.shaping.gs.freqresp(f)
    g0 = shaping_filter(tuple(Notch(n.f_hz, n.zeta, max(d.shaping.fit.x_init, n.zeta)) for n in d.shaping.notches),
                        ts)[1].freqresp(f)
    gn = d.shaped.nominal.freqresp(f)
    fig, am, ap = bode_axes(5.4)
    for h, lab, sty in ((gp, gp_label, "-"), (gn, "nominal G_n", ":"), (gp * gs, "optimally shaped G_s G_p", "-"),
                        (gp * g0, f"initial guess (x = {d.shaping.fit.x_init:g})", "--")):
        am.plot(f, 20 * np.log10(np.abs(h)), sty, lw=1, label=lab)
    band = d.shaping.f_hz
    am.axvspan(band[0], band[-1], color="tab:gray", alpha=0.08)
    am.legend(fontsize=8)
    ap.plot(f, _phase_deg(gp * gs), lw=1, label="G_s G_p")
    ap.plot(f, _phase_deg(gn), ":", lw=1, label=f"z^-{d.delay.delay_added} x ZOH double integrator")
    ap.axvline(d.delay.band_hz[1], color="k", lw=0.6, ls="--")
    ap.set_ylim(-900, 0)
    ap.legend(fontsize=8)
    return to_block(fig, "dob_shaping_fit", "Plant, nominal model, optimally shaped plant and plant with the initial "
                    "shaping filter (report Fig. 3.10; shaded: fitting band of eq. 3.25). Phase: the shaped plant "
                    "against the delay-matched nominal model (eq. 3.27; dashed line: band edge of the matching).")


def fig_filter(d: DobDesign, ts: float) -> Figure:
    """Frequency response of the optimal shaping filter (report Fig. 3.11).

    Parameters
    ----------
    d : DobDesign
        The design record.
    ts : float
        Sample time [s].
    """
    # log grid plus points across every lightly damped zero of G_s (the mode dampings zeta_i)
    f = resonance_grid(100.0, 0.5 / ts * (1 - 1e-5), 800, d.shaping.gs.zeros, ts, 25)
    fig, am, ap = bode_axes()
    for h, lab, sty in ((d.shaping.gs_continuous.freqresp(f), "G_s(s)", "--"), (d.shaping.gs.freqresp(f),
                                                                                  "G_s(z), matched", "-")):
        am.plot(f, 20 * np.log10(np.abs(h)), sty, lw=1, label=lab)
        ap.plot(f, _phase_deg(h, 0.0), sty, lw=1)
    am.legend(fontsize=8)
    return to_block(fig, "dob_shaping_filter", "Optimal shaping filter (report Fig. 3.11): notches at "
                    + ", ".join(f"{n.f_hz:g} Hz (x = {n.x:.3f})" for n in d.shaping.notches) + ".")


def _log_bins(f: np.ndarray, f_lo: float, f_hi: float, n_bins: int) -> np.ndarray:
    """Index of the log-frequency bin of every point (-1 outside ``[f_lo, f_hi]``)."""
    k = np.floor(np.log(np.asarray(f) / f_lo) / np.log(f_hi / f_lo) * n_bins).astype(int)
    k[(np.asarray(f) < f_lo) | (np.asarray(f) > f_hi)] = -1
    return np.minimum(k, n_bins - 1)


def _bin_extremes(f: np.ndarray, y: np.ndarray, f_lo: float, f_hi: float, n_bins: int, keep_max: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Points to draw: per log-frequency bin the minimum of ``y`` (and the maximum), in frequency order.

    Every drawn point is a computed point; a peak of ``|Delta|`` (minimum of ``1/|Delta|``) is never
    dropped, so the plotted bound is the computed one at the resolution of the figure.
    """
    f, y = np.asarray(f), np.asarray(y)
    k = _log_bins(f, f_lo, f_hi, n_bins)
    ok = k >= 0
    f, y, k = f[ok], y[ok], k[ok]
    pick = []
    for sel_y in ((y, -y) if keep_max else (y,)):
        order = np.lexsort((sel_y, k))  # by bin, then by y ascending
        first = np.ones(order.size, bool)
        first[1:] = k[order][1:] != k[order][:-1]
        pick.append(order[first])
    idx = np.unique(np.concatenate(pick))
    idx = idx[np.argsort(f[idx], kind="stable")]
    return f[idx], y[idx]


def fig_q(d: DobDesign, plant: PlantModel, ts: float, dob_spec: DobSpec, parts_standard: SmallGainData,
          parts_shaped: SmallGainData, n_bins: int = 2400) -> Figure:
    """Fig. 3.8 / 3.12 analogue drawn from the verification data of the Q-cutoff designs (no new evaluation).

    ``parts_*`` are ``((f_hz, |Delta|), ...)`` per plant, nominal first, on each plant's verification grid
    (10x denser than the design grid, every resonance resolved). The plant-set line is the smallest
    ``1/|Delta|`` over all plants in each of ``n_bins`` log-frequency bins.

    Parameters
    ----------
    d : DobDesign
        The design record.
    plant : PlantModel
        The plant.
    ts : float
        Sample time [s].
    dob_spec : DobSpec
        DOB options (the margin line).
    parts_standard, parts_shaped : tuple
        Verification data of the standard and shaped designs (see above).
    n_bins : int
        Log-frequency bins of the plant-set envelope.
    """
    nyq = 0.5 / ts
    f_lo, f_hi = 10.0, nyq
    fq = np.geomspace(f_lo, nyq * (1 - 1e-5), 1200)
    fig, ax = figure(1, 2, width_in=10.0, height_in=4.2, sharey=True)
    panels = ((ax[0, 0], parts_standard, d.q_standard, d.q_standard_robust, "standard DOB (Fig. 3.8)"),
              (ax[0, 1], parts_shaped, d.q_shaped, d.q_robust, "shaped DOB (Fig. 3.12)"))
    frd = d.basis == "frd"
    for a, parts, qn, qr, title in panels:
        with np.errstate(divide="ignore"):
            f0, y0 = _bin_extremes(parts[0][0], 20 * np.log10(1 / parts[0][1]), f_lo, f_hi, n_bins)
        a.semilogx(f0, y0, lw=0.9, color="tab:blue", label="1/|Delta| measured FRD" if frd else "1/|Delta| nominal")
        if len(parts) > 1:
            fa = np.concatenate([p[0] for p in parts])
            with np.errstate(divide="ignore"):
                ya = 20 * np.log10(1 / np.concatenate([p[1] for p in parts]))
            f1, y1 = _bin_extremes(fa, ya, f_lo, f_hi, n_bins, keep_max=False)
            a.semilogx(f1, y1, lw=0.7, color="tab:cyan", label=f"min over {len(parts)} plants of 1/|Delta|")
        a.semilogx(fq, 20 * np.log10(np.abs(q_filter(qn.f_c_hz, ts, dob_spec.q_family).freqresp(fq))), lw=1.4,
                   color="tab:red", label=f"|Q|, f_c = {qn.f_c_hz:.0f} Hz (nominal)")
        if qr is not None:
            a.semilogx(fq, 20 * np.log10(np.abs(q_filter(qr.f_c_hz, ts, dob_spec.q_family).freqresp(fq))), "--",
                       lw=1.2, color="tab:orange", label=f"|Q|, f_c = {qr.f_c_hz:.0f} Hz (robust)")
        a.set_xlim(f_lo, nyq)
        a.set_ylim(-80, 40)
        a.set_title(title, fontsize=9)
        a.set_xlabel("frequency [Hz]")
        a.legend(fontsize=7, loc="lower left")
    ax[0, 0].set_ylabel("magnitude [dB]")
    grids = "the measured FRD points" if frd else "the verification grids of the designs"
    return to_block(fig, "dob_q_bounds", f"Small-gain condition |Q| < 1/|Delta| (eq. 3.15, 3.20) for the standard "
                    f"DOB (left, report Fig. 3.8: 320 Hz) and the shaped DOB (right, Fig. 3.12: 2000 Hz); each Q is "
                    f"the largest meeting |Q Delta| <= {1 - dob_spec.margin:g} on the grid. 1/|Delta| is drawn from "
                    f"{grids} (lowest and highest value per "
                    f"{100 * np.expm1(np.log(f_hi / f_lo) / n_bins):.2g} % frequency bin).")


def _mark_margins(ax_mag: Axes, ax_ph: Axes, m: Margins, col: str) -> None:
    """The phase margin at the crossover and the gain margin at the -180 deg crossing, drawn as thick bars."""
    if np.isfinite(m.crossover_hz) and np.isfinite(m.phase_margin_deg):
        ax_mag.plot([m.crossover_hz], [0.0], "o", color=col, ms=4)
        ax_ph.plot([m.crossover_hz] * 2, [-180.0, -180.0 + m.phase_margin_deg], color=col, lw=3.0,
                   solid_capstyle="butt")
        ax_ph.text(m.crossover_hz * 1.08, -180.0 + 0.5 * m.phase_margin_deg, f"PM {m.phase_margin_deg:.1f} deg",
                   color=col, fontsize=7, va="center")
    if np.isfinite(m.gain_margin_db) and np.isfinite(m.gain_margin_f_hz):
        ax_mag.plot([m.gain_margin_f_hz] * 2, [0.0, -m.gain_margin_db], color=col, lw=3.0, solid_capstyle="butt")
        ax_mag.text(m.gain_margin_f_hz * 1.08, -0.5 * m.gain_margin_db, f"GM {m.gain_margin_db:.1f} dB",
                    color=col, fontsize=7, va="center")
        ax_ph.plot([m.gain_margin_f_hz], [-180.0], "o", color=col, ms=4)


def fig_loop(d: DobDesign, plant: PlantModel, ts: float, loop_spec: LoopSpec, dob_spec: DobSpec) -> Figure:
    """Loop gain, phase and sensitivity of both controllers on the nominal plant.

    Parameters
    ----------
    d : DobDesign
        The design record.
    plant : PlantModel
        The plant.
    ts : float
        Sample time [s].
    loop_spec : LoopSpec
        PD-loop limits (drawn as reference lines).
    dob_spec : DobSpec
        DOB options (grid density).
    """
    f, gp, _ = _plant_on_grid(plant, ts, 10.0, 2000, d.shaping.gs.poles, 15)
    fig, ax = figure(3, 1, height_in=7.0, sharex=True)
    for c, col in ((d.shaped, "tab:red"), (d.standard, "tab:blue")):
        gs = to_zpk(c.shaping) if c.shaping is not None else None
        L = c.pd.freqresp(f) * outer_plant(f, gp, c.q, c.nominal, gs, c.notch)
        check = (d.joint.loop if d.joint is not None else d.loop_shaped) if c is d.shaped else d.loop_standard
        m = check.cases[0].margins
        ax[0, 0].semilogx(f, 20 * np.log10(np.abs(L)), lw=1, color=col,
                          label=f"{c.label}: crossover {m.crossover_hz:.0f} Hz, PM {m.phase_margin_deg:.1f} deg, "
                                f"GM {m.gain_margin_db:.1f} dB")
        ph = _phase_deg(L)
        ax[1, 0].semilogx(f, ph, lw=1, color=col)
        ax[2, 0].semilogx(f, -20 * np.log10(np.abs(1 + L)), lw=1, color=col)
        _mark_margins(ax[0, 0], ax[1, 0], m, col)
    ax[0, 0].axhline(0, color="k", lw=0.6)
    ax[1, 0].axhline(-180, color="k", lw=0.6)
    ax[1, 0].set_ylim(-540, 0)
    ax[2, 0].axhline(loop_spec.sensitivity_peak_max_db, color="k", lw=0.6, ls="--")
    ax[0, 0].set_ylabel("|L| [dB]")
    ax[1, 0].set_ylabel("phase L [deg]")
    ax[2, 0].set_ylabel("|S| [dB]")
    ax[2, 0].set_xlabel("frequency [Hz]")
    ax[0, 0].legend(fontsize=8)
    return to_block(fig, "dob_loop", "Loop gain L = G_PD P of the full loop (plant, shaping filter or notches, DOB, "
                    "PD; Fig. 3.16) and sensitivity 1/(1 + L), " + ("nominal plant" if plant.has_model else
                                                                   "measured FRD points") +
                    "; thick bars: the phase margin at the crossover and the gain margin at the -180 deg crossing "
                    "(the margins of the loop tables, the nominal plant's); dashed: the |S| limit.")
