"""The one place where the ZPET-ILC design is chosen: learning filter, ``Q_ILC`` and certificate (report 4.2).

:func:`design_ilc` maps the ``[ilc]`` table and the loops of
:mod:`designer.synthesis.ilc.loops` onto

* the deployed design (the noisy and chapter-5 studies, the coefficient
  files): ``L`` as ``learning_model`` names it, ``Q_ILC`` = 1, eq. 4.12 with
  the table's ``b_i``, or the widest eq. 4.12 filter certifying
  ``certify_set`` (the perturbed cases; if none does, the nominal plant, and
  the design says why); or, for ``learning_model = "robust_fir"``, ``L`` and
  ``Q_ILC`` chosen together by a second-order cone program over every stable
  case (:mod:`designer.synthesis.ilc.fir_design`), with the lifted-matrix
  norm of every stable case; its eq. 4.9 certificate on every case, which
  must pass for the nominal plant;
* when asked, the nominal-plant design of the deterministic study (report
  Fig. 4.9, 4.10): ``L`` the two-sided stable inverse of the nominal-plant
  loop and the widest ``Q_ILC`` certifying that plant;
* when asked, the same nominal-plant design for other learning filters, for
  comparison.

A design that is not certified (``certify=False``: a loop whose plant cases
are not at hand) takes ``L`` as ``learning_model`` says and ``Q_ILC`` of
eq. 4.12 with the table's ``q_betas`` as given.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike

from designer.errors import CertificateError, InfeasibleDesignError, SpecError
from designer.lti.noncausal import Noncausal
from designer.lti.zpk import Zpk
from designer.synthesis.ilc.certificate import (CaseResponses, ConvergenceCertificate, convergence_certificate,
                                                lifted_convergence_norm, lifted_norms)
from designer.synthesis.ilc.fir_design import RobustFirDesign, robust_fir_design
from designer.synthesis.ilc.fit_design import FitDesign, robust_fit_design
from designer.synthesis.ilc.filters import q_bandwidth_hz, q_ilc, q_ilc_response, unit_q
from designer.synthesis.ilc.loops import IlcLoops
from designer.synthesis.ilc.q_design import QDesign, no_q_message, widest_certified_q
from designer.synthesis.ilc.spec import IlcSpec
from designer.synthesis.ilc.stable_inverse import stable_inverse
from designer.synthesis.zpet import ZpetSpec, zpet_design

__all__ = ["learning_filter", "IlcFilters", "IlcDesign", "design_ilc", "nominal_plant_design"]

#: Learning models designed over the plant cases (``L`` and ``Q_ILC`` together).
_ROBUST_MODELS = ("robust_fir", "robust_fit")


def learning_filter(model: str, closed: Zpk | None, zpet_spec: ZpetSpec | None,
                    feedforward_zpet: Noncausal | None = None) -> Noncausal:
    """The learning filter ``L`` that ``[ilc] learning_model`` names.

    Parameters
    ----------
    model : {"full", "nominal", "inverse"}
        ``"full"``: ZPET (eq. 4.7) of ``closed``; ``"nominal"``: the
        feedforward's ZPET of eq. 3.28's nominal loop (report 4.2.1, given as
        ``feedforward_zpet``); ``"inverse"``: the two-sided stable inverse of
        ``closed`` (:func:`designer.synthesis.ilc.stable_inverse.stable_inverse`).
    closed : Zpk or None
        The full nominal-plant loop ``T_u`` (not needed for ``"nominal"``).
    zpet_spec : ZpetSpec or None
        Zero split of the ZPET (``"full"``).
    feedforward_zpet : Noncausal, optional
        ``G_ZPET`` of the feedforward (``"nominal"``).
    """
    if model == "full":
        return zpet_design(closed, zpet_spec.zero_radius_max, use_efilter=False,
                           zero_damping_min=zpet_spec.zero_damping_min).zpet
    if model == "inverse":
        return stable_inverse(closed)
    if model in _ROBUST_MODELS:
        raise SpecError(f"learning_model {model!r} is chosen with Q_ILC by design_ilc over the plant cases")
    if model == "nominal":
        if feedforward_zpet is None:
            raise SpecError("learning_model 'nominal' needs the feedforward's ZPET")
        return feedforward_zpet
    raise SpecError(f"unknown learning_model {model!r}; valid: 'full', 'nominal', 'inverse', 'robust_fir', "
                    f"'robust_fit'")


@dataclass(frozen=True, kw_only=True)
class IlcFilters:
    """One learning filter and ``Q_ILC``, with the certificate that justifies them.

    Parameters
    ----------
    learning_model : str
        Which ``L`` (``[ilc] learning_model``).
    learning : Noncausal
        ``L``.
    q : Noncausal
        ``Q_ILC`` (or ``Q = 1``).
    ts_s : float
        Sample time [s].
    betas : tuple of float
        Zero-pair parameters of ``Q_ILC`` (empty for ``Q = 1``).
    use_q : bool
        False: ``Q = 1`` (no Q filter).
    bandwidth_hz : float or None
        -3 dB bandwidth of ``Q_ILC`` [Hz] (``None`` without zero pairs).
    q_design : QDesign or None
        The bandwidth maximisation, if ``Q_ILC`` was optimised.
    certificate : ConvergenceCertificate or None
        Eq. 4.9 on every plant case (``None``: not certified).
    robust_note : str
        Why the perturbed set could not be certified, if it could not.
    peak_f_hz : tuple of float
        Frequency of the largest ``|1 - Q L T_u|`` of every stable case that fails [Hz].
    fir : RobustFirDesign or None
        The cone program and ``Q_ILC`` search of ``learning_model = "robust_fir"``.
    fit : FitDesign or None
        The least-squares fit of ``learning_model = "robust_fit"`` (``Q_ILC = 1``).
    case_lifted_norm : Mapping
        ``{case_id: ||I - Q L T_u||_2}`` of the lifted matrices of every stable case (``"robust_fir"``,
        ``"robust_fit"``).
    case_lifted_interior_norm : Mapping
        The same for the interior block, without ``lifted_trim_samples`` at each end of the trial
        (:func:`~designer.synthesis.ilc.certificate.lifted_convergence_norms`).
    lifted_trim_samples : int
        Samples left out at each end for the interior block.
    lifted_end_share : float or None
        Share of the top right singular vector of the full lifted map of the case with the largest full
        norm in the last ``lifted_trim_samples`` samples (near 1: that norm is the trial's end effect).
    """

    learning_model: str
    learning: Noncausal
    q: Noncausal
    ts_s: float
    betas: tuple[float, ...] = ()
    use_q: bool = True
    bandwidth_hz: float | None = None
    q_design: QDesign | None = None
    certificate: ConvergenceCertificate | None = None
    robust_note: str = ""
    peak_f_hz: tuple[float, ...] = ()
    fir: RobustFirDesign | None = None
    fit: FitDesign | None = None
    case_lifted_norm: Mapping[str, float] = field(default_factory=dict)
    case_lifted_interior_norm: Mapping[str, float] = field(default_factory=dict)
    lifted_trim_samples: int = 0
    lifted_end_share: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "case_lifted_norm", MappingProxyType(dict(self.case_lifted_norm)))
        object.__setattr__(self, "case_lifted_interior_norm", MappingProxyType(dict(self.case_lifted_interior_norm)))

    def q_response(self, f_hz: ArrayLike) -> np.ndarray:
        """Real response of the ``Q`` applied (closed form of eq. 4.12, or 1).

        Parameters
        ----------
        f_hz : array_like
            Frequencies [Hz].
        """
        if not self.use_q:
            return np.ones_like(np.asarray(f_hz, float))
        return q_ilc_response(self.betas, f_hz, self.ts_s)

    def export_filters(self) -> dict[str, Noncausal]:
        """Learning filters for the C header (an offline, two-sided L is in ``coefficients.json`` only)."""
        out = {"q_ilc": self.q}
        if not self.learning.is_offline:
            out["learning"] = self.learning
        return out


@dataclass(frozen=True, kw_only=True)
class IlcDesign:
    """The ZPET-ILC design of a loop (module doc).

    Parameters
    ----------
    deployed : IlcFilters
        The design the noisy and chapter-5 studies use and the files export.
    nominal : IlcFilters or None
        The nominal-plant design of the deterministic study, if asked for and feasible.
    nominal_note : str
        Why there is no nominal-plant design, if it was asked for.
    alternatives : Mapping
        ``{learning_model: IlcFilters or None}``: the widest ``Q_ILC``
        certifying the nominal plant for other learning filters (``None``:
        none certifies).
    """

    deployed: IlcFilters
    nominal: IlcFilters | None = None
    nominal_note: str = ""
    alternatives: Mapping[str, IlcFilters | None] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "alternatives", MappingProxyType(dict(self.alternatives)))

    @property
    def learning(self) -> Noncausal:
        """``L`` of the deployed design."""
        return self.deployed.learning

    @property
    def q(self) -> Noncausal:
        """``Q_ILC`` of the deployed design."""
        return self.deployed.q

    @property
    def certificate(self) -> ConvergenceCertificate | None:
        """Certificate of the deployed design."""
        return self.deployed.certificate


def _optimised_q(spec: IlcSpec, learning: Noncausal, loops: IlcLoops) -> tuple[QDesign, str]:
    """Widest ``Q_ILC`` certifying ``spec.certify_set``; the nominal plant (and a note) if the perturbed set fails.

    Raises :class:`~designer.errors.InfeasibleDesignError` when none certifies the nominal plant.
    """
    args = dict(ts_s=loops.ts_s, margin=spec.convergence_margin, growth_tolerance=spec.growth_tolerance,
                max_pairs=spec.max_zero_pairs)
    note = ""
    if spec.certify_set == "perturbed":
        stable = loops.stable_cases
        qd = widest_certified_q(learning.freqresp, stable, certified_set="perturbed", **args)
        if qd is not None:
            return qd, note
        why = no_q_message(spec.max_zero_pairs, len(stable), spec.convergence_margin, spec.growth_tolerance)
        note = (f"the perturbed set cannot be certified: {why}; Q_ILC optimised for the nominal plant and the "
                f"perturbed cases reported")
    nominal = loops.nominal_cases
    qd = widest_certified_q(learning.freqresp, nominal, certified_set="nominal", **args)
    if qd is None:
        raise InfeasibleDesignError(no_q_message(spec.max_zero_pairs, len(nominal), spec.convergence_margin,
                                                 spec.growth_tolerance))
    return qd, note


def _certified(spec: IlcSpec, learning: Noncausal | None, loops: IlcLoops,
               verify: CaseResponses | None = None) -> IlcFilters:
    """``Q_ILC`` by the table (``L`` too for the robust models) and the certificate on every case; the nominal must pass."""
    ts = loops.ts_s
    qd, note, fir, fit = None, "", None, None
    if spec.learning_model == "robust_fit":
        fit = robust_fit_design(spec, loops, verify=verify)
        learning, betas, q = fit.learning, (), unit_q(ts)
        if not fit.all_certified:
            note = (f"the fitted F is certified on {fit.cases_certified}/{fit.cases_stable} stable cases only "
                    f"(scale {fit.alpha:.3f})")
    elif spec.learning_model == "robust_fir":
        fir = robust_fir_design(spec, loops)
        learning, betas, note = fir.chosen.solution.learning, fir.chosen.betas, fir.note
        q = q_ilc(betas, ts)
    elif not spec.use_q:
        betas, q = (), unit_q(ts)
    elif spec.optimize_q:
        qd, note = _optimised_q(spec, learning, loops)
        betas, q = qd.betas, q_ilc(qd.betas, ts)
    else:
        betas, q = spec.q_betas, q_ilc(spec.q_betas, ts)
    filters = IlcFilters(learning_model=spec.learning_model, learning=learning, q=q, ts_s=ts, betas=tuple(betas),
                         use_q=(spec.use_q or fir is not None) and fit is None,
                         bandwidth_hz=q_bandwidth_hz(betas, ts) if betas else None,
                         q_design=qd, robust_note=note, fir=fir, fit=fit)
    if fir is not None or fit is not None:
        filters = replace(filters, **_lifted_norms(q, learning, loops))
        lifted = filters.case_lifted_norm.get(loops.nominal_id, float("nan"))
    else:
        lifted = lifted_convergence_norm(q, learning, loops.nominal_impulse, loops.lifted_samples)
    cert = (replace(fit.certificate, lifted_norm=lifted) if fit is not None else  # the same eq. 4.9, Q = 1
            convergence_certificate(filters.q_response, learning.freqresp, loops.cases, spec.convergence_margin,
                                    spec.growth_tolerance, lifted_norm=lifted))
    nid = loops.nominal_id
    if not cert.case_passed(nid):
        raise CertificateError(
            f"ILC convergence certificate failed for the simulated plant {nid}: max |1 - Q L T_u| = "
            f"{cert.rho_max[nid]:.4g} (allowed {1 + spec.growth_tolerance:g}), learning-band margin "
            f"{cert.case_margin[nid]:.3g} (required {spec.convergence_margin}); learning would diverge. "
            f"Narrow Q_ILC (ilc.q_betas), enable ilc.use_q / ilc.optimize_q, or lower the margin.")
    peaks = tuple(float(f[np.argmax(np.abs(1 - filters.q_response(f) * learning.freqresp(f) * tu))])
                  for cid, pair in loops.cases.items() if pair is not None and not cert.case_passed(cid)
                  for f, tu in (pair,))
    return replace(filters, certificate=cert, peak_f_hz=peaks)


def _lifted_norms(q: Noncausal, learning: Noncausal, loops: IlcLoops) -> dict:
    """Full-trial and interior-block lifted norms of every stable case, and the worst one's end share.

    The interior block leaves out twice the filters' total preview at each end: the samples where the
    preview runs past the recorded error (zero padding) and the input learnt there acts after the trial; at most
    a quarter of the lifted trial each (a long preview), so that the interior block keeps half of it.
    """
    trim = min(2 * (q.preview_samples + learning.preview_samples), loops.lifted_samples // 4)
    ln = lifted_norms(q, learning, loops.case_impulses, loops.lifted_samples, trim)
    return dict(case_lifted_norm=ln.full, case_lifted_interior_norm=ln.interior, lifted_trim_samples=trim,
                lifted_end_share=ln.end_share)


def nominal_plant_design(spec: IlcSpec, loops: IlcLoops, learning_model: str, *,
                         zpet_spec: ZpetSpec | None = None) -> IlcFilters:
    """``L`` of ``learning_model`` with the widest ``Q_ILC`` certifying the nominal plant, certified on every case.

    Parameters
    ----------
    spec : IlcSpec
        Margin, growth tolerance and zero-pair limit of the certificate.
    loops : IlcLoops
        Nominal loop and plant cases.
    learning_model : {"full", "nominal", "inverse"}
        The learning filter (:func:`learning_filter`).
    zpet_spec : ZpetSpec, optional
        Zero split of the ZPET (``"full"``).

    Raises
    ------
    InfeasibleDesignError
        If the learning filter does not exist or no ``Q_ILC`` certifies the nominal plant.
    """
    nspec = replace(spec, learning_model=learning_model, use_q=True, optimize_q=True, certify_set="nominal")
    learning = learning_filter(learning_model, loops.closed, zpet_spec, loops.feedforward_zpet)
    return _certified(nspec, learning, loops)


def design_ilc(spec: IlcSpec, loops: IlcLoops, *, zpet_spec: ZpetSpec | None = None, certify: bool = True,
               nominal_study: bool = False, alternatives: Sequence[str] = (),
               verify: CaseResponses | None = None) -> IlcDesign:
    """The ZPET-ILC design of one loop (module doc).

    Parameters
    ----------
    spec : IlcSpec
        The ``[ilc]`` table.
    loops : IlcLoops
        Nominal loop, feedforward ZPET and (for a certified design) the plant cases.
    zpet_spec : ZpetSpec, optional
        Zero split of the ZPET learning filter (``learning_model = "full"``).
    certify : bool
        False: ``Q_ILC`` of eq. 4.12 with ``spec.q_betas`` as given, no
        certificate (``use_q``, ``optimize_q`` and ``certify_set`` are not
        consulted; ``loops`` needs no plant cases).
    nominal_study : bool
        Also design the deterministic study's nominal-plant design (stable
        inverse, ``Q_ILC`` certifying the nominal plant).
    alternatives : sequence of str
        Learning models for which to design the nominal-plant design too (a robust model: its design over
        the plant cases, as if deployed).
    verify : Mapping, optional
        The plant cases on the certificate's denser grids (:mod:`designer.synthesis.ilc.verify_grid`): the
        ``"robust_fit"`` correction holds eq. 4.9 there too.

    Raises
    ------
    CertificateError
        If the deployed design does not certify the nominal plant.
    InfeasibleDesignError
        If no ``Q_ILC`` certifies even the nominal plant, or the learning filter does not exist.
    """
    if spec.learning_model in _ROBUST_MODELS and not certify:
        raise SpecError(f"learning_model {spec.learning_model!r} needs the plant cases (a certified design)")
    learning = None if spec.learning_model in _ROBUST_MODELS else learning_filter(
        spec.learning_model, loops.closed, zpet_spec, loops.feedforward_zpet)
    if not certify:
        betas = tuple(spec.q_betas)
        return IlcDesign(deployed=IlcFilters(
            learning_model=spec.learning_model, learning=learning, q=q_ilc(betas, loops.ts_s), ts_s=loops.ts_s,
            betas=betas, bandwidth_hz=q_bandwidth_hz(betas, loops.ts_s) if betas else None))
    deployed = _certified(spec, learning, loops, verify)
    nominal, note = None, ""
    if nominal_study:
        try:
            nominal = nominal_plant_design(spec, loops, "inverse", zpet_spec=zpet_spec)
        except InfeasibleDesignError as exc:
            note = f"no nominal-plant design: {exc}"
    alts = {}
    for model in alternatives:
        try:
            alts[model] = (_certified(replace(spec, learning_model=model), None, loops, verify)
                           if model in _ROBUST_MODELS
                           else nominal_plant_design(spec, loops, model, zpet_spec=zpet_spec))
        except (InfeasibleDesignError, CertificateError):
            alts[model] = None
    return IlcDesign(deployed=deployed, nominal=nominal, nominal_note=note, alternatives=alts)
