"""Norm-optimal iterative learning control (NOILC) as QPs, for full trials.

Trial model (report ch. 4, eq. 4.5-4.6, lifted): ``e_{j+1} = e_j - G (u_{j+1} - u_j)``,
``z_{j+1} = z_j + G_z (u_{j+1} - u_j)``; each update minimises
``We ||F e_{j+1}||^2 + Ws ||u_{j+1} - u_j||^2 + Wr ||u_{j+1}||^2`` subject to
output amplitude / step limits and an error band (:mod:`.spec`).

Solvers, all returning :class:`NoilcUpdate` with a KKT certificate
(:class:`KktResiduals`: the accuracy it guarantees, a bound on the trial
cost's excess over the optimum and on ``||du - du*||``, per update):

=========================  ==========================================  ===========
law                        method                                      cost/trial
=========================  ==========================================  ===========
:class:`RiccatiNoilc`      exact LQ/Riccati form, no constraints       O(N n)
:class:`StructuredNoilc`   active set / interior point on Riccati      O(N n^2) x rounds
:func:`solve_piqp`         sparse state-space QP, PIQP (the            O(N n^3) x iterations
                           structured law's fallback, the reference
                           at full length)
:class:`DenseNoilc`        lifted QP, cvxpy + Clarabel (reference)     O(N^3)
:func:`dense_direct_update` lifted closed form (numpy), no constraints  O(N^3)
=========================  ==========================================  ===========

Limits against the first trial (:func:`limit_diagnosis`): whether the
first trial lies within them and the smallest error any input within them
gives on the model (:mod:`.feasibility`).

Robust design (:func:`robust_noilc_design`): the change weight, an input
weight on the learnt input ``u - u_1`` and a low-pass on the error chosen
so that the update contracts on every plant case (:mod:`.contraction`);
:class:`LearntInputLaw` applies the input weight to ``u - u_1``.

Entry points: :func:`noilc_law` (closed loop + :class:`NoilcSpec` -> law),
:func:`noilc_problem`, :func:`nominal_trials`, :func:`robust_noilc_design`.
Heavy modules (numba, cvxpy, piqp) load on first use.

Modules, in the order of the design flow: :mod:`.spec` (the ``[noilc]``
table and its limits), :mod:`.model` (trial model), :mod:`.schur` and
:mod:`.modal` (its well-scaled block-diagonal realisation),
:mod:`.augmented` and :mod:`.problem` (the per-trial QP), :mod:`.riccati`
(unconstrained law), :mod:`.ipm` (constrained law) with :mod:`.polish`,
:mod:`.exact` (active-set rounds) and :mod:`.interior` (interior point),
:mod:`.sparse_qp` (PIQP), :mod:`.feasibility`, :mod:`.dense` (lifted reference), :mod:`.trials`
and :mod:`.law`, :mod:`.contraction` and :mod:`.robust` (robust design); the numba
loops in :mod:`._kernels`, :mod:`._modal_kernels` and :mod:`._ipm_ops`.
"""

from __future__ import annotations

import importlib

from designer.synthesis.ilc.noilc.spec import ErrorBand, NoilcSpec, OutputLimit, RobustNoilcSpec

__all__ = [
    "NoilcSpec", "RobustNoilcSpec", "OutputLimit", "ErrorBand",
    "TrialModel", "ModalRealisation", "modal_form", "BlockSchur", "block_diagonal_schur",
    "NoilcProblem", "ConstraintRow", "noilc_problem",
    "NoilcUpdate", "KktResiduals",
    "RiccatiNoilc", "StructuredNoilc", "DenseNoilc", "dense_direct_update", "lifted_qp", "LiftedQp",
    "UpdateLaw", "NominalTrials", "nominal_trials", "noilc_law", "law_for_problem", "LearntInputLaw",
    "solve_piqp", "PiqpSolution", "LimitDiagnosis", "limit_diagnosis", "RobustNoilcDesign", "robust_noilc_design", "ContractionCertificate",
]

_LAZY = {
    "TrialModel": "model", "ModalRealisation": "modal", "modal_form": "modal", "BlockSchur": "schur",
    "block_diagonal_schur": "schur",
    "NoilcProblem": "problem", "ConstraintRow": "augmented", "noilc_problem": "problem",
    "NoilcUpdate": "result", "KktResiduals": "result",
    "RiccatiNoilc": "riccati", "StructuredNoilc": "ipm",
    "DenseNoilc": "dense", "dense_direct_update": "dense", "lifted_qp": "dense", "LiftedQp": "dense",
    "UpdateLaw": "trials", "NominalTrials": "trials", "nominal_trials": "trials",
    "noilc_law": "law", "law_for_problem": "law", "LearntInputLaw": "law",
    "solve_piqp": "sparse_qp", "PiqpSolution": "sparse_qp",
    "LimitDiagnosis": "feasibility", "limit_diagnosis": "feasibility",
    "RobustNoilcDesign": "robust", "robust_noilc_design": "robust", "ContractionCertificate": "contraction",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        mod = importlib.import_module(f"designer.synthesis.ilc.noilc.{_LAZY[name]}")
        return getattr(mod, name)
    raise AttributeError(f"module 'designer.synthesis.ilc.noilc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
