"""Closed-loop assembly: plant + controller + disturbance inputs (report Fig. 3.21, 4.6).

The plant input is ``i + w``; the output disturbance ``d = eta + nu`` adds to
the plant output ``y``; the measurement is ``m = y + d + n``::

    r --> [controller: (r, m) -> i] --> (+ w) --> [plant] --> y --> (+ d) --> (+ n) --> m
"""

from __future__ import annotations

from designer.errors import SpecError
from designer.lti._common import check_same_ts
from designer.lti.statespace import StateSpace, interconnect

__all__ = ["closed_loop", "LOOP_INPUTS"]

#: External inputs of :func:`closed_loop`, in order.
LOOP_INPUTS = ("r", "w", "d", "n")


def closed_loop(plant: StateSpace, controller: StateSpace, extra_outputs: tuple[str, ...] = ()) -> StateSpace:
    """Interconnect a SISO plant and a controller with inputs ``(r, m)``.

    Parameters
    ----------
    plant : StateSpace
        Discrete plant, one input (current) and one output (position).
    controller : StateSpace
        Inputs ``("r", "m")``; output ``"i"`` (the plant command) and any
        monitored signals.
    extra_outputs : tuple of str
        Controller outputs to expose besides ``y, m, i``.

    Returns
    -------
    StateSpace
        Inputs ``(r, w, d, n)``, outputs ``(y, m, i, *extra_outputs)``; states
        are the plant's followed by the controller's.
    """
    check_same_ts(plant.ts_s, controller.ts_s, "plant and controller")
    if plant.n_inputs != 1 or plant.n_outputs != 1:
        raise SpecError(f"closed_loop expects a SISO plant, got {plant.n_outputs}x{plant.n_inputs}")
    if set(controller.input_names) != {"r", "m"} or "i" not in controller.output_names:
        raise SpecError(f"controller must map (r, m) to i; has inputs {controller.input_names}, "
                        f"outputs {controller.output_names}")
    p = plant.renamed(inputs=("i_w",), outputs=("y",), name=plant.name or "plant")
    k = controller.renamed(inputs=tuple("r_k" if n == "r" else "m_k" for n in controller.input_names))
    meas = StateSpace([], [], [], [[1.0, 1.0, 1.0]], plant.ts_s, ("y_", "d_", "n_"), ("m",), "sensor")
    conn = {"i_w": ["i", "w"], "r_k": ["r"], "m_k": ["m"], "y_": ["y"], "d_": ["d"], "n_": ["n"]}
    return interconnect([p, k, meas], conn, list(LOOP_INPUTS), ["y", "m", "i", *extra_outputs],
                        name=f"loop[{plant.name}|{controller.name}]")
