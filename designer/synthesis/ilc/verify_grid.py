"""The plant cases' closed loops on the certificate's denser verification grid (report eq. 4.9).

The design grid of each case (:func:`~designer.synthesis.ilc.loops.ilc_loops`)
is a log grid plus points around that loop's resonances; the verification
grid is the same construction with ``factor`` times as many points in every
part, evaluated through the complex Schur form
(:class:`~designer.lti.frequency.SchurResponse`, ``O(n^2)`` per point).
"""

from __future__ import annotations

from collections.abc import Iterable

from designer.errors import SpecError
from designer.lti.frequency import SchurResponse, resonance_grid
from designer.lti.loop import closed_loop
from designer.lti.statespace import StateSpace
from designer.synthesis.ilc.certificate import CaseResponses

__all__ = ["VERIFY_FACTOR", "verification_cases"]

#: Points of the verification grid over the design grid's, in every part.
VERIFY_FACTOR = 10
#: Points per resonance of the design grid (:func:`~designer.lti.frequency.resonance_grid`'s default).
_PER_POLE = 25


def verification_cases(controller: StateSpace, case_plants: Iterable[tuple[str, StateSpace]], *, n_log: int = 2500,
                       factor: int = VERIFY_FACTOR) -> CaseResponses:
    """``{case_id: (f_hz, T_u response)}`` of every case on its verification grid (``None``: unstable loop).

    Parameters
    ----------
    controller : StateSpace
        Discrete controller, inputs ``(r, m)``, output ``i``.
    case_plants : iterable of (str, StateSpace)
        ``(case_id, discrete plant)`` of every case, the nominal plant first.
    n_log : int
        Log-spaced points of the design grid (:func:`~designer.synthesis.ilc.loops.ilc_loops`).
    factor : int
        Points of the verification grid over the design grid's.
    """
    if factor < 1:
        raise SpecError(f"the verification grid needs factor >= 1, got {factor}")
    out = {}
    for cid, plant in case_plants:
        tu = closed_loop(plant, controller).select(inputs="r", outputs="y")
        if not tu.is_stable():
            out[cid] = None
            continue
        ts = plant.ts_s
        f = resonance_grid(1.0, 0.5 / ts, factor * n_log, tu.poles(), ts, per_pole=factor * _PER_POLE)
        out[cid] = (f, SchurResponse(tu)(f))
    return out
