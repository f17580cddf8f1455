"""Settings of the ZPET-ILC / norm-optimal ILC comparison (the ``[compare]`` table) and its current limits.

Variants, in report order:

``zpet_ilc``
    The report's law, eq. 4.5, with the ``ilc`` stage's deployed ``L`` and ``Q_ILC``.
``noilc``, ``noilc_constrained``
    Norm-optimal ILC with the ``[noilc]`` weights (nominal design), without
    and with current limits.
``noilc_robust``, ``noilc_robust_constrained``
    The robust design (:func:`~designer.synthesis.ilc.noilc.robust.robust_noilc_design`),
    without and with the same current limits. With ``[noilc.robust] compare``
    (the default) each nominal NOILC variant a list names brings its robust
    counterpart (:func:`with_robust`), except that the constrained one joins
    the robustness study only when listed by name there (each of its runs on
    a mismatched plant is an interior-point update per case); they can also
    be listed by name.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, replace
from typing import Literal

from designer.errors import SpecError
from designer.problem.fields import check_params, param
from designer.problem.spec import Problem
from designer.synthesis.ilc.noilc.spec import NoilcSpec

__all__ = ["VARIANTS", "ROBUST_OF", "CONSTRAINED", "CompareSpec", "CurrentLimits", "with_robust", "without_robust"]

#: Variants of the comparison, in report order.
VARIANTS = ("zpet_ilc", "noilc", "noilc_robust", "noilc_constrained", "noilc_robust_constrained")
#: The robust counterpart of each nominal NOILC variant.
ROBUST_OF = {"noilc": "noilc_robust", "noilc_constrained": "noilc_robust_constrained"}
#: Variants with current limits.
CONSTRAINED = ("noilc_constrained", "noilc_robust_constrained")
#: Default variants of the deterministic comparison (the robust ones join through ``[noilc.robust] compare``).
_DETERMINISTIC = ("zpet_ilc", "noilc", "noilc_constrained")
#: Default variants of the noisy and robustness studies: the constrained update with noisy or mismatched
#: data falls back to the interior point, much costlier than a deterministic constrained update.
_QUICK = ("zpet_ilc", "noilc")


@dataclass(frozen=True, kw_only=True)
class CompareSpec:
    """Comparison settings (the ``[compare]`` table).

    The defaults are the short form of the main run;
    ``problems/nss_ilc_compare.toml`` sets the full-size study.
    """

    trials: int = param(2, doc="trials of the deterministic comparison, every variant", min=2,
                       max=10_000)
    noisy_trials: int = param(2, doc="trials of the noisy comparison (NSS profile); 0: none", min=0,
                             max=10_000)
    noise_runs: int = param(1, doc="independent sets of disturbance realisations in the noisy comparison (run r "
                                   "uses trial indices r * 100000 + j; run 0 those of the ilc stage)", min=1,
                           max=100)
    final_trials: int = param(1, doc="last noisy trials averaged for a final norm", min=1,
                             max=10_000)
    converge_band: float = param(0.1, doc="converged from the trial after which every l2 stays within this "
                                          "fraction of the final l2", gt=0, lt=1)
    robust_trials: int = param(2, doc="deterministic trials on each perturbed plant (0: no robustness study)", min=0,
                              max=10_000)
    robust_cases_suffix: str = param("-k+0", doc="perturbed plants: the cases whose id ends with this (NSS Ver.1: "
                                                 "the 10 models at loop gain +0 %)")
    variants: tuple[str, ...] = param(_DETERMINISTIC, doc="laws of the deterministic comparison")
    noisy_variants: tuple[str, ...] = param(_QUICK, doc="laws of the noisy comparison")
    robust_variants: tuple[str, ...] = param(_QUICK, doc="laws of the robustness study")
    current_limit_rule: Literal["peak", "between"] = param(
        "peak", doc="how current_max_frac / current_step_max_frac set the limits (unless noilc.current_max_a / "
                    "current_step_max_a are given): 'peak': the fraction x the unconstrained NOILC's largest |i| "
                    "(|di|) over its deterministic trials, the first included (below 1 the limit can exclude the "
                    "first trial: no input within it keeps the first trial's error); 'between': the first trial's "
                    "peak + the fraction x (the unconstrained NOILC's largest learned peak - the first trial's), "
                    "the fraction in (0, 1): the limits contain the first trial and bind in learning, so the "
                    "constrained error is monotone on the nominal model",
        choices=("peak", "between"))
    current_max_frac: float = param(0.9, doc="constrained NOILC: the |i| limit's fraction (current_limit_rule; "
                                             "unless noilc.current_max_a is set); 0: none", min=0)
    current_step_max_frac: float = param(0.9, doc="constrained NOILC: the |i_k - i_(k-1)| limit's fraction "
                                                  "(current_limit_rule; unless noilc.current_step_max_a is set); "
                                                  "0: none", min=0)
    constraint_signal: Literal["measured", "model"] = param(
        "measured", doc="current handed to the constrained update: the measured current of the last trial, or the "
                        "nominal model's noise-free current of its input (the same without disturbances)",
        choices=("measured", "model"))

    def __post_init__(self):
        check_params(self)
        for key in ("variants", "noisy_variants", "robust_variants"):
            vals = getattr(self, key)
            for i, v in enumerate(vals):
                if v not in VARIANTS:
                    near = difflib.get_close_matches(v, VARIANTS, n=1)
                    hint = f" (did you mean '{near[0]}'?)" if near else ""
                    raise SpecError(f"{v!r} is not a variant; choose from {list(VARIANTS)}{hint}", key=f"{key}[{i}]")
            if len(set(vals)) != len(vals):
                raise SpecError("a variant is listed twice", key=key)
        if not self.variants:
            raise SpecError("at least one variant is needed", key="variants")
        if self.current_limit_rule == "between":
            for key in ("current_max_frac", "current_step_max_frac"):
                frac = getattr(self, key)
                if frac != 0 and not 0 < frac < 1:
                    raise SpecError(f"{key} = {frac:g}: with current_limit_rule = 'between' the fraction places the "
                                    f"limit between the first trial's peak (0) and the unconstrained NOILC's learned "
                                    f"peak (1); valid: 0 < {key} < 1, or 0 for no limit", key=key)
        if self.noisy_trials and self.final_trials > self.noisy_trials:
            raise SpecError(f"final_trials = {self.final_trials} exceeds noisy_trials = {self.noisy_trials}",
                            key="final_trials")

    @property
    def all_variants(self) -> tuple[str, ...]:
        """Every variant used by any study, in report order."""
        used = set(self.variants) | set(self.noisy_variants if self.noisy_trials else ()) | set(
            self.robust_variants if self.robust_trials else ())
        return tuple(v for v in VARIANTS if v in used)

    def check_problem(self, problem: Problem) -> None:
        """A constrained variant needs a current limit from ``[noilc]`` or a fraction here.

        Parameters
        ----------
        problem : Problem
            The validated problem (its ``[noilc]`` table).
        """
        nspec = problem.section("noilc")
        if not any(v in CONSTRAINED for v in with_robust(self, nspec).all_variants):
            return
        if nspec.constraint_output != "i":
            raise SpecError("the comparison limits the current: noilc.constraint_output must be 'i'",
                            key="noilc.constraint_output")
        amp = nspec.current_max_a is not None or self.current_max_frac > 0
        step = nspec.current_step_max_a is not None or self.current_step_max_frac > 0
        if not (amp or step or nspec.error_band_track is not None):
            raise SpecError("noilc_constrained needs a limit: current_max_frac or current_step_max_frac > 0 (or "
                            "noilc.current_max_a / current_step_max_a / error_band_track)", key="compare.variants")


def with_robust(spec: CompareSpec, nspec: NoilcSpec) -> CompareSpec:
    """``spec`` with the robust counterpart of every nominal NOILC variant added when ``[noilc.robust] compare``.

    ``noilc_robust`` joins every list that names ``noilc``;
    ``noilc_robust_constrained`` joins the deterministic and noisy lists that
    name ``noilc_constrained``, the robustness study only by name (module doc).

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table.
    nspec : NoilcSpec
        The ``[noilc]`` table.
    """
    if not nspec.robust.compare:
        return spec

    def add(vals: tuple[str, ...], of: tuple[str, ...] = tuple(ROBUST_OF)) -> tuple[str, ...]:
        used = set(vals) | {ROBUST_OF[v] for v in vals if v in of}
        return tuple(v for v in VARIANTS if v in used)
    return replace(spec, variants=add(spec.variants), noisy_variants=add(spec.noisy_variants),
                   robust_variants=add(spec.robust_variants, ("noilc",)))


def without_robust(spec: CompareSpec, nspec: NoilcSpec) -> tuple[CompareSpec, NoilcSpec]:
    """``spec`` without the robust NOILC variants and ``nspec`` with ``[noilc.robust] compare`` off.

    Used when the robust design finds no weights: the comparison then runs
    the other variants and reports the failed design.

    Parameters
    ----------
    spec : CompareSpec
        The ``[compare]`` table.
    nspec : NoilcSpec
        The ``[noilc]`` table.
    """
    def drop(vals: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(v for v in vals if v not in ROBUST_OF.values())
    return (replace(spec, variants=drop(spec.variants), noisy_variants=drop(spec.noisy_variants),
                    robust_variants=drop(spec.robust_variants)),
            replace(nspec, robust=replace(nspec.robust, compare=False)))


@dataclass(frozen=True, kw_only=True)
class CurrentLimits:
    """The limits of the constrained NOILC variants and where they come from.

    Parameters
    ----------
    current_max_a : float or None
        ``|i|`` limit [A].
    current_step_max_a : float or None
        ``|i_k - i_{k-1}|`` limit [A per sample].
    error_band_track : float or None
        Error band of the ``[noilc]`` table [track].
    constraint_signal : str
        ``[compare] constraint_signal``.
    reference_peak_current_a, reference_max_current_step_a : float or None
        Largest ``|i|`` and ``|di|`` of the unconstrained NOILC's deterministic trials.
    source_current_max, source_current_step_max : str
        Where each limit comes from.
    """

    current_max_a: float | None
    current_step_max_a: float | None
    error_band_track: float | None
    constraint_signal: str
    reference_peak_current_a: float | None
    reference_max_current_step_a: float | None
    source_current_max: str
    source_current_step_max: str

    def to_dict(self) -> dict:
        """The ``compare.noilc_constrained.limits`` summary keys."""
        return {"current_max_a": self.current_max_a, "current_step_max_a": self.current_step_max_a,
                "error_band_track": self.error_band_track, "constraint_signal": self.constraint_signal,
                "reference_peak_current_a": self.reference_peak_current_a,
                "reference_max_current_step_a": self.reference_max_current_step_a,
                "source": {"current_max_a": self.source_current_max,
                           "current_step_max_a": self.source_current_step_max}}

    def spec_for(self, nspec: NoilcSpec) -> NoilcSpec:
        """``nspec`` with these limits and the structured solver (unless it names the dense one).

        Parameters
        ----------
        nspec : NoilcSpec
            The weights of the law.
        """
        return replace(nspec, current_max_a=self.current_max_a, current_step_max_a=self.current_step_max_a,
                       solver="structured" if nspec.solver in ("auto", "riccati") else nspec.solver)
