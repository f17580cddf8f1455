"""One trial loop for every learning law (designer.simulation.trials.run_trials), on the stand-in loop.

Short trials (N = 1500) of the STAND-IN PID + notch loop of ``benchmarks/_standin.py``: the loop's
updates and errors equal independent computations (one ZPET-ILC update is ``u + Q L e`` with the filters
applied directly, the hold law keeps ``u``, the error of trial 2 is the eq. 4.6 propagation with ``T_u``
simulated by scipy, the chapter-5 laws from their definitions), NOILC never increases the error norm on its
own (exact) model, the constrained law keeps the current within its limits in simulation, and failures end
a run with a status.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal as sig

from benchmarks._standin import standin_controller, standin_reference
from conftest import tol
from designer.disturbances.nss import DisturbanceGenerator, DisturbanceSpec
from designer.errors import InfeasibleDesignError, SolverError
from designer.lti.noncausal import Fir, Noncausal
from designer.plants import NSS_TS_S, nss_v1
from designer.simulation.engine import LoopSimulator
from designer.lti.loop import closed_loop, passthrough_controller
from designer.simulation.trial_run import current_step, trials_to_within
from designer.simulation.trials import TrialSetup, run_trials
from designer.synthesis.ilc.filters import q_ilc
from designer.synthesis.ilc.laws import HoldInputLaw, LawStep, ZpetIlcLaw
from designer.synthesis.ilc.noilc import NoilcSpec, noilc_law

N = 1500


@pytest.fixture(scope="module")
def standin():
    ts = NSS_TS_S
    plant = nss_v1("double_integrator").discretize(ts).ss
    ctrl = standin_controller(ts)
    tr = standin_reference(N)
    sim = LoopSimulator(plant, ctrl)
    gen = DisturbanceGenerator(spec=DisturbanceSpec(), ts_s=ts, n_samples=N, seed=7)
    learning = Noncausal(Fir([0.5], ts), 0, name="L = 0.5")
    setup = TrialSetup(sim=sim, y_d_track=np.array(tr.pos_track), u1_track=np.array(tr.pos_track), disturbances=gen,
                       learning=learning, q=q_ilc((-0.3, -0.7), ts), model_sim=sim,
                       plant_sim=LoopSimulator(plant, passthrough_controller(ts)),
                       writing_mask=np.array(tr.writing_mask))
    return {"setup": setup, "loop": closed_loop(plant, ctrl), "plant": plant, "ctrl": ctrl, "ts": ts}


def _trial(setup, u, j, rro, nonrep, x0=None):
    """Trial ``j`` simulated directly from the generator's realisation: (true error, measured error, response)."""
    dist = setup.disturbances.trial(j)
    z = np.zeros(N)
    d = (dist.eta_track if nonrep else z) + rro * dist.nu_track
    res = setup.sim.run(u, dist.w_a if nonrep else z, d, dist.n_track if nonrep else z, x0=x0)
    return setup.y_d_track - res.y_track - d, setup.y_d_track - res.m_track, res


def _qle(setup, e):
    return setup.q.apply(setup.learning.apply(e, pad="zero"), pad="zero")


@pytest.mark.parametrize("rro, nonrep", [(0.0, False), (1.0, True), (3.0, False)])
def test_plain_update_is_u_plus_q_l_e(standin, rro, nonrep):
    setup = standin["setup"]
    got = run_trials(setup, ZpetIlcLaw(learning=setup.learning, q=setup.q), 2, rro_scale=rro, nonrepeatable=nonrep)
    e1, m1, _ = _trial(setup, setup.u1_track, 0, rro, nonrep)
    u2 = setup.u1_track + _qle(setup, m1)
    assert np.array_equal(got.u_last_track, u2)
    e2, _, _ = _trial(setup, u2, 1, rro, nonrep)
    assert np.array_equal(got.first_error_tp, e1) and np.array_equal(got.last_error_tp, e2)
    wm = setup.writing_mask
    for k, e in enumerate((e1, e2)):
        assert got.l2_tp[k] == np.sqrt(np.sum(e**2)) and got.linf_tp[k] == np.max(np.abs(e))
        assert got.writing_linf_tp[k] == np.max(np.abs(e[wm])) and got.writing_std_tp[k] == np.std(e[wm])
    more = run_trials(setup, ZpetIlcLaw(learning=setup.learning, q=setup.q), 4, rro_scale=rro, nonrepeatable=nonrep)
    assert more.completed and more.update_wall_s.size == 3 and more.solvers == ("zpet-ilc",) * 3


@pytest.mark.parametrize("rro, nonrep", [(0.0, False), (1.0, True)])
def test_hold_law_keeps_the_first_input(standin, rro, nonrep):
    setup = standin["setup"]
    hold = run_trials(setup, HoldInputLaw(), 3, rro_scale=rro, nonrepeatable=nonrep)
    assert np.array_equal(hold.u_last_track, setup.u1_track)
    for j in range(3):
        e, _, _ = _trial(setup, setup.u1_track, j, rro, nonrep)
        assert hold.l2_tp[j] == np.sqrt(np.sum(e**2))


def test_error_of_trial_2_is_the_eq_46_propagation(standin):
    """Without disturbances e_2 = e_1 - T_u Q L e_1 (eq. 4.6), T_u simulated by scipy from the loop's state space."""
    setup = standin["setup"]
    r = run_trials(setup, ZpetIlcLaw(learning=setup.learning, q=setup.q), 2, rro_scale=0.0, nonrepeatable=False,
                   keep_stack=2)
    e1, e2 = r.stacked_error_tp[:N], r.stacked_error_tp[N:]
    tu = standin["loop"].select(inputs="r", outputs="y")
    pred = e1 - sig.dlsim((tu.a, tu.b, tu.c, tu.d, tu.ts_s), _qle(setup, e1))[1][:, 0]
    assert np.max(np.abs(e2 - pred)) < tol(1e-9) * np.max(np.abs(e1))


def test_trials_start_after_the_preroll(standin):
    """Setups whose trials start in steady track following of nu (a pre-roll): the loop state after it."""
    if "preroll_samples" not in {f.name for f in dataclasses.fields(TrialSetup)}:
        pytest.skip("TrialSetup without a pre-roll")
    setup = dataclasses.replace(standin["setup"], preroll_samples=300)
    got = run_trials(setup, ZpetIlcLaw(learning=setup.learning, q=setup.q), 2, rro_scale=2.0)
    nu = setup.disturbances.trial(0).nu_track
    x0 = setup.sim.settle(2.0 * nu[N - 300:])
    e1, m1, _ = _trial(setup, setup.u1_track, 0, 2.0, True, x0)
    u2 = setup.u1_track + _qle(setup, m1)
    assert got.l2_tp[0] == np.sqrt(np.sum(e1**2)) and np.array_equal(got.u_last_track, u2)
    # another simulator of the same loop gets the same pre-roll
    other = LoopSimulator(standin["plant"], standin["ctrl"])
    law = ZpetIlcLaw(learning=setup.learning, q=setup.q)
    assert np.array_equal(run_trials(setup, law, 2, rro_scale=2.0, sim=other).l2_tp, got.l2_tp)


def test_averaging_law_learns_from_the_mean_of_m_trials(standin):
    setup = standin["setup"]
    r = run_trials(setup, setup.law("averaging", average_m=2), 3)
    assert np.array_equal(r.u_last_track, setup.u1_track + _qle(setup, (
        _trial(setup, setup.u1_track, 0, 1.0, True)[1] + _trial(setup, setup.u1_track, 1, 1.0, True)[1]) / 2))
    r2 = run_trials(setup, setup.law("averaging", average_m=2), 2)
    assert np.array_equal(r2.u_last_track, setup.u1_track)  # no update before M trials


def test_error_estimation_law_first_update_learns_the_error(standin):
    """After one trial the estimate of the repeatable error is that trial's error (eq. 5.6 with one term)."""
    setup = standin["setup"]
    r = run_trials(setup, setup.law("error_estimation"), 2)
    _, m1, _ = _trial(setup, setup.u1_track, 0, 1.0, True)
    np.testing.assert_allclose(r.u_last_track, setup.u1_track + _qle(setup, m1), rtol=0,
                               atol=tol(1e-9) * np.max(np.abs(setup.u1_track)))


def test_disturbance_estimate_is_nu_for_an_exact_model(standin):
    """With nu alone and an exact model, m - P i = nu (eq. 5.15): the first estimate is nu itself."""
    setup = standin["setup"]
    r = run_trials(setup, setup.law("disturbance_estimation"), 2, nonrepeatable=False)
    nu = setup.disturbances.trial(0).nu_track
    np.testing.assert_allclose(r.nu_hat_track, nu, rtol=0, atol=tol(1e-9) * np.max(np.abs(setup.y_d_track)))
    corr = _qle(setup, setup.td(r.nu_hat_track))
    assert np.array_equal(r.u_last_track, setup.u1_track - corr)


def test_disturbance_estimate_is_nu_on_a_prerolled_trial(standin):
    """Trials that start from the loop pre-rolled on nu: the estimate subtracts P i from the trial's initial
    plant state, so it is nu itself, without the initial position and velocity's drift a + b t; from rest the
    same subtraction leaves that drift."""
    setup = dataclasses.replace(standin["setup"], preroll_samples=300)
    r = run_trials(setup, setup.law("disturbance_estimation"), 2, nonrepeatable=False)
    nu = setup.disturbances.trial(0).nu_track
    np.testing.assert_allclose(r.nu_hat_track, nu, rtol=0, atol=tol(1e-9) * np.max(np.abs(setup.y_d_track)))
    # the independent reference: the pre-rolled loop simulated directly, P i of scipy from that plant state
    x0 = setup.sim.settle(nu[N - 300:])
    _, _, res = _trial(setup, setup.u1_track, 0, 1.0, False, x0)
    p = standin["plant"]
    _, y_free, _ = sig.dlsim(sig.StateSpace(p.a, p.b[:, :1], p.c, p.d[:, :1], dt=p.ts_s), res.i_a, x0=x0[0])
    np.testing.assert_allclose(res.m_track - y_free[:, 0], nu, rtol=0,
                               atol=tol(1e-9) * np.max(np.abs(setup.y_d_track)))
    drift = res.m_track - setup.plant(res.i_a) - nu  # P i from rest: the free response stays in
    assert np.max(np.abs(drift)) > 1e3 * tol(1e-9) * np.max(np.abs(setup.y_d_track))


def test_trial_offset_selects_other_realisations(standin):
    setup = standin["setup"]
    a = run_trials(setup, HoldInputLaw(), 2, rro_scale=0.0)
    b = run_trials(setup, HoldInputLaw(), 2, rro_scale=0.0, trial_offset=100_000)
    c = run_trials(setup, HoldInputLaw(), 2, rro_scale=0.0)
    assert np.array_equal(a.l2_tp, c.l2_tp) and not np.allclose(a.l2_tp, b.l2_tp, rtol=1e-6, atol=0)


def test_current_metrics(standin):
    setup = standin["setup"]
    r = run_trials(setup, HoldInputLaw(), 1, rro_scale=0.0, nonrepeatable=False)
    i = setup.sim.run(setup.u1_track).i_a
    assert r.i_peak_a[0] == np.abs(i).max()
    assert r.di_max_a[0] == np.abs(np.diff(i, prepend=0.0)).max() == np.abs(current_step(i)).max()


def test_noilc_norm_non_increasing_on_its_model(standin):
    setup = standin["setup"]
    law = noilc_law(standin["loop"], NoilcSpec(change_weight=1e-3), N)
    r = run_trials(setup, law, 5, rro_scale=0.0, nonrepeatable=False)
    assert r.completed and set(r.solvers) == {"riccati"}
    assert np.all(np.diff(r.l2_tp) <= tol(1e-9) * r.l2_tp[0]), r.l2_tp
    assert r.l2_tp[-1] < 0.5 * r.l2_tp[0]
    assert np.nanmax(r.kkt_worst) < tol(1e-9)


def test_constrained_noilc_respects_limits_in_simulation(standin):
    setup = standin["setup"]
    free = run_trials(setup, noilc_law(standin["loop"], NoilcSpec(change_weight=1e-3), N), 3, rro_scale=0.0,
                      nonrepeatable=False)
    i_max, di_max = 0.97 * free.i_peak_a.max(), 0.9 * free.di_max_a.max()
    spec = NoilcSpec(change_weight=1e-3, current_max_a=float(i_max), current_step_max_a=float(di_max))
    law = noilc_law(standin["loop"], spec, N)
    r = run_trials(setup, law, 4, rro_scale=0.0, nonrepeatable=False, catch=(InfeasibleDesignError, SolverError))
    assert r.completed, r.message
    assert all(s.startswith("structured") for s in r.solvers)
    assert np.all(r.kkt_worst <= tol(1e-6))
    assert any(sum(a.values()) > 0 for a in r.n_active)  # the limits bind
    assert r.i_peak_a[1:].max() <= i_max * (1 + tol(1e-6))
    assert r.di_max_a[1:].max() <= di_max * (1 + tol(1e-6))
    # descent from the first trial within the limits (du = 0 admissible there)
    ok = (r.i_peak_a <= i_max * (1 + 1e-6)) & (r.di_max_a <= di_max * (1 + 1e-6))
    k0 = int(np.argmax(ok))
    assert np.all(np.diff(r.l2_tp[k0:]) <= tol(1e-9) * r.l2_tp[0])


def test_constrained_noilc_with_model_current(standin):
    """``z_model``: the limits act on a current computed from the input (here the exact model's)."""
    setup = standin["setup"]
    spec = NoilcSpec(change_weight=1e-3, current_max_a=0.012)
    law = noilc_law(standin["loop"], spec, N)
    seen = []

    def z_model(u):
        seen.append(u.copy())
        return {"i": setup.model_sim.run(u).i_a}

    r = run_trials(setup, law, 3, rro_scale=0.0, nonrepeatable=False, z_model=z_model)
    assert len(seen) == 2 and np.array_equal(seen[0], setup.u1_track)
    assert r.i_peak_a[1:].max() <= 0.012 * (1 + tol(1e-6))


class _FailingLaw:
    def __init__(self, exc):
        self.exc, self.calls = exc, 0

    def update(self, e_j, u_j, z_j=None):
        self.calls += 1
        if self.calls == 2:
            raise self.exc
        return LawStep(u_next=u_j, solve_time_s=0.0)


def test_failed_update_ends_the_run_with_a_status(standin):
    setup = standin["setup"]
    r = run_trials(setup, _FailingLaw(InfeasibleDesignError("status PrimalInfeasible: band")), 5, rro_scale=0.0,
                   nonrepeatable=False)
    assert r.status == "infeasible" and r.n_trials == 2 and not r.completed
    assert "update 2" in r.message and "PrimalInfeasible" in r.message
    r = run_trials(setup, _FailingLaw(SolverError("status MaxIterations")), 5, rro_scale=0.0, nonrepeatable=False,
                   catch=(InfeasibleDesignError, SolverError))
    assert r.status == "solver_error" and r.n_trials == 2
    with pytest.raises(SolverError):  # not caught by default: a solver failure is a real error
        run_trials(setup, _FailingLaw(SolverError("status MaxIterations")), 5, rro_scale=0.0, nonrepeatable=False)


def test_trials_to_within():
    assert trials_to_within([10, 5, 1.2, 1.05, 1.0], 1.0, 0.1) == 4
    assert trials_to_within([1.0, 1.0], 1.0, 0.1) == 1
    assert trials_to_within([4.9, 5.3, 4.6, 5.0], 4.95, 0.1) == 1
    assert trials_to_within([4.9, 5.3, 4.0], 4.95, 0.1) is None


def test_robust_counterparts_join_the_lists_of_their_nominal_variants():
    """``[noilc.robust] compare``: noilc_robust beside noilc in every list, noilc_robust_constrained beside
    noilc_constrained except in the robustness study (there by name only); off: the lists as written."""
    from designer.simulation.compare_spec import CompareSpec, with_robust
    from designer.synthesis.ilc.noilc import RobustNoilcSpec

    spec = CompareSpec(variants=("zpet_ilc", "noilc", "noilc_constrained"), noisy_variants=("noilc_constrained",),
                       robust_variants=("zpet_ilc", "noilc", "noilc_constrained"))
    out = with_robust(spec, NoilcSpec())
    assert out.variants == ("zpet_ilc", "noilc", "noilc_robust", "noilc_constrained", "noilc_robust_constrained")
    assert out.noisy_variants == ("noilc_constrained", "noilc_robust_constrained")
    assert out.robust_variants == ("zpet_ilc", "noilc", "noilc_robust", "noilc_constrained")
    named = dataclasses.replace(spec, robust_variants=("noilc_constrained", "noilc_robust_constrained"))
    assert with_robust(named, NoilcSpec()).robust_variants == ("noilc_constrained", "noilc_robust_constrained")
    assert with_robust(spec, NoilcSpec(robust=RobustNoilcSpec(compare=False))) == spec
