"""Report section of the ZPET feedforward and the single-spiral study (report 3.4-3.5, Fig. 3.18-3.28).

Reads the ZPET designs of both DOB loops and a :class:`~designer.simulation.spiral.SpiralStudy`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import scipy.signal as sig

from designer.lti.statespace import StateSpace
from designer.report.blocks import Certificate, Table, Text
from designer.report.figures import decimate, figure, to_block
from designer.simulation.spiral import SpiralSpec, SpiralStudy
from designer.synthesis.zpet import ZpetDesign, ZpetSpec
from designer.trajectory.spiral import Trajectory

__all__ = ["blocks", "certificates", "summary", "published", "headline"]

#: The loops of the study in report order (baseline first).
_LOOPS = ("standard", "shaped")


def _zero_rule(zspec: ZpetSpec) -> str:
    if zspec.model == "exact":
        return (f"the full-plant closed loop of each DOB, every stable zero cancelled; zeros with |z| >= "
                f"{zspec.series_radius_min} inverted by their truncated series (error {zspec.series_tol:g}), "
                f"uncancellable zeros (B^-, {zspec.zero_radius_max} <= |z| < {zspec.series_radius_min})")
    return (f"the {zspec.model} closed loop of each DOB; uncancellable zeros (|z| >= {zspec.zero_radius_max} or "
            f"damping < {zspec.zero_damping_min})")


def _text(zp: ZpetDesign, zspec: ZpetSpec, spec: SpiralSpec) -> Text:
    series = (f", series part {zp.series_zeros.size} zero(s) (|z| {np.round(np.abs(zp.series_zeros), 4).tolist()}), "
              f"+{zp.series.preview_samples} samples" if zp.series is not None else "")
    return Text(
        f"ZPET (eq. 3.29-3.31) inverts {_zero_rule(zspec)} of the shaped loop: "
        f"{np.round(zp.uncancelled_zeros, 6).tolist()}, preview d + s = {zp.zpet.preview_samples} samples"
        + series
        + (f", E-filter beta_e = {zp.beta_e:.4f} (+1 sample)" if zp.efilter is not None else "")
        + ". Tracking error = y_d - (y + d): the head relative to the disk, without sensor noise. Metrics of the "
          f"noisy study are means over {spec.n_seeds} disturbance realisations, the same for both loops.")


def _overall_figure(zp: ZpetDesign, f: np.ndarray):
    fig, ax = figure(1, 1)
    a = ax[0, 0]
    a.semilogx(f, 20 * np.log10(np.abs(zp.overall_freqresp(f, with_efilter=False)) + 1e-300),
               label="G_overall (ZPET)")
    if zp.efilter is not None:
        a.semilogx(f, 20 * np.log10(np.abs(zp.overall_freqresp(f, with_efilter=True)) + 1e-300),
                   label="G_overall with E-filter")
    a.set_ylim(-40, 6)
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("magnitude [dB]")
    a.legend(fontsize=8)
    return to_block(fig, "g_overall", "Magnitude of G_overall with and without the E-filter (report Fig. 3.18).")


def _deterministic_figure(study: SpiralStudy, tr: Trajectory):
    fig, ax = figure(2, 1, height_in=5.0, sharex=True)
    t = tr.t_s
    ax[0, 0].plot(t, tr.pos_track, lw=1, label="y_d")
    ax[0, 0].plot(t, study.deterministic_y_track, "--", lw=1, label="y")
    ax[0, 0].set_ylabel("position [track]")
    ax[0, 0].legend(fontsize=8)
    ax[1, 0].plot(*decimate(t, study.deterministic_error_tp, n_bins=1500), lw=0.8)
    ax[1, 0].set_ylabel("error [TP]")
    ax[1, 0].set_xlabel("time [s]")
    for a in ax[:, 0]:
        a.axvspan(*tr.phases["writing"], color="tab:green", alpha=0.1)
    return to_block(fig, "spiral_deterministic", "Deterministic tracking with the shaped DOB, ZPET and E-filter "
                                                 "(report Fig. 3.19, 3.20); writing region shaded.")


def _traces_figure(study: SpiralStudy, tr: Trajectory):
    wm, t = tr.writing_mask, tr.t_s
    fig, ax = figure(2, 1, height_in=5.0, sharex=True, sharey=True)
    for i, k in enumerate(_LOOPS):
        ax[i, 0].plot(*decimate(t[wm], study.noisy[k].first_error_tp[wm], n_bins=1500), lw=0.5)
        ax[i, 0].set_ylabel(f"{k} [TP]")
    ax[1, 0].set_xlabel("time [s]")
    return to_block(fig, "spiral_noisy_traces", "Tracking error in the writing region, standard vs shaped DOB, same "
                                                "disturbances (report Fig. 3.24, 3.26); both on one error scale.")


def _spectra_figure(study: SpiralStudy, tr: Trajectory, w_to_y: Mapping[str, StateSpace], f: np.ndarray):
    fig, ax = figure(1, 2, width_in=9.5, height_in=3.6)
    for k in _LOOPS:
        fw, pw = sig.welch(study.noisy[k].first_error_tp[tr.writing_mask], 1 / tr.ts_s, nperseg=2048)
        ax[0, 0].loglog(fw[1:], np.sqrt(pw[1:]), lw=0.8, label=f"{k} DOB")
        ax[0, 1].semilogx(f, 20 * np.log10(np.abs(w_to_y[k].siso_freqresp(f))), lw=0.9, label=f"{k} DOB")
    ax[0, 0].set_xlabel("frequency [Hz]")
    ax[0, 0].set_ylabel("error ASD [TP/sqrt(Hz)]")
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].set_xlabel("frequency [Hz]")
    ax[0, 1].set_ylabel("|w -> y| [dB, track/A]")
    ax[0, 1].legend(fontsize=8)
    return to_block(fig, "spiral_spectra", "Error spectra in the writing region (report Fig. 3.25, 3.27) and "
                                           "magnitude from the input disturbance to the output (Fig. 3.28).")


def blocks(study: SpiralStudy, zp: ZpetDesign, zspec: ZpetSpec, spec: SpiralSpec, tr: Trajectory,
           w_to_y: Mapping[str, StateSpace]) -> tuple:
    """The section's blocks in order.

    Parameters
    ----------
    study : SpiralStudy
        Deterministic and noisy spirals.
    zp : ZpetDesign
        ZPET of the shaped loop.
    zspec : ZpetSpec
        The ``[zpet]`` table.
    spec : SpiralSpec
        The ``[spiral]`` table.
    tr : Trajectory
        The reference.
    w_to_y : Mapping
        ``{loop: closed loop w -> y}`` (Fig. 3.28).
    """
    f = np.geomspace(10, 0.5 / tr.ts_s, 600)
    rows = tuple((k, study.noisy[k].mean_max_tp, study.noisy[k].mean_std_tp,
                  " ".join(f"{x:.4f}" for x in study.noisy[k].max_error_tp)) for k in _LOOPS)
    table = Table(("DOB", "max |e| [TP]", "sigma e [TP]", "max |e| per seed"), rows,
                  "Writing-region error with the NSS disturbance profile")
    return (_text(zp, zspec, spec), _overall_figure(zp, f), _deterministic_figure(study, tr),
            _traces_figure(study, tr), _spectra_figure(study, tr, w_to_y, f), table)


def certificates(study: SpiralStudy) -> list[Certificate]:
    """Deterministic writing error (the deployed loop and feedforward) and the shaped DOB's improvement (a study).

    The improvement over the standard DOB is the report's published comparison
    (38 %, Fig. 3.26): a study beside the deployed design, not a requirement
    of it.

    Parameters
    ----------
    study : SpiralStudy
        Deterministic and noisy spirals.
    """
    imp_max, imp_std = study.improvement("shaped", "standard")
    det_w = study.writing_max_error_tp
    return [
        Certificate("deterministic writing-region error < 0.001 TP", det_w < 1e-3, f"{det_w:.2e} TP", "< 1e-3 TP",
                    role="deployed"),
        Certificate("shaped DOB improves max |e| over the standard DOB", imp_max > 0.1, f"{imp_max:.1%}", "> 10 %",
                    role="study"),
        Certificate("shaped DOB improves sigma of e over the standard DOB", imp_std > 0.1, f"{imp_std:.1%}", "> 10 %",
                    role="study"),
    ]


def summary(study: SpiralStudy, zp: ZpetDesign, spec: SpiralSpec) -> dict:
    """The ``spiral.*`` summary keys.

    Parameters
    ----------
    study : SpiralStudy
        Deterministic and noisy spirals.
    zp : ZpetDesign
        ZPET of the shaped loop.
    spec : SpiralSpec
        The ``[spiral]`` table.
    """
    imp_max, imp_std = study.improvement("shaped", "standard")
    return {"spiral": {
        "deterministic": {"max_error_tp": study.max_error_tp, "writing_max_error_tp": study.writing_max_error_tp,
                          "settling_max_error_tp": study.settling_max_error_tp,
                          "writing_max_from_end_samples": study.writing_max_from_end_samples},
        "noisy": {k: {"max_error_tp": n.mean_max_tp, "std_error_tp": n.mean_std_tp,
                      "max_error_per_seed_tp": list(n.max_error_tp), "std_error_per_seed_tp": list(n.std_error_tp)}
                  for k, n in study.noisy.items()} | {"improvement_max": imp_max, "improvement_std": imp_std,
                                                      "n_seeds": spec.n_seeds},
        "zpet": {"preview_samples": zp.preview_samples, "uncancelled_zeros_re": np.real(zp.uncancelled_zeros).tolist(),
                 "series_zeros_abs": np.abs(zp.series_zeros).tolist(),
                 "series_preview_samples": zp.series.preview_samples if zp.series is not None else 0},
    }}


def published(study: SpiralStudy) -> list[tuple]:
    """Rows of the table of the report's published numbers beside this run.

    Parameters
    ----------
    study : SpiralStudy
        Deterministic and noisy spirals.
    """
    std, shp = study.noisy["standard"], study.noisy["shaped"]
    imp_max, _ = study.improvement("shaped", "standard")
    return [
        ("deterministic max error over the stroke [TP]", "< 0.02", round(study.max_error_tp, 5),
         "same trajectory and loop structure"),
        ("deterministic writing-region error [TP]", "0 (< 0.001 settling)", f"{study.writing_max_error_tp:.2e}", ""),
        ("noisy max |e|, standard -> shaped [TP]", "0.21 -> 0.13", f"{std.mean_max_tp:.3f} -> {shp.mean_max_tp:.3f}",
         "means over seeds; the report's standard-DOB baseline notches and PD are not given"),
        ("noisy sigma e, standard -> shaped [TP]", "0.0518 -> 0.0319",
         f"{std.mean_std_tp:.4f} -> {shp.mean_std_tp:.4f}", ""),
        ("max-error improvement", "38 %", f"{imp_max:.0%}", ""),
    ]


def headline(study: SpiralStudy) -> list[str]:
    """The terminal summary line.

    Parameters
    ----------
    study : SpiralStudy
        Deterministic and noisy spirals.
    """
    return [f"spiral: deterministic writing error {study.writing_max_error_tp:.1e} TP; noisy max |e| "
            f"{study.noisy['standard'].mean_max_tp:.3f} -> {study.noisy['shaped'].mean_max_tp:.3f} TP "
            f"(standard -> shaped)"]
