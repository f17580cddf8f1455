"""Where the error left after the deterministic trials sits: per frequency band, with the contraction there.

The max-error reduction after a few trials is bounded by the error in the
bands where the learning contracts slowly or not at all (``|1 - Q L T_u|``
near 1: above the ``Q_ILC`` bandwidth, at a growth cone that binds) and by the
trial's ends, which no frequency-domain contraction describes. This splits the
first and the last trial's error by band (the RMS of the band's component, from
the DFT by Parseval: the bands' values add in quadrature to the trial's RMS) beside the largest contraction ``|1 - Q L T_u|`` of the nominal plant in
that band, so the report can name the band that limits the reduction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["ResidualBand", "residual_bands"]


@dataclass(frozen=True, kw_only=True)
class ResidualBand:
    """The error of one frequency band before and after learning.

    Parameters
    ----------
    f_lo_hz, f_hi_hz : float
        Band edges [Hz].
    first_rms_tp : float
        RMS of the first trial's error component in the band [TP].
    last_rms_tp : float
        The same for the last trial [TP].
    rho_max : float
        Largest ``|1 - Q L T_u|`` of the nominal plant in the band.
    """

    f_lo_hz: float
    f_hi_hz: float
    first_rms_tp: float
    last_rms_tp: float
    rho_max: float

    def to_dict(self) -> dict:
        """JSON-safe form."""
        return {"f_lo_hz": self.f_lo_hz, "f_hi_hz": self.f_hi_hz, "first_rms_tp": self.first_rms_tp,
                "last_rms_tp": self.last_rms_tp, "rho_max": self.rho_max}


def residual_bands(first_tp: np.ndarray, last_tp: np.ndarray, ts_s: float, edges_hz: Sequence[float],
                   f_hz: np.ndarray, rho: np.ndarray) -> tuple[ResidualBand, ...]:
    """Split two trials' errors by frequency band (module doc).

    Parameters
    ----------
    first_tp, last_tp : numpy.ndarray
        Error of the first and the last trial [TP], same length.
    ts_s : float
        Sample time [s].
    edges_hz : sequence of float
        Band edges, increasing [Hz] (the last one: Nyquist or below).
    f_hz : numpy.ndarray
        Grid of ``rho`` [Hz].
    rho : numpy.ndarray
        ``|1 - Q L T_u|`` of the nominal plant on ``f_hz``.
    """
    n = np.size(first_tp)
    fr = np.fft.rfftfreq(n, ts_s)
    w = np.full(fr.size, 2.0)  # one-sided spectrum: every bin but DC (and Nyquist) stands for two
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    e0, e1 = w * np.abs(np.fft.rfft(first_tp)) ** 2, w * np.abs(np.fft.rfft(last_tp)) ** 2
    out = []
    for lo, hi in zip(edges_hz[:-1], edges_hz[1:]):
        sel = (fr >= lo) & (fr < hi)
        grid = (f_hz >= lo) & (f_hz < hi)
        out.append(ResidualBand(f_lo_hz=float(lo), f_hi_hz=float(hi),
                                first_rms_tp=float(np.sqrt(np.sum(e0[sel])) / n),
                                last_rms_tp=float(np.sqrt(np.sum(e1[sel])) / n),
                                rho_max=float(np.max(rho[grid])) if grid.any() else float("nan")))
    return tuple(out)
