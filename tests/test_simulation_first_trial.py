"""The first trial of a run simulated once per setup and loop (TrialSetup.first_trial, LoopSimulator.fingerprint).

Checked against the computation it replaces: every run simulating its own
first trial (a fresh setup, so nothing is memoised). The memo hands over the
same simulation of the same loop and signals, so the runs are equal, not
merely close.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from benchmarks._standin import standin_controller
from designer.disturbances.nss import DisturbanceGenerator, DisturbanceSpec
from designer.lti.loop import passthrough_controller
from designer.lti.noncausal import Fir, Noncausal
from designer.plants import NSS_TS_S, nss_v1
from designer.simulation.engine import LoopSimulator
from designer.simulation.trials import TrialSetup, run_trials, simulate_trial
from designer.synthesis.ilc.laws import HoldInputLaw, ZpetIlcLaw

N = 1320


def _setup() -> TrialSetup:
    ts = NSS_TS_S
    plant = nss_v1("double_integrator").discretize(ts).ss
    sim = LoopSimulator(plant, standin_controller(ts))
    gen = DisturbanceGenerator(spec=DisturbanceSpec(), ts_s=ts, n_samples=N, seed=3)
    unit = Noncausal(causal=Fir(np.array([0.5]), ts), preview_samples=0)
    u1 = 1e-3 * np.sin(np.arange(N) / 50.0)
    return TrialSetup(sim=sim, y_d_track=u1, u1_track=u1, disturbances=gen, learning=unit, q=unit, model_sim=sim,
                      plant_sim=LoopSimulator(plant, passthrough_controller(ts)), preroll_samples=N // 2)


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if f.name in ("update_wall_s", "solve_time_s"):
                continue
            assert (x is None) == (y is None) and (x is None or x.tobytes() == y.tobytes()), f.name
        elif f.name not in ("update_wall_s", "solve_time_s"):
            assert x == y, f.name


@pytest.mark.parametrize("kw", [dict(), dict(rro_scale=0.0, nonrepeatable=False), dict(rro_scale=2.0),
                                dict(trial_offset=7), dict(rro_scale=1.0, nonrepeatable=False)])
def test_runs_sharing_a_first_trial_equal_runs_on_their_own(kw):
    shared = _setup()
    laws = [lambda s: ZpetIlcLaw(learning=s.learning, q=s.q), lambda s: HoldInputLaw(),
            lambda s: ZpetIlcLaw(learning=s.learning, q=s.q)]
    for make in laws:
        got = run_trials(shared, make(shared), 3, **kw)
        alone = _setup()
        _same(got, run_trials(alone, make(alone), 3, **kw))


def test_another_simulator_of_the_same_loop_shares_it_and_a_changed_error_stays_the_callers():
    s = _setup()
    twin = LoopSimulator(s.sim.plant, s.sim.controller)
    other = LoopSimulator(s.sim.plant, s.sim.controller, i_max_a=1.0)  # the same matrices, a current limit
    assert twin.fingerprint == s.sim.fingerprint != other.fingerprint
    first = s.first_trial(twin, 1.0)
    want = simulate_trial(s.sim, s.y_d_track, s.u1_track, s.trial_disturbance(0), 1.0, True, s.initial_state(1.0))
    assert first.e_true_tp.tobytes() == want.e_true_tp.tobytes()
    assert first.response.y_track.tobytes() == want.response.y_track.tobytes()
    first.e_meas_tp[:] = 0.0
    assert s.first_trial(s.sim, 1.0).e_meas_tp.tobytes() == want.e_meas_tp.tobytes()
