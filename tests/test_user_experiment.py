"""A plant defined in a file outside the package goes through every command:
``desn run``, ``desn compare`` (LQR and NMPC rows), ``desn sweep``, and the library API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rossler.py"
REF = f"{EXAMPLE}:experiment"


def _cli(args, cwd):
    return subprocess.run([sys.executable, "-m", "toolkit.cli", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=900)


def test_run_compare_and_sweep_a_plant_of_ones_own(tmp_path):
    run = _cli(["run", REF, "--out", "run", "--quiet"], tmp_path)
    assert run.returncode == 0, run.stderr
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert result["preset"] == "rossler-fp" and result["config"]["source"] == REF
    l1, l2 = result["layers"]
    assert result["controlled"] and l2["control_error"] < l1["control_error"] / 5  # measured 50x
    for name in ("trajectory.png", "phase.png", "inversion.png", "controller.json"):
        assert (tmp_path / "run" / name).exists(), name

    cmp = _cli(["compare", REF, "--controllers", "lqr", "nmpc", "desn", "--starts", "1", "--studies",
                "--out", "cmp", "--quiet"], tmp_path)
    assert cmp.returncode == 0, cmp.stderr
    rows = {r["controller"]: r for r in json.loads((tmp_path / "cmp" / "compare.json").read_text())["rows"]}
    assert rows["lqr"]["successes"] == rows["nmpc"]["successes"] == 1
    assert rows["desn"]["successes"] == 1 and rows["desn"]["needs"] == "data only"
    html = (tmp_path / "cmp" / "compare.html").read_text()
    assert "data:image/png;base64," in html  # self-contained

    toml = tmp_path / "sweep.toml"
    toml.write_text((EXAMPLE.parent / "rossler_sweep.toml").read_text().replace(
        'preset = "examples/rossler.py:experiment"', f'preset = "{REF}"').replace("N = [25, 50]", "N = [50]"))
    sw = _cli(["sweep", str(toml), "--out", "sweep", "--workers", "1", "--no-progress"], tmp_path)
    assert sw.returncode == 0, sw.stderr
    table = (tmp_path / "sweep" / "results.csv").read_text().splitlines()
    assert len(table) == 3 and "control_error@-1" in table[0]  # header + 2 seeds
    assert "ok/trials" in sw.stdout and "median control_error@-1" in sw.stdout  # grouped by N


@pytest.mark.parametrize("body, words", [
    ("raise RuntimeError('boom')\n", ["failed to load at line 1", "RuntimeError: boom"]),
    ("experiment = 3\n", ["is a int, not a toolkit.experiments.Experiment"]),
    ("x = 1\n", ["has no 'experiment'"]),
])
def test_a_broken_user_file_is_one_line(body, words, tmp_path, capsys):
    f = tmp_path / "mine.py"
    f.write_text(body)
    assert main(["run", f"{f}:experiment", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err


def test_a_reference_of_the_wrong_length_is_refused(tmp_path, capsys):
    f = tmp_path / "mine.py"
    f.write_text(EXAMPLE.read_text().replace("reference=inner_fixed_point", "reference=lambda p: [0.0, 0.0]"))
    assert main(["run", f"{f}:experiment", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "reference(plant) returned [0.0, 0.0]" in err and "3 finite numbers" in err
    assert not (tmp_path / "o" / "result.json").exists()


def test_the_hardware_study_takes_a_users_circuit_experiment(tmp_path):
    """studies/hardware/run.py runs its dESN points through get_experiment: a study.toml
    whose ``preset`` is ``my_board.py:experiment`` runs the user's variant of the board."""
    import importlib.util

    mine = tmp_path / "my_board.py"
    mine.write_text("from toolkit.experiments import CIRCUIT_FPGA\n"
                    "experiment = CIRCUIT_FPGA.replace(name='my-board', design={**CIRCUIT_FPGA.design,"
                    " 'adc_bits': 10})\n")
    spec = importlib.util.spec_from_file_location(
        "hardware_study", Path(__file__).resolve().parents[1] / "studies" / "hardware" / "run.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    point = study.desn_point(f"{mine}:experiment", {"realisations": 1, "repetitions": 1, "layers": 1,
                                                    "settle": 1024e-6}, 0)
    assert "error" not in point, point
    assert point["status"] == "ok" and point["layers"][0]["n_periods"] == 1
    assert 13e-3 < point["layers"][0]["control_rmse_mean"] < 0.5  # above the noise floor


def test_a_noisy_plant_of_ones_own_gives_the_same_numbers_for_the_same_seed():
    # the uncontrolled run's noise is a fixed stream of the run's seed (it used to draw
    # fresh entropy, so a noisy plant's uncontrolled error and verdict changed run to run)
    from toolkit.experiments import load_experiment, run

    exp = load_experiment(REF)
    noisy = exp.replace(plant=lambda: exp.plant().replace(measurement_noise=0.05))
    short = {"T_train": 40.0, "layers": 1}
    a, b, c = (run(noisy, seed=s, overrides=short, figures=False) for s in (0, 0, 1))
    assert a.uncontrolled_error == b.uncontrolled_error
    assert a.layers[0].control_error == b.layers[0].control_error
    assert c.uncontrolled_error != a.uncontrolled_error  # another seed, another noise stream
