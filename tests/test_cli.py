import json
import subprocess
import sys
from pathlib import Path

import pytest

from toolkit.cli import main


def _run_cli(args, tmp_path):
    return subprocess.run([sys.executable, "-m", "toolkit.cli", *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)


def test_desn_run_end_to_end(tmp_path):
    out = tmp_path / "mg"
    proc = _run_cli(["run", "mg-uss", "--seed", "3", "--out", str(out), "--quiet",
                     "--set", "T_train=400", "--set", "N=60"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "layer" in proc.stdout and "control err" in proc.stdout
    result = json.loads((out / "result.json").read_text())
    assert set(result) >= {"preset", "seed", "status", "config", "layers", "uncontrolled_error",
                           "sim_steps_per_second"}
    assert result["preset"] == "mg-uss" and result["seed"] == 3 and result["status"] == "ok"
    assert result["config"]["N"] == 60 and result["config"]["T_train"] == 400.0
    row = result["layers"][0]
    assert set(row) >= {"layer", "nodes", "inversion_error", "control_error", "control_rms",
                        "control_max", "train_seconds"}
    assert row["nodes"] == 60
    for name in ("inversion.png", "trajectory.png"):
        assert (out / name).stat().st_size > 10_000


def test_same_seed_same_result(tmp_path):
    a = main(["run", "mg-uss", "--seed", "5", "--out", str(tmp_path / "a"), "--quiet",
              "--no-figures", "--set", "T_train=300"])
    b = main(["run", "mg-uss", "--seed", "5", "--out", str(tmp_path / "b"), "--quiet",
              "--no-figures", "--set", "T_train=300"])
    assert a == b == 0
    ra = json.loads((tmp_path / "a" / "result.json").read_text())
    rb = json.loads((tmp_path / "b" / "result.json").read_text())
    assert ra["layers"][0]["control_error"] == rb["layers"][0]["control_error"]
    assert ra["layers"][0]["inversion_error"] == rb["layers"][0]["inversion_error"]


@pytest.mark.parametrize("setting, words", [
    ("N=0", ["N = 0", ">= 1"]),
    ("rho=0", ["rho = 0", "> 0"]),
    ("rho=-2", ["rho = -2", "> 0"]),
    ("k=500", ["k = 500", "k <= N"]),
    ("c=0", ["c = 0", "> 0"]),
    ("beta=-1e-3", ["beta = -0.001", ">= 0"]),
    ("delta=0.65", ["delta = 0.65", "multiple of the step"]),
    ("foo=1", ["foo", "allowed"]),
    ("T_train=1e12", ["memory", "limit"]),
    ("N=100000000", ["memory", "limit"]),
    ("layers=1000000", ["layers = 1000000", "in [1, 1000]"]),
    ("layers=900", ["memory", "limit"]),
    ("N=abc", ["N = 'abc'", "integer"]),
    ("layers=0", ["layers = 0", "in [1, 1000]"]),
    ("c_growth=0", ["c_growth = 0", "> 0"]),
    ("c_growth=1,2", ["c_growth", "shared by all layers"]),
    ("N", ["NAME=VALUE"]),
])
def test_bad_input_is_one_line_and_exit_2(setting, words, tmp_path, capsys):
    code = main(["run", "mg-uss", "--out", str(tmp_path), "--quiet", "--set", setting])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    assert not (tmp_path / "result.json").exists()


def test_time_constants_that_overflow_are_refused(tmp_path, capsys):
    assert main(["run", "lorenz-deep", "--out", str(tmp_path), "--set", "c_growth=1e300"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "c_growth = 1e+300" in err and "finite" in err, err


@pytest.mark.parametrize("target", ["file", "under-file"])
def test_out_that_cannot_be_a_folder_is_refused_before_any_work(target, tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    out = f if target == "file" else f / "sub"
    assert main(["run", "lorenz-uss", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "file" in err, err


def test_negative_seed_is_refused(tmp_path, capsys):
    assert main(["run", "mg-uss", "--seed", "-1", "--out", str(tmp_path)]) == 2
    assert "seed = -1" in capsys.readouterr().err


def test_bad_input_has_no_traceback(tmp_path):
    proc = _run_cli(["run", "lorenz-deep", "--set", "k=60"], tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().startswith("desn: error: k = 60")


def test_unknown_experiment_suggests_a_name(capsys):
    assert main(["run", "lorenz-nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown experiment 'lorenz-nope'" in err and "did you mean 'lorenz-" in err


def test_unknown_set_name_suggests_a_name(capsys):
    assert main(["run", "mg-uss", "--set", "n=50"]) == 2
    assert "did you mean 'N'?" in capsys.readouterr().err


def test_diverging_run_writes_status_and_time(tmp_path):
    out = tmp_path / "div"
    code = main(["run", "mg-uss", "--out", str(out), "--quiet", "--no-figures",
                 "--set", "p=1e5", "--set", "T_train=300"])
    assert code == 3  # finished, written, but diverged (EXIT_CODES)
    text = (out / "result.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    result = json.loads(text)
    assert result["status"] == "diverged"
    assert 0 < result["t_diverged"] <= 300


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("lorenz-uss", "lorenz-deep", "lorenz-ellipse", "mg-uss"):
        assert name in out


def test_run_saves_a_loadable_controller(tmp_path):
    from toolkit.rc import load_controller

    out = tmp_path / "c"
    assert main(["run", "mg-uss", "--out", str(out), "--quiet", "--no-figures",
                 "--set", "T_train=300"]) == 0
    ctrl = load_controller(out / "controller")
    assert len(ctrl.layers_) == 1 and ctrl.layers_[0].W_out_.shape == (1, 100)


def test_a_run_over_its_input_bound_is_not_controlled(tmp_path, capsys):
    from toolkit.experiments import get_experiment, run

    exp = get_experiment("mg-uss")
    bounded = exp.replace(protocol=exp.protocol.__class__(**{**exp.protocol.__dict__, "v_bound": 1e-9}))
    r = run(bounded, seed=0, overrides={"T_train": 300.0}, figures=False)
    assert r.status == "ok" and not r.controlled
    assert any("input bound exceeded" in w for w in r.warnings)


def test_auto_derives_the_hyperparameters_from_the_free_run(tmp_path, capsys):
    assert main(["run", "lorenz-deep", "--auto", "--out", str(tmp_path), "--no-figures",
                 "--set", "layers=2"]) == 0
    err = capsys.readouterr().err
    assert "--auto: c = " in err and "h = " in err
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["config"]["c"] != 0.01 and r["controlled"]  # the rule's c, not Table 2's
    assert r["config"]["layers"] == 2  # explicit --set wins


def test_auto_on_the_circuit_keeps_its_step_and_controls(tmp_path, capsys):
    # the circuit's own runner: --auto keeps h = 0.1 us (its sensor noise is per step) and
    # refines sigma; one realisation of 5 periods. Measured (seed 0, 5 realisations x 30
    # periods): layer 2 32.1 mV, the preset's 16.7 mV, the paper's 26.9 mV; here 3x the paper's
    assert main(["run", "circuit-switch", "--auto", "--out", str(tmp_path), "--no-figures",
                 "--set", "realisations=1", "--set", "repetitions=5"]) == 0
    err = capsys.readouterr().err
    assert "h = 1e-07" in err and "sigma = " in err
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["config"]["sigma"] < 0.6 and r["config"]["c"] < 10e-6  # refined sigma; c = T / 80, not 24 us
    assert r["layers"][1]["control_rmse_mean"] < 3 * 0.0269


def test_auto_deep_controller_from_a_plant():
    from toolkit.plants import Lorenz63
    from toolkit.rc import DeepESNController

    ctrl = DeepESNController.auto(Lorenz63(), layers=2, seed=0)
    assert len(ctrl.layers) == 2 and ctrl.layers[1].reservoir.c == 2 * ctrl.layers[0].reservoir.c
    assert ctrl.window == 5 * 80 * ctrl.layers[0].reservoir.c


@pytest.mark.parametrize("command", [
    ["export", "CONTROLLER"], ["compare", "lorenz-uss", "--controllers", "lqr", "--studies"],
    ["sweep", "examples/rossler_sweep.toml"], ["benchmark", "dysts", "--quick"],
    ["reproduce", "--quick"],
])
def test_every_command_checks_out_before_any_work(command, tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    root = Path(__file__).resolve().parents[1]
    args = [str(root / a) if a.endswith(".toml") else a for a in command]
    if args[0] == "export":
        ctrl = tmp_path / "c"
        assert main(["run", "mg-uss", "--set", "T_train=300", "--out", str(ctrl), "--quiet",
                     "--no-figures"]) == 0
        args[1] = str(ctrl / "controller")
        capsys.readouterr()
    assert main([*args, "--out", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err, err


@pytest.mark.parametrize("argv, words", [
    (["--starts", "1000000000"], ["starts = 1000000000", "[1, 1000]"]),
    (["--seeds", "-1"], ["seeds = [-1]", ">= 0"]),
])
def test_compare_bounds_its_runs(argv, words, tmp_path, capsys):
    assert main(["compare", "lorenz-uss", "--controllers", "lqr", "--studies", "--out",
                 str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, err
