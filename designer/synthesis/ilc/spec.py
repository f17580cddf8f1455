"""The ``[ilc]`` table: how the ZPET-ILC design of report chapter 4 is chosen and studied."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from designer.problem.fields import check_params, param

__all__ = ["IlcSpec"]


@dataclass(frozen=True, kw_only=True)
class IlcSpec:
    """ZPET-ILC settings (the ``[ilc]`` table)."""

    trials: int = param(14, doc="trials of the deterministic study (Fig. 4.9, 4.10)", min=2,
                       max=10_000)
    noisy_trials: int = param(30, doc="trials of the noisy study (Fig. 4.11-4.13)", min=2,
                             max=10_000)
    q_betas: tuple[float, ...] = param((-0.3, -0.7), doc="zero-pair parameters b_i of Q_ILC (eq. 4.12)",
                                       gt=-1.0, lt=1.0, max_len=16)
    optimize_q: bool = param(True, doc="choose the b_i for the widest Q_ILC bandwidth that certifies")
    convergence_margin: float = param(0.05, doc="normalised convergence margin required", min=0.0, lt=1.0)
    rro_boost: float = param(10.0, doc="scale of nu in the enhanced-repetitive case (Fig. 4.13)", min=0.0)
    use_q: bool = param(True, doc="apply Q_ILC (false: Q = 1, to show what the certificate catches)")
    learning_model: Literal["full", "nominal", "inverse", "robust_fir", "robust_fit"] = param(
        "full", doc="L = ZPET of the full nominal-plant closed loop, of eq. 3.28's nominal loop (the report), the "
                    "two-sided stable inverse of the full nominal-plant loop (offline; L T_u = 1 for that plant), "
                    "the FIR of fir_taps taps chosen with Q_ILC by a second-order cone program over every stable "
                    "plant case, or a long FIR fitted by least squares to the learning bound's optimal "
                    "F = Q L over every stable plant case, scaled into its certificate (Q_ILC = 1)")
    deterministic_design: Literal["nominal", "deployed"] = param(
        "nominal", doc="design of the deterministic study (Fig. 4.9, 4.10), the report's disturbance-free nominal "
                       "plant: 'nominal' = L the stable inverse of the nominal-plant loop and the widest Q_ILC "
                       "certifying that plant; 'deployed' = the L and Q of the noisy and chapter-5 studies (both "
                       "are run and reported)")
    growth_tolerance: float = param(
        1e-3, doc="largest per-trial growth factor - 1 allowed for any component (perturbed cases)", min=0.0)
    certify_set: Literal["perturbed", "nominal"] = param(
        "perturbed", doc="plant set the Q_ILC optimisation must certify (falls back to nominal if infeasible)")
    max_zero_pairs: int = param(8, doc="largest number of Q_ILC zero pairs the optimisation may use", min=1, max=16)

    fir_taps: int = param(61, doc="taps of the robust FIR learning filter (learning_model 'robust_fir')", min=3,
                          max=401)
    fir_preview_samples: int = param(30, doc="preview of the robust FIR learning filter [samples]", min=0,
                                     max=400)
    fir_q_stop_frac: tuple[float, ...] = param(
        (1.0, 0.8, 0.65, 0.5), doc="candidate Q_ILC stop bands of 'robust_fir', widest first: the fir_q_pairs zero "
                                   "pairs spread over [frac x Nyquist, Nyquist] (1: eq. 4.10 alone)",
        gt=0.0, max=1.0, max_len=16)
    fir_q_pairs: int = param(2, doc="zero pairs of each candidate Q_ILC of 'robust_fir'", min=1, max=8)
    fir_q_band: float = param(0.5, doc="Q_ILC level from which 'robust_fir' bounds the contraction (learning band)",
                              gt=0.0, lt=1.0)
    fir_robust_gamma: float = param(
        0.6, doc="largest contraction |1 - L T_u| allowed in the learning band on every perturbed case: the widest "
                 "Q_ILC candidate meeting it (and certified) is deployed", gt=0.0, max=1.0)
    fir_robust_weight: float = param(1.0, doc="weight of the perturbed cases' contraction in the objective",
                                     min=0.0, max=1e3)
    bound_margins: tuple[float, ...] = param(
        (), doc="other certificate margins m for which the learning bound is also computed (the trade-off of "
                "speed of learning against robustness in the bound's table; each costs one bound)",
        min=0.0, lt=1.0, max_len=8)
    compare_robust_fir: bool = param(
        False, doc="with 'robust_fit' deployed, also design 'robust_fir' (the fir_* keys) over the plant cases for "
                   "the learning-filter table (its cone program's time)")

    def __post_init__(self):
        check_params(self)
