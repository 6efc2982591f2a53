"""The figure studies of studies/: their sweep files validate, and each plot script draws
its figure and summarises a tiny real sweep (a few points, one seed, short training)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from toolkit.sweep import SweepSpec, run_sweep

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

STUDIES = Path(__file__).resolve().parents[1] / "studies"
NAMES = ("fig2", "fig3", "fig6", "per_layer")


def _module(name):
    spec = importlib.util.spec_from_file_location(f"study_{name}", STUDIES / name / "plot.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", NAMES)
def test_study_files_validate(name):
    module = _module(name)
    assert module.TITLE and module.SWEEPS
    for sweep in module.SWEEPS:
        full = SweepSpec.from_toml(STUDIES / name / f"{sweep}.toml")
        quick = SweepSpec.from_toml(STUDIES / name / f"{sweep}_quick.toml")
        assert quick.preset == full.preset and quick.parameters == full.parameters
        assert quick.n_trials <= full.n_trials
        assert set(quick.metrics) == set(full.metrics)


def _tiny(name, sweep, *, grid, fixed=None, metrics=None):
    """The study's quick sweep cut down to ``grid``, one seed and ``fixed`` overrides."""
    doc = tomllib.loads((STUDIES / name / f"{sweep}_quick.toml").read_text())
    table = doc["sweep"]
    table.update(seeds=1, grid=grid, name=f"tiny-{name}-{sweep}")
    table["fixed"] = {**table.get("fixed", {}), **(fixed or {})}
    if metrics is not None:
        table["metrics"] = metrics
        table["objective"] = metrics[0]
    return SweepSpec.from_dict(doc)


MG = {"T_train": 300.0}
LORENZ = {"T_train": 6.0, "T_init": 1.0}
TINY = {
    "fig2": [("lambda_delta", {"lambda": [0.4, 0.8], "delta": [0.4]}, MG, None),
             ("lambda_c", {"lambda": [0.6], "c": [0.4, 0.8]}, MG, None)],
    "fig3": [("error_vs_N", {"N": [2, 20]}, MG, None)],
    "fig6": [("deep", {"N": [20]}, {**LORENZ, "layers": 2},
              ["control_error@1", "control_error@2", "inversion_error@1", "uncontrolled_error"]),
             ("single", {"N": [20, 40]}, {"T_train": 20.0, "T_init": 5.0}, None)],
    "per_layer": [("c", {"c": [0.01, [0.01, 0.02]]}, {**LORENZ, "layers": 2, "N": 20},
                   ["control_error@1", "control_error@2", "uncontrolled_error"]),
                  ("rho", {"rho": [0.9, [0.9, 1.1]]}, {**LORENZ, "layers": 2, "N": 20},
                   ["control_error@1", "control_error@2", "uncontrolled_error"])],
}


@pytest.mark.parametrize("name", NAMES)
def test_plot_draws_a_tiny_sweep(name, tmp_path):
    module = _module(name)
    for sweep, grid, fixed, metrics in TINY[name]:
        spec = _tiny(name, sweep, grid=grid, fixed=fixed, metrics=metrics)
        result = run_sweep(spec, tmp_path / sweep, workers=1, progress=False)
        assert result.complete and result.counts["failed"] == 0, result.table
    png = module.plot(tmp_path, tmp_path / "figure.png")
    assert png.stat().st_size > 5_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = module.summary(tmp_path)
    assert summary["rows"], summary
    for row in summary["rows"]:
        assert set(row) >= {"quantity", "paper", "ours", "ok"}
    for table in summary.get("tables", []):
        assert all(len(r) == len(table["columns"]) for r in table["rows"])


def test_plot_with_a_sweep_missing(tmp_path):
    """A study of two sweeps draws what it has (the report must not die on a missing sweep)."""
    module = _module("fig2")
    sweep, grid, fixed, _ = TINY["fig2"][1]
    run_sweep(_tiny("fig2", sweep, grid=grid, fixed=fixed), tmp_path / sweep, workers=1, progress=False)
    assert module.plot(tmp_path, tmp_path / "f.png").exists()
    assert all(not r["quantity"].startswith("a)") for r in module.summary(tmp_path)["rows"])


# ----------------------------------------------------------------------------- Fig. 3 numbers


def step_trial(preset, *, seed, overrides):
    """Stand-in for run_preset: uncontrolled below N = 10 (but for a lucky N = 4), a
    fixed point from N = 10 on."""
    n = overrides["N"]
    rng = np.random.default_rng(seed)
    err = 0.19 if n < 10 else 1e-4 * (1 + rng.random())
    if n == 4:  # below the level, but N = 6 is not: the drop is where it stays below
        err = 1e-3
    return {"status": "ok", "uncontrolled_error": 0.19,
            "layers": [{"layer": 1, "nodes": n, "inversion_error": 1.0 / np.sqrt(n), "control_error": err}]}


def test_fig3_summary_reports_the_drop(tmp_path):
    module = _module("fig3")
    doc = tomllib.loads((STUDIES / "fig3" / "error_vs_N_quick.toml").read_text())
    doc["sweep"].update(seeds=3, grid={"N": [2, 4, 6, 10, 20, 40]})
    spec = SweepSpec.from_dict(doc)
    run_sweep(spec, tmp_path / "error_vs_N", workers=1, progress=False, trial=step_trial)
    s = module.summary(tmp_path)
    numbers = s["numbers"]
    assert numbers["drop_N"] == 10 and numbers["first_below_N"] == 4
    assert numbers["N"] == [2, 4, 6, 10, 20, 40]
    assert numbers["ratio_smallest_over_largest"] > 100
    assert np.allclose(numbers["median_control_error"][:3], [0.19, 1e-3, 0.19])
    checks = {r["quantity"]: r["ok"] for r in s["rows"] if r["ok"] is not None}
    assert all(checks.values()), checks
    assert s["tables"][0]["rows"][3][0] == 10
