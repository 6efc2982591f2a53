"""The paper's experiments as named presets: configs, the task they control, and the run.

A preset is a frozen :class:`PresetConfig`: the task (plant and reference), the
shared or per-layer hyperparameters in the paper's symbols, and the protocol
(free run, training and control phases). :func:`run_preset` runs one and returns the
``result.json`` dictionary; ``desn run`` is a thin shell over it.

Hyperparameters (the paper's symbols, ``--set NAME=VALUE``): ``N, rho, k, sigma,
b_mean, b_max, c, delta, lambda, p, T_init, T_train, beta, layers``, and
``c_growth``, the ratio of successive layers' time constants. Any of them but
``delta``, ``layers`` and ``c_growth`` may be given per layer as a list
(``c=0.01,0.02``).

The deep Lorenz presets depart from the paper in one place: their layers' time
constants grow as ``c_i = 0.01 * 2**(i - 1)`` (``c_growth = 2``) instead of one
shared ``c = 0.01``. With the shared ``c`` the fourth layer's error is only 1/19 of
the first's (geometric mean over seeds 0-7; 1/54 over seeds 100-123). The later
layers control a plant that the earlier ones already hold near the reference, whose
residual error is slow, and slower nodes invert it better: 1/111 and 1/443 on the
same seeds (the per-layer study, ``studies/per_layer``; the README gives the
measurements). ``--set c_growth=1`` restores the paper's shared ``c``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from ._errors import ConfigError, check
from .metrics import control_error
from .plants import Lorenz63, MackeyGlass
from .rc import DeepESNController, ESNController, ReservoirSpec
from .references import Constant, Ellipse
from .sim import simulate, steps_of

#: name -> (type, description) of every hyperparameter ``--set`` accepts
HYPERPARAMETERS: dict[str, tuple[type, str]] = {
    "N": (int, "nodes per layer (>= 1)"),
    "rho": (float, "spectral radius of W (> 0)"),
    "k": (float, "mean in-degree of W (0 < k <= N)"),
    "sigma": (float, "input weight scale (> 0)"),
    "b_mean": (float, "mean bias"),
    "b_max": (float, "maximum bias (>= b_mean)"),
    "c": (float, "node time constant (> 0)"),
    "delta": (float, "look-ahead delta (a positive multiple of the step h)"),
    "lambda": (float, "exploration time scale: cut-off 1/lambda (> 0)"),
    "p": (float, "exploration amplitude (>= 0)"),
    "T_init": (float, "start of the training window (delta <= T_init < T_train)"),
    "T_train": (float, "length of each exploration phase (> 0)"),
    "beta": (float, "ridge parameter, time-averaged convention (>= 0)"),
    "layers": (int, "number of reservoir layers (>= 1)"),
    "c_growth": (float, "ratio of successive layers' time constants: layer i has "
                        "c * c_growth**(i - 1) (> 0; 1 = one c for all layers)"),
}
#: hyperparameters that take one value for all layers (no per-layer list)
SHARED_ONLY = ("delta", "layers", "c_growth")
_SHARED_ONLY = SHARED_ONLY
#: scalar keys of result.json a sweep may record, and the keys of each layer's row
METRICS = ("uncontrolled_error", "sim_steps_per_second", "wall_seconds", "last_over_first",
           "t_diverged", "controlled")
LAYER_METRICS = ("inversion_error", "control_error", "control_rms", "control_max", "train_seconds",
                 "nodes", "control_rmse_mean", "control_rmse_std")
#: a run "controls" the plant when its final control error is below this fraction of
#: the uncontrolled error (the free plant's mean distance from the reference)
CONTROLLED_FRACTION = 0.05
_SPEC_KEYS = ("N", "rho", "k", "sigma", "b_mean", "b_max", "c")


@dataclass(frozen=True)
class PresetConfig:
    """One experiment of the paper.

    Attributes
    ----------
    name, description : str
    task : {"lorenz-uss", "lorenz-ellipse", "mg-uss"}
        Plant and reference (see :func:`task`).
    hyper : mapping
        Hyperparameters in the paper's symbols; a per-layer value is a tuple.
    free_time, control_time, window, final_control_time : float
        The protocol: a free run, then per layer ``T_train`` of exploration and
        ``control_time`` of control; errors over each control phase's last
        ``window``; the last control phase lasts ``final_control_time``.
    record_every : int
        Decimation of the recorded trajectory (steps).
    paper : mapping
        The paper's figures for this experiment, printed beside ours.
    """

    name: str
    description: str
    task: str
    hyper: Mapping
    free_time: float
    control_time: float
    window: float
    final_control_time: float | None = None
    record_every: int = 10
    paper: Mapping = field(default_factory=dict)
    #: optional custom experiment ``runner(config, *, seed, out, progress, figures,
    #: on_layer) -> dict`` for presets whose protocol is not the layered one
    runner: Callable | None = None
    #: preset-specific ``--set`` names (name -> (type, description)) beyond
    #: :data:`HYPERPARAMETERS`, read by its ``runner``; register them with
    #: :func:`register_parameters` so that :func:`parse_overrides` knows them
    parameters: Mapping = field(default_factory=dict)

    def with_overrides(self, overrides: Mapping) -> "PresetConfig":
        """A copy with ``--set`` overrides applied and validated (see :func:`parse_overrides`)."""
        hyper = dict(self.hyper)
        for name, value in overrides.items():
            if name not in HYPERPARAMETERS and name not in self.parameters:
                allowed = ", ".join([*HYPERPARAMETERS, *self.parameters])
                raise ConfigError(f"unknown hyperparameter {name!r} for preset {self.name!r}; allowed: {allowed}")
            hyper[name] = value
        new = dataclasses.replace(self, hyper=hyper)
        new.layer_hyper()  # validates
        return new

    def layer_hyper(self) -> list[dict]:
        """Per-layer hyperparameter dictionaries (lists broadcast, values checked)."""
        hyper = dict(self.hyper)
        n = hyper["layers"]
        check(isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1,
              f"layers = {n!r}: must be an integer >= 1")
        out = [dict() for _ in range(n)]
        for name, value in hyper.items():
            if name == "layers" or name not in HYPERPARAMETERS:
                continue
            typ = HYPERPARAMETERS[name][0]
            values = list(value) if isinstance(value, (list, tuple)) else [value] * n
            if name in _SHARED_ONLY and len(set(values)) > 1:
                raise ConfigError(f"{name} = {value!r}: must be one value shared by all layers")
            if len(values) != n:
                raise ConfigError(f"{name} = {value!r}: give one value or one per layer ({n})")
            for i, val in enumerate(values):
                out[i][name] = _coerce(name, val, typ)
        growth = out[0].get("c_growth", 1.0)
        check(growth > 0, f"c_growth = {growth!r}: must be > 0")
        for i, hp in enumerate(out):
            hp["c_growth"] = growth
            if "c" in hp:
                hp["c"] = hp["c"] * growth**i
        return out

    def controllers(self, seed) -> tuple[list[ESNController], np.random.SeedSequence]:
        """Unfitted layers (seeded from children of ``seed``) and the loop's noise seed."""
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        per_layer = self.layer_hyper()
        children = ss.spawn(len(per_layer) + 1)
        layers = []
        for hp, child in zip(per_layer, children):
            spec = ReservoirSpec(**{k: hp[k] for k in _SPEC_KEYS})
            layers.append(ESNController(spec, delta=hp["delta"], lam=hp["lambda"], p=hp["p"],
                                        T_init=hp["T_init"], T_train=hp["T_train"],
                                        beta=hp["beta"], seed=child))
        return layers, children[-1]


def _coerce(name, value, typ):
    if typ is str:
        return str(value)
    if isinstance(value, str):
        try:
            value = typ(value) if typ is int else float(value)
        except ValueError:
            raise ConfigError(f"{name} = {value!r}: must be {'an integer' if typ is int else 'a number'}") from None
    if typ is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: must be an integer")
        return int(value)
    if not isinstance(value, (int, float, np.number)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r}: must be a finite number")
    return float(value)


#: ``--set`` names that some presets accept beyond :data:`HYPERPARAMETERS`
#: (name -> (type, description)); each preset lists its own in ``PresetConfig.parameters``
EXTRA_PARAMETERS: dict[str, tuple[type, str]] = {}
#: modules that register presets and tasks when imported, loaded on a failed lookup
PLUGINS = ("toolkit.circuit",)


def register_parameters(params: Mapping) -> None:
    """Make preset-specific ``--set`` names known to :func:`parse_overrides`."""
    EXTRA_PARAMETERS.update(params)


def _load_plugins() -> None:
    import importlib

    for module in PLUGINS:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:  # an absent plugin; a broken one still raises
            if exc.name != module:
                raise


def parse_overrides(items) -> dict:
    """Parse ``NAME=VALUE`` strings (``VALUE`` a number or a comma-separated list)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE, e.g. --set N=100")
        name, raw = (s.strip() for s in item.split("=", 1))
        if name not in HYPERPARAMETERS and name not in EXTRA_PARAMETERS:
            _load_plugins()
        if name not in HYPERPARAMETERS and name not in EXTRA_PARAMETERS:
            raise ConfigError(f"--set {name}: unknown hyperparameter; allowed: {', '.join(HYPERPARAMETERS)}")
        typ = (HYPERPARAMETERS.get(name) or EXTRA_PARAMETERS[name])[0]
        parts = [s.strip() for s in raw.split(",")]
        if not raw or any(not s for s in parts):
            raise ConfigError(f"--set {name}={raw}: give a value")
        vals = [_coerce(name, s, typ) for s in parts]
        out[name] = vals[0] if len(vals) == 1 else tuple(vals)
    return out


_TABLE2 = dict(N=200, rho=0.9, k=20, sigma=0.05, b_mean=0.0, b_max=1.0, c=0.01, delta=0.05,
               **{"lambda": 0.05}, p=10.0, T_init=25.0, T_train=250.0, beta=1e-8, layers=1,
               c_growth=1.0)
_TABLE1 = dict(N=100, rho=1.15, k=10, sigma=1.0, b_mean=0.0, b_max=1.0, c=0.6, delta=0.6,
               **{"lambda": 0.6}, p=0.1, T_init=100.0, T_train=1500.0, beta=1e-8, layers=1,
               c_growth=1.0)
#: Fig. 6 and 7: Table 2 with 4 layers of N = 50 trained for 25 time units each, and
#: time constants doubling from layer to layer (see the module docstring)
_DEEP = {**_TABLE2, "N": 50, "T_init": 1.0, "T_train": 25.0, "layers": 4, "c_growth": 2.0}

PRESETS: dict[str, PresetConfig] = {
    "lorenz-uss": PresetConfig(
        "lorenz-uss", "Table 2: one layer of N = 200 stabilises the positive USS of Lorenz (Fig. 5)",
        "lorenz-uss", _TABLE2, free_time=0.0, control_time=50.0, window=25.0,
        paper={"inversion_error": 0.50}),
    "lorenz-deep": PresetConfig(
        "lorenz-deep", "Table 2 with 4 layers of N = 50 (c doubling per layer), training and control "
                       "phases alternating (Fig. 6)",
        "lorenz-uss", _DEEP, free_time=20.0, control_time=10.0, window=5.0,
        paper={"layer4_over_layer1": 0.01}),
    "lorenz-ellipse": PresetConfig(
        "lorenz-ellipse", "Fig. 7: 4 layers of N = 50 (c doubling per layer) track an ellipse fitted "
                          "to the positive leaf",
        "lorenz-ellipse", _DEEP, free_time=20.0, control_time=10.0, window=5.0,
        final_control_time=30.0, paper={"control_error": 0.13}),
    "mg-uss": PresetConfig(
        "mg-uss", "Table 1: one layer of N = 100 stabilises x = 1 of Mackey-Glass (Figs. 2, 3)",
        "mg-uss", _TABLE1, free_time=0.0, control_time=1000.0, window=500.0, record_every=1,
        paper={"uncontrolled_error": 0.19}),
}

def _lorenz_ellipse(plant) -> Ellipse:
    """Least-squares ellipse through a free Lorenz segment orbiting the positive USS.

    The plant runs free from its default ``x0`` (deterministic: every seed gets the
    same reference); the longest stretch with ``x1 > 0`` of at least three orbits is
    fitted.
    """
    traj = simulate(plant, None, None, duration=60.0, record_every=10)
    t, y = traj.t, traj.y
    pos = y[:, 0] > 0
    best, start = (0, 0), None
    for i, flag in enumerate(np.append(pos, False)):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best[1] - best[0] and t[start] > 5.0:
                best = (start, i)
            start = None
    seg = slice(*best)
    return Ellipse.fit(t[seg], y[seg])


def _task_lorenz_uss():
    nominal = Lorenz63()
    return nominal, Constant(nominal.positive_uss().y)


def _task_lorenz_ellipse():
    nominal = Lorenz63()
    return nominal, _lorenz_ellipse(nominal)


def _task_mg_uss():
    return MackeyGlass(), Constant([1.0])


#: task name -> builder of ``(nominal plant, reference)``; extend with :func:`register_task`
TASK_BUILDERS: dict[str, Callable] = {
    "lorenz-uss": _task_lorenz_uss,
    "lorenz-ellipse": _task_lorenz_ellipse,
    "mg-uss": _task_mg_uss,
}


def register_task(name: str, builder: Callable) -> None:
    """Add a task: ``builder() -> (nominal plant, reference)``."""
    TASK_BUILDERS[name] = builder


def task(name: str, plant=None):
    """The plant and reference of a task: ``(plant, reference)``.

    Parameters
    ----------
    name : str
        A key of :data:`TASK_BUILDERS` (``lorenz-uss``, ``lorenz-ellipse``, ``mg-uss``...).
    plant : Plant, optional
        A plant to use instead of the nominal one (e.g. with mismatched parameters);
        the reference is computed from the nominal plant.
    """
    if name not in TASK_BUILDERS:
        _load_plugins()
    if name not in TASK_BUILDERS:
        raise ConfigError(f"unknown task {name!r}; choose from {', '.join(TASK_BUILDERS)}")
    nominal, reference = TASK_BUILDERS[name]()
    return (plant or nominal), reference


def get_preset(name: str) -> PresetConfig:
    if name not in PRESETS:
        _load_plugins()
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]


def _validate_steps(config: PresetConfig, plant) -> None:
    """Check every time against the plant step before any work starts."""
    for hp in config.layer_hyper():
        for name in ("delta", "T_init", "T_train"):
            steps_of(hp[name], plant.h, name)
        ESNController(ReservoirSpec(**{k: hp[k] for k in _SPEC_KEYS}), delta=hp["delta"],
                      lam=hp["lambda"], p=hp["p"], T_init=hp["T_init"], T_train=hp["T_train"],
                      beta=hp["beta"])
        check(hp["lambda"] >= plant.h, f"lambda = {hp['lambda']!r}: must be at least the step h = {plant.h}")
    for name in ("free_time", "control_time", "window"):
        steps_of(getattr(config, name), plant.h, name)


def build(preset: str | PresetConfig, *, seed=0, overrides: Mapping | None = None, plant=None):
    """Everything a run needs, validated: ``(config, plant, reference, controller, noise_seed)``."""
    config = get_preset(preset) if isinstance(preset, str) else preset
    config = config.with_overrides(overrides or {})
    plant, reference = task(config.task, plant)
    _validate_steps(config, plant)
    layers, noise_seed = config.controllers(seed)
    ctrl = DeepESNController(layers, control_time=config.control_time,
                             free_time=config.free_time, window=config.window)
    return config, plant, reference, ctrl, noise_seed


def validate_overrides(preset: str, overrides: Mapping) -> None:
    """Check ``overrides`` for ``preset`` without running anything (ConfigError if bad)."""
    base = get_preset(preset)
    if base.runner is not None:
        base.with_overrides(overrides)
        return
    build(base, overrides=overrides)


def fit_controller(task_or_preset: str, *, seed=0, overrides=None, plant=None):
    """Fit the dESN of a task or preset; returns ``(controller, plant, reference)``.

    For a task name (``lorenz-uss``, ``lorenz-ellipse``, ``mg-uss``) the preset of the
    same name is used, except that ``lorenz-uss`` takes the deep (4 x 50) controller
    of ``lorenz-deep``, the paper's best controller of that task.
    """
    name = {"lorenz-uss": "lorenz-deep"}.get(task_or_preset, task_or_preset)
    config, plant, reference, ctrl, noise_seed = build(name, seed=seed, overrides=overrides, plant=plant)
    ctrl.fit(plant, reference, seed=noise_seed, record_every=config.record_every,
             final_control_time=config.final_control_time)
    return ctrl, plant, reference


def uncontrolled_error(plant, reference, *, duration: float, seed=None) -> float:
    """Time-averaged ``|y - r|`` of the free plant over ``duration``, after a transient
    of the same length from the plant's ``x0``."""
    free = simulate(plant, None, reference, duration=2 * duration, record_every=10, seed=seed)
    return control_error(free.window(free.final_state.t - duration))


def _seed_repr(seed):
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": str(seed.entropy), "spawn_key": list(seed.spawn_key)}
    return seed


def run_preset(preset: str | PresetConfig, *, seed=0, overrides: Mapping | None = None,
               out: Path | None = None, progress: bool = False, figures: bool = True,
               on_layer=None) -> dict:
    """Run a preset and return its ``result.json`` dictionary (written to ``out`` if given).

    Parameters
    ----------
    preset : str or PresetConfig
    seed : int or numpy.random.SeedSequence
    overrides : mapping, optional
        Hyperparameters in the paper's symbols (validated; :class:`ConfigError`).
    out : path, optional
        Directory for ``result.json``, the figures and the fitted controller
        (``controller.json`` + ``controller.npz``, see :func:`toolkit.rc.save_controller`).
    progress : bool
        Progress bars for the long phases.
    figures : bool
        Write the paper-style PNG figures into ``out``.
    on_layer : callable, optional
        ``on_layer(i, row)`` after each layer.

    Returns
    -------
    dict
        ``{"preset", "seed", "status", "t_diverged", "config", "layers": [...],
        "uncontrolled_error", "controlled", "sim_steps_per_second", "paper",
        "wall_seconds"}``; ``controlled`` is true when the final control error is below
        :data:`CONTROLLED_FRACTION` of the uncontrolled error;
        a quantity that could not be computed (after a divergence) is ``None``.
    """
    tic = time.perf_counter()
    base = get_preset(preset) if isinstance(preset, str) else preset
    if base.runner is not None:
        return base.runner(base.with_overrides(overrides or {}), seed=seed, out=out,
                           progress=progress, figures=figures, on_layer=on_layer)
    config, plant, reference, ctrl, noise_seed = build(preset, seed=seed, overrides=overrides)
    ctrl.fit(plant, reference, seed=noise_seed, record_every=config.record_every,
             progress=progress, on_layer=on_layer, keep_states=figures and out is not None,
             final_control_time=config.final_control_time)
    hist = ctrl.history_
    result = {
        "preset": config.name,
        "seed": _seed_repr(seed),
        "status": ctrl.status_,
        "t_diverged": ctrl.t_diverged_,
        "config": {"task": config.task, **{k: (list(v) if isinstance(v, tuple) else v)
                                            for k, v in config.hyper.items()},
                   "free_time": config.free_time, "control_time": config.control_time,
                   "window": config.window, "final_control_time": config.final_control_time,
                   "h": plant.h, "beta_convention": "time-averaged: (U^T U / n + beta I)"},
        "layers": ctrl.report_,
        "uncontrolled_error": uncontrolled_error(plant, reference, duration=config.window),
        "sim_steps_per_second": hist.steps_per_second if hist.steps else None,
        "paper": dict(config.paper),
    }
    last_err = ctrl.report_[-1]["control_error"] if ctrl.report_ else None
    result["controlled"] = bool(ctrl.status_ == "ok" and last_err is not None
                                and last_err < CONTROLLED_FRACTION * result["uncontrolled_error"])
    if ctrl.status_ == "ok" and len(ctrl.report_) > 1:
        first, last = ctrl.report_[0]["control_error"], ctrl.report_[-1]["control_error"]
        result["last_over_first"] = (last / first) if first and last is not None else None
    result["wall_seconds"] = time.perf_counter() - tic
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if figures:
            from .figures import preset_figures

            result["figures"] = [p.name for p in preset_figures(config, ctrl, plant, reference, out)]
        if ctrl.layers_:
            from .rc import save_controller

            save_controller(ctrl, out / "controller")
            result["controller"] = "controller.json"
        write_json(out / "result.json", result)
    return result


def write_json(path: Path, data) -> None:
    """Write JSON atomically; a NaN or infinity is a bug, so it is refused."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
