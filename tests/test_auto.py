"""Hyperparameters from data: the one rule of toolkit.rc.auto_hyperparameters."""

import math

import numpy as np
import pytest

from toolkit import ConfigError
from toolkit.plants import Lorenz63, MackeyGlass
from toolkit.rc import SIGMA_FACTOR, SIGMA_STEPS, auto_hyperparameters, free_run_stats
from toolkit.sim import simulate

SYMBOLS = {"N", "rho", "k", "sigma", "b_mean", "b_max", "c", "delta", "lambda", "p", "T_init", "T_train",
           "beta", "layers", "c_growth", "h"}


def test_time_scale_of_a_sinusoid_is_its_period():
    # y = (a sin(w t), b cos(w t)): s / g = 1 / w in both outputs, so T = 2 pi / w exactly
    # up to the central-difference error (w h)^2 / 6 and the finite-window bias
    w, h = 2 * np.pi / 3.0, 1e-3
    t = np.arange(0, 300.0, h)
    y = np.column_stack([2.0 * np.sin(w * t), 0.5 * np.cos(w * t) + 4.0])
    st = free_run_stats(t, y)
    assert st.T == pytest.approx(3.0, rel=1e-4)
    # A: RMS norm of the raw outputs: sqrt(4/2 + 0.25/2 + 16)
    assert st.amplitude == pytest.approx(math.sqrt(2 + 0.125 + 16), rel=1e-4)


def test_the_rule_on_a_sinusoid():
    w, h = 1.0, 1e-3
    t = np.arange(0, 2 * np.pi * 64, h)  # whole periods: no window bias in std and RMS
    y = np.sin(w * t)[:, None]
    hp = auto_hyperparameters((t, y), layers=1)
    T = 2 * np.pi
    assert set(hp) == SYMBOLS
    assert hp["c"] == pytest.approx(T / 80, rel=1e-4) and hp["lambda"] == pytest.approx(T / 80, rel=1e-4)
    assert hp["h"] == 0.01  # largest {1,2,5}e^k below T / 500 = 0.0126
    assert hp["delta"] == pytest.approx(round(T / 80 / 0.01) * 0.01)
    assert hp["sigma"] == pytest.approx(math.sqrt(1.5) / math.sqrt(0.5), rel=1e-4)
    assert hp["p"] == pytest.approx(0.25 * w / math.sqrt(2), rel=1e-4)  # G = RMS of cos = 1/sqrt 2
    assert hp["N"] == 100 and hp["c_growth"] == 1.0 and hp["layers"] == 1


def test_the_rule_on_the_paper_plants_is_near_the_hand_values():
    lor = auto_hyperparameters(Lorenz63(), layers=4, refine=False)
    # Lorenz: T ~ 0.86 (the paper's dominant period ~0.75), Table 2: c = 0.01, sigma = 0.05, h = 1e-3
    assert 0.008 < lor["c"] < 0.013 and lor["delta"] == pytest.approx(round(lor["c"] / 1e-3) * 1e-3)
    assert lor["h"] == 1e-3 and 0.035 < lor["sigma"] < 0.06
    assert lor["N"] == 50 and lor["c_growth"] == 2.0 and lor["layers"] == 4
    mg = auto_hyperparameters(MackeyGlass(), layers=1, refine=False)
    # Mackey-Glass tau = 17: T ~ 43, Table 1: c = delta = lambda = 0.6, sigma = 1
    assert 0.45 < mg["c"] < 0.65 and 0.9 < mg["sigma"] < 1.6
    assert abs(17.0 / mg["h"] - round(17.0 / mg["h"])) < 1e-9  # the step divides the delay


def test_a_trajectory_gives_what_its_plant_gives():
    plant = Lorenz63()
    free = simulate(plant, None, None, duration=60.0, record_every=1)
    from_traj = auto_hyperparameters(free.window(20.0), layers=4)
    from_plant = auto_hyperparameters(plant, layers=4, refine=False)
    for key in ("c", "sigma", "p"):  # different stretches of one attractor: within 15 %
        assert from_traj[key] == pytest.approx(from_plant[key], rel=0.15)


def test_bad_input_is_one_line():
    t = np.arange(0, 10.0, 0.01)
    with pytest.raises(ConfigError, match="do not move"):
        auto_hyperparameters((t, np.ones((len(t), 1))))
    with pytest.raises(ConfigError, match="layers = 0"):
        auto_hyperparameters((t, np.sin(t)[:, None]), layers=0)
    with pytest.raises(ConfigError, match="NaN"):
        auto_hyperparameters((t, np.full((len(t), 1), np.nan)))
    with pytest.raises(ConfigError, match="give a Plant, a Trajectory"):
        auto_hyperparameters("lorenz")


def test_refinement_walks_the_sigma_ladder_to_the_lowest_inversion_error():
    hp = auto_hyperparameters(Lorenz63(), layers=4)
    search = dict(hp["sigma_search"])
    ladder = {round(math.log2(s / hp["sigma_rule"]), 9) for s in search}
    assert ladder <= set(range(-SIGMA_STEPS, SIGMA_STEPS + 1)) and 0 in ladder
    # the chosen sigma is the tried one with the lowest error, and its neighbours on the
    # ladder were tried and are worse (a local minimum of the walk), unless at the end
    assert search[hp["sigma"]] == min(search.values())
    j = round(math.log2(hp["sigma"] / hp["sigma_rule"]))
    for k in (j - 1, j + 1):
        if abs(k) <= SIGMA_STEPS:
            assert search[hp["sigma_rule"] * SIGMA_FACTOR**k] > search[hp["sigma"]]
    # everything else is the rule's
    rule = auto_hyperparameters(Lorenz63(), layers=4, refine=False)
    assert {k: v for k, v in hp.items() if k not in ("sigma", "sigma_rule", "sigma_search")} == \
        {k: v for k, v in rule.items() if k != "sigma"}
    assert hp["sigma_rule"] == rule["sigma"]


def test_a_noisy_plant_keeps_its_step_and_the_circuit_gets_a_smaller_sigma():
    from toolkit.experiments import get_experiment
    from toolkit.rc import own_step

    assert own_step(Lorenz63()) is None
    plant = get_experiment("circuit-switch").build_plant()  # 9.26 mV per 0.1 us sample
    assert own_step(plant) == plant.h == 1e-7
    hp = auto_hyperparameters(plant, layers=2)
    assert hp["h"] == 1e-7
    # one input, two outputs, sensor noise: the rule's sigma (2.0, from the amplitude alone)
    # gives a worse inversion than sigma / 4 or lower (measured: 0.974 -> 0.957)
    assert hp["sigma"] <= hp["sigma_rule"] / 4
    assert dict(hp["sigma_search"])[hp["sigma"]] < dict(hp["sigma_search"])[hp["sigma_rule"]] - 0.01
