"""The convergence figure of the ILC section: Q_ILC and the condition of eq. 4.9 on every plant case.

The condition ``|1 - Q L T_u| <= 1 + tol`` is drawn on a log scale (its whole range, the worst case named) and
near 1 on a linear one, where the tolerance can be told from 1.
"""

from __future__ import annotations

import numpy as np

from designer.report.blocks import Figure
from designer.report.figures import decimate, figure, to_block
from designer.synthesis.ilc.design import IlcFilters
from designer.synthesis.ilc.filters import REPORT_Q_BETAS, q_ilc_response
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.spec import IlcSpec

__all__ = ["q_figure"]


def q_figure(dep: IlcFilters, loops: IlcLoops, spec: IlcSpec) -> Figure:
    """Q_ILC beside the report's example and the convergence factor of eq. 4.9 on every stable case.

    Parameters
    ----------
    dep : IlcFilters
        The deployed ILC filters.
    loops : IlcLoops
        The loops of the plant cases.
    spec : IlcSpec
        The ``[ilc]`` table (the growth tolerance of the criterion).
    """
    ts = loops.ts_s
    f = np.linspace(1, 0.5 / ts, 2000)
    fig, ax = figure(1, 3, width_in=12.0, height_in=3.8)
    if dep.betas:
        ax[0, 0].plot(f, q_ilc_response(dep.betas, f, ts), label=f"Q_ILC, b = {[round(b, 3) for b in dep.betas]}")
    ax[0, 0].plot(f, q_ilc_response(REPORT_Q_BETAS, f, ts), "--", label=f"report example b = {REPORT_Q_BETAS}")
    ax[0, 0].set_xlabel("frequency [Hz]")
    ax[0, 0].set_ylabel("Q_ILC")
    ax[0, 0].legend(fontsize=7)
    tol = spec.growth_tolerance
    curves = {cid: (fc, np.abs(1 - dep.q_response(fc) * dep.learning.freqresp(fc) * tu))
              for cid, (fc, tu) in loops.stable_cases.items()}
    worst = max(curves, key=lambda c: float(np.max(curves[c][1]))) if curves else None
    for cid, (fc, rho) in curves.items():
        if cid != worst:
            ax[0, 1].loglog(*decimate(fc, rho, n_bins=300, log=True), lw=0.5, color="0.6")
    if worst is not None:
        fc, rho = curves[worst]
        k = int(np.argmax(rho))
        ax[0, 1].loglog(*decimate(fc, rho, n_bins=600, log=True), lw=1.2, color="tab:red",
                        label=f"worst case {worst}: max {rho[k]:.6f} at {fc[k]:.0f} Hz")
        ax[0, 1].plot([fc[k]], [rho[k]], "o", color="tab:red", ms=4)
    ax[0, 1].plot([], [], lw=0.5, color="0.6", label=f"the other {max(len(curves) - 1, 0)} stable cases")
    ax[0, 1].axhline(1.0, color="k", lw=0.8, label="1")
    ax[0, 1].axhline(1.0 + tol, color="k", lw=0.8, ls="--", label=f"criterion 1 + {tol:g}")
    ax[0, 1].set_xlabel("frequency [Hz]")
    ax[0, 1].set_ylabel("|1 - Q L T_u| (log)")
    ax[0, 1].legend(fontsize=7, loc="lower left")
    zoom = ax[0, 2]  # the criterion is 1 + tol: invisible beside 1 on the log scale
    for cid, (fc, rho) in curves.items():
        near = np.where(rho >= 1 - 5 * tol, rho, np.nan)
        zoom.semilogx(*decimate(fc, near, n_bins=300, log=True), lw=1.2 if cid == worst else 0.5,
                      color="tab:red" if cid == worst else "0.6")
    zoom.axhline(1.0, color="k", lw=0.8)
    zoom.axhline(1.0 + tol, color="k", lw=0.8, ls="--")
    zoom.set_ylim(1 - 5 * tol, 1 + 2 * tol)
    zoom.set_xlabel("frequency [Hz]")
    zoom.set_ylabel("|1 - Q L T_u| near 1 (linear)")
    zoom.ticklabel_format(axis="y", useOffset=False)
    return to_block(fig, "ilc_q_and_convergence", "Q_ILC response (report Fig. 4.8) and the convergence factor "
                    f"|1 - Q L T_u| of eq. 4.9 for every stable plant case on a log scale (grey), the worst case in "
                    f"red; the certificate requires it to stay at or below 1 + {tol:g} (dashed) at every frequency; right: "
                    f"the same curves near 1 on a linear scale, where the criterion can be seen.")
