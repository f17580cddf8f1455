"""A small joint-search problem (two candidate notches, one Q family, delays 2-3) shared by the DOB search tests."""

from __future__ import annotations

from designer.plants import NSS_TS_S
from designer.plants.spec import PlantSpec, build_plant
from designer.synthesis.dob.joint.evaluate import design_grid
from designer.synthesis.dob.joint.search import StructureProblem
from designer.synthesis.dob.joint.spec import DobJointSpec, candidate_modes

#: |S_DOB| limit of the small problem [dB].
S_DB = 7.0


def small_structure_problem() -> StructureProblem:
    """The NSS nominal plant, notches at 4.1 / 5 kHz (+-5 % centre, zeta up to 0.1), a coarse grid."""
    plant = build_plant(PlantSpec(), NSS_TS_S)
    spec = DobJointSpec(candidate_modes_hz=(4100.0, 5000.0), q_families=("binomial3",), delay_steps_range=(2, 3),
                        max_notches=2, centre_range=0.05, zeta_max=0.1)
    grid = design_grid([plant.discrete], plant.nominal_gain, NSS_TS_S, 100.0, 300, 15)
    return StructureProblem(grid, candidate_modes(plant, spec), spec, True, True, 40, None, "small", 1,
                            s_dob_max_db=S_DB)
