"""Tests of toolkit.sweep: spec validation, determinism across backends, resume after SIGKILL."""

from __future__ import annotations

import csv
import inspect
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from toolkit._errors import ConfigError, DivergenceError
from toolkit.sweep import CorruptTrialWarning, Registry, SweepResult, SweepSpec, run_sweep
from toolkit.sweep._cli import main as sweep_main

REPO = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
MODULE = __name__  # "test_sweep" or "tests.test_sweep", as pytest imported it

# A hand-made registry: the names of the experiments, without their validation.
REGISTRY = Registry(
    presets=("lorenz-uss", "lorenz-deep", "lorenz-ellipse", "mg-uss"),
    hyperparameters={
        **{name: (int, name) for name in ("N", "k", "layers")},
        **{name: (float, name) for name in ("rho", "sigma", "b_mean", "b_max", "c", "delta", "lambda", "p",
                                             "T_init", "T_train", "beta")},
    },
)

CALLS: list = []  # trials called in this process (to show that validation comes first)


# ----------------------------------------------------------------------------- fake trials


def fake_trial(preset, *, seed, overrides):
    """Deterministic stand-in for run_preset: every number comes from ``seed``."""
    CALLS.append(overrides)
    rng = np.random.default_rng(seed)
    n = overrides.get("N", 100)
    rho = overrides.get("rho", 1.0)
    layers = overrides.get("layers", 2)
    if n == 13:
        raise RuntimeError("N = 13 is unlucky\nsecond line")
    if not isinstance(rho, list) and rho >= 9.0:
        return {"status": "diverged", "message": "reservoir state left the finite range", "layers": []}
    if not isinstance(rho, list) and rho <= -9.0:
        raise DivergenceError("plant state", 1.5)
    per_layer = []
    for i in range(layers):
        r = rho[i] if isinstance(rho, list) else rho
        per_layer.append({"layer": i + 1, "nodes": n, "inversion_error": float(rng.random()),
                          "control_error": float(abs(rng.standard_normal()) * r / n),
                          "control_rms": float(rng.random()), "control_max": float(rng.random() + 1),
                          "train_seconds": 0.0})
    return {"preset": preset, "seed": seed, "status": "ok", "config": dict(overrides), "layers": per_layer,
            "uncontrolled_error": float(rng.random()), "sim_steps_per_second": float(np.int64(1000)),
            "trace": np.arange(5.0)}


def slow_trial(preset, *, seed, overrides):
    """fake_trial taking 0.15 s."""
    time.sleep(0.15)
    return fake_trial(preset, seed=seed, overrides=overrides)


def crash_trial(preset, *, seed, overrides):
    """Kills its worker process for N = 666."""
    if overrides.get("N") == 666:
        os._exit(3)
    time.sleep(0.05)
    return fake_trial(preset, seed=seed, overrides=overrides)


def threads_trial(preset, *, seed, overrides):
    """Reports the worker's BLAS and OpenMP thread settings (-1: unset)."""
    return {"status": "ok", "layers": [],
            "uncontrolled_error": float(os.environ.get("OPENBLAS_NUM_THREADS", -1)),
            "sim_steps_per_second": float(os.environ.get("OMP_NUM_THREADS", -1))}


# ----------------------------------------------------------------------------- helpers

BASE = {
    "preset": "mg-uss",
    "seeds": 2,
    "entropy": 1234,
    "metrics": ["control_error", "control_error@1", "uncontrolled_error"],
    "objective": "control_error",
}


def spec_of(registry=REGISTRY, **sweep):
    table = {**BASE, **sweep}
    return SweepSpec.from_dict({"sweep": table}, registry=registry)


def small_spec():
    return spec_of(grid={"N": [50, 100, 200], "rho": [0.9, 1.1]}, fixed={"T_train": 300.0})  # 12 trials


def numbers(result: SweepResult):
    """The table without wall times: what must not depend on how the sweep ran."""
    return [{k: v for k, v in row.items() if k != "seconds"} for row in result.table]


def results_of(out: Path):
    return {p.stem: json.loads(p.read_text())["result"] for p in sorted((out / "trials").glob("*.json"))}


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


SMALL_TOML = """
[sweep]
preset = "mg-uss"
seeds = 4
entropy = 99
metrics = ["control_error", "uncontrolled_error"]

[sweep.grid]
N = [50, 100, 200, 400]
"""


# ----------------------------------------------------------------------------- spec


def test_example_toml_validates():
    spec = SweepSpec.from_toml(REPO / "studies" / "sweeps" / "example_mg_N.toml", registry=REGISTRY)
    assert spec.preset == "mg-uss" and spec.parameters == ("N",)
    assert spec.grid["N"] == (50, 100, 200, 400, 800)
    assert spec.n_trials == len(spec.trials()) == 15
    assert "entropy = 20240613" in spec.source


def test_all_example_tomls_validate():
    for path in sorted((REPO / "studies" / "sweeps").glob("*.toml")):
        spec = SweepSpec.from_toml(path, registry=REGISTRY)
        assert len(spec.trials()) == spec.n_trials > 0


def test_grid_ranges_expand():
    spec = spec_of(grid={
        "rho": {"start": 0.8, "stop": 1.2, "num": 5},
        "beta": {"start": 1e-8, "stop": 1e-4, "num": 3, "log": True},
        "k": {"start": 2, "stop": 10, "step": 4},
        "sigma": {"start": 0.1, "stop": 0.3, "step": 0.1},
        "N": [100],
        "c": [1, 2.5],
    })
    assert spec.grid["rho"] == (0.8, 0.9, 1.0, 1.1, 1.2)
    assert spec.grid["beta"] == (1e-8, 1e-6, 1e-4)
    assert spec.grid["k"] == (2, 6, 10)
    assert spec.grid["sigma"] == (0.1, 0.2, 0.3)
    assert spec.grid["c"] == (1.0, 2.5) and all(type(v) is float for v in spec.grid["c"])
    assert spec.n_trials == 5 * 3 * 3 * 3 * 1 * 2 * 2


def test_per_layer_values_are_passed_as_lists():
    spec = spec_of(grid={"rho": [[0.9, 1.1], [1.0, 1.0]]}, seeds=1)
    assert [t.overrides["rho"] for t in spec.trials()] == [[0.9, 1.1], [1.0, 1.0]]


def test_trial_ids_and_seeds_do_not_depend_on_the_rest_of_the_grid():
    small = {t.params["N"]: t for t in spec_of(grid={"N": [50, 100]}, seeds=1).trials()}
    large = {t.params["N"]: t for t in spec_of(grid={"N": [25, 50, 75, 100]}, seeds=1).trials()}
    for n in (50, 100):
        assert small[n].trial_id == large[n].trial_id
        assert small[n].seed_sequence().generate_state(4).tolist() == large[n].seed_sequence().generate_state(4).tolist()
    ids = [t.trial_id for t in spec_of(grid={"N": [25, 50, 75, 100]}, seeds=3).trials()]
    assert len(set(ids)) == len(ids) == 12
    other_entropy = spec_of(grid={"N": [50, 100]}, seeds=1, entropy=1235).trials()
    assert {t.trial_id for t in other_entropy}.isdisjoint(t.trial_id for t in small.values())


def test_random_draws_are_reproducible_and_extend_with_count():
    random = {"rho": {"low": 0.5, "high": 1.5}, "beta": {"low": 1e-9, "high": 1e-3, "log": True},
              "N": {"low": 10, "high": 20}, "layers": [1, 2, 3]}
    a = spec_of(method="random", count=20, random=random).trials()
    b = spec_of(method="random", count=20, random=random).trials()
    c = spec_of(method="random", count=30, random=random).trials()
    assert [t.params for t in a] == [t.params for t in b] == [t.params for t in c[:40]]
    assert [t.trial_id for t in a] == [t.trial_id for t in c[:40]]
    draws = [t.params for t in a[::2]]
    assert all(0.5 <= d["rho"] <= 1.5 and 1e-9 <= d["beta"] <= 1e-3 for d in draws)
    assert all(isinstance(d["N"], int) and 10 <= d["N"] <= 20 for d in draws)
    assert {d["layers"] for d in draws} <= {1, 2, 3}
    assert len({t.trial_id for t in a}) == 40


def test_metrics_address_layers_from_one_and_from_the_end():
    from toolkit.sweep import Metric

    result = {"uncontrolled_error": 0.5, "layers": [{"control_error": 3.0}, {"control_error": 2.0},
                                                    {"control_error": 1.0}]}
    parse = lambda text: Metric.parse(text, where="m", metrics=("uncontrolled_error",),  # noqa: E731
                                      layer_metrics=("control_error",))
    values = {t: parse(t).read(result) for t in
              ("control_error", "control_error@1", "control_error@3", "control_error@-2", "control_error@4",
               "uncontrolled_error")}
    assert values == {"control_error": 1.0, "control_error@1": 3.0, "control_error@3": 1.0,
                      "control_error@-2": 2.0, "control_error@4": None, "uncontrolled_error": 0.5}
    assert parse("control_error").read({"status": "diverged", "layers": []}) is None


BAD = [
    # (what, changes to BASE, key named in the message, words in the message)
    ("unknown hyperparameter", {"grid": {"rhoo": [1.0]}}, "sweep.grid.rhoo", ["unknown hyperparameter", "allowed:", "rho", "did you mean 'rho'"]),
    ("unknown fixed", {"fixed": {"T_trian": 300.0}}, "sweep.fixed.T_trian", ["unknown hyperparameter", "allowed:"]),
    ("wrong type int", {"grid": {"N": [100, 1.5]}}, "sweep.grid.N[1]", ["N takes an integer", "1.5"]),
    ("wrong type float", {"grid": {"rho": ["big"]}}, "sweep.grid.rho[0]", ["rho takes a number"]),
    ("bool for int", {"fixed": {"layers": True}}, "sweep.fixed.layers", ["layers takes an integer"]),
    ("list for layers", {"grid": {"layers": [[1, 2]]}}, "sweep.grid.layers[0]", ["not a list"]),
    ("grid not a list", {"grid": {"rho": 1.0}}, "sweep.grid.rho", ["expected a list of values", "sweep.fixed"]),
    ("empty grid", {"grid": {"rho": []}}, "sweep.grid.rho", ["empty grid; give at least one value"]),
    ("duplicate grid value", {"grid": {"N": [100, 100]}}, "sweep.grid.N", ["appears twice"]),
    ("range num and step", {"grid": {"rho": {"start": 0, "stop": 1, "num": 3, "step": 0.5}}}, "sweep.grid.rho", ["exactly one of num or step"]),
    ("range bad key", {"grid": {"rho": {"start": 0, "stop": 1, "n": 3}}}, "sweep.grid.rho.n", ["unknown range key", "allowed:"]),
    ("range zero num", {"grid": {"rho": {"start": 0, "stop": 1, "num": 0}}}, "sweep.grid.rho.num", ["positive integer"]),
    ("log range at zero", {"grid": {"beta": {"start": 0.0, "stop": 1.0, "num": 3, "log": True}}}, "sweep.grid.beta", ["start > 0"]),
    ("negative count", {"method": "random", "count": -3, "random": {"rho": {"low": 0.5, "high": 1.5}}}, "sweep.count", ["must be a positive integer", "-3"]),
    ("count for a grid", {"count": 5, "grid": {"N": [1]}}, "sweep.count", ["only used by method"]),
    ("missing count", {"method": "random", "random": {"rho": {"low": 0.5, "high": 1.5}}}, "sweep.count", ["missing"]),
    ("random low >= high", {"method": "random", "count": 3, "random": {"rho": {"low": 2.0, "high": 1.0}}}, "sweep.random.rho", ["low < high"]),
    ("random empty", {"method": "random", "count": 3}, "sweep.random", ["nothing to draw"]),
    ("unknown preset", {"preset": "mg-usss"}, "sweep.preset", ["unknown preset 'mg-usss'", "allowed:", "mg-uss", "lorenz-deep"]),
    ("unknown metric", {"metrics": ["control_error", "control_eror"]}, "sweep.metrics[1]", ["unknown metric 'control_eror'", "allowed:", "did you mean 'control_error'"]),
    ("layer of a scalar metric", {"metrics": ["uncontrolled_error@1"]}, "sweep.metrics[0]", ["not a per-layer metric"]),
    ("layer zero", {"metrics": ["control_error@0"]}, "sweep.metrics[0]", ["numbered from 1"]),
    ("bad metric syntax", {"metrics": ["layers[0].control_error"]}, "sweep.metrics[0]", ["NAME@LAYER", "allowed:"]),
    ("no metrics", {"metrics": []}, "sweep.metrics", ["empty"]),
    ("objective not kept", {"objective": "control_rms"}, "sweep.objective", ["not a recorded metric", "control_error@1"]),
    ("unknown method", {"method": "bayes"}, "sweep.method", ["allowed:", "'grid'", "'random'", "'optuna'"]),
    ("negative seeds", {"seeds": -1}, "sweep.seeds", ["positive integer"]),
    ("repeated seed", {"seeds": [0, 1, 1]}, "sweep.seeds", ["repeated"]),
    ("negative entropy", {"entropy": -5}, "sweep.entropy", [">= 0"]),
    ("unknown key", {"seed": 3}, "sweep.seed", ["unknown key", "allowed:", "did you mean 'seeds'"]),
    ("fixed and varied", {"fixed": {"N": 100}, "grid": {"N": [50, 100]}}, "sweep.fixed.N", ["also varied"]),
    ("bad direction", {"direction": "down"}, "sweep.direction", ["'minimize'", "'maximize'"]),
]


@pytest.mark.parametrize("what, changes, key, words", BAD, ids=[b[0] for b in BAD])
def test_malformed_sweep_raises_config_error_naming_the_key(what, changes, key, words):
    with pytest.raises(ConfigError) as info:
        spec_of(**changes)
    message = str(info.value)
    assert message.startswith(f"{key}:"), message
    for word in words:
        assert word in message, (word, message)
    assert "\n" not in message


def test_missing_required_keys_and_unknown_tables(tmp_path):
    for key in ("preset", "metrics", "entropy"):
        table = {k: v for k, v in BASE.items() if k != key}
        with pytest.raises(ConfigError, match=rf"^sweep\.{key}: missing"):
            SweepSpec.from_dict({"sweep": table}, registry=REGISTRY)
    with pytest.raises(ConfigError, match=r"^grid: unknown top-level key"):
        SweepSpec.from_dict({"sweep": BASE, "grid": {"N": [1]}}, registry=REGISTRY)
    bad = write_toml(tmp_path / "bad.toml", "[sweep\npreset = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        SweepSpec.from_toml(bad, registry=REGISTRY)
    with pytest.raises(ConfigError, match="cannot read"):
        SweepSpec.from_toml(tmp_path / "absent.toml", registry=REGISTRY)


def test_optuna_missing_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "optuna", None)  # import optuna -> ImportError
    with pytest.raises(ConfigError) as info:
        spec_of(method="optuna", count=4, random={"rho": {"low": 0.5, "high": 1.5}})
    assert str(info.value).startswith("sweep.method:") and "pip install optuna" in str(info.value)


@pytest.mark.parametrize("line, key", [
    ('rhoo = [1.0]', "sweep.grid.rhoo"),
    ('N = [100, 2.5]', "sweep.grid.N[1]"),
    ('rho = []', "sweep.grid.rho"),
])
def test_cli_config_error_is_one_line_exit_2_and_no_trial_runs(tmp_path, capsys, line, key):
    toml = write_toml(tmp_path / "bad.toml", SMALL_TOML.replace("N = [50, 100, 200, 400]", line))
    out = tmp_path / "out"
    CALLS.clear()
    code = sweep_main([str(toml), "--out", str(out), "--workers", "1", "--no-progress",
                       "--trial", f"{MODULE}:fake_trial", "--registry", f"{MODULE}:REGISTRY"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith(f"desn sweep: error: {key}:") and "Traceback" not in err
    assert not out.exists() and CALLS == []


def test_cli_rejects_bad_options(tmp_path, capsys):
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML)
    args = [str(toml), "--out", str(tmp_path / "o"), "--registry", f"{MODULE}:REGISTRY"]
    assert sweep_main(args + ["--trial", "no_such_module_xyz:f"]) == 2
    assert "--trial: cannot import" in capsys.readouterr().err
    assert sweep_main(args + ["--workers", "0", "--trial", f"{MODULE}:fake_trial"]) == 2
    assert "workers: must be a positive integer" in capsys.readouterr().err
    assert sweep_main(args + ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1", "--trial", f"{MODULE}:fake_trial"]) == 2
    assert "give one of the two" in capsys.readouterr().err


# ----------------------------------------------------------------------------- running


def test_serial_two_workers_and_dask_give_identical_numbers(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = small_spec()
    serial = run_sweep(spec, tmp_path / "serial", workers=1, trial=fake_trial, progress=False)
    two = run_sweep(spec, tmp_path / "two", workers=2, trial=fake_trial, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        dask = run_sweep(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, trial=fake_trial,
                         progress=False)
    assert len(serial.table) == 12 and serial.counts["ok"] == 12
    assert numbers(serial) == numbers(two) == numbers(dask)
    assert results_of(serial.out_dir) == results_of(two.out_dir) == results_of(dask.out_dir)
    assert {r["pid"] for r in map(json.loads, map(Path.read_text, two.trials_dir.glob("*.json")))} != {os.getpid()}
    # the table is what the CSV holds
    assert SweepResult.from_dir(two.out_dir).table == two.table


def test_results_table_and_metadata(tmp_path):
    spec = SweepSpec.from_toml(write_toml(tmp_path / "s.toml", SMALL_TOML), registry=REGISTRY)
    result = run_sweep(spec, tmp_path / "out", trial=fake_trial, progress=False)
    with open(result.table_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["trial_id", "seed_index", "N", "status", "control_error", "uncontrolled_error",
                             "seconds", "message"]
    assert len(rows) == 16 and [int(r["N"]) for r in rows[:5]] == [50, 50, 50, 50, 100]
    assert float(rows[0]["control_error"]) == result.table[0]["control_error"]
    meta = json.loads(result.metadata_path.read_text())
    assert meta["toml"] == SMALL_TOML and meta["spec"]["sweep"]["grid"] == {"N": [50, 100, 200, 400]}
    assert meta["environment"]["packages"]["numpy"] == np.__version__
    assert "revision" in meta["environment"]["git"] and meta["status"] == "complete"
    assert meta["wall_seconds"] > 0 and meta["counts"] == {"ok": 16, "diverged": 0, "failed": 0}
    record = json.loads(next(result.trials_dir.glob("*.json")).read_text())
    assert record["result"]["trace"] == [0.0, 1.0, 2.0, 3.0, 4.0]  # numpy made JSON
    assert set(record["result"]["seed"]) == {"entropy", "spawn_key"}
    assert record["seed"] == {"entropy": 99, "spawn_key": [int(record["trial_id"], 16)]}


def test_failing_and_diverging_trials_are_recorded_and_the_sweep_goes_on(tmp_path):
    spec = spec_of(grid={"N": [13, 100], "rho": [1.0, 9.5, -9.5]}, seeds=1)
    result = run_sweep(spec, tmp_path / "out", trial=fake_trial, progress=False)
    by = {(r["N"], r["rho"]): r for r in result.table}
    assert len(by) == 6 and result.counts == {"ok": 1, "diverged": 2, "failed": 3}
    assert by[13, 1.0]["status"] == "failed" and by[13, 1.0]["message"] == "RuntimeError: N = 13 is unlucky second line"
    assert by[100, 9.5]["status"] == "diverged" and by[100, 9.5]["message"] == "reservoir state left the finite range"
    assert by[100, -9.5]["status"] == "diverged" and by[100, -9.5]["message"].startswith("plant state at t = 1.5")
    assert by[100, 1.0]["status"] == "ok" and by[100, 1.0]["control_error"] > 0
    assert by[100, 9.5]["control_error"] is None
    failed = json.loads((result.trials_dir / f"{by[13, 1.0]['trial_id']}.json").read_text())
    assert "Traceback" in failed["traceback"] and "RuntimeError" in failed["traceback"]
    again = run_sweep(spec, tmp_path / "out", trial=fake_trial, progress=False)
    assert (again.ran, again.skipped) == (0, 6) and numbers(again) == numbers(result)
    retry = run_sweep(spec, tmp_path / "out", trial=fake_trial, progress=False, retry_failed=True)
    assert (retry.ran, retry.skipped) == (3, 3)


def test_a_trial_that_kills_its_worker_is_recorded_and_the_others_run(tmp_path):
    spec = spec_of(grid={"N": [50, 666, 100, 200]}, seeds=2)
    result = run_sweep(spec, tmp_path / "out", workers=2, trial=crash_trial, progress=False)
    assert len(result.table) == 8
    for row in result.table:
        if row["N"] == 666:
            assert row["status"] == "failed" and "worker process" in row["message"]
        else:
            assert row["status"] == "ok", row
    reference = run_sweep(spec_of(grid={"N": [50, 100, 200]}, seeds=2), tmp_path / "ref", trial=fake_trial,
                          progress=False)
    ok = {r["trial_id"]: r["control_error"] for r in result.table if r["status"] == "ok"}
    assert ok == {r["trial_id"]: r["control_error"] for r in reference.table}


def test_local_workers_get_one_blas_thread_per_core_unless_the_user_chose(tmp_path, monkeypatch):
    # two workers with OpenBLAS's default thread per core each oversubscribe two cores
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    spec = spec_of(grid={"N": [50, 100]}, seeds=1, metrics=["uncontrolled_error", "sim_steps_per_second"],
                   objective=None)
    result = run_sweep(spec, tmp_path / "out", workers=2, trial=threads_trial, progress=False)
    expected = max(1, (os.cpu_count() or 1) // 2)
    assert [row["uncontrolled_error"] for row in result.table] == [expected, expected]
    assert [row["sim_steps_per_second"] for row in result.table] == [3, 3]  # the user's setting stands
    assert "OPENBLAS_NUM_THREADS" not in os.environ  # this process's environment is left as it was


def test_resume_skips_finished_trials_and_extends_a_grid(tmp_path):
    out = tmp_path / "out"
    first = run_sweep(spec_of(grid={"N": [50, 100]}), out, trial=fake_trial, progress=False)
    bigger = run_sweep(spec_of(grid={"N": [25, 50, 100]}), out, trial=fake_trial, progress=False)
    assert (bigger.ran, bigger.skipped) == (2, 4)
    old = {r["trial_id"]: r for r in first.table}
    assert all(old[r["trial_id"]] == r for r in bigger.table if r["trial_id"] in old)
    # debris of a killed write is removed; an unreadable trial file is rerun, not trusted
    (out / "trials" / ".abc.json.123.tmp").write_text('{"half": ')
    victim = bigger.table[0]["trial_id"]
    (out / "trials" / f"{victim}.json").write_text('{"format": "desn-sweep-trial/1", "trial_')
    with pytest.warns(CorruptTrialWarning, match=f"{victim}.json: not valid JSON .* moved to trials/corrupt/"):
        again = run_sweep(spec_of(grid={"N": [25, 50, 100]}), out, trial=fake_trial, progress=False)
    assert (again.ran, again.skipped) == (1, 5) and numbers(again) == numbers(bigger)
    [kept] = (out / "trials" / "corrupt").glob(f"{victim}.*.json")  # the damaged file is kept for inspection
    assert kept.read_text() == '{"format": "desn-sweep-trial/1", "trial_'
    assert not list((out / "trials").glob(".*.tmp"))
    meta = json.loads((out / "metadata.json").read_text())
    assert [r["ran"] for r in meta["runs"]] == [4, 2, 1]
    assert [c["trial_id"] for c in meta["runs"][-1]["corrupt_trials"]] == [victim]


def test_an_output_directory_in_use_is_refused(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a+") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        with pytest.raises(ConfigError, match="in use by another running sweep"):
            run_sweep(small_spec(), out, trial=fake_trial, progress=False)


def test_sigkill_mid_sweep_then_rerun_has_every_trial_once(tmp_path):
    psutil = pytest.importorskip("psutil")
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML)  # 16 trials of 0.15 s on 2 workers
    out = tmp_path / "out"
    command = [sys.executable, "-m", "toolkit.sweep", str(toml), "--out", str(out), "--workers", "2",
               "--no-progress", "--trial", f"{MODULE}:slow_trial", "--registry", f"{MODULE}:REGISTRY"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(TESTS), os.environ.get("PYTHONPATH", "")])}
    log = open(tmp_path / "log.txt", "w")
    process = subprocess.Popen(command, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "trials").glob("*.json"))) < 4:
            assert process.poll() is None, (tmp_path / "log.txt").read_text()
            assert time.monotonic() < deadline, "no trial finished in 60 s"
            time.sleep(0.02)
        children = psutil.Process(process.pid).children(recursive=True)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(10)
        _, lingering = psutil.wait_procs(children, timeout=10)  # workers notice and exit
        assert not lingering
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        for child in locals().get("children", []):  # orphaned workers of the killed run
            try:
                child.kill()
            except psutil.NoSuchProcess:
                pass
        log.close()
    assert process.returncode == -signal.SIGKILL
    survivors = sorted((out / "trials").glob("*.json"))
    assert 4 <= len(survivors) < 16
    for path in survivors:  # every file there is whole
        assert json.loads(path.read_text())["status"] == "ok"

    rerun = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert f"skipped {len(survivors)} already finished" in rerun.stdout

    spec = SweepSpec.from_toml(toml, registry=REGISTRY)
    expected = [t.trial_id for t in spec.trials()]
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["trial_id"] for r in rows] == expected  # every trial exactly once, in order
    assert sorted(p.stem for p in (out / "trials").glob("*.json")) == sorted(expected)
    assert not list(out.rglob("*.tmp"))
    for path in (out / "trials").glob("*.json"):
        assert json.loads(path.read_text())["status"] == "ok"
    reference = run_sweep(spec, tmp_path / "reference", trial=fake_trial, progress=False)
    assert numbers(SweepResult.from_dir(out)) == numbers(reference)
    runs = json.loads((out / "metadata.json").read_text())["runs"]
    assert [r["status"] for r in runs] == ["killed", "complete"]


# ----------------------------------------------------------------------------- optuna, real presets


def test_optuna_search(tmp_path):
    pytest.importorskip("optuna")
    spec = spec_of(method="optuna", count=8, seeds=1, random={"rho": {"low": 0.1, "high": 2.0}, "N": [50, 100]})
    first = run_sweep(spec, tmp_path / "a", trial=fake_trial, progress=False)
    second = run_sweep(spec, tmp_path / "b", trial=fake_trial, progress=False)
    assert len(first.table) == 8 and numbers(first) == numbers(second)
    resumed = run_sweep(spec, tmp_path / "a", trial=fake_trial, progress=False)
    assert (resumed.ran, resumed.skipped) == (0, 8)
    meta = json.loads(first.metadata_path.read_text())
    assert meta["optuna"]["best_value"] == pytest.approx(first.best()["control_error"])


def test_real_preset_registry_rejects_bad_names():
    base = {"preset": "mg-uss", "entropy": 0, "metrics": ["control_error"]}
    with pytest.raises(ConfigError, match=r"^sweep\.preset: unknown preset 'mg'.*allowed: .*mg-uss"):
        SweepSpec.from_dict({"sweep": {**base, "preset": "mg"}})
    with pytest.raises(ConfigError, match=r"^sweep\.grid\.delta\[0\]: delta takes a number, not a list"):
        SweepSpec.from_dict({"sweep": {**base, "grid": {"delta": [[0.6, 1.2]]}}})
    with pytest.raises(ConfigError, match=r"^sweep\.metrics\[0\]: unknown metric"):
        SweepSpec.from_dict({"sweep": {**base, "metrics": ["score"]}})


def test_real_preset_sweep_mg_uss(tmp_path):
    spec = SweepSpec.from_dict({"sweep": {
        "preset": "mg-uss", "seeds": 2, "entropy": 7, "fixed": {"T_train": 300.0},
        "metrics": ["control_error", "uncontrolled_error"]}})
    result = run_sweep(spec, tmp_path / "out", progress=False)
    assert len(result.table) == 2
    for row in result.table:
        assert row["status"] in ("ok", "diverged"), row["message"]
        if row["status"] == "ok":
            assert np.isfinite(row["control_error"])


# ----------------------------------------------------------------------------- docs


@pytest.mark.parametrize("obj", [run_sweep, SweepSpec, SweepSpec.from_toml, SweepSpec.from_dict, Registry,
                                 SweepResult, SweepResult.best, SweepResult.from_dir])
def test_every_argument_is_documented(obj):
    doc = inspect.getdoc(obj)
    params = inspect.signature(obj).parameters
    for name in params:
        if name in ("self", "cls"):
            continue
        assert any(line.startswith(name) or f", {name}" in line.split(":")[0] for line in doc.splitlines()), name


def test_out_of_range_values_rejected_before_any_trial(tmp_path):
    from toolkit._errors import ConfigError as _CE
    from toolkit.sweep import SweepSpec

    doc = {"sweep": {"preset": "mg-uss", "seeds": 1, "entropy": 1, "metrics": ["control_error"],
                     "grid": {"rho": [0.5, -1.0]}}}
    with pytest.raises(_CE, match=r"sweep.grid \(rho = -1.0\): rho = -1.0: must be > 0"):
        SweepSpec.from_dict(doc)
    doc = {"sweep": {"preset": "mg-uss", "method": "random", "count": 2, "seeds": 1, "entropy": 1,
                     "metrics": ["control_error"], "random": {"k": {"low": 1.0, "high": 500.0}}}}
    with pytest.raises(_CE, match="k = 500"):
        SweepSpec.from_dict(doc)


# ----------------------------------------------------------------------------- hostile input


def _sweep_command(tmp_path, *extra):
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML)
    command = [sys.executable, "-m", "toolkit.sweep", str(toml), "--out", str(tmp_path / "out"), "--no-progress",
               "--trial", f"{MODULE}:slow_trial", "--registry", f"{MODULE}:REGISTRY", *extra]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(TESTS), os.environ.get("PYTHONPATH", "")])}
    return command, env


class _Listener:
    """A plain TCP server on 127.0.0.1 that accepts and then says nothing, or ``greeting``."""

    def __init__(self, greeting: bytes | None = None):
        import socket
        import threading

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.greeting, self.conns = greeting, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            if self.greeting:
                conn.sendall(self.greeting)

    def close(self):
        for conn in self.conns:
            conn.close()
        self.sock.close()


def _free_loopback_port() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp://127.0.0.1:{s.getsockname()[1]}"  # closed again: nobody listens there


@pytest.mark.parametrize("case", ["garbage", "no-port", "not-dask-silent", "not-dask-talks", "unreachable",
                                  "unresolvable"])
def test_bad_scheduler_ends_within_10_s_with_one_line(tmp_path, case):
    """The four hang cases of issue 10 (and two more), through the real CLI, default timeout."""
    listener = None
    if case == "garbage":
        address, words = "garbage", "is not a scheduler address"
    elif case == "no-port":
        address, words = "tcp://127.0.0.1", "is not a scheduler address"
    elif case == "not-dask-silent":
        listener = _Listener()
        address, words = listener.address, "accepts connections but sent no Dask handshake within 3 s"
    elif case == "not-dask-talks":  # what made distributed try to allocate 3 EiB
        listener = _Listener(b"HTTP/1.1 200 OK\r\n\r\n" + b"\xff" * 64)
        address, words = listener.address, "answers, but not as a Dask scheduler"
    elif case == "unreachable":
        address, words = _free_loopback_port(), "cannot connect (Connection refused)"
    else:
        address, words = "tcp://no-such-host.invalid:8786", "cannot resolve host"
    command, env = _sweep_command(tmp_path, "--scheduler", address)
    try:
        t0 = time.monotonic()
        proc = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
        wall = time.monotonic() - t0
    finally:
        if listener is not None:
            listener.close()
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("desn sweep: error: scheduler:") and words in lines[0], lines
    assert wall < 10, f"{case}: {wall:.1f} s"
    assert not (tmp_path / "out" / "trials").exists() or not list((tmp_path / "out" / "trials").iterdir())


def test_scheduler_timeout_flag_and_its_range(tmp_path, capsys):
    listener = _Listener()
    try:
        args = [str(write_toml(tmp_path / "s.toml", SMALL_TOML)), "--out", str(tmp_path / "o"),
                "--registry", f"{MODULE}:REGISTRY", "--trial", f"{MODULE}:fake_trial", "--scheduler", listener.address]
        t0 = time.monotonic()
        assert sweep_main(args + ["--scheduler-timeout", "0.5"]) == 2
        assert time.monotonic() - t0 < 3
        assert "no Dask handshake within 0.5 s" in capsys.readouterr().err
    finally:
        listener.close()
    for bad in ("0", "-1", "nan", "inf", "1e9"):
        assert sweep_main(args + ["--scheduler-timeout", bad]) == 2
        assert "--scheduler-timeout" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="scheduler-timeout"):
        run_sweep(small_spec(), tmp_path / "x", scheduler=listener.address, scheduler_timeout=0, trial=fake_trial)


@pytest.mark.parametrize("sweep, words", [
    ({"grid": {name: list(range(10)) for name in ("N", "k", "layers", "rho", "sigma", "c")}},
     "sweep.grid: 10 x 10 x 10 x 10 x 10 x 10 points x 2 seed(s) = 2000000 trials, more than the limit of 10000"),
    ({"grid": {"rho": {"start": 0.1, "stop": 2.0, "num": 1_000_000_000}}},
     "sweep.grid.rho: num = 1000000000 values = 1000000000 trials, more than the limit of 10000"),
    ({"grid": {"rho": {"start": 0.0, "stop": 1.0, "step": 1e-300}}}, "give 1e+300 values, more than the limit"),
    ({"grid": {"rho": {"start": 0.0, "stop": 1.0, "step": 1e-6}}}, "give 1000001 values, more than the limit"),
    ({"method": "random", "count": 1_000_000_000, "random": {"rho": {"low": 0.5, "high": 1.5}}},
     "sweep.count: count = 1000000000 points x 2 seed(s) = 2000000000 trials"),
    ({"seeds": 1_000_000_000, "grid": {"N": [50]}}, "sweep.seeds: seeds = 1000000000 = 1000000000 trials"),
])
def test_sweep_size_is_bounded_before_any_point_is_built(sweep, words):
    validated = []
    registry = Registry(REGISTRY.presets, REGISTRY.hyperparameters, validate=lambda p, o: validated.append(o))
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        spec_of(registry=registry, **sweep)
    assert time.perf_counter() - t0 < 1.0
    assert words in str(info.value) and "\n" not in str(info.value), str(info.value)
    assert validated == []  # refused from the sizes, before any point was validated


def test_max_trials_raises_the_limit():
    spec = SweepSpec.from_dict({"sweep": {**BASE, "grid": {"N": list(range(1, 6001))}}}, registry=REGISTRY,
                               max_trials=12_000)
    assert spec.n_trials == 12_000
    with pytest.raises(ConfigError, match="more than the limit of 10000"):
        SweepSpec.from_dict({"sweep": {**BASE, "grid": {"N": list(range(1, 6001))}}}, registry=REGISTRY)


def test_unreadable_sweep_files_give_one_line(tmp_path, capsys):
    cases = {
        "latin1.toml": "[sweep]\npreset = \"mg-uss\"  # caf\xe9\n".encode("latin-1"),
        "huge.toml": b"# " + b"x" * (2**20 + 10),
        "deep.toml": b"[sweep]\nfixed = " + b"[" * 5000 + b"]" * 5000,
        "bad.toml": b"[sweep\n",
    }
    words = {"latin1.toml": "not UTF-8 text (byte 0xe9 at offset", "huge.toml": "larger than 1 MiB",
             "deep.toml": "nested too deeply", "bad.toml": "not valid TOML"}
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
        assert sweep_main([str(tmp_path / name), "--out", str(tmp_path / "o"), "--registry", f"{MODULE}:REGISTRY"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and words[name] in err, err
    assert sweep_main([str(tmp_path), "--registry", f"{MODULE}:REGISTRY"]) == 2
    assert "not a regular file" in capsys.readouterr().err


def test_layer_metric_beyond_the_presets_layers_is_refused():
    """control_error@9 on the one-layer mg-uss was a silently empty column."""
    with pytest.raises(ConfigError, match=r"sweep.metrics\[0\]: 'control_error@9' names layer 9, but the trials "
                                          r"of preset 'mg-uss' in this sweep have at most 1 layer;"):
        SweepSpec.from_dict({"sweep": {"preset": "mg-uss", "entropy": 1, "metrics": ["control_error@9"]}})
    with pytest.raises(ConfigError, match="have at most 2 layers"):
        SweepSpec.from_dict({"sweep": {"preset": "mg-uss", "entropy": 1, "metrics": ["control_error@-3"],
                                       "grid": {"layers": [1, 2]}}})
    spec = SweepSpec.from_dict({"sweep": {"preset": "mg-uss", "entropy": 1, "metrics": ["control_error@2"],
                                          "grid": {"layers": [1, 2]}}})
    assert spec.n_trials == 2  # layer 2 exists in one of the points: a partly empty column is the user's design
    spec = SweepSpec.from_dict({"sweep": {"preset": "lorenz-deep", "entropy": 1, "metrics": ["control_error@4"]}})
    assert spec.metrics == ("control_error@4",)


def _wait_for_trials(out: Path, n: int, process):
    deadline = time.monotonic() + 60
    while len(list((out / "trials").glob("*.json"))) < n:
        assert process.poll() is None
        assert time.monotonic() < deadline, "no trial finished in 60 s"
        time.sleep(0.02)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_sweep_exits_130_and_says_so_in_its_metadata(tmp_path, sig):
    command, env = _sweep_command(tmp_path, "--workers", "1")
    # the sweep as a user's terminal starts it: a runner launched in the background (``&``
    # without job control) hands SIGINT down ignored, and Python then keeps it ignored
    process = subprocess.Popen(command, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for_trials(tmp_path / "out", 2, process)
        meta = json.loads((tmp_path / "out" / "metadata.json").read_text())
        assert meta["status"] == "running" and meta["runs"][-1]["status"] == "running"
        process.send_signal(sig)
        _, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("desn sweep: interrupted; finished trials are kept")
    meta = json.loads((tmp_path / "out" / "metadata.json").read_text())
    assert meta["status"] == "interrupted" and meta["runs"][-1]["status"] == "interrupted"
    assert meta["runs"][-1]["finished_at"] is not None and meta["n_finished"] >= 2


def test_exit_codes_of_desn_sweep(tmp_path, capsys):
    """0 complete (failed trials included), 2 bad input; 130 is tested above."""
    toml = write_toml(tmp_path / "s.toml", SMALL_TOML.replace("[50, 100, 200, 400]", "[13, 50]"))
    args = [str(toml), "--out", str(tmp_path / "o"), "--registry", f"{MODULE}:REGISTRY", "--workers", "1",
            "--no-progress", "--trial", f"{MODULE}:fake_trial"]
    assert sweep_main(args) == 0  # N = 13 fails in every seed: recorded, the sweep completes
    assert "4 failed" in capsys.readouterr().out
    assert sweep_main(args + ["--max-trials", "3"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def exit_trial(preset, *, seed, overrides):
    """Ends the process it runs in (not a trial error: the sweep itself stops)."""
    raise SystemExit("disk on fire")


def test_a_run_that_raises_records_error(tmp_path):
    with pytest.raises(SystemExit):
        run_sweep(small_spec(), tmp_path / "o", trial=exit_trial, progress=False)
    meta = json.loads((tmp_path / "o" / "metadata.json").read_text())
    assert meta["status"] == "error" and meta["runs"][-1]["error"] == "SystemExit: disk on fire"
