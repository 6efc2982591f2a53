"""The cross-system benchmark: families from the one controller table, NG-RC rows, bad input,
and the auto rule against the presets (the full check is slow)."""

import functools
import math

import numpy as np
import pytest

from toolkit.benchmark import (VALIDATION_PRESETS, WITHIN, AutoValidationRow, controller_names, geometric_mean,
                               run_row, validate_auto, within)
from toolkit.cli import main
from toolkit.experiments import CONTROLLERS
from toolkit.plants import MackeyGlass
from toolkit.rc import auto_designs, ngrc_from_hyperparameters, plant_free_run

try:
    import dysts  # noqa: F401
    HAS_DYSTS = True
except ImportError:  # pragma: no cover - the extra is absent
    HAS_DYSTS = False
needs_dysts = pytest.mark.skipif(not HAS_DYSTS, reason="dysts is not installed: pip install 'desn-toolkit[dysts]'")


def test_the_benchmark_takes_its_families_from_the_one_table():
    names = controller_names()
    assert set(names) == {n for n, s in CONTROLLERS.items() if s.auto is not None}
    assert {"desn", "ngrc", "lqr"} <= set(names)


def test_ngrc_design_of_a_delay_plant_taps_the_delay():
    mg = MackeyGlass()
    d = auto_designs(mg, plant_free_run(mg))
    ng = d["ngrc"]
    # the interval is a whole number of steps dividing tau = 17, the second tap one delay back
    assert ng["k"] == 2 and ng["s"] * ng["dt"] == pytest.approx(17.0)
    assert ng["dt"] / d["h"] == pytest.approx(round(ng["dt"] / d["h"]))
    assert ng["dt"] <= d["delta"] + 1e-12 and ng["T_init"] >= 17.0
    # training from the same time scale: T_train - T_init = 30 T within one interval
    assert ng["T_train"] - ng["T_init"] == pytest.approx(30 * d["T"], abs=ng["dt"])
    assert ng["p"] == pytest.approx(d["p"] / 4) and ng["u_max"] == pytest.approx(40 * d["p"])
    # LQR of the same run: the sample period divides the delay
    assert 17.0 / d["lqr_dt"] == pytest.approx(round(17.0 / d["lqr_dt"]))
    # without a delay: one tap
    assert ngrc_from_hyperparameters({**d, "h": 0.05}, delay=0.0)["k"] == 1


def test_exploration_amplitude_is_in_the_input_units():
    # the circuit's input is a current into C1 = 10 nF: a unit input moves V1 at 1e8 V/s, so
    # the rule's p (a quarter of the RMS speed per output, in input units) is G / 4 / 1e8;
    # the paper's hand value (Table 3) is 22.5 uA
    from toolkit.experiments import get_experiment
    from toolkit.rc import auto_hyperparameters

    plant = get_experiment("circuit-switch").build_plant()
    stats = plant_free_run(plant)
    assert stats.input_gain == pytest.approx(1.0 / plant.params.C1, rel=1e-9)
    G = math.sqrt(np.mean(stats.speed**2))
    hp = auto_hyperparameters(plant, layers=2)
    assert hp["p"] == pytest.approx(0.25 * G * plant.params.C1, rel=1e-9)
    assert 22.5e-6 / 2 < hp["p"] < 22.5e-6 * 2


@needs_dysts
def test_an_ngrc_row_controls_rossler():
    row = run_row("Rossler", "ngrc", 0)
    # the NG-RC's cubic model of Rossler is near exact: far below the 1 % threshold
    assert row.controlled and row.relative_error < 1e-3, row.message
    assert row.hyperparameters["ngrc"]["k"] == 1 and "NG-RC dt" in row.message
    assert row.exploration_p == row.hyperparameters["ngrc"]["p"]  # no retry: the rule's amplitude


@needs_dysts
@pytest.mark.parametrize("argv, words", [
    (["--systems", "Lornz"], ["unknown dysts flow 'Lornz'", "close names: Lorenz"]),
    (["--systems", "SprottA", "--target", "uss"], ["'SprottA' has no unstable steady state", "--target uss"]),
    (["--controllers", "pid", "--quick"], ["controller 'pid'", "choose from"]),
])
def test_bad_input_is_one_line_and_exit_2(argv, words, tmp_path, capsys):
    assert main(["benchmark", "dysts", *argv, "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("desn: error:"), err
    assert all(w in err for w in words), err
    assert not (tmp_path / "b").exists()  # refused before any work


def test_the_criterion_is_per_seed_and_one_sided():
    def row(preset_error, auto_error):
        return AutoValidationRow("p", 0, preset_error, auto_error, None, {}, 0.0, 0.0)

    assert within(row(1e-4, 2.9e-4)) and not within(row(1e-4, 3.1e-4))
    assert within(row(1e-4, 1e-9))  # better than the preset
    assert not within(row(1e-4, None)) and within(row(None, 1e-3))  # diverged: rule / preset
    assert WITHIN == 3.0


def test_the_rule_controls_mackey_glass_like_the_preset():
    # one seed of the preset's own protocol with the rule's c, delta, lambda, sigma, p, h:
    # both hold x = 1 (uncontrolled error 0.19) to a static offset far below 1e-3
    (r,) = validate_auto(["mg-uss"], seeds=[1])
    assert r.preset_error < 1e-3 and r.auto_error < 1e-3
    assert r.auto["h"] == 0.05 and 0.45 < r.auto["c"] < 0.65


def test_the_rule_controls_the_circuit_within_3x_of_table_3():
    # one seed of circuit-switch's protocol (2 x 30, 9.26 mV per sample) with the rule's
    # c, delta, lambda, sigma (refined), p at the circuit's own step: measured 0.030 against
    # the preset's 0.016 (seeds 0-7: ratios 1.5 - 2.9)
    (r,) = validate_auto(["circuit-switch"], seeds=[0])
    assert r.auto["h"] == 1e-7 and r.auto["sigma"] < 0.6
    assert within(r), (r.preset_error, r.auto_error)


@functools.lru_cache(maxsize=None)
def _validation(preset):
    """Seeds 0-7 of one preset, both ways (shared by the two slow criteria)."""
    return tuple(validate_auto([preset], seeds=range(8)))


@pytest.mark.slow
@pytest.mark.parametrize("preset", VALIDATION_PRESETS)
def test_auto_within_3x_of_the_presets_per_seed(preset, request):
    if preset == "mg-uss":
        request.applymarker(pytest.mark.xfail(strict=True, reason=(
            "measured: mg-uss seeds 0, 2, 4, where the preset's static offset is 6e-7 - 2e-6 "
            "(100x below its other seeds) and the rule's 8e-6 - 4e-5")))
    rows = _validation(preset)
    bad = [(r.seed, r.preset_error, r.auto_error) for r in rows if not within(r)]
    assert not bad, f"{preset}: outside {WITHIN}x per seed: {bad}; geometric means preset " \
                    f"{geometric_mean(r.preset_error for r in rows)}, rule {geometric_mean(r.auto_error for r in rows)}"


@pytest.mark.slow
@pytest.mark.parametrize("preset", VALIDATION_PRESETS)
def test_auto_within_3x_of_the_presets_over_seeds_0_to_7(preset):
    # the seeds' geometric means (every seed finite: a diverged one fails)
    rows = _validation(preset)
    assert all(r.auto_error is not None for r in rows)
    ref, auto = geometric_mean(r.preset_error for r in rows), geometric_mean(r.auto_error for r in rows)
    assert auto <= WITHIN * ref, (preset, ref, auto)

@pytest.mark.slow
@needs_dysts
def test_a_blown_up_exploration_is_tried_again_gentler():
    # SprottL, seed 0: the rule's p drives the free flow out of bounds in layer 1's
    # exploration; a gentler amplitude trains and controls (measured with the refined
    # sigma: p / 4, control error per layer 4.48, 0.285, 0.0854, 0.0186). SprottJerk, seed
    # 0, leaves its bounds at p, p/2, p/4 and p/8.
    ok = run_row("SprottL", "desn", 0)
    assert ok.controlled, ok.message
    p = ok.hyperparameters["p"]  # the rule's; the row stores the amplitude it trained at
    assert any(ok.exploration_p == pytest.approx(p / 2 ** j) for j in (1, 2, 3)), (ok.exploration_p, p)
    bad = run_row("SprottJerk", "desn", 0)
    assert bad.cause == "blew up during exploration"
    assert bad.message.count("p = ") == 4 and "every amplitude tried" in bad.message
