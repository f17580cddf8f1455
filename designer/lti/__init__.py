"""LTI core: ZPK, SOS, state space, noncausal filters, discretisation.

Every system carries its sample time (``ts_s``; ``None`` means continuous) and
combining different sample times raises
:class:`~designer.errors.SampleTimeError`.
"""

from designer.lti.discretize import bilinear, lift_held, matched, zoh
from designer.lti.noncausal import Fir, Noncausal, apply_with_preview
from designer.lti.sos import Sos
from designer.lti.statespace import StateSpace, append, interconnect, parallel, series
from designer.lti.zpk import Zpk
from designer.lti.frequency import log_grid

__all__ = [
    "Zpk", "Sos", "StateSpace", "Fir", "Noncausal",
    "series", "parallel", "append", "interconnect",
    "matched", "bilinear", "zoh", "lift_held", "apply_with_preview", "log_grid",
]
