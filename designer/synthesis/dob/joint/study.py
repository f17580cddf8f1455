"""The joint DOB study as one call: nominal and robust structure searches, fixed-structure table, certificates.

:func:`search_jointly` runs what the ``dob_joint`` stage reports:

* the structure search of :mod:`~designer.synthesis.dob.joint.search` on the
  nominal plant and, with ``robust``, with the bound imposed on every plant of
  the perturbed set at once, each with its trade-off curve against the notch
  width;
* the fixed structures of :data:`FIXED_TABLE` (no shaping, the report's three
  notches, the report's notches plus a 5 kHz notch) by the closed form, on a
  plain log grid (as the reference values were measured) and on the
  resonance-resolving grid;
* the dense-grid certificates (:func:`~designer.synthesis.dob.joint.certify.certify_design`)
  of every returned design on the plants it claims.

The records :class:`StudyRow` and :class:`JointStudy` carry the deployed
designs (:mod:`~designer.synthesis.dob.joint.deploy`) together with the
writing-region errors the stage's single-spiral runs measure for them.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np

from designer.plants.modal import DiscretePlant
from designer.plants.spec import PlantModel
from designer.synthesis.dob.controller import DobController
from designer.synthesis.dob.joint.certify import DesignCertificate, certify_design
from designer.synthesis.dob.joint.evaluate import design_grid, log_design_grid
from designer.synthesis.dob.joint.global_study import GlobalStudy
from designer.synthesis.dob.joint.search import StructureProblem, fixed_design
from designer.synthesis.dob.joint.spec import Candidate, DobJointSpec, JointDesign, SearchResult, candidate_modes
from designer.synthesis.dob.notch import Notch
from designer.synthesis.dob.shaping import ShapingSpec, design_shaping

__all__ = ["FIXED_TABLE", "TableRow", "JointSearch", "StudyRow", "JointStudy", "fit_start", "fixed_table",
           "search_jointly"]

#: Fixed structures reproduced by the closed form: ``(label, reference cutoff [Hz], where it binds)``. The
#: reference cutoffs were measured independently on a plain log grid 10 Hz - 13.2 kHz with the bound < 1.
FIXED_TABLE: tuple[tuple[str, float, str], ...] = (
    ("standard DOB (no shaping), m = 0", 515.0, "the 4.1 kHz mode"),
    ("the report's three notches, m = 2", 1500.0, "the 5 kHz mode"),
    ("plus a 5 kHz notch, x4 = 0.02, m = 2", 3200.0, "just below 5 kHz"),
    ("plus a 5 kHz notch, x4 = 0.03, m = 2", 3200.0, "just below 5 kHz"),
    ("plus a 5 kHz notch, x4 = 0.05, m = 2", 3200.0, "just below 5 kHz"))


@dataclass(frozen=True, kw_only=True)
class TableRow:
    """One fixed structure of :data:`FIXED_TABLE`, on both grids.

    Parameters
    ----------
    label : str
        The structure.
    reference_q_cutoff_hz : float
        The independently measured cutoff [Hz].
    reference_binds_at : str
        Where it binds, in words.
    log_grid, resolved_grid : JointDesign
        The closed-form cutoff on the plain log grid and on the resonance-resolving grid.
    """

    label: str
    reference_q_cutoff_hz: float
    reference_binds_at: str
    log_grid: JointDesign
    resolved_grid: JointDesign


@dataclass(frozen=True, kw_only=True)
class JointSearch:
    """The searches, the fixed-structure table and the certificates of the joint study.

    Parameters
    ----------
    nominal, robust : SearchResult or None
        The two searches (``robust`` ``None`` without a plant set or with ``robust = false``).
    nominal_cert, robust_cert, nominal_all_cert, reference_cert : DesignCertificate or None
        Dense-grid certificates: nominal design on the nominal plant and on the
        whole set, robust design on the whole set, the report's design on the nominal plant.
    table : tuple of TableRow
        The fixed structures.
    table_log_points, table_resolved_points : int
        Points of the table's plain log grid and resonance-resolving grid.
    width_nominal, width_robust : tuple of JointDesign
        Cutoff against the largest notch coefficient (``spec.width_caps``).
    returned_certs : tuple of DesignCertificate
        Certificates of the other returned designs (per notch count, width curves).
    cases : tuple of (str, DiscretePlant)
        The plant set (nominal first) the robust search and the certificates used.
    times_s : Mapping[str, float]
        Wall time of the parts [s] (``nominal_search_s``, ``robust_search_s``, ``certificates_s``).
    """

    nominal: SearchResult
    robust: SearchResult | None
    nominal_cert: DesignCertificate
    robust_cert: DesignCertificate | None
    nominal_all_cert: DesignCertificate
    reference_cert: DesignCertificate | None
    table: tuple[TableRow, ...]
    table_log_points: int
    table_resolved_points: int
    width_nominal: tuple[JointDesign, ...]
    width_robust: tuple[JointDesign, ...]
    returned_certs: tuple[DesignCertificate, ...]
    cases: tuple[tuple[str, DiscretePlant], ...] = field(default=(), repr=False)
    times_s: Mapping[str, float] = field(default_factory=dict, compare=False)
    global_search: GlobalStudy | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "times_s", MappingProxyType(dict(self.times_s)))


@dataclass(frozen=True, kw_only=True)
class StudyRow:
    """One design of the consequence study: its deployment and its noisy single-spiral error.

    Parameters
    ----------
    label : str
        Design name.
    q_cutoff_hz : float
        Equivalent Q cutoff [Hz].
    controller : DobController or None
        The controller (``None`` if no PD met the loop limits).
    pd_crossover_hz : float
        PD crossover [Hz] (NaN without a PD).
    stable_cases : int
        Closed-loop stable plants of the set.
    n_cases : int
        Plants checked.
    max_error_tp, std_error_tp : float
        Writing-region max and sigma of the error, means over the seeds [TP].
    max_error_per_seed_tp, std_error_per_seed_tp : tuple of float
        Per seed [TP].
    note : str
        Why a design was not simulated, or which loop limits were relaxed.
    s_dob_peak_db : float
        Peak of the DOB's own sensitivity on the nominal plant [dB].
    """

    label: str
    q_cutoff_hz: float
    controller: DobController | None = field(repr=False)
    pd_crossover_hz: float = float("nan")
    stable_cases: int = 0
    n_cases: int = 0
    max_error_tp: float = float("nan")
    std_error_tp: float = float("nan")
    max_error_per_seed_tp: tuple[float, ...] = ()
    std_error_per_seed_tp: tuple[float, ...] = ()
    note: str = ""
    s_dob_peak_db: float = float("nan")


@dataclass(frozen=True, kw_only=True)
class JointStudy:
    """What the ``dob_joint`` stage found (its ``data``).

    Parameters
    ----------
    search : JointSearch
        Searches, table and certificates.
    study : tuple of StudyRow
        Consequence study (empty when not run).
    n_seeds : int
        Disturbance seeds of the study.
    times_s : Mapping[str, float]
        Wall time of every part of the stage [s] (the search's and ``study_s``).
    global_search : GlobalStudy or None
        The global feasibility search at ``[dob_joint] global_target_hz`` over the deployed DOB's search
        (:func:`~designer.synthesis.dob.joint.global_study.global_study`; ``None``: not asked).
    """

    search: JointSearch
    study: tuple[StudyRow, ...] = ()
    n_seeds: int = 0
    times_s: Mapping[str, float] = field(default_factory=dict, compare=False)
    global_search: GlobalStudy | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "times_s", MappingProxyType(dict(self.times_s)))


def fit_start(plant: PlantModel, shaping_spec: ShapingSpec, candidates: Sequence[Candidate]) -> np.ndarray:
    """Eq. 3.25 magnitude fit over every candidate: the start ``x_i`` of the searches.

    Parameters
    ----------
    plant : PlantModel
        Plant with a modal model.
    shaping_spec : ShapingSpec
        The ``[shaping]`` table (fitting band, grid, magnitudes).
    candidates : sequence of Candidate
        The candidate modes (all notched in the fit).
    """
    sspec = replace(shaping_spec, modes_hz=tuple(c.f_hz for c in candidates), notch_zeta=(), grid_search_points=4)
    return np.array(design_shaping(plant, sspec).x)


def fixed_table(plant: PlantModel, spec: DobJointSpec) -> tuple[tuple[TableRow, ...], int, int]:
    """The structures of :data:`FIXED_TABLE` on the plain log grid and the resonance-resolving grid.

    Parameters
    ----------
    plant : PlantModel
        Plant with a modal model (the notches take the modes' dampings).
    spec : DobJointSpec
        Grids, the reference notches and the table's margin.

    Returns
    -------
    (tuple of TableRow, int, int)
        The rows and the points of the two grids.
    """
    ts = plant.ts_s
    g_log = log_design_grid([plant.discrete], plant.nominal_gain, ts, spec.grid_f_min_hz,
                            min(13199.0, 0.5 / ts * (1 - 1e-5)), spec.table_log_points)
    g_res = design_grid([plant.discrete], plant.nominal_gain, ts, spec.grid_f_min_hz, spec.grid_points,
                        spec.resonance_points)
    ref = [Notch(f, 0.02, x) for f, x in zip(spec.reference_modes_hz, spec.reference_x)]
    zeta = {m.f_hz: m.zeta for m in plant.continuous.modes}
    ref = [Notch(n.f_hz, zeta.get(n.f_hz, n.zeta), n.x) for n in ref]
    structures = (([], 0), (ref, spec.reference_delay_steps),
                  *[(sorted(ref + [Notch(5000.0, zeta.get(5000.0, 0.001), x4)], key=lambda n: n.f_hz), 2)
                    for x4 in (0.02, 0.03, 0.05)])
    rows = []
    for (label, reference, binds), (notches, m) in zip(FIXED_TABLE, structures):
        rows.append(TableRow(label=label, reference_q_cutoff_hz=reference, reference_binds_at=binds,
                             log_grid=fixed_design(g_log, notches, m, "binomial3", spec, label,
                                                   margin=spec.table_margin),
                             resolved_grid=fixed_design(g_res, notches, m, "binomial3", spec, label,
                                                        margin=spec.table_margin)))
    return tuple(rows), g_log.size, g_res.size


def search_jointly(plant: PlantModel, spec: DobJointSpec, shaping_spec: ShapingSpec) -> JointSearch:
    """Nominal and robust structure searches, the fixed-structure table and every certificate (module doc).

    Parameters
    ----------
    plant : PlantModel
        Plant with a modal model and its perturbed set (nominal first).
    spec : DobJointSpec
        The ``[dob_joint]`` table.
    shaping_spec : ShapingSpec
        The ``[shaping]`` table (the eq. 3.25 fit that starts the searches).
    """
    ts, k0 = plant.ts_s, plant.nominal_gain
    cases = plant.case_models() or [(plant.name, plant.discrete)]
    times = {}
    t0 = time.perf_counter()
    cands = candidate_modes(plant, spec)
    x0 = fit_start(plant, shaping_spec, cands)
    g_nom = design_grid([plant.discrete], k0, ts, spec.grid_f_min_hz, spec.grid_points, spec.resonance_points)
    pn = StructureProblem(g_nom, cands, spec, spec.tune_centre, spec.tune_zeta, spec.working_points, x0, "nominal")
    nom = pn.search(ipopt=spec.screen_ipopt, polish=0 if spec.screen_ipopt else spec.polish_structures)
    width_nom = pn.width_curve(nom.best.structure, spec.width_caps) if nom.best.structure else ()
    times["nominal_search_s"] = time.perf_counter() - t0
    rob, width_rob = None, ()
    if spec.robust and len(cases) > 1:
        t1 = time.perf_counter()
        g_rob = design_grid([c for _, c in cases], k0, ts, spec.grid_f_min_hz, spec.robust_grid_points,
                            spec.resonance_points)
        pr = StructureProblem(g_rob, cands, spec, spec.robust_tune_centre, spec.robust_tune_zeta,
                              spec.robust_working_points, x0, "robust", spec.robust_bound_point_stride)
        rob = pr.search(ipopt=spec.robust_screen_ipopt, polish=spec.polish_structures)
        if rob.best.structure:
            width_rob = pr.width_curve(rob.best.structure, spec.width_caps, ipopt=spec.robust_screen_ipopt)
        times["robust_search_s"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    table, n_log, n_res = fixed_table(plant, spec)
    c_nom = certify_design(nom.best, cases[:1], k0, ts, spec)
    c_nom_all = certify_design(nom.best, cases, k0, ts, spec)
    c_rob = certify_design(rob.best, cases, k0, ts, spec) if rob is not None else None
    c_ref = certify_design(nom.reference, cases[:1], k0, ts, spec) if nom.reference is not None else None
    # every other returned design (per notch count, width curve) on the plants it claims
    others = [certify_design(d, cases[:1], k0, ts, spec) for d in list(nom.per_count) + list(width_nom)
              if d is not None]
    if rob is not None:
        others += [certify_design(d, cases, k0, ts, spec) for d in list(rob.per_count) + list(width_rob)
                   if d is not None]
    times["certificates_s"] = time.perf_counter() - t2
    return JointSearch(nominal=nom, robust=rob, nominal_cert=c_nom, robust_cert=c_rob, nominal_all_cert=c_nom_all,
                       reference_cert=c_ref, table=table, table_log_points=n_log, table_resolved_points=n_res,
                       width_nominal=width_nom, width_robust=width_rob, returned_certs=tuple(others),
                       cases=tuple(cases), times_s=times)
