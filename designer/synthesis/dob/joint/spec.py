"""Records of the joint DOB structure search: the ``[dob_joint]`` table, candidates, structures, designs, results.

See :mod:`designer.synthesis.dob.joint.search` for the search itself and
:mod:`designer.synthesis.dob.joint.certify` for the dense-grid certificates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from designer.errors import SpecError
from designer.lti.zpk import Zpk
from designer.plants.spec import PlantModel
from designer.problem.fields import check_params, param
from designer.synthesis.dob.controller import Q_FAMILIES, q_filter
from designer.synthesis.dob.notch import Notch, shaping_filter

__all__ = ["DobJointSpec", "Candidate", "Structure", "JointDesign", "StructureRecord", "SearchResult",
           "candidate_modes"]


@dataclass(frozen=True, kw_only=True)
class DobJointSpec:
    """The ``[dob_joint]`` table: joint structure / Q-filter search, deployment and consequence study."""

    candidate_modes_hz: tuple[float, ...] = param((), doc="plant modes that may get a notch; empty: every plant "
                                                       "mode in [band_min_hz, Nyquist)", unit="Hz", gt=0)
    band_min_hz: float = param(1000.0, doc="lowest candidate mode (automatic candidates)", unit="Hz", gt=0)
    max_notches: int = param(5, doc="largest number of notches searched", min=0, max=12)
    notch_cost: float = param(0.02, doc="cost per notch in units of ln(cutoff) (order; 0.02: a notch must raise "
                                        "the cutoff by 2 %)", min=0)
    phase_cost_per_deg: float = param(0.001, doc="cost per degree of shaping-filter phase lag at phase_ref_hz",
                                      min=0)
    phase_ref_hz: float = param(1000.0, doc="frequency of the phase-lag cost (below the cutoff)", unit="Hz", gt=0)
    delay_cost: float = param(0.01, doc="cost per added delay step, in units of ln(cutoff) (the outer loop sees "
                                        "the delay of G_n)", min=0)
    q_families: tuple[str, ...] = param(("binomial3", "binomial4", "butterworth3"),
                                        doc="Q families searched (designer.synthesis.dob.controller.Q_FAMILIES)")
    delay_steps_range: tuple[int, ...] = param((0, 5), doc="[m_min, m_max] of the added delay (eq. 3.27)", min=0,
                                            max=50, max_len=2)
    margin: float = param(0.05, doc="small-gain margin: |Q Delta| <= 1 - margin", min=0, lt=1)
    x_max: float = param(0.9, doc="largest notch coefficient x_i (eq. 3.26: x < 1)", gt=0, lt=1)
    tune_centre: bool = param(False, doc="nominal search: notch centres are variables too")
    tune_zeta: bool = param(False, doc="nominal search: numerator dampings are variables too")
    centre_range: float = param(0.1, doc="tuned centres within (1 +- centre_range) x the mode frequency", gt=0,
                                lt=0.5)
    zeta_max: float = param(0.3, doc="largest tuned numerator damping (shallower notch)", gt=0, lt=1)
    robust: bool = param(True, doc="also search with the bound imposed on every plant of the perturbed set")
    robust_tune_centre: bool = param(True, doc="robust search: notch centres are variables")
    robust_tune_zeta: bool = param(True, doc="robust search: numerator dampings are variables (depth for width)")
    grid_f_min_hz: float = param(10.0, doc="lowest design-grid frequency (also the start of the table's plain log "
                                           "grid)", unit="Hz", gt=0)
    grid_points: int = param(1500, doc="log points of the design grid per plant (plus points at resonances)",
                             min=100, max=100_000)
    resonance_points: int = param(25, doc="grid points across each lightly damped plant pole", min=3,
                                 max=1000)
    verify_factor: int = param(10, doc="the certificate grid is this many times denser", min=2,
                               max=100)
    robust_grid_points: int = param(750, doc="log points of the robust design grid per plant (plus points at "
                                             "resonances); the certificate uses grid_points x verify_factor",
                                    min=100, max=100_000)
    working_points: int = param(64, doc="working-set size of the nominal NLP (exchange method)", min=10,
                               max=10_000)
    robust_working_points: int = param(200, doc="working-set size of the robust NLP", min=10,
                                      max=10_000)
    screen_ipopt: bool = param(True, doc="nominal search: every structure not pruned is refined by IPOPT")
    robust_screen_ipopt: bool = param(False, doc="robust search: every structure by IPOPT (false: coordinate "
                                                 "search, then IPOPT for the best ones)")
    polish_starts: int = param(5, doc="starts of each re-optimised structure (from 3 on with generic starts)",
                               min=1, max=100)
    polish_structures: int = param(6, doc="best structures re-optimised with every start and IPOPT after the "
                                          "search (with the best of each notch count)", min=0, max=1000)
    exchange_rounds: int = param(8, doc="largest number of exchange rounds per NLP start", min=1,
                                 max=1000)
    coord_points: int = param(10, doc="values per coordinate in the coordinate search", min=3,
                              max=1000)
    coord_sweeps: int = param(2, doc="sweeps of the coordinate search", min=1, max=100)
    starts: int = param(2, doc="best starts (fit, the report's x, best nested structure) each refined by the "
                               "coordinate search and IPOPT", min=1, max=100)
    bound_splits: tuple[int, ...] = param((2, 4), doc="branch and bound: successive cuts of each notch's x range "
                                                      "used to tighten a structure's bound before optimising it",
                                          min=1, max=64, max_len=10)
    bound_point_stride: int = param(1, doc="bounds use every n-th grid point per plant plus its resonance peaks "
                                           "(fewer points: a looser but still valid bound)", min=1,
                                    max=10_000)
    robust_bound_point_stride: int = param(1, doc="bound_point_stride of the robust search (1: every point)", min=1,
                                           max=10_000)
    width_caps: tuple[float, ...] = param((0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.9),
                                          doc="trade-off curve: largest allowed notch coefficient x", gt=0, lt=1,
                                          max_len=100)
    cutoff_max_hz: float | None = param(None, doc="largest equivalent cutoff searched (default 0.9 x Nyquist)",
                                        unit="Hz", gt=0)
    reference_modes_hz: tuple[float, ...] = param((4100.0, 8200.0, 12300.0),
                                                  doc="the report's notched modes (fixed reference design)",
                                                  unit="Hz", gt=0)
    reference_x: tuple[float, ...] = param((0.41, 0.29, 0.37), doc="the report's notch coefficients", gt=0, lt=1)
    reference_delay_steps: int = param(2, doc="the report's added delay (eq. 3.27)", min=0, max=50)
    table_log_points: int = param(4000, doc="points of the plain log grid of the fixed-structure table", min=100,
                                  max=200_000)
    table_margin: float = param(0.0, doc="margin of the fixed-structure table (its reference values: bound < 1)",
                                min=0, lt=1)
    deploy_max_optimised: int = param(20, doc="deployed DOB ([dob] deploy = \"joint\"): structures optimised at "
                                               "most by the branch and bound over the plant set (the others are "
                                               "pruned by their bound or reported open with it)", min=1, max=10_000)
    deploy_grid_points: int = param(400, doc="deployed DOB: log points of the search grid per plant (plus "
                                             "resonance_points at every plant pole); the certificates use "
                                             "grid_points x verify_factor from grid_f_min_hz", min=100,
                                  max=100_000)
    deploy_grid_f_min_hz: float = param(100.0, doc="deployed DOB: lowest frequency of the search grid (below it "
                                                   "the plant is its rigid body and neither limit binds; the "
                                                   "certificate grid starts at grid_f_min_hz)", unit="Hz", gt=0)
    deploy_polish: int = param(3, doc="deployed DOB: best structures re-optimised with more starts", min=0,
                               max=1000)
    deploy_close: bool = param(False, doc="deployed DOB: after the budget, optimise every structure still open "
                                          "(coordinate search on the screening points, value on the whole grid): "
                                          "every structure is then optimised or pruned by its bound")
    reach_max_leaves: int = param(200, doc="deployed DOB with [dob] target_cutoff_hz: sub-boxes per structure "
                                           "of the branch and bound in the notch parameters that proves the target "
                                           "out of reach, pooled over the structures and spent on the highest bound "
                                           "first (a structure not refuted within them stays open with its bound)",
                                  min=1, max=10_000_000)
    global_target_hz: float | None = param(None, doc="side study: global search (differential evolution, fixed "
                                                     "seed) of each structure's notch parameters for a design at "
                                                     "this equivalent cutoff under both DOB limits, and bisection "
                                                     "below it when none is found (none: not run)", unit="Hz", gt=0)
    global_structures: int = param(8, doc="global search: structures searched in full (the best of a short "
                                          "screening run of every structure whose bound reaches the target)",
                                   min=1, max=10_000)
    global_seed: int = param(1, doc="global search and the deployed DOB's global step: seed of every evolution",
                             min=0, max=2**32 - 1)
    global_maxiter: int = param(120, doc="global search: generations per round (screening: a fifth)", min=1,
                                max=100_000)
    global_bisect_steps: int = param(4, doc="global search: bisection steps in ln f_c below the target", min=0,
                                     max=50)
    deploy_global_target_hz: float | None = param(None, doc="deployed DOB: global step after the branch and "
                                                            "bound when its certified cutoff is below this "
                                                            "equivalent cutoff (differential evolution at it on "
                                                            "the local optimum's notch set and its supersets by "
                                                            "one candidate, then the coordinate search from what "
                                                            "it finds; a design certified at or above it is "
                                                            "deployed, the best J of those; none: no step)",
                                                  unit="Hz", gt=0)
    deploy_global_structures: int = param(3, doc="deployed DOB, global step: structures searched at most (in "
                                                 "increasing violation of their seeds at the target; the step "
                                                 "stops at the first that reaches it)", min=1, max=1000)
    deploy_global_maxiter: int = param(150, doc="deployed DOB, global step: generations per structure at most",
                                       min=1, max=100_000)
    deploy_global_popsize: int = param(10, doc="deployed DOB, global step: population per free search dimension",
                                       min=1, max=1000)
    deploy_global_slack: float = param(0.005, doc="deployed DOB, global step: an evolution stops once its best "
                                                  "design meets both limits at the target with this relative "
                                                  "slack at every point of the search grid (v < -slack)",
                                       min=0, lt=0.5)
    study: bool = param(True, doc="run the single-spiral consequence study of the designs")
    study_cutoff_fractions: tuple[float, ...] = param((0.5, 0.75), doc="the joint designs are also studied with "
                                                                     "their Q cutoff scaled by these factors "
                                                                     "(error against the cutoff, same structure)",
                                                      gt=0, lt=1)
    study_same_pd_bandwidth: bool = param(True, doc="also study every design with its PD crossover held at most "
                                                    "at the dob stage's (equal feedback bandwidth)")

    def __post_init__(self) -> None:
        check_params(self)
        bad = [f for f in self.q_families if f not in Q_FAMILIES]
        if bad or not self.q_families:
            raise SpecError(f"unknown Q families {bad}; valid: {sorted(Q_FAMILIES)}", key="q_families")
        if len(self.delay_steps_range) != 2 or self.delay_steps_range[0] > self.delay_steps_range[1]:
            raise SpecError(f"delay_steps_range must be [m_min, m_max], got {list(self.delay_steps_range)}",
                            key="delay_steps_range")
        if len(self.reference_x) != len(self.reference_modes_hz):
            raise SpecError(f"reference_x has {len(self.reference_x)} entries, reference_modes_hz "
                            f"{len(self.reference_modes_hz)}", key="reference_x")

    @property
    def delays(self) -> tuple[int, ...]:
        """Delays searched."""
        return tuple(range(self.delay_steps_range[0], self.delay_steps_range[1] + 1))


@dataclass(frozen=True, kw_only=True)
class Candidate:
    """A plant mode that may get a notch.

    Parameters
    ----------
    f_hz : float
        Mode frequency [Hz] (the notch's nominal centre).
    zeta : float
        Mode damping (the notch's nominal numerator damping).
    peak_db : float
        Peak of the mode alone over ``K0 / w^2`` [dB] (:func:`~designer.synthesis.dob.shaping.select_modes`).
    """

    f_hz: float
    zeta: float
    peak_db: float


def candidate_modes(plant: PlantModel, spec: DobJointSpec) -> tuple[Candidate, ...]:
    """Candidate modes of a modal plant: the listed ones, or every mode in ``[band_min_hz, Nyquist)``.

    Parameters
    ----------
    plant : PlantModel
        Plant with a modal continuous model.
    spec : DobJointSpec
        Candidate settings.
    """
    modes = getattr(plant.continuous, "modes", None)
    if not modes:
        raise SpecError("the structure search needs a modal plant model (its modes are the notch candidates)",
                        key="plant")
    nyq = 0.5 / plant.ts_s
    flex = [m for m in modes if m.f_hz > 0]
    if spec.candidate_modes_hz:
        out = []
        for f in spec.candidate_modes_hz:
            m = min(flex, key=lambda mm: abs(mm.f_hz - f))
            if abs(m.f_hz - f) > 1e-6 * f:
                raise SpecError(f"{f:g} Hz is not a mode of the plant; modes: {[mm.f_hz for mm in flex]}",
                                key="dob_joint.candidate_modes_hz")
            out.append(m)
    else:
        out = [m for m in flex if spec.band_min_hz <= m.f_hz < nyq]
    k0 = abs(plant.nominal_gain)
    return tuple(Candidate(f_hz=float(m.f_hz), zeta=float(m.zeta),
                           peak_db=float(20 * np.log10(abs(m.residue) / (2 * m.zeta * k0))))
                 for m in sorted(out, key=lambda m: m.f_hz))


@dataclass(frozen=True)
class Structure:
    """The discrete decisions: notched candidates, added delay, Q family.

    Parameters
    ----------
    modes : tuple of int
        Indices of the notched candidates (increasing).
    delay : int
        Added delay ``m`` (eq. 3.27).
    family : str
        Q family.
    """

    modes: tuple[int, ...]
    delay: int
    family: str

    def describe(self, cands: Sequence[Candidate]) -> str:
        """``"{4100, 5000} Hz, m = 2, binomial3"``."""
        s = ", ".join(f"{cands[i].f_hz:g}" for i in self.modes) or "no notch"
        return f"{{{s}}}{' Hz' if self.modes else ''}, m = {self.delay}, {self.family}"


@dataclass(frozen=True, kw_only=True)
class JointDesign:
    """One structure with its optimised parameters and cutoff.

    Parameters
    ----------
    label : str
        Name.
    structure : Structure or None
        The structure (``None`` for a fixed design off the candidate list).
    notches : tuple of Notch
        The notches (centre, numerator damping, coefficient).
    family : str
        Q family.
    delay_steps : int
        Added delay ``m``.
    tau_cutoff_hz : float
        ``1 / (2 pi tau)`` of the deployed Q [Hz].
    q_cutoff_hz : float
        Equivalent cutoff ``kappa / (2 pi tau)`` [Hz] (equal for ``binomial3``).
    objective : float
        ``J`` of the module doc.
    phase_lag_deg : float
        Phase lag of ``G_s`` at the phase reference [deg].
    binding_f_hz : float
        Where ``|Q Delta|`` is largest on the design grid [Hz].
    design_peak : float
        ``max |Q Delta|`` on the design grid.
    n_plants : int
        Plants the bound was imposed on.
    method : str
        How the parameters were found.
    solver_status : str
        IPOPT status of the solve that produced the parameters (or ``"-"``).
    iterations : int
        IPOPT iterations (all starts and exchange rounds of the structure).
    exchange_rounds : int
        Exchange rounds of the winning start.
    working_points : int
        Working-set points of the last solve.
    binding : str
        The limit that sets the cutoff: ``"small-gain"`` (eq. 3.20) or ``"S_DOB"`` (the DOB's own sensitivity).
    s_dob_peak_db : float
        Largest ``|S_DOB|`` on the design grid [dB] (NaN when the search had no such limit).
    """

    label: str
    structure: Structure | None
    notches: tuple[Notch, ...]
    family: str
    delay_steps: int
    tau_cutoff_hz: float
    q_cutoff_hz: float
    objective: float
    phase_lag_deg: float
    binding_f_hz: float
    design_peak: float
    n_plants: int
    method: str
    solver_status: str = "-"
    iterations: int = 0
    exchange_rounds: int = 0
    working_points: int = 0
    binding: str = "small-gain"
    s_dob_peak_db: float = float("nan")

    @property
    def n_notches(self) -> int:
        """Number of notches."""
        return len(self.notches)

    @property
    def notches_hz(self) -> tuple[float, ...]:
        """Notch centres [Hz]."""
        return tuple(n.f_hz for n in self.notches)

    @property
    def idle_notches_hz(self) -> tuple[float, ...]:
        """Centres of notches with ``x = zeta`` (exactly 1: the structure pays for a notch that does nothing)."""
        return tuple(n.f_hz for n in self.notches if n.x <= n.zeta * (1 + 1e-6))

    def shaping(self, ts_s: float) -> tuple[Zpk, Zpk] | tuple[None, None]:
        """``(G_s(s), G_s(z))`` (matched, eq. 3.22), or ``(None, None)`` without notches."""
        return shaping_filter(self.notches, ts_s) if self.notches else (None, None)

    def q(self, ts_s: float) -> Zpk:
        """The discrete Q filter (:func:`~designer.synthesis.dob.controller.q_filter`)."""
        return q_filter(self.tau_cutoff_hz, ts_s, self.family)


@dataclass(frozen=True, kw_only=True)
class StructureRecord:
    """One structure of the branch and bound.

    Parameters
    ----------
    structure : Structure
        The structure.
    bound : float
        Upper bound ``J_ub`` valid over its whole parameter box.
    cutoff_bound_hz : float
        The cutoff bound behind it [Hz].
    status : str
        ``"optimised"`` or ``"pruned"`` (bound below the incumbent of its notch count).
    objective : float
        ``J`` reached (NaN if pruned).
    q_cutoff_hz : float
        Cutoff reached [Hz] (NaN if pruned).
    closing : bool
        Optimised by the closing pass of the deployed search (beyond its budget of optimisations).
    """

    structure: Structure
    bound: float
    cutoff_bound_hz: float
    status: str
    objective: float = float("nan")
    q_cutoff_hz: float = float("nan")
    closing: bool = False


class StructureCounts:
    """How a search's structures ended (``optimised``, ``pruned``, ``open``), from its ``records``."""

    records: tuple[StructureRecord, ...]

    @property
    def n_optimised(self) -> int:
        """Structures optimised."""
        return sum(r.status == "optimised" for r in self.records)

    @property
    def n_pruned(self) -> int:
        """Structures proved unable to beat the best design by their bound."""
        return sum(r.status == "pruned" for r in self.records)

    @property
    def n_open(self) -> int:
        """Structures neither optimised (budget) nor proved unable to beat the best design."""
        return sum(r.status == "open" for r in self.records)


@dataclass(frozen=True, kw_only=True)
class SearchResult(StructureCounts):
    """Result of one structure search (nominal or robust).

    Parameters
    ----------
    label : str
        ``"nominal"`` or ``"robust"``.
    best : JointDesign
        Largest ``J`` over all structures (and the fixed reference).
    per_count : tuple of JointDesign or None
        Best design per number of notches ``0..max_notches`` (trade-off curve).
    records : tuple of StructureRecord
        Every structure, optimised or pruned.
    reference : JointDesign or None
        The report's fixed design evaluated the same way.
    candidates : tuple of Candidate
        The candidate modes.
    n_plants : int
        Plants of the bound.
    grid_points : int
        Design-grid points (all plants).
    live_points : int
        Of those, the points some design of the box could make binding (the rest
        provably cannot, :func:`~designer.synthesis.dob.joint.evaluate.delta_upper_bound`).
    margin : float
        ``|Q Delta| <= 1 - margin``.
    n_nlp : int
        IPOPT solves.
    time_s : float
        Wall time of the search [s].
    """

    label: str
    best: JointDesign
    per_count: tuple[JointDesign | None, ...]
    records: tuple[StructureRecord, ...] = field(repr=False)
    reference: JointDesign | None
    candidates: tuple[Candidate, ...]
    n_plants: int
    grid_points: int
    live_points: int
    margin: float
    n_nlp: int
    time_s: float

    @property
    def covered(self) -> bool:
        """Every structure optimised or pruned by a bound at or below its count's incumbent."""
        inc = {k: d.objective for k, d in enumerate(self.per_count) if d is not None}
        return all(r.status == "optimised" or r.bound <= inc.get(len(r.structure.modes), -np.inf) + 1e-9
                   for r in self.records)
