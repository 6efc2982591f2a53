"""Tests of toolkit.baselines: designs checked against python-control and the simulator,
bad input refused in one line, the must-show behaviours on Lorenz and Mackey-Glass."""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg

from toolkit._errors import ConfigError
from toolkit.baselines import (DelayedFeedbackController, LinearMPCController, NMPCController,
                               Saturated, check_bounds, discretize, lqr_controller,
                               model_feedforward)
from toolkit.plants import Lorenz63, MackeyGlass, Plant
from toolkit.references import Constant, Ellipse
from toolkit.sim import simulate


@pytest.fixture(scope="module")
def lorenz():
    return Lorenz63()


@pytest.fixture(scope="module")
def uss(lorenz):
    return lorenz.positive_uss().x


@pytest.fixture(scope="module")
def lorenz_starts(lorenz):
    """Three states of the free Lorenz attractor (deterministic)."""
    free = simulate(lorenz, None, None, duration=40.0, x0=[1.0, 1.0, 1.0], record_every=10)
    return [free.x[i] for i in (1500, 2600, 3700)]


@pytest.fixture(scope="module")
def mg():
    return MackeyGlass()


@pytest.fixture(scope="module")
def mg_state(mg):
    """A loop state on the Mackey-Glass attractor, its delay history included."""
    return simulate(mg, None, None, duration=300.0, record_every=100).final_state


@dataclass(frozen=True)
class _P:
    a: float = 1.0


def _uncontrollable_plant():
    """x1' = x1 + v, x2' = a x2: the unstable mode x2 is out of reach of v."""
    return Plant("uncontrollable", lambda x, v, p, xd: (ca.vertcat(x[0] + v[0], p.a * x[1]), x), _P(),
                 states=("x1", "x2"), inputs=("v",), outputs=("x1", "x2"), h=0.01, x0=(0.1, 0.1))


def _linear_delay_plant(tau=1.0):
    """x' = -0.1 x - 0.4 x(t - tau) + v: the Mackey-Glass linearisation at x = 1."""
    return Plant("lin_delay", lambda x, v, p, xd: (-0.1 * x[0] - 0.4 * xd[0] + v[0], x), _P(),
                 states=("x",), inputs=("v",), outputs=("x",), h=0.1, x0=(1.0,), delay=tau)


def _one_line(exc_info):
    msg = str(exc_info.value)
    assert "\n" not in msg and len(msg) < 300, msg
    return msg


# -- bad input: one clear line each -------------------------------------------------------


@pytest.mark.parametrize("Q, what", [
    (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "symmetric"),
    (np.diag([1.0, -1.0, 1.0]), "semi-definite"),
    (np.ones((2, 2)), "shape"),
])
def test_bad_Q_is_refused(lorenz, uss, Q, what):
    for design in (lambda: lqr_controller(lorenz, uss, Q=Q, R=0.1, dt=0.01),
                   lambda: NMPCController(lorenz, horizon=5, dt=0.02, Q=Q, target=uss),
                   lambda: LinearMPCController(lorenz, uss, horizon=5, dt=0.01, Q=Q)):
        with pytest.raises(ConfigError) as info:
            design()
        msg = _one_line(info)
        assert "Q" in msg and what in msg


@pytest.mark.parametrize("R", [0.0, -1.0, np.diag([1.0, 1.0, 0.0]), np.array([[1, 2, 0], [0, 1, 0], [0, 0, 1.0]])])
def test_bad_R_is_refused(lorenz, uss, R):
    with pytest.raises(ConfigError) as info:
        lqr_controller(lorenz, uss, Q=1.0, R=R)
    assert "R" in _one_line(info)
    with pytest.raises(ConfigError):
        NMPCController(lorenz, horizon=5, dt=0.02, R=R)
    with pytest.raises(ConfigError):
        LinearMPCController(lorenz, uss, horizon=5, dt=0.01, R=R)


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True])
def test_bad_horizon_is_refused(lorenz, uss, horizon):
    with pytest.raises(ConfigError) as info:
        NMPCController(lorenz, horizon=horizon, dt=0.02, target=uss)
    assert "horizon" in _one_line(info)
    with pytest.raises(ConfigError) as info:
        LinearMPCController(lorenz, uss, horizon=horizon, dt=0.01)
    assert "horizon" in _one_line(info)


def test_bound_below_the_steady_input_is_refused(lorenz):
    target = np.array([1.0, 2.0, 3.0])  # not a steady state: it needs v* = -f(x, 0)
    v_star = lorenz.steady_input(target)
    np.testing.assert_allclose(v_star, [-10.0, -23.0, 6.0], atol=1e-12)
    for design in (lambda vm: lqr_controller(lorenz, target, Q=1.0, R=0.1, dt=0.01, v_max=vm),
                   lambda vm: NMPCController(lorenz, horizon=5, dt=0.02, v_max=vm, target=target),
                   lambda vm: LinearMPCController(lorenz, target, horizon=5, dt=0.01, v_max=vm)):
        with pytest.raises(ConfigError) as info:
            design(20.0)
        msg = _one_line(info)
        assert "v_max = 20" in msg and "v2" in msg and "23" in msg
        design(25.0)  # enough


def test_bound_below_the_feedforward_of_a_moving_reference(lorenz):
    ell = Ellipse(center=[7.3, 7.3, 25.3], a=[0.7, -3.3, 6.6], b=[-4.4, -5.1, -3.8], omega=9.1)
    with pytest.raises(ConfigError) as info:
        check_bounds(lorenz, ell, 10.0)
    assert "feed-forward" in _one_line(info)
    check_bounds(lorenz, ell, 60.0)


def test_uncontrollable_linearisation_is_refused():
    plant = _uncontrollable_plant()
    for design in (lambda: lqr_controller(plant, [0.0, 0.0], Q=1.0, R=1.0),
                   lambda: lqr_controller(plant, [0.0, 0.0], Q=1.0, R=1.0, dt=0.1),
                   lambda: NMPCController(plant, horizon=5, dt=0.1, target=[0.0, 0.0]),
                   lambda: LinearMPCController(plant, [0.0, 0.0], horizon=5, dt=0.1)):
        with pytest.raises(ConfigError) as info:
            design()
        assert "uncontrollable" in _one_line(info)
    # a stable uncontrolled mode is fine (stabilisable)
    lqr_controller(plant.with_params(a=-1.0), [0.0, 0.0], Q=1.0, R=1.0, dt=0.1)


def test_bad_sample_periods_are_refused(lorenz, uss, mg):
    with pytest.raises(ConfigError, match="multiple of the plant step"):
        lqr_controller(lorenz, uss, dt=0.0105)
    with pytest.raises(ConfigError, match="multiple of dt"):
        lqr_controller(mg, [1.0], dt=0.3)  # tau = 17 is not a multiple of 0.3
    with pytest.raises(ConfigError, match="cannot keep the delay"):
        lqr_controller(mg, [1.0])


def test_delayed_feedback_config_is_validated():
    with pytest.raises(ConfigError, match="multiple of dt"):
        DelayedFeedbackController(K=1.0, T=0.015, dt=0.01, n_outputs=3)
    with pytest.raises(ConfigError, match=r"\[0, 1\)"):
        DelayedFeedbackController(K=1.0, T=0.1, dt=0.01, n_outputs=3, R_e=1.0)
    with pytest.raises(ConfigError, match="radius"):
        DelayedFeedbackController(K=1.0, T=0.1, dt=0.01, n_outputs=3, switch_on="near")
    with pytest.raises(ConfigError, match="switch_on"):
        DelayedFeedbackController(K=1.0, T=0.1, dt=0.01, n_outputs=3, switch_on="later")


# -- the designs against python-control and the simulator ----------------------------------


def test_lqr_gains_match_python_control(lorenz, uss):
    A, _, B, _ = lorenz.jacobians(uss)[0], None, lorenz.jacobians(uss)[2], None
    Q, R = np.eye(3), 0.1 * np.eye(3)
    cont = lqr_controller(lorenz, uss, Q=Q, R=R)
    K, _, _ = control.lqr(A, B, Q, R)
    np.testing.assert_allclose(cont.K, K, rtol=1e-9, atol=1e-9)
    assert cont.continuous and cont.dt == lorenz.h
    samp = lqr_controller(lorenz, uss, Q=Q, R=R, dt=0.05)
    sysd = control.c2d(control.ss(A, B, np.eye(3), 0), 0.05, "zoh")
    Kd, _, _ = control.dlqr(sysd.A, sysd.B, Q, R)
    np.testing.assert_allclose(samp.K, Kd, rtol=1e-8, atol=1e-10)
    assert not np.allclose(samp.K, K, rtol=1e-2)  # the sampled gain is not the continuous one


def test_method_of_steps_model_matches_the_simulator():
    """With dt = h the discrete model and the simulator interpolate the same samples."""
    plant = _linear_delay_plant(tau=1.0)
    model = discretize(plant, [0.0], [0.0], dt=0.1)
    assert model.D == 10 and model.n_z == 11
    # free response from a constant history x = 1, with a constant input 0.3
    traj = simulate(plant, _Hold(0.3, 0.1), [0.0], duration=5.0, x0=[1.0])
    z = np.ones(11)
    xs = [z[0]]
    for _ in range(50):
        z = model.Phi @ z + model.Gamma[:, 0] * 0.3 + model.d
        xs.append(z[0])
    np.testing.assert_allclose(traj.x[::1, 0][:50], xs[:50], atol=1e-8)


def test_delay_free_model_is_the_zoh_of_a_plus_ad(mg):
    model = discretize(mg, [1.0], dt=0.5, keep_delay=False)
    A, Ad, B, _ = mg.jacobians([1.0])
    assert model.D == 0
    np.testing.assert_allclose(model.Phi, scipy.linalg.expm((A + Ad) * 0.5), rtol=1e-12)
    with_delay = discretize(mg, [1.0], dt=0.5)
    assert with_delay.D == 34
    # the delay-free model is stable (A + A_d = -0.5); the method of steps sees the instability
    assert np.max(np.abs(np.linalg.eigvals(model.Phi))) < 1
    assert np.max(np.abs(np.linalg.eigvals(with_delay.Phi))) > 1


class _Hold:
    """A constant input, sampled every dt (a minimal protocol controller for tests)."""

    needs = "nothing"

    def __init__(self, v, dt):
        self.v, self.dt, self.n_inputs, self.n_outputs = np.atleast_1d(float(v)), dt, 1, 1

    def reset(self, seed=None):
        return None

    def step(self, state, t, y, reference):
        return self.v.copy(), state


def test_model_feedforward_holds_a_reference_exactly(lorenz):
    """With v = v_ff(t) applied continuously the reference itself is a solution."""
    ell = Ellipse(center=[7.3, 7.3, 25.3], a=[0.7, -3.3, 6.6], b=[-4.4, -5.1, -3.8], omega=9.1)
    t = np.linspace(0.0, 0.7, 9)
    v = model_feedforward(lorenz, ell, t, np.eye(3))
    dr = (ell(t + 1e-6) - ell(t - 1e-6)) / 2e-6
    rhs = np.array([lorenz.rhs(x, u) for x, u in zip(ell(t), v)])
    np.testing.assert_allclose(rhs, dr, atol=1e-6)


# -- must-show behaviour ---------------------------------------------------------------


def test_lqr_stabilises_the_lorenz_uss_from_the_attractor(lorenz, uss, lorenz_starts):
    ctrl = lqr_controller(lorenz, uss, Q=1.0, R=0.1, dt=0.01)
    assert ctrl.needs == "linearisation"
    for x0 in lorenz_starts:
        tr = simulate(lorenz, ctrl, Constant(uss), duration=12.0, x0=x0, record_every=100)
        assert np.linalg.norm(tr.y[-1] - uss) < 1e-10


def test_nmpc_with_tight_bounds_stabilises_the_lorenz_uss(lorenz, uss, lorenz_starts):
    ctrl = NMPCController(lorenz, horizon=20, dt=0.02, substeps=2, v_max=10.0, Q=1.0, R=0.1,
                          target=uss, solver="sqp")
    for x0 in lorenz_starts[:2]:
        tr = simulate(lorenz, ctrl, Constant(uss), duration=8.0, x0=x0, record_every=20)
        assert np.max(np.abs(tr.v)) <= 10.0 + 1e-9
        assert np.linalg.norm(tr.y[-1] - uss) < 1e-6
        assert tr.final_state.controller_state[1].failures == 0


def test_linear_mpc_stabilises_the_lorenz_uss_and_is_compiled_once(lorenz, uss, lorenz_starts):
    ctrl = LinearMPCController(lorenz, uss, horizon=20, dt=0.01, v_max=50.0, Q=1.0, R=0.1)
    assert ctrl.problem.is_dpp()
    prog = ctrl.problem._cache.param_prog  # cvxpy's cached parameter -> data map
    assert prog is not None
    tr = simulate(lorenz, ctrl, Constant(uss), duration=10.0, x0=lorenz_starts[0], record_every=50)
    assert ctrl.problem._cache.param_prog is prog  # never recompiled
    assert np.max(np.abs(tr.v)) <= 50.0 + 1e-9
    assert np.linalg.norm(tr.y[-1] - uss) < 1e-8


def test_osqp_and_clarabel_agree(lorenz, uss, lorenz_starts):
    y = lorenz_starts[1]
    vs = []
    for solver in ("OSQP", "CLARABEL"):
        ctrl = LinearMPCController(lorenz, uss, horizon=15, dt=0.01, v_max=50.0, solver=solver)
        vs.append(ctrl.step(ctrl.reset(), 0.0, y, Constant(uss))[0])
    np.testing.assert_allclose(vs[0], vs[1], atol=1e-4)


def test_method_of_steps_dlqr_stabilises_mackey_glass_where_the_delay_free_design_fails(mg, mg_state):
    ref = Constant([1.0])
    kept = lqr_controller(mg, [1.0], Q=1.0, R=100.0, dt=0.5)
    dropped = lqr_controller(mg, [1.0], Q=1.0, R=100.0, dt=0.5, keep_delay=False)
    assert kept.D == 34 and dropped.D == 0
    tr = simulate(mg, kept, ref, duration=400.0, state=mg_state, record_every=5)
    assert np.max(np.abs(tr.y[-200:, 0] - 1.0)) < 1e-3
    tr = simulate(mg, dropped, ref, duration=400.0, state=mg_state, record_every=5)
    assert np.mean(np.abs(tr.y[-200:, 0] - 1.0)) > 0.05


def test_nmpc_keeps_the_delay_and_stabilises_mackey_glass(mg, mg_state):
    ctrl = NMPCController(mg, horizon=20, dt=0.5, v_max=1.0, Q=1.0, R=1.0, target=[1.0])
    assert ctrl.D == 34
    tr = simulate(mg, ctrl, Constant([1.0]), duration=150.0, state=mg_state, record_every=5)
    assert abs(tr.y[-1, 0] - 1.0) < 1e-4
    assert tr.final_state.controller_state[1].failures == 0


def test_linear_mpc_keeps_the_delay_on_mackey_glass(mg, mg_state):
    ctrl = LinearMPCController(mg, [1.0], horizon=10, dt=0.5, v_max=1.0, Q=1.0, R=1.0)
    assert ctrl.model.D == 34
    tr = simulate(mg, ctrl, Constant([1.0]), duration=150.0, state=mg_state, record_every=5)
    assert abs(tr.y[-1, 0] - 1.0) < 1e-4


def test_failed_nmpc_solves_are_counted_and_the_last_input_held(lorenz, uss, lorenz_starts):
    ctrl = NMPCController(lorenz, horizon=10, dt=0.02, substeps=1, v_max=50.0, target=uss, max_iter=1)
    state = ctrl.reset()
    v0, state = ctrl.step(state, 0.0, lorenz_starts[0], Constant(uss))
    assert state.failures == 1 and state.solves == 1
    np.testing.assert_allclose(v0, np.zeros(3), atol=1e-12)  # the steady input at the target
    held = np.array([1.0, -2.0, 3.0])
    from dataclasses import replace

    v1, state = ctrl.step(replace(state, v_last=held), 0.02, lorenz_starts[0], Constant(uss))
    assert state.failures == 2
    np.testing.assert_array_equal(v1, held)
    tr = simulate(lorenz, ctrl, Constant(uss), duration=1.0, x0=lorenz_starts[1])  # never raises
    assert tr.final_state.controller_state[1].failures >= 1


def test_ipopt_and_sqp_agree(lorenz, uss, lorenz_starts):
    y = lorenz_starts[2]
    vs = [NMPCController(lorenz, horizon=10, dt=0.02, substeps=1, v_max=50.0, target=uss, solver=s)
          for s in ("ipopt", "sqp")]
    out = [c.step(c.reset(), 0.0, y, Constant(uss))[0] for c in vs]
    np.testing.assert_allclose(out[0], out[1], atol=1e-5)


def test_delayed_feedback_is_pyragas_and_etdas():
    T, dt = 0.03, 0.01
    ys = np.random.default_rng(3).normal(size=(12, 2))
    for R_e in (0.0, 0.4):
        ctrl = DelayedFeedbackController(K=np.array([[2.0, 0.0], [0.5, 1.0]]), T=T, dt=dt,
                                         n_outputs=2, R_e=R_e)
        state, vs = ctrl.reset(), []
        for k, y in enumerate(ys):
            v, state = ctrl.step(state, k * dt, y, lambda t: np.zeros(2))
            vs.append(v)
        # explicit series: F(t) = (1 - R) sum_k R^(k-1) y(t - kT), with y = y_0 before t = 0
        for k in range(3, 12):
            F = np.zeros(2)
            for j in range(1, 40):
                idx = k - 3 * j
                F += (1 - R_e) * R_e ** (j - 1) * ys[max(idx, 0)]
            np.testing.assert_allclose(vs[k], ctrl.K @ (F - ys[k]), atol=1e-12)


def test_delayed_feedback_waits_until_near():
    ctrl = DelayedFeedbackController(K=1.0, T=0.02, dt=0.01, n_outputs=1, switch_on="near", radius=0.5)
    ref = Constant([0.0])
    state = ctrl.reset()
    v, state = ctrl.step(state, 0.0, np.array([2.0]), ref)
    v, state = ctrl.step(state, 0.01, np.array([1.0]), ref)
    v, state = ctrl.step(state, 0.02, np.array([0.8]), ref)
    assert not state.active and v[0] == 0.0
    v, state = ctrl.step(state, 0.03, np.array([0.3]), ref)
    assert state.active and v[0] == pytest.approx(1.0 - 0.3)  # y(t - T) = 1.0


def test_pyragas_can_settle_on_the_wrong_steady_state(lorenz, uss, lorenz_starts):
    """Its feedback vanishes at every steady state: switched on at once it may pick C-."""
    c_minus = lorenz.steady_states()[2].x
    ctrl = DelayedFeedbackController(K=2.0, T=0.2, dt=0.01, n_outputs=3)
    ends = []
    for x0 in lorenz_starts:
        tr = simulate(lorenz, ctrl, Constant(uss), duration=15.0, x0=x0, record_every=100)
        ends.append(tr.x[-1])
    dist = [min(np.linalg.norm(e - uss), np.linalg.norm(e - c_minus)) for e in ends]
    assert max(dist) < 1e-6  # every run stops at a steady state ...
    assert any(np.linalg.norm(e - c_minus) < 1e-6 for e in ends)  # ... some at C-


def test_saturated_clips_any_controller(lorenz, uss, lorenz_starts):
    ctrl = Saturated(lqr_controller(lorenz, uss, Q=1.0, R=0.1, dt=0.01), 5.0)
    assert ctrl.dt == 0.01 and ctrl.needs == "linearisation"
    v, _ = ctrl.step(ctrl.reset(), 0.0, lorenz_starts[0], Constant(uss))
    assert np.max(np.abs(v)) == pytest.approx(5.0)
    with pytest.raises(ConfigError):
        Saturated(ctrl.controller, 0.0)


# -- documentation ---------------------------------------------------------------------


@pytest.mark.parametrize("obj", [lqr_controller, NMPCController, LinearMPCController,
                                 DelayedFeedbackController, Saturated, discretize, check_bounds])
def test_every_argument_is_documented(obj):
    doc = inspect.getdoc(obj) or ""
    params = [p for p in inspect.signature(obj).parameters if p not in ("self",)]
    section = doc.split("Parameters")[1] if "Parameters" in doc else ""
    for name in params:
        assert re.search(rf"(^|[\s,]){re.escape(name)}\b", section), f"{obj.__name__}: {name} undocumented"
