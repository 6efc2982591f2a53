"""The NG-RC controller: features, the learnt model, the control law, the contract, hardware."""

from math import comb

import numpy as np
import pytest

from toolkit import ConfigError, ExplorationDivergedError
from toolkit.hardware import (FixedPointNGRC, HardwareModel, export_ngrc, ngrc_resource_estimate,
                              read_hex)
from toolkit.plants import Lorenz63, MackeyGlass
from toolkit.rc import (LORENZ_NGRC, MG_NGRC, NGRCController, NGRCFeatures, fit_ngrc, load_controller,
                        monomial_exponents, run_ngrc, save_controller)
from toolkit.references import Constant
from toolkit.sim import simulate


@pytest.fixture(scope="module")
def lorenz():
    plant = Lorenz63()
    return plant, Constant(plant.positive_uss().y)


@pytest.fixture(scope="module")
def fitted(lorenz):
    plant, ref = lorenz
    design = dict(LORENZ_NGRC, T_train=21.0)
    return fit_ngrc(plant, ref, design, seed=0)


# ----------------------------------------------------------------------- features
@pytest.mark.parametrize("d,order", [(3, 2), (4, 3), (6, 2)])
def test_all_monomials_are_the_unique_ones(d, order):
    ex = monomial_exponents(d, order, "all")
    assert len(ex) == sum(comb(d + q - 1, q) for q in range(2, order + 1))
    assert len(set(ex)) == len(ex) and all(tuple(sorted(e)) == e for e in ex)


def test_features_of_a_known_series():
    f = NGRCFeatures(n_outputs=2, k=2, s=2, order=2, monomials="diagonal", input_scale=0.5)
    Y = np.array([[2.0, 4.0], [0.0, 0.0], [6.0, 8.0]])  # rows n = 0, 1, 2; s = 2 looks back to n = 0
    lin = f.linear(Y)
    np.testing.assert_array_equal(lin, [[3.0, 4.0, 1.0, 2.0]])
    O = f.transform(lin)
    np.testing.assert_array_equal(O, [[1.0, 3.0, 4.0, 1.0, 2.0, 9.0, 16.0, 1.0, 4.0]])
    assert f.n_features == O.shape[1] and f.history == 2


# ---------------------------------------------------------------------- the model
def test_input_matrix_is_the_held_input_integrated_over_dt(fitted):
    # Lorenz adds v to each equation: over an interval dt with v held, y moves by dt v + O(dt^2)
    dt = fitted.dt
    np.testing.assert_allclose(fitted.W_u_, dt * np.eye(3), atol=0.1 * dt)
    assert fitted.inversion_error_ < 1e-2


def test_one_step_prediction_on_fresh_data(fitted, lorenz):
    plant, _ = lorenz
    traj = simulate(plant, None, None, duration=2.0, x0=[-5.0, 3.0, 20.0], record_every=10)
    pred = fitted.predict(traj.y[:-1], np.zeros((len(traj.y) - 1, 3)))
    err = np.abs(pred[:-1] - traj.y[1:-1]).max()
    step = np.abs(np.diff(traj.y, axis=0)).max()
    assert err < 0.02 * step


# ------------------------------------------------------------------- the control law
def test_error_contracts_by_the_gain(lorenz):
    """Near the USS (model error << e), the law gives e_{n+1} = K e_n."""
    plant, ref = lorenz
    for K in (0.3, 0.7):
        ctrl = fit_ngrc(plant, ref, dict(LORENZ_NGRC, T_train=21.0, K=K), seed=1)
        x0 = plant.positive_uss().x + np.array([0.5, -0.3, 0.4])
        traj = simulate(plant, ctrl, ref, duration=0.06, x0=x0, record_every=10)
        e = np.linalg.norm(traj.y - traj.r, axis=1)
        ratios = e[2:5] / e[1:4]  # sample 0 fills the taps; 1 -> 2 is the first controlled step
        np.testing.assert_allclose(ratios, K, atol=0.03)


def test_controls_lorenz_uss(lorenz):
    plant, ref = lorenz
    run = run_ngrc(plant, ref, dict(LORENZ_NGRC, control_time=10.0, window=5.0), seed=0)
    assert run.status == "ok" and run.control_error < 1e-3
    assert run.n_samples == 5000 and run.control_max <= LORENZ_NGRC["u_max"]


def test_controls_mackey_glass():
    run = run_ngrc(MackeyGlass(), Constant([1.0]), dict(MG_NGRC, control_time=300.0, window=100.0),
                   seed=0)
    assert run.status == "ok" and run.control_error < 5e-3  # uncontrolled: 0.19


def test_input_bound_holds(fitted, lorenz):
    plant, ref = lorenz
    ctrl = NGRCController(**{**fitted.get_params(), "u_max": 5.0}).fit(plant)
    traj = simulate(plant, ctrl, ref, duration=1.0, record_every=10)
    assert np.abs(traj.v).max() <= 5.0


# ----------------------------------------------------------------- estimator contract
def test_same_seed_bit_identical_readout(lorenz):
    plant, _ = lorenz
    kw = dict(dt=0.01, k=2, order=2, input_scale=0.05, T_init=0.5, T_train=3.0)
    a = NGRCController(**kw, seed=7).fit(plant).W_out_
    b = NGRCController(**kw, seed=7).fit(plant).W_out_
    c = NGRCController(**kw, seed=8).fit(plant).W_out_
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_params_stored_untouched_and_validated_in_fit(lorenz):
    plant, _ = lorenz
    ctrl = NGRCController(0.01, K=3.0, cv_betas=[1e-8, 1e-6])  # no validation in __init__
    assert ctrl.get_params(deep=True)["K"] == 3.0 and ctrl.get_params()["cv_betas"] == [1e-8, 1e-6]
    assert not hasattr(ctrl, "W_out_")
    with pytest.raises(ConfigError, match="K = 3.0"):
        ctrl.fit(plant)
    ctrl.set_params(K=0.2, T_train=3.0, T_init=0.5, input_scale=0.05)
    assert ctrl.fit(plant).beta_ in (1e-8, 1e-6)
    with pytest.raises(ConfigError, match="'gain' is not a hyperparameter"):
        ctrl.set_params(gain=1.0)


@pytest.mark.parametrize("change,message", [
    (dict(k=0), "k = 0: the number of delay taps must be an integer >= 1"),
    (dict(order=0), "order = 0: the polynomial order must be an integer >= 1"),
    (dict(K=1.0), "K = 1.0: the feedback gain must satisfy -1 < K < 1"),
    (dict(K=-1.5), "K = -1.5: the feedback gain must satisfy -1 < K < 1"),
    (dict(dt=0.0105), "dt = 0.0105: must be a non-negative multiple of the step h = 0.001"),
    (dict(s=0), "s = 0: the tap spacing must be an integer >= 1"),
    (dict(p=0.0), "p = 0.0: the exploration amplitude must be > 0"),
    (dict(T_init=0.505), "T_init = 0.505: must be a multiple of the control interval dt = 0.01"),
])
def test_bad_input_one_line(lorenz, change, message):
    plant, _ = lorenz
    ctrl = NGRCController(**{**dict(dt=0.01, T_init=0.5, T_train=3.0), **change})
    with pytest.raises(ConfigError) as info:
        ctrl.fit(plant)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_save_load_round_trip(fitted, lorenz, tmp_path):
    plant, ref = lorenz
    save_controller(fitted, tmp_path / "ngrc")
    loaded = load_controller(tmp_path / "ngrc")
    assert isinstance(loaded, NGRCController)
    assert np.array_equal(loaded.W_out_, fitted.W_out_)
    assert {k: v for k, v in loaded.get_params().items() if k != "seed"} == \
        {k: v for k, v in fitted.get_params().items() if k != "seed"}
    s1, s2 = fitted.reset(), loaded.reset()
    for n, y in enumerate(np.random.default_rng(0).normal(8.0, 3.0, (5, 3))):
        v1, s1 = fitted.step(s1, n * 0.01, y, ref)
        v2, s2 = loaded.step(s2, n * 0.01, y, ref)
        assert np.array_equal(v1, v2)


def test_load_refuses_a_wrong_shape(fitted, tmp_path):
    save_controller(fitted, tmp_path / "ngrc")
    with np.load(tmp_path / "ngrc.npz") as data:
        W = data["W_out"]
    np.savez(tmp_path / "ngrc.npz", W_out=W[:, :-1])
    with pytest.raises(ConfigError, match=r"W_out: shape \(3, 22\); the description implies \(3, 23\)"):
        load_controller(tmp_path / "ngrc")


def test_load_refuses_a_bad_gain(fitted, tmp_path):
    import json

    jpath, _ = save_controller(fitted, tmp_path / "ngrc")
    meta = json.loads(jpath.read_text())
    meta["params"]["K"] = 2.0
    jpath.write_text(json.dumps(meta))
    with pytest.raises(ConfigError, match="K = 2.0: the feedback gain must satisfy -1 < K < 1"):
        load_controller(tmp_path / "ngrc")


# ------------------------------------------------------------------------ hardware
def test_fixed_point_matches_float(fitted, lorenz):
    _, ref = lorenz
    fx = FixedPointNGRC.from_controller(fitted)
    # rounding bound: every input word within half an LSB of state_fmt (times |G|), every
    # weight within half an LSB of weight_fmt (times |x| <= 4 here), monomials compound it
    G = fx.weight_fmt.to_float(fx.G)
    lsb_x, lsb_w = fx.state_fmt.resolution, fx.weight_fmt.resolution
    bound = 4 * np.abs(G).sum(axis=1) * lsb_x + fx.G.shape[1] * 4.0 * lsb_w + fx.out_fmt.resolution
    s1, s2 = fitted.reset(), fx.reset()
    rng = np.random.default_rng(1)
    for n in range(100):
        y = ref.value + rng.normal(0.0, 0.3, 3)  # near the USS: inputs well inside u_max
        v1, s1 = fitted.step(s1, n * 0.01, y, ref)
        v2, s2 = fx.step(s2, n * 0.01, y, ref)
        assert np.all(np.abs(v2 - v1) <= bound)
    assert s2.overflows == 0


def test_export_and_budget(fitted, tmp_path):
    fx = FixedPointNGRC.from_controller(fitted)
    files = export_ngrc(fx, tmp_path / "export")
    assert files["header"].read_text().count("static const") == 4  # G, scale, u_max, monomials
    words = read_hex(files["G"]["mem"], fx.weight_fmt.word_bits)
    np.testing.assert_array_equal(words, fx.G.ravel())
    est = ngrc_resource_estimate(fx)
    m, l = 3, 3
    n_mono = len(fitted.features_.exponents)
    assert est["products_per_evaluation"] == 3 * m + n_mono + l * (fitted.features_.n_features + 2 * m)
    assert est["mac_per_evaluation"] == fx.G.size


def test_runs_inside_the_hardware_model():
    from toolkit.experiments import circuit_plant, positive_uss
    from toolkit.rc import CIRCUIT_NGRC

    plant = circuit_plant()
    ref = Constant(positive_uss(plant).y)
    ctrl = fit_ngrc(plant, ref, dict(CIRCUIT_NGRC, T_train=1024e-6), seed=0)
    fx = FixedPointNGRC.from_controller(ctrl)
    hw = HardwareModel(fx, solve_time=1e-6)  # one tick of computation, as the dESN's readout
    traj = hw.run(plant, ref, duration=512e-6, seed=0)
    assert traj.status == "ok"
    assert np.abs(traj.v).max() <= CIRCUIT_NGRC["u_max"] * (1 + 1e-9)
    err = np.linalg.norm(traj.y - traj.r, axis=1)
    assert err[-100:].mean() < 0.02  # 12-bit ADC over +-2 V and two ticks of delay: ~7 mV measured


def test_an_exploration_that_diverges_is_a_typed_one_line_error(lorenz):
    # the remedy is a gentler exploration: a ConfigError (one line, exit 2) of its own type,
    # which the benchmark's auto designs catch to retry at p / 2
    plant, ref = lorenz
    with pytest.raises(ExplorationDivergedError, match=r"exploration run diverged at t = .*: lower p = 1000000.0") as exc:
        fit_ngrc(plant, ref, dict(LORENZ_NGRC, T_train=5.0, p=1e6), seed=0)
    assert isinstance(exc.value, ConfigError) and "\n" not in str(exc.value) and exc.value.time > 0
