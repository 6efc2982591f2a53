"""The closed-loop margin from CasADi against simulation: a stable margin holds the
target from a small perturbation, an unstable one does not (fixed seeds)."""

import copy
import dataclasses

import numpy as np
import pytest

from toolkit._errors import ConfigError
from toolkit.analysis import closed_loop_margin, lorenz_partial_task, perturbation_growth
from toolkit.baselines import DelayedFeedbackController, lqg_controller, lqr_controller
from toolkit.rc import DeepESNController


def _with_readout(esn, scale):
    out = copy.copy(esn)
    out.layer_ = dataclasses.replace(esn.layer_, W_out_=scale * esn.layer_.W_out_)
    out.W_out_ = out.layer_.W_out_
    return out


def _agrees(plant, ctrl, ref, duration=10.0):
    m = closed_loop_margin(plant, ctrl, ref)
    growth = perturbation_growth(plant, ctrl, ref, m, eps=1e-3, duration=duration, seed=0)
    # a stable loop shrinks the perturbation by far more than 10x in 10 time units, an
    # unstable one (Lorenz's own instability) grows it far beyond 10x: no borderline rows
    if m.stable:
        assert growth < 0.1, (m, growth)
    else:
        assert growth > 10.0, (m, growth)
    return m, growth


def test_lqr_margin_is_the_sampled_closed_loop(lorenz_task):
    plant, uss, ref = lorenz_task
    ctrl = lqr_controller(plant, uss.x, Q=1.0, R=0.1, dt=0.01)
    m = closed_loop_margin(plant, ctrl, ref)
    expect = np.max(np.abs(np.linalg.eigvals(ctrl.model.Phi - ctrl.model.Gamma @ ctrl.K)))
    # the simulator's RK4 map over 10 steps vs the exact ZOH: O(h^4) apart
    assert m.kind == "discrete" and abs(m.value - expect) < 1e-8
    assert m.offset == 0.0


@pytest.mark.parametrize("scale, stable", [(1.0, True), (-0.2, False)])
def test_lqr_margin_agrees_with_simulation(lorenz_task, scale, stable):
    plant, uss, ref = lorenz_task
    ctrl = lqr_controller(plant, uss.x, Q=1.0, R=0.1, dt=0.01)
    m, _ = _agrees(plant, dataclasses.replace(ctrl, K=scale * ctrl.K), ref)
    assert m.stable is stable


@pytest.mark.parametrize("scale, stable", [(1.0, True), (-1.0, False)])
def test_lqg_margin_agrees_with_simulation(scale, stable):
    plant, ref = lorenz_partial_task()
    ctrl = lqg_controller(plant, ref, Q=1.0, R=0.1, dt=0.01)
    obs = dataclasses.replace(ctrl.observer, M=scale * ctrl.observer.M)
    m, _ = _agrees(plant, dataclasses.replace(ctrl, observer=obs), ref)
    assert m.stable is stable
    assert m.n_internal == 3  # the filter's prediction is part of the loop


@pytest.mark.parametrize("scale, stable", [(1.0, True), (-1.0, False)])
def test_esn_margin_agrees_with_simulation(lorenz_task, small_lorenz_esn, scale, stable):
    plant, _, ref = lorenz_task
    m, _ = _agrees(plant, _with_readout(small_lorenz_esn, scale), ref, duration=5.0)
    assert m.kind == "continuous" and m.stable is stable
    assert m.n_internal == 50


def test_deep_esn_margin_includes_every_layer(lorenz_task, small_lorenz_esn):
    plant, _, ref = lorenz_task
    deep = DeepESNController.from_fitted([small_lorenz_esn, _with_readout(small_lorenz_esn, 0.0)])
    m = closed_loop_margin(plant, deep, ref)
    single = closed_loop_margin(plant, small_lorenz_esn, ref)
    assert m.n_internal == 100
    # a second layer with a zero readout adds its own stable modes (-1/c) and nothing else
    assert abs(m.value - single.value) < 1e-6 * abs(single.value)


class _UserLaw:
    """A user's sampled controller: no linearisation is known for it."""

    dt, n_inputs, n_outputs, needs = 0.01, 3, 3, "nothing"

    def reset(self, seed=None):
        return None

    def step(self, state, t, y, reference):
        return np.zeros(3), state


def test_margin_bad_input(lorenz_task):
    plant, uss, ref = lorenz_task
    with pytest.raises(ConfigError, match="no linearisation of _UserLaw"):
        closed_loop_margin(plant, _UserLaw(), ref)
    with pytest.raises(ConfigError, match="constant target"):
        from toolkit.references import Ellipse

        closed_loop_margin(plant, lqr_controller(plant, uss.x, dt=0.01),
                           Ellipse(center=uss.y, a=[1, 0, 0], b=[0, 1, 0], omega=1.0))


def test_ekf_nmpc_margin_agrees_with_simulation():
    """Near the target NMPC with the DARE terminal cost acts as the sampled LQR, and the
    EKF as the steady-state filter of its RK4 map: the linearised loop of both."""
    from toolkit.analysis import LORENZ_PARTIAL_DESIGN, build_ekf_nmpc

    plant, ref = lorenz_partial_task()
    ctrl = build_ekf_nmpc(plant, ref, LORENZ_PARTIAL_DESIGN)
    m, _ = _agrees(plant, ctrl, ref, duration=6.0)
    assert m.stable and m.n_internal == 3


def test_compiled_reservoir_step_is_the_protocol_step(lorenz_task, small_lorenz_esn):
    """The step timed by step_cost computes what the ESN's own step computes."""
    from toolkit.rc import CompiledReservoirStep
    from toolkit.sim import simulate

    plant, uss, ref = lorenz_task
    traj = simulate(plant, small_lorenz_esn, ref, duration=0.2, x0=uss.x + 1.0, record_every=1)
    Z = np.hstack([traj.y, ref(traj.t + small_lorenz_esn.delta)])
    packed = CompiledReservoirStep.from_layers(small_lorenz_esn.compiled_layers(), small_lorenz_esn.h_)
    V, u = packed.run(np.zeros(50), Z)
    state, Vp = small_lorenz_esn.reset(), []
    for k in range(len(Z)):
        v, state = small_lorenz_esn.step(state, traj.t[k], traj.y[k], ref)
        Vp.append(v)
    # the compiled tanh is 1 - 2 / (exp(2a) + 1): equal to rounding
    np.testing.assert_allclose(V, np.array(Vp), rtol=0, atol=1e-10)
    np.testing.assert_allclose(u, state[0], rtol=0, atol=1e-12)
    # 4 RK4 stages of W u (N^2), the drive W_in z once (2 m N), the readout (l N)
    assert packed.macs == 4 * 50 * 50 + 6 * 50 + 3 * 50 and packed.tanh == 200


def test_step_cost_reports_each_path(lorenz_task, small_lorenz_esn):
    from toolkit.analysis import step_cost
    from toolkit.baselines import NMPCController

    plant, uss, ref = lorenz_task
    esn = step_cost(small_lorenz_esn, plant, ref, x0=uss.x + 1.0, duration=0.5)
    assert esn.path == "numba single step" and esn.steps == 500 and esn.macs == 10450
    assert 0 < esn.seconds_min <= esn.seconds_median <= esn.seconds_p95
    nmpc = NMPCController(plant, horizon=10, dt=0.02, substeps=2, v_max=50.0, target=ref, solver="sqp")
    cost = step_cost(nmpc, plant, ref, x0=uss.x + 1.0, duration=0.5)
    assert cost.path == "CasADi solver" and cost.steps == 25 and cost.iterations_mean > 0
    assert cost.macs is None


@pytest.mark.parametrize("gain, stable", [(2.0, True), (-1.0, False)])
def test_delayed_feedback_margin_is_its_delay_line(lorenz_task, gain, stable):
    """Pyragas feedback at the USS: the delay line (T / dt samples) is the loop's state;
    the margin agrees with simulation over the horizon it sizes."""
    from toolkit.analysis import agrees, check_horizon

    plant, _, ref = lorenz_task
    ctrl = DelayedFeedbackController(K=gain, T=0.2, dt=0.01, n_outputs=3)
    m = closed_loop_margin(plant, ctrl, ref)
    # radius 0.9825 (K = 2) and 1.0153 (K = -1): the y and F lines of 20 samples each
    assert m.kind == "discrete" and m.n_internal == 2 * 20 * 3 and m.offset < 1e-9
    T = check_horizon(m, h=plant.h)
    g = perturbation_growth(plant, ctrl, ref, m, duration=T)
    assert 0 <= abs(m.rate) * T - np.log(1e4) <= abs(m.rate) * 0.01 + 1e-9  # ln(1e4) / |rate|, whole samples
    assert m.stable is stable and agrees(m, g), (m.value, g)


def test_check_horizon_is_sized_by_the_margin():
    """ln(1e4) / |ln(radius) / dt|, in whole samples; a neutral loop gets the longest horizon."""
    from toolkit.analysis import Margin, check_horizon

    def margin(value, kind="discrete", dt=1e-6):
        return Margin(kind=kind, value=value, stable=value < (1 if kind == "discrete" else 0), eigenvalues=np.zeros(1),
                      jacobian=np.zeros((1, 1)), x_eq=np.zeros(1), z_eq=np.zeros(0), offset=0.0, controller="x",
                      dt=dt if kind == "discrete" else None)

    # the circuit's LQG: radius 0.9747 per 1 us -> 9.21 / 0.02562 = 359.5 samples
    assert check_horizon(margin(0.974703), h=1e-7) == pytest.approx(360e-6)
    assert check_horizon(margin(-5.0, "continuous"), h=1e-3) == pytest.approx(1.843, abs=1e-3)
    assert check_horizon(margin(1.0), h=1e-7, max_steps=1000) == pytest.approx(1000 * 1e-7)


def test_circuit_nmpc_acts_on_small_errors():
    """Near the circuit's USS the SQP stalls ("search direction too small": absolute KKT
    tolerances out of reach in SI units); its iterate is the solution, not a failure, so
    the input is linear in the error (it used to hold the last input: an open loop)."""
    from toolkit.analysis import CIRCUIT_DESIGN, build_oracle_nmpc, oracle_plant
    from toolkit.baselines import lift_reference
    from toolkit.experiments import circuit_plant, positive_uss
    from toolkit.references import Constant

    plant = circuit_plant()
    ref = Constant(positive_uss(plant).y)
    ctrl = build_oracle_nmpc(plant, ref, CIRCUIT_DESIGN)
    xr = lift_reference(plant, ref)
    d = np.array([1.0, 1.0, 1e-3])  # 1 V, 1 V, 1 mA
    vs = []
    for eps in (1e-6, 1e-4):
        state = ctrl.reset()
        for k in range(2):  # the second solve is warm-started
            v, state = ctrl.step(state, k * 1e-6, xr.value + eps * d, xr)
        assert state.failures == 0, eps
        vs.append(float(v[0]))
    # measured -1.34e-9 A and -1.34e-7 A: linear to 1e-3
    assert vs[0] != 0.0 and abs(vs[1] / vs[0] - 100.0) < 0.1, vs
