"""Typed results of the experiment layer, written to JSON in one place (``toolkit._io``).

:class:`LayerResult` is one row of the per-layer table, :class:`RunResult` one run of an
experiment (``result.json``), :class:`CompareRow` one controller of a comparison
(``compare.json``). The sweep's metric names are these classes' numeric fields
(:func:`metric_names`), not a second hand-kept list.
"""

from __future__ import annotations

import dataclasses
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .._io import to_jsonable, write_json

#: version of the layout of ``result.json`` and ``compare.json``
SCHEMA_VERSION = 2


@dataclass
class LayerResult:
    """One layer of a run (errors over the last ``window`` of its control phase).

    Attributes
    ----------
    layer : int
        1 = first.
    nodes : int
    c : float or None
        The layer's node time constant.
    inversion_error : float or None
        NRMSE of the readout on its training data.
    control_error : float or None
        Time average of ``|y - r|``; ``None`` after a divergence.
    control_rms, control_max : float or None
        RMS of ``|v|`` and peak ``|v_j|``.
    train_seconds : float or None
    control_rmse_mean, control_rmse_std : float or None
        Scored RMSE over periods (the circuit experiments), mean and std.
    extra : mapping
        Experiment-specific fields of the row.
    """

    layer: int
    nodes: int
    c: float | None = None
    inversion_error: float | None = None
    control_error: float | None = None
    control_rms: float | None = None
    control_max: float | None = None
    train_seconds: float | None = None
    control_rmse_mean: float | None = None
    control_rmse_std: float | None = None
    extra: Mapping = field(default_factory=dict)

    @classmethod
    def from_row(cls, row: Mapping) -> "LayerResult":
        """From a row dict (unknown keys go to ``extra``).

        Parameters
        ----------
        row : mapping
        """
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        return cls(**{k: v for k, v in row.items() if k in names},
                   extra={k: v for k, v in row.items() if k not in names})

    def to_json(self) -> dict:
        """The row of ``result.json`` (fields that are ``None`` only where they apply)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name != "extra"}
        for key in ("c", "control_rmse_mean", "control_rmse_std"):
            if out[key] is None:
                del out[key]
        out.update(self.extra)
        return to_jsonable(out)


@dataclass
class RunResult:
    """One run of an experiment: what ``result.json`` holds.

    Attributes
    ----------
    preset : str
        The experiment's name.
    seed : int or dict
    status : {"ok", "diverged"}
    t_diverged : float or None
    config : dict
        The configuration that ran.
    layers : list of LayerResult
    uncontrolled_error : float or None
    controlled : bool
        Final error below :data:`CONTROLLED_FRACTION` of the uncontrolled error, no
        divergence and the input within its bound.
    sim_steps_per_second : float or None
    paper : dict
        The paper's figures.
    wall_seconds : float
    last_over_first : float or None
        Last layer's error over the first's (deep runs).
    warnings : list of str
        Why a run that finished is not a success (e.g. not controlled), one line each.
    figures, controller : written files (names relative to the output folder)
    extra : dict
        Experiment-specific fields (the circuit's noise floor, realisations, ...).
    """

    preset: str
    seed: Any
    status: str
    t_diverged: float | None
    config: Mapping
    layers: list
    uncontrolled_error: float | None
    controlled: bool
    sim_steps_per_second: float | None
    paper: Mapping
    wall_seconds: float = 0.0
    last_over_first: float | None = None
    warnings: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    controller: str | None = None
    extra: Mapping = field(default_factory=dict)

    @property
    def final_error(self) -> float | None:
        """The last layer's control error."""
        return self.layers[-1].control_error if self.layers else None

    def to_json(self) -> dict:
        """The content of ``result.json`` (``schema_version`` first)."""
        out: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        for f in dataclasses.fields(self):
            if f.name in ("extra", "layers"):
                continue
            value = getattr(self, f.name)
            if f.name in ("last_over_first", "controller") and value is None:
                continue
            if f.name == "figures" and not value:
                continue
            out[f.name] = value
        out["layers"] = [lay.to_json() for lay in self.layers]
        out.update(self.extra)
        return to_jsonable(out)

    def write(self, folder: str | os.PathLike[str]) -> Path:
        """Write ``folder/result.json``; returns its path.

        Parameters
        ----------
        folder : path-like
        """
        return write_json(Path(folder) / "result.json", self.to_json())

    def __getitem__(self, key: str) -> Any:
        """Dict-style access to the ``result.json`` fields (``result["layers"]``...)."""
        return self.to_json()[key]


@dataclass
class CompareRow:
    """One controller of a comparison (medians over the runs of every seed and start).

    Attributes
    ----------
    controller, label : str
    starts, successes, diverged : int or None
    final_error, final_error_max, mean_error, mean_error_max : float or None
    window : list of float
    settling_time : float or None
    control_rms, control_max : float or None
    step_seconds_median, step_seconds_p95 : float or None
        Seconds per control step on the deployment footing (``step_path``).
    step_calls : int
    step_path : str
        What was timed (:attr:`toolkit.analysis.StepCost.path`): ``"numba single step"``,
        ``"CasADi solver"``, ``"QP solver"`` or ``"Python step"``.
    step_python_seconds_median : float or None
        The Python protocol step (interpreter overhead included).
    step_macs : int or None
        Multiply-accumulates per step (reservoirs, NG-RC).
    step_iterations : float or None
        Solver iterations per step (optimisers), mean.
    step_dt : float or None
        The interval one step covers (the reservoir's ``h``, a sampled controller's ``dt``).
    design_seconds : float or None
    solver_failures : int
    needs : str or None
    margin : float or None
        Local stability of the closed loop at the target (:func:`toolkit.analysis.closed_loop_margin`):
        spectral abscissa of the continuous loop (reservoir controllers; stable < 0) or spectral
        radius of the sampled one (stable < 1); ``None`` where it does not apply (a moving
        target, a delay plant, a family without a linearisation: ``margin_note`` says which).
    margin_kind : {"continuous", "discrete"} or None
    margin_growth : float or None
        The simulation check: ``|x(T) - x_eq| / eps`` from a perturbation of ``eps`` (< 1 where
        the margin says stable, > 1 where it says unstable).
    margin_horizon : float or None
        ``T`` of the check, sized by the margin (:func:`toolkit.analysis.check_horizon`).
    margin_agrees : bool or None
        :func:`toolkit.analysis.agrees`: the growth is on the margin's side by the check's
        factor (``None``: not separated within the longest horizon).
    margin_note : str
    note : str
    """

    controller: str
    label: str
    starts: int = 0
    successes: int | None = None
    diverged: int | None = None
    final_error: float | None = None
    final_error_max: float | None = None
    mean_error: float | None = None
    mean_error_max: float | None = None
    window: list = field(default_factory=list)
    settling_time: float | None = None
    control_rms: float | None = None
    control_max: float | None = None
    step_seconds_median: float | None = None
    step_seconds_p95: float | None = None
    step_calls: int = 0
    step_path: str = ""
    step_python_seconds_median: float | None = None
    step_macs: int | None = None
    step_iterations: float | None = None
    step_dt: float | None = None
    design_seconds: float | None = None
    solver_failures: int = 0
    needs: str | None = None
    margin: float | None = None
    margin_kind: str | None = None
    margin_growth: float | None = None
    margin_horizon: float | None = None
    margin_agrees: bool | None = None
    margin_note: str = ""
    note: str = ""

    def to_json(self) -> dict:
        """The row of ``compare.json``."""
        return to_jsonable({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})

    def __getitem__(self, key: str) -> Any:
        return getattr(self, key)

    def get(self, key: str, default: Any = None) -> Any:
        """Dict-style ``get`` (reports read rows by name)."""
        return getattr(self, key, default)


def _numeric(cls: type) -> tuple[str, ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        args = set(typing.get_args(t)) or {t}
        if args & {int, float, bool} and f.name not in ("layer",):
            out.append(f.name)
    return tuple(out)


def metric_names() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(run metrics, layer metrics)``: the numeric fields of :class:`RunResult` and
    :class:`LayerResult`, the names a sweep may record."""
    return _numeric(RunResult), _numeric(LayerResult)
