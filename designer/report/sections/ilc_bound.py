"""The ILC section's account of the learning bound (what any certified LTI learning filter can reach) and of the
robust learning filters designed over the plant cases (the cone program's Q_ILC candidates, the fitted F).

Reads a :class:`~designer.synthesis.ilc.bound.LearningBound` (the per-frequency optimum of the certificate's
discs over every stable case) and sets it beside the deployed design's simulated reduction: words, a table of
the ideal and deployed contraction per band, a figure of both, and the ``ilc.deployed.bound.*`` summary keys.
"""

from __future__ import annotations

import numpy as np

from designer.report.blocks import Certificate, Figure, Table
from designer.report.figures import decimate, figure, to_block
from designer.synthesis.ilc.bound import COLLAPSE_CONTRACTION, LearningBound, MarginPoint
from designer.synthesis.ilc.design import IlcFilters
from designer.synthesis.ilc.fir_design import RobustFirDesign
from designer.synthesis.ilc.fit_design import FitDesign

__all__ = ["tradeoff_table", "fit_text", "fit_summary", "bound_text", "bound_table", "bound_figure", "bound_summary", "bound_note", "BAND_EDGES_HZ", "START_SAMPLES"]

#: A peak within this many samples of the trial's start is the start's transient [samples].
START_SAMPLES = 64
#: Band edges of the contraction table [Hz] (Nyquist closes the last band).
BAND_EDGES_HZ = (0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0, 7000.0, 8000.0, 10000.0)


def tradeoff_table(fir: RobustFirDesign) -> Table:
    """The robust FIR's ``Q_ILC`` candidates, widest first: learning band against robustness.

    Parameters
    ----------
    fir : RobustFirDesign
        The cone program's ``Q_ILC`` search.
    """
    rows = tuple((f"{c.stop_frac:g}", round(c.bandwidth_hz), round(c.solution.gamma_nominal, 3),
                  round(c.solution.gamma_robust, 3), f"{c.cases_certified}/{c.cases_stable}", c.solution.status,
                  f"{c.solution.binding_case} @ {c.solution.binding_f_hz:.0f} Hz")
                 for c in fir.candidates)
    return Table(("stop band / Nyquist", "Q bandwidth [Hz]", "gamma_0 (nominal)", "gamma_r (perturbed)",
                  "stable cases certified", "solver", "binding constraint"), rows,
                 "Robust FIR learning filter: the Q_ILC candidates tried, widest first (learning band against "
                 "robustness)")


def fit_text(fit: FitDesign) -> str:
    """The learning filter of ``learning_model = "robust_fit"`` in words: fit, scale and certificate.

    Parameters
    ----------
    fit : FitDesign
        The fitted design.
    """
    n_taps, preview_samples, last = fit.learning.causal.taps.size, fit.learning.preview_samples, fit.rounds[-1]
    where = (f"; the unscaled fit fails most on {last.worst_case} near {last.worst_f_hz:.0f} Hz"
             if last.worst_case else "")
    return (f"L = noncausal FIR of {n_taps} taps (preview {preview_samples} samples, applied offline between "
            f"trials to the recorded error) fitted by weighted least squares on {fit.n_grid} uniform frequencies "
            f"to the learning bound's optimal F over every stable case for margin {fit.fit_margin:g} without "
            f"growth slack, weight max_i |T_u,i|^2; Q_ILC = 1. Scaled by {fit.alpha:.4g}, the largest scale "
            f"certified on every stable case, after {len(fit.rounds)} fit round(s) (relative weighted fit error "
            f"{last.residual:.3f}{where}){_correction_text(fit)}; certified on {fit.cases_certified}/"
            f"{fit.cases_stable} stable cases")


def _correction_text(fit: FitDesign) -> str:
    c = fit.correction
    if c is None:
        return f"; {fit.correction_note}" if fit.correction_note else ""
    grids = "design and 10x denser grids" if fit.verify_certificate is not None else "design grids"
    return (f"; plus a correction of {fit.correction_taps} taps (preview {fit.correction_preview_samples}) chosen by "
            f"a cone program "
            f"(Clarabel {c.status}, {c.rounds} cutting-plane rounds, {c.n_active} cones, duality gap "
            f"{c.duality_gap:.1e}) that changes the learning least while holding eq. 4.9 on the {grids}, the nominal "
            f"plant strictly (binding: {c.binding_case} near {c.binding_f_hz:.0f} Hz)")


def fit_certificate(fit: FitDesign, nominal_id: str) -> Certificate:
    """The fitted filter's correction solved, and eq. 4.9 on the denser grid (the nominal plant strictly).

    Parameters
    ----------
    fit : FitDesign
        The fitted design.
    nominal_id : str
        The nominal plant's case id.
    """
    c, v = fit.correction, fit.verify_certificate
    solved = c is not None and c.status in ("Solved", "AlmostSolved") and c.duality_gap <= 1e-6
    dense = "" if v is None else (f"; 10x grid: nominal max rho {v.rho_max[nominal_id]:.9f}, smallest margin "
                                  f"{v.margin:.3f}")
    found = "no correction" if c is None else f"{c.status}, duality gap {c.duality_gap:.1e}"
    return Certificate("fitted FIR learning filter: correction solved (Clarabel), eq. 4.9 on the design and 10x "
                       "grids, every stable case", solved and fit.all_certified and v is not None,
                       f"{found}; {fit.cases_certified}/{fit.cases_stable} cases{dense}",
                       "Solved, gap <= 1e-6, all cases (nominal rho <= 1 + 1e-9)", fit.correction_note,
                       role="deployed")


def fit_summary(dep: IlcFilters) -> dict:
    """The ``ilc.deployed.fit.*`` summary keys of a fitted learning filter (``learning_model = "robust_fit"``).

    Parameters
    ----------
    dep : IlcFilters
        The deployed filters (``dep.fit`` set).
    """
    fit = dep.fit
    return {"taps": int(fit.learning.causal.taps.size), "preview_samples": fit.learning.preview_samples,
            "alpha": fit.alpha, "grid_points": fit.n_grid, "fit_margin": fit.fit_margin,
            "cases_certified": fit.cases_certified, "cases_stable": fit.cases_stable,
            "rounds": [{"alpha": x.alpha, "residual": x.residual, "worst_case": x.worst_case,
                        "worst_f_hz": x.worst_f_hz} for x in fit.rounds],
            **_correction_summary(fit),
            "lifted_norm": dict(dep.case_lifted_norm), "lifted_norm_interior": dict(dep.case_lifted_interior_norm),
            "lifted_trim_samples": dep.lifted_trim_samples, "lifted_end_share": dep.lifted_end_share}


def _correction_summary(fit: FitDesign) -> dict:
    c, v = fit.correction, fit.verify_certificate
    out = {"verify_grid_points": v.n_freq if v is not None else 0,
           "verify_margin": v.margin if v is not None else None}
    if c is None:
        return {**out, "correction": None, "correction_note": fit.correction_note}
    return {**out, "correction": {"status": c.status, "duality_gap": c.duality_gap, "rounds": c.rounds,
                                  "cones": c.n_active, "iterations": c.iterations, "max_violation": c.max_violation,
                                  "binding_case": c.binding_case, "binding_f_hz": c.binding_f_hz}}


def bound_text(b: LearningBound, nominal_id: str) -> str:
    """The bound in words: its construction, the best reductions, the binding case and the collapsed bands.

    Parameters
    ----------
    b : LearningBound
        The bound.
    nominal_id : str
        The nominal plant's case id.
    """
    bands = ", ".join(f"{lo:.0f}-{hi:.0f} Hz" for lo, hi in b.collapse_bands_hz if hi - lo >= 10.0)
    worst = b.min_case or nominal_id
    model = (f"; the deployed filter in the same model reduces it by {b.deployed_reduction_model:.1%} (the model's "
             "fidelity against the simulated trials)" if b.deployed_reduction_model is not None else "")
    start = b.peak_sample_trial < START_SAMPLES
    trial = (f" The same F applied to the finite trial as the update applies it (the error zero-padded past the "
             f"ends, the input learnt confined to the trial) reduces the nominal maximum error by "
             f"{b.reduction_nominal_trial:.1%} (at least {b.reduction_min_case_trial:.1%} on every stable case, "
             f"worst {b.min_case_trial or nominal_id}); its error after {b.trials} trials peaks at sample "
             f"{b.peak_sample_trial}"
             + (": at the trial's start, where learning would need input before the trial, which the circular "
                "model takes from the trial's end" if start else "")
             + "; the circular number bounds the model, the finite trial's number is what that F reaches on the "
               "trial (neither proves a limit of the finite trial)"
             + (f"; the deployed filter there: {b.deployed_reduction_trial:.1%}" if b.deployed_reduction_trial
                is not None else "") + ".")
    return (
        f"Learning bound (beyond the report): Q_ILC and L act together as one filter F = Q L, and eq. 4.9 with "
        f"the certificate's margin m = {b.margin:g} on every stable case puts, at each frequency, F T_u,i in the "
        f"disc-like set |1 - F T_u,i| + m |F T_u,i| <= 1 + {b.slack:.4g} (the growth tolerance plus m times the "
        f"learning-band threshold: every filter the certificate accepts lies in it). The F of the intersection "
        f"of these sets that minimises the nominal contraction |1 - F T_u,0| is the fastest any certified linear "
        f"time-invariant learning (any length, any preview, any Q_ILC) can be, frequency by frequency (solved "
        f"per frequency to an optimality gap <= {b.max_gap:.1e}). Applied {b.trials} times to the first trial's "
        f"error (FFT of the trial, circular; T_u interpolated from the cases' grids) it reduces the nominal "
        f"plant's maximum error by at most {b.reduction_nominal:.1%}, and by at least {b.reduction_min_case:.1%} "
        f"on every stable case ({worst}){model}. That ideal error peaks at sample {b.peak_sample}; the frequency "
        f"contributing most there is {b.binding_f_hz:.0f} Hz, where {b.binding_case or 'no case'} bounds the set. "
        f"The set collapses to F = 0 (contraction >= {COLLAPSE_CONTRACTION}: the cases' T_u phases disagree) in "
        + (bands if bands else "no band") + (f", bounded there mostly by {', '.join(b.collapse_cases[:3])}"
                                             if b.collapse_cases else "") + "." + trial)


def _band_rows(b: LearningBound) -> list[tuple]:
    f = b.f_hz
    edges = (*BAND_EDGES_HZ, float(f[-1]) + 1.0)
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (f >= lo) & (f < hi)
        if not m.any():
            continue
        dep = b.contraction_deployed
        rows.append((f"{lo:.0f}-{min(hi, f[-1]):.0f}", round(float(np.median(b.contraction_ideal[m])), 3),
                     round(float(np.max(b.contraction_ideal[m])), 3),
                     "-" if dep is None else round(float(np.median(dep[m])), 3),
                     "-" if dep is None else round(float(np.max(dep[m])), 3)))
    return rows


def bound_table(b: LearningBound) -> Table:
    """The ideal and the deployed nominal contraction per band (the trade-off the robustness imposes).

    Parameters
    ----------
    b : LearningBound
        The bound.
    """
    return Table(("band [Hz]", "ideal |1 - F T_u,0| (median)", "ideal (max)", "deployed |1 - Q L T_u,0| (median)",
                  "deployed (max)"), tuple(_band_rows(b)),
                 "Learning bound: the smallest nominal contraction any LTI learning certified on every stable case "
                 "can have, against the deployed design's, per band")


def bound_tables(b: LearningBound) -> tuple[Table, ...]:
    """:func:`bound_table`, and the trade-off against the certificate's margin if the bound holds one.

    Parameters
    ----------
    b : LearningBound
        The bound.
    """
    if not b.tradeoff:
        return (bound_table(b),)
    points = sorted([*b.tradeoff, MarginPoint(
        margin=b.margin, reduction_nominal=b.reduction_nominal, reduction_min_case=b.reduction_min_case,
        reduction_nominal_trial=b.reduction_nominal_trial, reduction_min_case_trial=b.reduction_min_case_trial,
        binding_case=b.binding_case, binding_f_hz=b.binding_f_hz)], key=lambda x: x.margin)
    rows = tuple((f"{p.margin:g}" + (" (deployed)" if p.margin == b.margin else ""), f"{p.reduction_nominal:.1%}",
                  f"{p.reduction_min_case:.1%}", f"{p.reduction_nominal_trial:.1%}", f"{p.reduction_min_case_trial:.1%}",
                  f"{p.binding_case} near {p.binding_f_hz:.0f} Hz") for p in points)
    return bound_table(b), Table(
        ("margin m", "best nominal reduction (circular)", "best min over cases (circular)",
         "optimal F on the finite trial, nominal", "finite trial, min over cases", "binding"), rows,
        f"Learning bound against the certificate's margin (growth tolerance and {b.trials} trials as deployed): "
        "the speed of learning the robustness costs")


def bound_figure(b: LearningBound) -> Figure:
    """The ideal and the deployed nominal contraction against frequency.

    Parameters
    ----------
    b : LearningBound
        The bound.
    """
    fig, ax = figure(1, 1, width_in=8.0, height_in=3.4)
    a = ax[0, 0]
    f, ideal = decimate(b.f_hz, b.contraction_ideal, n_bins=1500)
    a.plot(f, ideal, lw=0.8, label="bound: min |1 - F T_u,0| over the certified set")
    if b.contraction_deployed is not None:
        f, dep = decimate(b.f_hz, b.contraction_deployed, n_bins=1500)
        a.plot(f, dep, lw=0.8, label="deployed |1 - Q L T_u,0|")
    a.set_xlabel("frequency [Hz]")
    a.set_ylabel("contraction per trial")
    a.set_ylim(-0.02, 1.05)
    a.legend(fontsize=7)
    return to_block(fig, "ilc_bound", "Learning bound: the fastest nominal contraction any LTI learning filter "
                                      "certified on every stable case can reach, per frequency, and the deployed "
                                      "design's.")


def bound_note(b: LearningBound | None, target: float, *, case: bool = False) -> str:
    """The bound's number beside a reduction target (``case``: the per-case minimum).

    Parameters
    ----------
    b : LearningBound or None
        The bound (``None``: no note).
    target : float
        The target reduction.
    case : bool
        The per-case floor instead of the nominal plant.
    """
    if b is None:
        return ""
    best = b.reduction_min_case if case else b.reduction_nominal
    trial = b.reduction_min_case_trial if case else b.reduction_nominal_trial
    verdict = "does not exclude" if best >= target else "excludes"
    where = f" ({b.min_case or 'nominal plant'})" if case else ""
    where_trial = f" ({b.min_case_trial or 'nominal plant'})" if case else ""
    return (f"bound for any certified LTI learning (circular model): {best:.1%}{where}, which {verdict} the "
            f"target; that optimal F on the finite trial: {trial:.1%}{where_trial}; binding: {b.binding_case} "
            f"near {b.binding_f_hz:.0f} Hz")


def bound_summary(b: LearningBound) -> dict:
    """``ilc.deployed.bound.*``.

    Parameters
    ----------
    b : LearningBound
        The bound.
    """
    return {"reduction_after_4_nominal_best": b.reduction_nominal, "reduction_after_4_min_best": b.reduction_min_case,
            "min_case": b.min_case, "binding_case": b.binding_case, "binding_f_hz": b.binding_f_hz,
            "reduction_after_4_best": dict(b.reduction_case),
            "reduction_after_4_nominal_trial": b.reduction_nominal_trial,
            "reduction_after_4_min_trial": b.reduction_min_case_trial, "min_case_trial": b.min_case_trial,
            "reduction_after_4_trial": dict(b.reduction_case_trial), "peak_sample_trial": b.peak_sample_trial,
            "deployed_reduction_model": b.deployed_reduction_model,
            "deployed_reduction_trial": b.deployed_reduction_trial, "max_gap": b.max_gap, "margin": b.margin,
            "slack": b.slack, "trials": b.trials, "collapse_bands_hz": [list(x) for x in b.collapse_bands_hz],
            "tradeoff": [{"margin": p.margin, "reduction_nominal": p.reduction_nominal,
                          "reduction_min_case": p.reduction_min_case, "reduction_nominal_trial": p.reduction_nominal_trial,
                          "reduction_min_case_trial": p.reduction_min_case_trial, "binding_case": p.binding_case,
                          "binding_f_hz": p.binding_f_hz} for p in b.tradeoff]}
