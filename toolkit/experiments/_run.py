"""Running an experiment: the layered protocol, its result, its files."""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, cast

import numpy as np

from .._errors import check
from ..metrics import control_error
from ..sim import simulate
from ._experiment import CONTROLLED_FRACTION, Experiment, Limits
from ._results import LayerResult, RunResult

if TYPE_CHECKING:
    import os

    from ..plants import Plant
    from ..rc import DeepESNController
    from ..references import Reference
    from ..sim import Trajectory


def uncontrolled_error(plant: Plant, reference: Reference, *, duration: float,
                       seed: int | np.random.SeedSequence | None = None) -> float | None:
    """Time-averaged ``|y - r|`` of the free plant over ``duration``, after a transient of
    the same length from the plant's ``x0``.

    Parameters
    ----------
    plant : Plant
    reference : Reference
    duration : float
    seed : int, optional
        Noise stream of the free run.
    """
    free = cast("Trajectory", simulate(plant, None, reference, duration=2 * duration, record_every=10, seed=seed))
    assert free.final_state is not None
    return control_error(free.window(free.final_state.t - duration))


#: spawn-key entry of the uncontrolled run's noise stream: far above the children the
#: training draws, so both streams are fixed by the run's seed and independent
_FREE_RUN_KEY = 2**31


def _free_run_seed(seed: np.random.SeedSequence) -> np.random.SeedSequence:
    """The uncontrolled run's noise stream, a fixed child of the run's noise seed."""
    return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, _FREE_RUN_KEY),
                                  pool_size=seed.pool_size)


def seed_repr(seed: int | np.random.SeedSequence) -> int | dict[str, Any]:
    """A seed as JSON: an int as is, a ``SeedSequence`` as its entropy and spawn key.

    Parameters
    ----------
    seed : int or numpy.random.SeedSequence
    """
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": str(seed.entropy), "spawn_key": list(seed.spawn_key)}
    return seed


def check_seed(seed: object) -> None:
    """A seed must be a non-negative integer or a ``SeedSequence`` (one-line error).

    Parameters
    ----------
    seed : object
    """
    if isinstance(seed, np.random.SeedSequence):
        return
    check(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0,
          f"seed = {seed!r}: must be an integer >= 0")


def controlled_verdict(status: str, final_error: float | None, uncontrolled: float | None, *,
                       v_max: float | None = None, v_bound: float | None = None) -> tuple[bool, list[str]]:
    """``(controlled, warnings)`` of a finished run (see :class:`RunResult`).

    Parameters
    ----------
    status : str
    final_error, uncontrolled : float or None
    v_max : float, optional
        Peak ``|v_j|`` the controller applied.
    v_bound : float, optional
        The bound it had to respect.
    """
    warnings = []
    if status != "ok":
        warnings.append("the run diverged")
        return False, warnings
    if final_error is None or uncontrolled is None:
        warnings.append("the final error could not be computed")
        return False, warnings
    ok = final_error < CONTROLLED_FRACTION * uncontrolled
    if not ok:
        warnings.append(f"not controlled: final error {final_error:.3g} is not below "
                        f"{CONTROLLED_FRACTION:g} x the uncontrolled error {uncontrolled:.3g}")
    if v_bound is not None and v_max is not None and v_max > v_bound:
        warnings.append(f"input bound exceeded: max |v| = {v_max:.3g} > {v_bound:g}")
        ok = False
    return bool(ok), warnings


def prepare(experiment: Experiment, *, seed: int | np.random.SeedSequence = 0,
            overrides: Mapping[str, Any] | None = None, plant: Plant | None = None,
            limits: Limits | None = None
            ) -> tuple[Experiment, Plant, Reference, DeepESNController, np.random.SeedSequence]:
    """Everything a layered run needs, validated before any work:
    ``(experiment, plant, reference, controller, noise_seed)``.

    Parameters
    ----------
    experiment : Experiment
    seed : int or SeedSequence
    overrides : mapping, optional
    plant : Plant, optional
        The plant as it is (default the experiment's nominal plant); the reference comes
        from the nominal plant.
    limits : Limits, optional
    """
    check_seed(seed)
    exp = experiment.with_overrides(overrides or {})
    nominal = exp.build_plant()
    reference = exp.build_reference(nominal)
    plant = plant if plant is not None else nominal
    exp.validate(plant, limits)
    ctrl, noise_seed = exp.controller(seed)
    return exp, plant, reference, ctrl, noise_seed


def fit_controller(experiment: Experiment, *, seed: int | np.random.SeedSequence = 0,
                   overrides: Mapping[str, Any] | None = None,
                   plant: Plant | None = None) -> tuple[DeepESNController, Plant, Reference]:
    """Fit the experiment's deep ESN; returns ``(controller, plant, reference)``.

    Parameters
    ----------
    experiment : Experiment
    seed : int or SeedSequence
    overrides : mapping, optional
    plant : Plant, optional
        Train on this plant (e.g. with mismatched parameters).
    """
    exp, plant, reference, ctrl, noise_seed = prepare(experiment, seed=seed, overrides=overrides,
                                                      plant=plant)
    ctrl.fit(plant, reference, seed=noise_seed, record_every=exp.protocol.record_every,
             final_control_time=exp.protocol.final_control_time)
    return ctrl, plant, reference


def run(experiment: Experiment, *, seed: int | np.random.SeedSequence = 0,
        overrides: Mapping[str, Any] | None = None, out: str | os.PathLike[str] | None = None,
        progress: bool = False, figures: bool = True, on_layer: Callable[..., Any] | None = None,
        limits: Limits | None = None) -> RunResult:
    """Run an experiment and return its :class:`RunResult` (written to ``out`` if given).

    Parameters
    ----------
    experiment : Experiment
    seed : int or numpy.random.SeedSequence
    overrides : mapping, optional
        ``--set`` values (validated; :class:`~toolkit.ConfigError`).
    out : path, optional
        Folder for ``result.json``, the figures and the fitted controller
        (``controller.json`` + ``controller.npz``).
    progress : bool
        Progress bars for the long phases.
    figures : bool
        Write the figures into ``out``.
    on_layer : callable, optional
        ``on_layer(i, row)`` after each layer.
    limits : Limits, optional
        Resource ceilings (default: the available memory).
    """
    tic = time.perf_counter()
    check_seed(seed)
    runner = experiment.runner  # with_overrides keeps it
    if runner is not None:
        exp = experiment.with_overrides(overrides or {})
        return runner(exp, seed=seed, out=out, progress=progress, figures=figures,
                      on_layer=on_layer, limits=limits)
    exp, plant, reference, ctrl, noise_seed = prepare(experiment, seed=seed, overrides=overrides,
                                                      limits=limits)
    pr = exp.protocol
    ctrl.fit(plant, reference, seed=noise_seed, record_every=pr.record_every, progress=progress,
             on_layer=on_layer, keep_states=figures and out is not None,
             final_control_time=pr.final_control_time)
    hist = ctrl.history_
    layers = [LayerResult.from_row(r) for r in ctrl.report_]
    uncontrolled = uncontrolled_error(plant, reference, duration=pr.window, seed=_free_run_seed(noise_seed))
    final = layers[-1].control_error if layers else None
    controlled, warnings = controlled_verdict(ctrl.status_, final, uncontrolled,
                                              v_max=layers[-1].control_max if layers else None,
                                              v_bound=pr.v_bound)
    last_over_first = None
    if ctrl.status_ == "ok" and len(layers) > 1:
        first, last = layers[0].control_error, layers[-1].control_error
        last_over_first = (last / first) if first and last is not None else None
    config = {"task": exp.name, **{k: (list(v) if isinstance(v, tuple) else v) for k, v in exp.design.items()},
              "free_time": pr.free_time, "control_time": pr.control_time, "window": pr.window,
              "final_control_time": pr.final_control_time, "h": plant.h,
              "beta_convention": "time-averaged: (U^T U / n + beta I)"}
    if exp.source != "toolkit":
        config["source"] = exp.source
    result = RunResult(preset=exp.name, seed=seed_repr(seed), status=ctrl.status_,
                       t_diverged=ctrl.t_diverged_, config=config, layers=layers,
                       uncontrolled_error=uncontrolled, controlled=controlled,
                       sim_steps_per_second=hist.steps_per_second if hist.steps else None,
                       paper=dict(exp.paper), last_over_first=last_over_first, warnings=warnings)
    result.wall_seconds = time.perf_counter() - tic
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if figures:
            from ._figures import run_figures

            result.figures = [p.name for p in run_figures(exp, ctrl, plant, reference, out)]
        if ctrl.layers_:
            from ..rc import save_controller

            save_controller(ctrl, out / "controller")
            result.controller = "controller.json"
        result.write(out)
    return result
