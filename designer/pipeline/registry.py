"""Registry of pipeline stages (name -> module), imported on demand.

A stage module defines ``NAME``, ``TITLE``, ``REQUIRES`` (stage names whose
results it reads) and ``run(ctx) -> StageOutput``. Stages are small: the
design or simulation itself lives in ``designer.synthesis`` /
``designer.simulation``; the stage maps the problem onto those calls and
packages summary numbers, coefficients, figures and the report section.
"""

from __future__ import annotations

import importlib

__all__ = ["STAGES", "load_stage", "resolve_order"]

#: Stage name -> module path. Order here is the canonical pipeline order.
STAGES: dict[str, str] = {
    "plant": "designer.pipeline.stages.plant",
    "dob": "designer.pipeline.stages.dob",
    "trajectory": "designer.pipeline.stages.trajectory",
    "disturbances": "designer.pipeline.stages.disturbances",
    "dob_joint": "designer.pipeline.stages.dob_joint",
    "spiral": "designer.pipeline.stages.spiral",
    "ilc": "designer.pipeline.stages.ilc",
    "robust_ilc": "designer.pipeline.stages.robust_ilc",
    "noilc_compare": "designer.pipeline.stages.noilc_compare",
    "campaign": "designer.pipeline.stages.campaign",
    "export": "designer.pipeline.stages.export",  # keep last: it exports the filters of every earlier stage
}


def load_stage(name: str):
    """Import the module of stage ``name``.

    Parameters
    ----------
    name : str
        Stage name (a key of :data:`STAGES`).
    """
    return importlib.import_module(STAGES[name])


def resolve_order(requested: tuple[str, ...] | list[str]) -> list[str]:
    """Requested stages plus their prerequisites, in canonical order.

    Parameters
    ----------
    requested : sequence of str
        Stages asked for.
    """
    needed: set[str] = set()

    def add(n: str):
        if n in needed:
            return
        needed.add(n)
        for r in load_stage(n).REQUIRES:
            add(r)

    for n in requested:
        add(n)
    return [n for n in STAGES if n in needed]
