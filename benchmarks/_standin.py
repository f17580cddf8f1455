"""STAND-IN closed loop for the NOILC tests and benchmark (not part of the package).

The report's final loop (shaped DOB + PD on ``nss_v1("double_integrator")``)
is being designed elsewhere; until it exists, this builds a stable loop of
realistic order (25 states) from the NSS benchmark's example track-following
controller (``nss_benchmark.md``): the discrete PID

    C(z) = (0.043243 z^2 - 0.085255 z + 0.042042) / (z^2 - z)

at Ts = 1/26400 s in series with four notch filters at 4.1, 5, 8.2 and
12.3 kHz (matched discretisations of continuous notches
``(s^2 + 2 zeta_z w s + w^2) / (s^2 + 2 zeta_p w s + w^2)``; the benchmark's
own notches run at Ts/2), on ``nss_v1("double_integrator").discretize(Ts).ss`` (or ``"mode90"``).

Replace :func:`standin_loop` by the real loop once it is designed; the NOILC
code only needs a stable discrete ``StateSpace`` with input ``r`` and outputs
``y`` and ``i``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from designer.lti import StateSpace, Zpk, matched, series
from designer.plants import NSS_TS_S, nss_v1
from designer.simulation.loop import closed_loop

__all__ = ["standin_controller", "standin_loop", "standin_reference", "standin_case", "NOTCH_F_HZ"]

#: Notch centre frequencies [Hz] (the benchmark's notch set).
NOTCH_F_HZ = (4100.0, 5000.0, 8200.0, 12300.0)
#: Zero and pole damping of each notch (depth about zeta_z / zeta_p = -12 dB).
_ZETA_Z, _ZETA_P = 0.05, 0.2


def _notch(f_hz: float, ts_s: float) -> Zpk:
    w = 2 * np.pi * f_hz
    zc = np.roots([1.0, 2 * _ZETA_Z * w, w * w])
    pc = np.roots([1.0, 2 * _ZETA_P * w, w * w])
    return matched(Zpk(zc, pc, 1.0, None, f"notch {f_hz:g} Hz"), ts_s)


def standin_controller(ts_s: float = NSS_TS_S) -> StateSpace:
    """Benchmark PID + notches as a controller ``(r, m) -> i`` (10 states)."""
    pid = Zpk.from_num_den([0.043243, -0.085255, 0.042042], [1.0, -1.0, 0.0], ts_s, "PID")
    k = series(*[_notch(f, ts_s).to_ss() for f in NOTCH_F_HZ], pid.to_ss())
    # i = K(z) (r - m): the error summing junction folded into B and D.
    sign = np.array([[1.0, -1.0]])
    return StateSpace(k.a, k.b @ sign, k.c, k.d @ sign, ts_s, ("r", "m"), ("i",), "standin PID+notch")


@lru_cache(maxsize=4)
def standin_loop(rigid_body: str = "double_integrator", ts_s: float = NSS_TS_S) -> StateSpace:
    """STAND-IN closed loop of :mod:`designer.simulation.loop` (inputs r, w, d, n; outputs y, m, i).

    ``rigid_body="double_integrator"`` (the default, the report's seeking
    plant) is stable with this PID without a DOB (max pole radius 0.99886,
    the 5 kHz zeta = 0.001 mode); ``"mode90"`` is the benchmark's
    track-following plant. 25 states either way.

    Raises ``RuntimeError`` if the loop is not stable.
    """
    plant = nss_v1(rigid_body).discretize(ts_s).ss
    loop = closed_loop(plant, standin_controller(ts_s))
    if not loop.is_stable():
        raise RuntimeError(f"stand-in loop unstable: max |pole| = {loop.max_pole_radius()}")
    return loop


def standin_reference(n_samples: int, ts_s: float = NSS_TS_S):
    """Spiral-writing trial of ``n_samples`` samples (report 4.1, Fig. 4.5), time-scaled.

    The full trial (``n_samples = 26400``, 1 s) is the Table 3.1 trajectory.
    Shorter trials keep the acceleration limit (500 in/s^2, so the same
    current ``a / Kp`` of about 13 mA) and scale the phases with the period
    ``T``: speed ``5 T`` in/s, stroke ``1.7 T^2`` in, dwell ``0.05 T`` s.
    Returns a :class:`designer.trajectory.spiral.Trajectory`.
    """
    from designer.trajectory.spiral import TrajectorySpec, build_trajectory

    t = n_samples * ts_s
    spec = TrajectorySpec(speed_in_s=5.0 * t, stroke_in=1.7 * t * t, dwell_id_s=0.05 * t, period_s=t)
    return build_trajectory(spec, ts_s)


def standin_case(n_samples: int, change_weight: float = 1e-3, current_frac: float = 0.98,
                 step_frac: float = 0.8, band_frac: float = 0.5, rigid_body: str = "double_integrator"):
    """A constrained NOILC case on the stand-in loop with every kind of limit active.

    The limits are set relative to the first *unconstrained* update (so that
    they bind whatever the trajectory details): ``current_max_a`` =
    ``current_frac`` x its peak current, ``current_step_max_a`` =
    ``step_frac`` x its largest current step, ``error_band_track`` =
    ``band_frac`` x its largest error in the writing region. Trial 0 runs
    the loop with ``u_0 = y_d`` (feedback only).

    Returns
    -------
    dict
        ``model`` (TrialModel u=r -> y, i), ``spec`` (NoilcSpec with the
        limits), ``spec_free`` (same weights, no limits), ``y_d``, ``mask``
        (writing region), ``u0``, ``e0``, ``z0`` (``{"i": ...}``), ``trajectory``.
    """
    from designer.synthesis.noilc import NoilcSpec, RiccatiNoilc, TrialModel, noilc_problem

    tr = standin_reference(n_samples)
    model = TrialModel.from_loop(standin_loop(rigid_body), n_samples, u="r", y="y", z=("i",))
    y_d = np.array(tr.pos_track)
    u0 = y_d.copy()
    out = model.simulate(u0)
    e0, z0 = y_d - out["y"], {"i": out["i"]}
    free = NoilcSpec(change_weight=change_weight)
    up = RiccatiNoilc(noilc_problem(model, free)).update(e0, u0)
    o1 = model.simulate(up.u_next)
    i1, e1 = o1["i"], y_d - o1["y"]
    spec = NoilcSpec(change_weight=change_weight,
                     current_max_a=float(current_frac * np.abs(i1).max()),
                     current_step_max_a=float(step_frac * np.abs(np.diff(i1, prepend=0.0)).max()),
                     error_band_track=float(band_frac * np.abs(e1[tr.writing_mask]).max()))
    return {"model": model, "spec": spec, "spec_free": free, "y_d": y_d, "mask": np.array(tr.writing_mask),
            "u0": u0, "e0": e0, "z0": z0, "trajectory": tr}
