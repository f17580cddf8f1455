"""Stage ``spiral``: ZPET feedforward and the single-spiral study (report 3.4-3.5, Fig. 3.16-3.28).

Maps the ``[zpet]`` table onto :func:`~designer.simulation.spiral.spiral_loop`
(:func:`~designer.synthesis.zpet.zpet_for_loop`) for both DOB loops and the
``[spiral]`` table onto :func:`~designer.simulation.spiral.spiral_study`, and
hands both to :mod:`designer.report.sections.spiral`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from designer.errors import SpecError
from designer.export.coefficients import filter_record
from designer.lti._common import frozen_array
from designer.lti.loop import closed_loop
from designer.lti.noncausal import Noncausal
from designer.pipeline.context import RunContext
from designer.pipeline.outputs import StageOutput
from designer.report.blocks import ReportSection
from designer.report.sections import spiral as section
from designer.simulation.engine import LoopSimulator
from designer.simulation.spiral import spiral_loop, spiral_study
from designer.synthesis.zpet import ZpetDesign

NAME = "spiral"
TITLE = "ZPET feedforward and single-spiral writing"
REQUIRES: tuple[str, ...] = ("plant", "dob", "trajectory", "disturbances")


@dataclass(frozen=True, kw_only=True)
class SpiralData:
    """What later stages need: the ZPET designs and simulators of both loops.

    Parameters
    ----------
    zpet_shaped, zpet_standard : ZpetDesign
        Feedforward of the shaped and the standard DOB loop.
    sim_shaped, sim_standard : LoopSimulator
        The loops on the nominal plant.
    u1_shaped : numpy.ndarray
        First input ``G_E G_ZPET y_d`` of the shaped loop [track].
    preroll_samples : int
        Pre-roll of the noisy trials [samples].
    """

    zpet_shaped: ZpetDesign
    zpet_standard: ZpetDesign
    sim_shaped: LoopSimulator
    sim_standard: LoopSimulator
    u1_shaped: np.ndarray
    preroll_samples: int = 0

    def __post_init__(self):
        object.__setattr__(self, "u1_shaped", frozen_array(self.u1_shaped, name="u1_shaped"))

    def export_filters(self) -> dict[str, Noncausal]:
        """Feedforward filters for the C header (applied in this order: ZPET, its series part, E-filter)."""
        return self.zpet_shaped.export_filters()


def run(ctx: RunContext) -> StageOutput:
    """ZPET for both loops, deterministic and noisy single-spiral simulations."""
    prob = ctx.problem
    spec, zspec = prob.section("spiral"), prob.section("zpet")
    plant = ctx.data("plant")
    if not plant.has_model:
        raise SpecError("the spiral study needs a plant model (FRD data alone cannot be simulated)", key="plant")
    dob, tr = ctx.data("dob"), ctx.data("trajectory")
    pss = plant.discrete.ss
    ctrls = {"shaped": dob.shaped, "standard": dob.standard}
    loops = {k: spiral_loop(c, pss, zspec, tr, i_max_a=spec.i_max_a) for k, c in ctrls.items()}
    zp = {k: lp.zpet for k, lp in loops.items()}
    sims = {k: lp.sim for k, lp in loops.items()}
    u1 = {k: lp.u1_track for k, lp in loops.items()}
    study = spiral_study(sims, u1, tr, ctx.data("disturbances"), spec,
                         progress=ctx.progress.task(spec.n_seeds * 2, "noisy spirals"))
    w_to_y = {k: closed_loop(pss, c.ss()).select(inputs="w", outputs="y") for k, c in ctrls.items()}
    coeffs = {"feedforward": {
        "zpet": filter_record(zp["shaped"].zpet, "track", "track", "G_ZPET of the shaped loop (eq. 3.30, Fig. 3.17)"),
    }}  # the standard-DOB baseline's ZPET is a study: not in the coefficient files
    for tag, key in (("shaped", "zpet_series"),):
        if zp[tag].series is not None:
            coeffs["feedforward"][key] = filter_record(
                zp[tag].series, "track", "track", f"series inverse of the {tag} loop's zeros far outside the unit "
                                                  f"circle, applied after {key.removesuffix('_series')} (its own preview)")
    if zp["shaped"].efilter is not None:
        coeffs["feedforward"]["efilter"] = filter_record(zp["shaped"].efilter, "track", "track", "E-filter (eq. 3.32)")
    return StageOutput(
        summary=section.summary(study, zp["shaped"], spec), coefficients=coeffs,
        section=ReportSection(TITLE, section.blocks(study, zp["shaped"], zspec, spec, tr, w_to_y)),
        certificates=section.certificates(study), published=section.published(study),
        data=SpiralData(zpet_shaped=zp["shaped"], zpet_standard=zp["standard"], sim_shaped=sims["shaped"],
                        sim_standard=sims["standard"], u1_shaped=u1["shaped"], preroll_samples=study.preroll_samples),
        headline=section.headline(study))

