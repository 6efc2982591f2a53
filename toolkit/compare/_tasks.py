"""Comparison tasks: the plant and reference of a task plus how each controller is run.

The plant and reference come from :func:`toolkit.presets.task` (the same objects the
dESN presets train on); a local copy of the three paper tasks is used when
``toolkit.presets`` cannot be imported. What this module adds is the protocol of the
comparison: run length, error window, success tolerance, how starts are drawn on the
attractor, the design parameters of every baseline, and the robustness settings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .._errors import ConfigError, check
from ..references import Constant, Ellipse


@dataclass(frozen=True)
class CompareTask:
    """How controllers are compared on one task.

    Attributes
    ----------
    name : str
        A task of :func:`toolkit.presets.task`.
    duration : float
        Length of each closed-loop run from a start on the attractor.
    window : float
        The time-averaged error is taken over the last ``window`` of each run.
    success_tol : float
        A run succeeds if it does not diverge and its time-averaged error over the
        window is below this (also the settling-time tolerance).
    transient, span : float
        The free plant runs ``transient`` from its default ``x0``; starts are taken at
        random times in the following ``span``.
    record_every : int
        Decimation of the recorded runs (steps of ``plant.h``).
    controllers : tuple of str
        The default controllers of ``desn compare TASK``.
    design : mapping
        Design parameters: ``Q``, ``R`` (all model-based designs), ``lqr_dt``,
        ``mpc_dt``, ``horizon``, ``substeps``, ``v_max`` (MPCs), and the delayed
        feedback ``etdas`` / ``pyragas`` settings.
    noise_levels : tuple of 3 float
        Measurement-noise standard deviations of the noise study.
    mismatch : tuple of (str, float)
        ``(parameter, factor)`` pairs of the model-mismatch study (``"tau"`` is the
        delay of a delay plant, the others fields of ``plant.params``).
    bounds : tuple of float
        ``v_max`` levels of the input-bound study.
    robust_controllers : tuple of str
        The controllers of the robustness studies by default (empty: those of the
        nominal comparison that are marked robust).
    """

    name: str
    duration: float
    window: float
    success_tol: float
    transient: float
    span: float
    record_every: int
    controllers: tuple
    design: Mapping = field(default_factory=dict)
    noise_levels: tuple = ()
    mismatch: tuple = ()
    bounds: tuple = (10.0, 50.0)
    robust_controllers: tuple = ()

    def __post_init__(self):
        check(self.duration > 0, f"duration = {self.duration!r}: must be positive")
        check(0 < self.window <= self.duration,
              f"window = {self.window!r}: must satisfy 0 < window <= duration = {self.duration}")
        check(self.success_tol > 0, f"success_tol = {self.success_tol!r}: must be positive")
        check(isinstance(self.record_every, (int, np.integer)) and self.record_every >= 1,
              f"record_every = {self.record_every!r}: must be a positive integer")
        check(len(self.noise_levels) in (0, 3),
              f"noise_levels = {self.noise_levels!r}: give three levels")
        object.__setattr__(self, "design", MappingProxyType(dict(self.design)))
        object.__setattr__(self, "controllers", tuple(self.controllers))
        object.__setattr__(self, "robust_controllers", tuple(self.robust_controllers))

    def replace(self, **changes) -> "CompareTask":
        return dataclasses.replace(self, **changes)

    def plant_and_reference(self):
        """``(nominal plant, reference)`` of the task."""
        try:
            from .. import presets
        except ImportError:  # pragma: no cover - presets being written
            return _fallback_task(self.name)
        return presets.task(self.name)


def _lorenz_ellipse(plant) -> Ellipse:
    """Least-squares ellipse through the longest free orbit stretch around ``C+``."""
    from ..sim import simulate

    traj = simulate(plant, None, None, duration=60.0, record_every=10)
    t, y = traj.t, traj.y
    pos = np.append(y[:, 0] > 0, False)
    best, start = (0, 0), None
    for i, flag in enumerate(pos):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best[1] - best[0] and t[start] > 5.0:
                best = (start, i)
            start = None
    return Ellipse.fit(t[slice(*best)], y[slice(*best)])


def _fallback_task(name):  # pragma: no cover - used only while toolkit.presets is missing
    from ..plants import Lorenz63, MackeyGlass

    if name == "lorenz-uss":
        p = Lorenz63()
        return p, Constant(p.positive_uss().y)
    if name == "lorenz-ellipse":
        p = Lorenz63()
        return p, _lorenz_ellipse(p)
    if name == "mg-uss":
        return MackeyGlass(), Constant([1.0])
    raise ConfigError(f"unknown task {name!r}; choose from {', '.join(TASKS)}")


_LORENZ_DESIGN = dict(
    Q=1.0, R=0.1, lqr_dt=0.01, mpc_dt=0.02, horizon=20, substeps=2, v_max=50.0,
    lmpc_dt=0.01, lmpc_horizon=20, staged_radius=1.0, staged_dwell=1.0,
    etdas=dict(K=2.0, T=0.2, R_e=0.5, dt=0.01, switch_on="near", radius=8.0),
    pyragas=dict(K=2.0, T=0.2, R_e=0.0, dt=0.01, switch_on="immediate"),
)

TASKS: dict[str, CompareTask] = {
    "lorenz-uss": CompareTask(
        "lorenz-uss", duration=30.0, window=5.0, success_tol=0.1, transient=20.0, span=200.0,
        record_every=10,
        controllers=("lqr", "nmpc", "nmpc-ipopt", "linear-mpc", "etdas", "pyragas", "desn",
                     "desn-layer1", "desn-staged"),
        design=_LORENZ_DESIGN, noise_levels=(0.01, 0.1, 1.0),
        mismatch=(("rho", 0.8), ("rho", 0.9), ("rho", 1.1), ("rho", 1.2),
                  ("sigma", 0.8), ("sigma", 0.9), ("sigma", 1.1), ("sigma", 1.2)),
        bounds=(10.0, 50.0),
        robust_controllers=("lqr", "nmpc", "linear-mpc", "etdas", "desn-layer1", "desn-staged")),
    "lorenz-ellipse": CompareTask(
        "lorenz-ellipse", duration=20.0, window=5.0, success_tol=0.5, transient=20.0, span=200.0,
        record_every=10, controllers=("lqr", "lqr-continuous", "nmpc", "linear-mpc", "desn", "desn-layer1",
                                    "desn-staged"),
        design=_LORENZ_DESIGN, noise_levels=(0.01, 0.1, 1.0),
        mismatch=(("rho", 0.8), ("rho", 0.9), ("rho", 1.1), ("rho", 1.2),
                  ("sigma", 0.8), ("sigma", 0.9), ("sigma", 1.1), ("sigma", 1.2)),
        bounds=(10.0, 50.0),
        robust_controllers=("lqr", "nmpc", "linear-mpc", "desn-layer1", "desn-staged")),
    "mg-uss": CompareTask(
        "mg-uss", duration=400.0, window=100.0, success_tol=0.01, transient=300.0, span=2000.0,
        record_every=5,
        controllers=("lqr", "lqr-delay-free", "nmpc", "linear-mpc", "etdas", "desn"),
        design=dict(Q=1.0, R=100.0, lqr_dt=0.5, mpc_dt=0.5, horizon=20, substeps=5, v_max=1.0,
                    lmpc_dt=0.5, lmpc_horizon=20,
                    etdas=dict(K=0.5, T=17.0, R_e=0.0, dt=0.5, switch_on="immediate"),
                    pyragas=dict(K=0.5, T=17.0, R_e=0.0, dt=0.5, switch_on="immediate")),
        noise_levels=(0.001, 0.01, 0.1),
        mismatch=(("beta", 0.8), ("beta", 0.9), ("beta", 1.1), ("beta", 1.2),
                  ("tau", 0.8), ("tau", 0.9), ("tau", 1.1), ("tau", 1.2)),
        bounds=(0.02, 0.1),
        robust_controllers=("lqr", "lqr-delay-free", "nmpc", "linear-mpc", "etdas", "desn")),
}


def get_task(name: str) -> CompareTask:
    """The :class:`CompareTask` called ``name``."""
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; choose from {', '.join(TASKS)}")
    return TASKS[name]


def register_task(task: CompareTask) -> None:
    """Add a task (e.g. the circuit tasks of the hardware room); its plant and
    reference must be known to :func:`toolkit.presets.task`."""
    check(isinstance(task, CompareTask), f"task = {task!r}: must be a CompareTask")
    TASKS[task.name] = task


def perturbed(plant, parameter: str, factor: float):
    """A copy of ``plant`` with one parameter multiplied by ``factor``.

    ``"tau"`` scales the delay (rounded to a multiple of ``plant.h``); any other name
    is a field of ``plant.params``.
    """
    check(np.isfinite(factor) and factor > 0, f"factor = {factor!r}: must be positive")
    if parameter == "tau":
        check(plant.has_delay, f"plant {plant.name!r} has no delay tau to perturb")
        tau = round(plant.delay * factor / plant.h) * plant.h
        return plant.replace(tau=float(np.round(tau, 12)))
    names = [f.name for f in dataclasses.fields(plant.params)]
    check(parameter in names, f"parameter {parameter!r}: plant {plant.name!r} has {', '.join(names)}"
                              + (" and tau" if plant.has_delay else ""))
    return plant.with_params(**{parameter: getattr(plant.params, parameter) * factor})
