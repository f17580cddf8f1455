"""Trials without the non-repetitive sources read ``nu`` alone (TrialSetup.repeatable_disturbance).

Checked against the computation they replace: the same trial with each
trial's full realisation (:meth:`DisturbanceGenerator.trial`, ``w``, ``eta``,
``n`` drawn and then ignored). Both feed the loop the same ``nu`` array
values, so the trials are equal, not merely close; ``nu`` itself is computed
once and shared read-only.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks._standin import standin_controller
from designer.disturbances.nss import DisturbanceGenerator, DisturbanceSpec
from designer.lti.loop import passthrough_controller
from designer.lti.noncausal import Fir, Noncausal
from designer.plants import NSS_TS_S, nss_v1
from designer.simulation.engine import LoopSimulator
from designer.simulation.trials import TrialSetup, run_trials, simulate_trial
from designer.synthesis.ilc.laws import HoldInputLaw

N = 1320


@pytest.fixture(scope="module")
def setup():
    ts = NSS_TS_S
    plant = nss_v1("double_integrator").discretize(ts).ss
    sim = LoopSimulator(plant, standin_controller(ts))
    gen = DisturbanceGenerator(spec=DisturbanceSpec(), ts_s=ts, n_samples=N, seed=3)
    unit = Noncausal(causal=Fir(np.array([1.0]), ts), preview_samples=0)
    u1 = 1e-3 * np.sin(np.arange(N) / 50.0)
    return TrialSetup(sim=sim, y_d_track=u1, u1_track=u1, disturbances=gen, learning=unit, q=unit, model_sim=sim,
                      plant_sim=LoopSimulator(plant, passthrough_controller(ts)), preroll_samples=N // 2)


def test_nu_is_shared_and_equals_every_trials_nu(setup):
    gen = setup.disturbances
    rep = setup.repeatable_disturbance()
    assert not rep.nu_track.flags.writeable
    assert np.any(rep.nu_track != 0) and not np.any(rep.w_a) and not np.any(rep.eta_track) and not np.any(rep.n_track)
    for j in (0, 5):
        np.testing.assert_array_equal(gen.trial(j).nu_track, rep.nu_track)
    fresh = gen.repeatable()
    np.testing.assert_array_equal(fresh, rep.nu_track)
    fresh[:] = 0.0  # the public copy is the caller's own
    assert np.any(gen.repeatable() != 0)


@pytest.mark.parametrize("rro_scale", [0.0, 1.0, 2.5])
def test_deterministic_trial_equals_the_trial_with_the_full_realisation(setup, rro_scale):
    yd, u = setup.y_d_track, setup.u1_track
    x0 = setup.initial_state(rro_scale)
    for j in (0, 3):
        full = simulate_trial(setup.sim, yd, u, setup.disturbances.trial(j), rro_scale, False, x0)
        rep = simulate_trial(setup.sim, yd, u, setup.repeatable_disturbance(), rro_scale, False, x0)
        for name in ("e_true_tp", "e_meas_tp", "d_track"):
            np.testing.assert_array_equal(getattr(rep, name), getattr(full, name))
        np.testing.assert_array_equal(rep.response.i_a, full.response.i_a)
    run = run_trials(setup, HoldInputLaw(), 2, rro_scale=rro_scale, nonrepeatable=False)
    full0 = simulate_trial(setup.sim, yd, u, setup.disturbances.trial(0), rro_scale, False, x0)
    np.testing.assert_array_equal(run.first_error_tp, full0.e_true_tp)
