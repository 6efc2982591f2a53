"""The comparison: every controller from the same starts on the attractor, by one simulator.

Model-based controllers are designed once on the nominal plant; learned ones (the dESN)
are trained per seed on the plant as it is. Each run starts from a state of the free
plant's attractor (with its delay history, for a delay plant), lasts
``task.duration``, and is scored on the *true* output ``g(x)`` (measurement noise
excluded): final error, time-averaged error over the last ``task.window``, settling
time, RMS and peak input. Compute time per control step is measured on the footing
the step would run in deployment (:func:`toolkit.analysis.replay_cost`): a reservoir's
or NG-RC's compiled single step replayed on the recorded measurements, an MPC's
compiled solver time, else the Python step; the Python step's median (interpreter
overhead included), the operations (multiply-accumulates, solver iterations) and the
interval one step covers are columns beside it.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Iterator, Sequence

import numpy as np

from .._errors import ConfigError, check
from .._io import to_jsonable
from ..experiments import (BuildContext, CompareRow, CompareSettings, ControllerSpec, Experiment, Oracle,
                           Skip, build_timed, get_controller, get_experiment, on_board, perturbed)
from ..hardware import PAPER_BOARD, HardwareState
from ..references import Constant
from ..sim import LoopState, Trajectory, simulate

if TYPE_CHECKING:
    from ..analysis import StepCost, StepTimer
    from ..plants import Plant
    from ..protocol import Controller
    from ..references import Reference

STUDIES = ("noise", "mismatch", "bounds")
#: ``--hardware``: floating point, or every row on the paper's emulated board
HARDWARE = {"none": None, "paper": PAPER_BOARD}
#: the most starts per seed and seeds a comparison takes (a stated limit: each start is a run)
MAX_STARTS = 1000
MAX_SEEDS = 100


# -- measurement harness ----------------------------------------------------------------


class Timed:
    """A sampled controller that records the wall time of each ``step`` into ``sink``.

    Parameters
    ----------
    controller : Controller
        Stepped through its Python ``step`` (a reservoir controller then runs sampled
        at its ``h_``).
    sink : list
        Receives one float (seconds) per call; owned by the caller.
    """

    def __init__(self, controller: Controller, sink: list[float]) -> None:
        self.controller, self.sink = controller, sink
        dt = getattr(controller, "dt", None)
        self.dt = dt if dt is not None else getattr(controller, "h_", None)
        self.n_inputs, self.n_outputs = controller.n_inputs, controller.n_outputs
        self.needs = controller.needs

    def reset(self, seed: int | None = None) -> Any:
        return self.controller.reset(seed=seed)

    def step(self, state: Any, t: float, y: np.ndarray, reference: Reference) -> tuple[np.ndarray, Any]:
        tic = time.perf_counter()
        out = self.controller.step(state, t, y, reference)
        self.sink.append(time.perf_counter() - tic)
        return out


def attractor_starts(plant: Plant, n: int, *, seed: int | np.random.SeedSequence, transient: float,
                     span: float) -> list[LoopState]:
    """``n`` loop states on the free plant's attractor, at random times.

    The plant runs free from its default ``x0`` for ``transient``, then ``n`` times are
    drawn uniformly in the following ``span`` (on the grid of ``plant.h``) from
    ``numpy.random.default_rng(seed)``. Each state carries the plant's delay history.

    Parameters
    ----------
    plant : Plant
        Run without its measurement and process noise.
    n : int
        Number of starts (>= 1).
    seed : int or numpy.random.SeedSequence
        Draws the start times.
    transient : float
        Free run before the first possible start.
    span : float
        Starts are drawn in ``[transient, transient + span)``.

    Returns
    -------
    list of LoopState, in time order
    """
    check(isinstance(n, (int, np.integer)) and n >= 1, f"starts = {n!r}: must be a positive integer")
    free_plant = plant.replace(measurement_noise=0.0, process_noise=0.0)
    rng = np.random.default_rng(seed)
    h = plant.h
    ks = np.sort(rng.integers(0, int(round(span / h)), size=n))
    first = simulate(free_plant, None, None, duration=transient, record_every=10_000, seed=0)
    assert isinstance(first, Trajectory) and first.final_state is not None
    state = first.final_state
    out: list[LoopState] = []
    k_prev = 0
    for k in ks:
        if k > k_prev:
            nxt = simulate(free_plant, None, None, duration=(k - k_prev) * h, state=state,
                           record_every=10_000)
            assert isinstance(nxt, Trajectory) and nxt.final_state is not None
            state = nxt.final_state
            k_prev = k
        out.append(state.copy())
    return out


def _seeded(state: LoopState, plant: Plant, ss: np.random.SeedSequence) -> LoopState:
    """The start with fresh noise streams (and its current measurement noise) from ``ss``."""
    rng_y, rng_x = (np.random.default_rng(s) for s in ss.spawn(2))
    noise = rng_y.standard_normal(plant.n_outputs) * plant.measurement_noise
    return dataclasses.replace(state.copy(), rng_y=rng_y, rng_x=rng_x, noise_y=noise,
                               controller_state=None)


@dataclass
class Run:
    """One closed-loop run from one start.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time since the start.
    error : ndarray, shape (n,)
        ``|g(x) - r|`` (true output, noise excluded).
    y, r : ndarray, shape (n, n_outputs)
        True output and reference.
    v : ndarray, shape (n, n_inputs)
    diverged : bool
    failures : int
        Failed solver calls (MPC controllers), else 0.
    """

    t: np.ndarray
    error: np.ndarray
    y: np.ndarray
    r: np.ndarray
    v: np.ndarray
    diverged: bool
    failures: int = 0

    def final_error(self) -> float | None:
        return None if self.diverged or not len(self.error) else float(self.error[-1])

    def mean_error(self, window: float) -> float | None:
        if self.diverged or not len(self.error):
            return None
        return float(np.mean(self.error[self.t >= self.t[-1] - window + 1e-9]))

    def settling_time(self, tol: float) -> float | None:
        if self.diverged:
            return None
        bad = np.nonzero(self.error >= tol)[0]
        if not len(bad):
            return 0.0
        return None if bad[-1] == len(self.error) - 1 else float(self.t[bad[-1] + 1])

    def control_rms(self) -> float | None:
        return float(np.sqrt(np.mean(np.sum(self.v ** 2, axis=1)))) if len(self.v) else None

    def control_max(self) -> float | None:
        return float(np.max(np.abs(self.v))) if len(self.v) else None


def _true_output(plant: Plant, x: np.ndarray) -> np.ndarray:
    if not len(x):
        return np.zeros((0, plant.n_outputs))
    return np.asarray(plant.g_fun.map(x.shape[0])(x.T, plant.p)).T.reshape(x.shape[0], -1)


def run_from(controller: Controller, plant: Plant, reference: Reference, start: LoopState, *,
             duration: float, record_every: int, ss: np.random.SeedSequence,
             scored_by: tuple[Plant, Reference] | None = None) -> Run:
    """Run ``controller`` on ``plant`` from ``start`` for ``duration`` and score it.

    Parameters
    ----------
    controller : Controller
    plant : Plant
    reference : Reference
    start : LoopState
        From :func:`attractor_starts`; its noise streams are replaced from ``ss``.
    duration : float
    record_every : int
        Decimation of the records (steps).
    ss : numpy.random.SeedSequence
        The run's noise streams.
    scored_by : (Plant, Reference), optional
        Score the run on this plant's outputs against this reference (an oracle row
        runs on the full-state twin and is scored on the task's outputs); default
        ``(plant, reference)``.

    Returns
    -------
    Run
    """
    state = _seeded(start, plant, ss)
    traj = simulate(plant, controller, reference, duration=duration, state=state,
                    record_every=record_every)
    assert isinstance(traj, Trajectory)
    return _scored(plant, traj, start, scored_by)


@dataclass(frozen=True)
class Batching:
    """How a comparison advances a reservoir controller's starts of one seed.

    A controller with ``compiled_layers()`` (the dESN rows) runs its starts ``size``
    at a time in one kernel call (``simulate`` with a list of states: the trial index
    innermost, the trained controller's weights shared by the trials, one ``gemm``
    per layer), each start with its own state, noise streams and engagement latch as
    when it runs alone; the runs are scored by the same code. The numbers equal the
    one-by-one runs' within 1e-10 relative (the kernels sum in another order;
    ``tests/test_batch.py``). A group of fewer than ``min_size`` starts, and any other
    controller, runs start by start.

    Attributes
    ----------
    size : int
        The most starts in one kernel call; ``1`` runs every start alone through the
        single-run kernel (:data:`ONE_BY_ONE`, the reference).
    min_size : int
        The fewest starts worth a batch. Measured, one core, against the same starts
        one by one through the single-run kernel: lorenz-uss's dESN (4 layers of 50)
        from its attractor starts, 30,000 steps each, 0.88x (B = 2), 1.14x (4), 1.28x
        (5) (``python benchmarks/bench_compare.py``); lorenz-deep's loop from its
        controlled state 0.97-1.12x (2), 1.24-1.55x (4), 1.40-1.65x (5), 1.9-2.0x (8),
        2.1-2.2x (64) (``benchmarks/bench_memory.py``, three runs at load 2.4-3.5).
    """

    size: int = 64
    min_size: int = 4

    def __post_init__(self) -> None:
        for name in ("size", "min_size"):
            v = getattr(self, name)
            check(isinstance(v, (int, np.integer)) and not isinstance(v, bool) and 1 <= v <= MAX_STARTS,
                  f"Batching {name} = {v!r}: must be an integer in [1, {MAX_STARTS}]")

    def groups(self, n: int) -> list[tuple[int, int, bool]]:
        """``(first, stop, batched)`` of the groups ``n`` starts run in.

        Parameters
        ----------
        n : int
            Number of starts.

        Returns
        -------
        list of (int, int, bool)
            Consecutive ranges covering ``0 .. n``; ``batched`` when the range runs as
            one kernel call.
        """
        out = []
        for i in range(0, n, self.size):
            stop = min(i + self.size, n)
            out.append((i, stop, self.size > 1 and stop - i >= self.min_size))
        return out


#: every start alone through the single-run kernel: the reference of the batched runs
ONE_BY_ONE = Batching(size=1)


def runs_from(controller: Controller, plant: Plant, reference: Reference, starts: Sequence[LoopState], *,
              duration: float, record_every: int, seeds: Sequence[np.random.SeedSequence],
              scored_by: tuple[Plant, Reference] | None = None, batching: Batching | None = None) -> list[Run]:
    """:func:`run_from` for every start; a reservoir controller's runs are batched.

    A controller with ``compiled_layers()`` runs its starts in groups of ``batching``
    (:class:`Batching`: by default up to 64 starts in one kernel call from 4 on);
    any other controller, and ``batching=ONE_BY_ONE``, runs start by start through
    :func:`run_from`. Either way each start has the noise streams of its seed and is
    scored the same way.

    Parameters
    ----------
    controller : Controller
    plant : Plant
    reference : Reference
    starts : sequence of LoopState
        From :func:`attractor_starts`.
    duration : float
    record_every : int
        Decimation of the records (steps).
    seeds : sequence of numpy.random.SeedSequence
        The noise streams of each run, one per start.
    scored_by : (Plant, Reference), optional
        As in :func:`run_from`: score on another plant's outputs (an oracle row's twin).
    batching : Batching, optional
        Default ``Batching()``.

    Returns
    -------
    list of Run
    """
    check(len(seeds) == len(starts), f"{len(seeds)} noise seeds for {len(starts)} starts: give one per start")
    batching = _batching(batching)
    compiled = hasattr(controller, "compiled_layers")
    out: list[Run] = []
    for i, stop, batched in batching.groups(len(starts)):
        group, sss = list(starts[i:stop]), seeds[i:stop]
        if not (batched and compiled):
            out.extend(run_from(controller, plant, reference, s, duration=duration, record_every=record_every,
                                ss=ss, scored_by=scored_by) for s, ss in zip(group, sss))
            continue
        states = [_seeded(s, plant, ss) for s, ss in zip(group, sss)]
        trajs = simulate(plant, controller, reference, duration=duration, state=states,
                         record_every=record_every)
        assert isinstance(trajs, list)
        out.extend(_scored(plant, traj, s, scored_by) for traj, s in zip(trajs, group))
    return out


def _batching(batching: object) -> Batching:
    check(batching is None or isinstance(batching, Batching),
          f"batching = {batching!r}: give a toolkit.compare.Batching, e.g. Batching(size=1) "
          f"(toolkit.compare.ONE_BY_ONE) to run the starts one by one")
    return batching if isinstance(batching, Batching) else Batching()


def _scored(plant: Plant, traj: Trajectory, start: LoopState,
            scored_by: tuple[Plant, Reference] | None = None) -> Run:
    score_plant, r = plant, traj.r
    if scored_by is not None:
        score_plant = scored_by[0]
        r = np.asarray(scored_by[1](traj.t), float).reshape(len(traj.t), score_plant.n_outputs)
    y = _true_output(score_plant, traj.x)
    err = np.linalg.norm(y - r, axis=1)
    assert traj.final_state is not None
    cstate = traj.final_state.controller_state
    failures = int(getattr(cstate[1], "failures", 0)) if cstate is not None else 0
    if isinstance(cstate[1] if cstate is not None else None, HardwareState):
        inner = cstate[1].inner
        failures = int(getattr(inner[1] if isinstance(inner, tuple) and len(inner) == 2 else inner,
                               "failures", 0) or 0)
    return Run(t=traj.t - start.t, error=err, y=y, r=r, v=traj.v, diverged=traj.diverged,
               failures=failures)


def _median(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def _max(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.max(vals)) if vals else None


def summarise(name: str, spec: ControllerSpec, controller: Controller, runs: Sequence[Run],
              step_times: Sequence[float],
              design_seconds: float | None, task: CompareSettings, note: str = "") -> CompareRow:
    """The row of ``compare.json`` for one controller (medians over the runs).

    Parameters
    ----------
    name : str
        The controller's name in :data:`toolkit.experiments.CONTROLLERS`.
    spec : ControllerSpec
    controller : Controller
        The controller that ran (its ``needs`` is recorded).
    runs : sequence of Run
    step_times : sequence of float
        Seconds per control step.
    design_seconds : float or None
    task : CompareSettings
        Window and success tolerance.
    note : str
        A remark for the row.

    Returns
    -------
    CompareRow
    """
    ok = [not r.diverged and (r.mean_error(task.window) or np.inf) < task.success_tol for r in runs]
    settle = [r.settling_time(task.success_tol) for r, good in zip(runs, ok) if good]
    st = np.asarray(step_times, float)
    return CompareRow(
        controller=name, label=spec.label, starts=len(runs), successes=int(sum(ok)),
        diverged=int(sum(r.diverged for r in runs)),
        final_error=_median([r.final_error() for r in runs]),
        final_error_max=_max([r.final_error() for r in runs]),
        mean_error=_median([r.mean_error(task.window) for r in runs]),
        mean_error_max=_max([r.mean_error(task.window) for r in runs]),
        window=[task.duration - task.window, task.duration], settling_time=_median(settle),
        control_rms=_median([r.control_rms() for r in runs]),
        control_max=_max([r.control_max() for r in runs]),
        step_seconds_median=float(np.median(st)) if st.size else None,
        step_seconds_p95=float(np.percentile(st, 95)) if st.size else None,
        step_calls=int(st.size), design_seconds=design_seconds,
        solver_failures=int(sum(r.failures for r in runs)),
        needs=getattr(controller, "needs", None), note=note)


def _skipped_row(name: str, spec: ControllerSpec, task: CompareSettings, reason: str) -> CompareRow:
    return CompareRow(controller=name, label=spec.label,
                      window=[task.duration - task.window, task.duration], note=reason)


# -- options and results ----------------------------------------------------------------


@dataclass(frozen=True)
class CompareOptions:
    """User overrides of a task's design parameters (``None``: the task's value).

    Attributes
    ----------
    Q, R : float or array_like, optional
        Weights of every model-based design.
    horizon : int, optional
        Horizon of both MPCs (samples).
    v_max : float, optional
        Input bound of both MPCs in the nominal study.
    """

    Q: object = None
    R: object = None
    horizon: int | None = None
    v_max: float | None = None

    def __post_init__(self) -> None:
        if self.horizon is not None:
            check(isinstance(self.horizon, (int, np.integer)) and not isinstance(self.horizon, bool)
                  and self.horizon > 0,
                  f"horizon = {self.horizon!r}: must be a positive integer number of samples")
        if self.v_max is not None:
            check(np.isfinite(self.v_max) and self.v_max > 0, f"v_max = {self.v_max!r}: must be positive")

    def apply(self, design: dict[str, Any]) -> dict[str, Any]:
        out = dict(design)
        for key in ("Q", "R", "v_max"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if self.horizon is not None:
            out["horizon"] = out["lmpc_horizon"] = int(self.horizon)
        return out


@dataclass
class CompareResult:
    """Everything ``desn compare`` writes.

    Attributes
    ----------
    experiment : Experiment
    rows : list of CompareRow
        The nominal comparison, one row per controller (see :func:`summarise`).
    robustness : list of dict
        One row per study setting and controller.
    traces : dict
        ``controller -> Run`` of the first start, for the figures.
    robust_traces : dict
        ``(study, setting) -> {controller -> Run}`` of the first start.
    seeds, n_starts : list of int, int
    notes : list of str
    seconds : float
        Wall time of the comparison.
    """

    experiment: Experiment
    rows: list
    robustness: list = field(default_factory=list)
    traces: dict = field(default_factory=dict)
    robust_traces: dict = field(default_factory=dict)
    seeds: list = field(default_factory=list)
    n_starts: int = 0
    notes: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def task(self) -> CompareSettings:
        """The experiment's comparison settings."""
        return self.experiment.compare

    def to_json(self) -> dict:
        """The content of ``compare.json``."""
        from ..experiments import SCHEMA_VERSION

        t = self.task
        return to_jsonable({
            "schema_version": SCHEMA_VERSION,
            "task": self.experiment.name,
            "rows": [r.to_json() for r in self.rows],
            "robustness": self.robustness,
            "seeds": list(self.seeds),
            "starts_per_seed": self.n_starts,
            "duration": t.duration,
            "window": [t.duration - t.window, t.duration],
            "success_tol": t.success_tol,
            "design": {k: v for k, v in t.design.items()},
            "notes": list(self.notes),
            "seconds": self.seconds,
        })


# -- the comparison ---------------------------------------------------------------------


class _Session:
    """Caches of one comparison: starts per (plant, seed), learned controllers."""

    def __init__(self, experiment: Experiment, nominal: Plant, reference: Reference, design: dict[str, Any],
                 seeds: Sequence[int], n_starts: int, log: Callable[[str], None], board: Any = None,
                 batching: Batching | None = None) -> None:
        self.board = board
        self.batching = _batching(batching)
        self.experiment, self.task = experiment, experiment.compare
        self.nominal, self.reference = nominal, reference
        self.design, self.seeds, self.n_starts, self.log = design, list(seeds), n_starts, log
        self._starts: dict = {}
        self._learned: dict = {}

    def starts(self, plant: Plant, key: str, seed: int, n: int | None = None) -> list[LoopState]:
        n = n or self.n_starts
        k = (key, seed, n)
        if k not in self._starts:
            self._starts[k] = attractor_starts(plant, n, seed=seed, transient=self.task.transient,
                                               span=self.task.span)
        return self._starts[k]

    def learned(self, spec: ControllerSpec, plant: Plant, key: str, seed: int,
                v_max: float | None = None) -> tuple[Any, float | None]:
        ctx = BuildContext(self.experiment, self.nominal, plant, self.reference, self.design, seed,
                           v_max=v_max, plant_key=key, cache=self._learned)
        if ("desn", key, seed) not in self._learned:
            self.log(f"  training the dESN (seed {seed}, plant {key})")
        return build_timed(spec, ctx)


def _evaluate(session: _Session, spec: ControllerSpec, plant: Plant, key: str, *, learn_key: str | None = None,
              v_max: float | None = None, n_starts: int | None = None, designed: Any = None,
              time_steps: bool = True, study_id: int = 0, margins: bool = False) -> tuple[CompareRow, Run | None]:
    """Run one controller (per seed for a learned one) from every start; return
    ``(row, first_run)``."""
    from ..analysis import StepTimer

    task, ref = session.task, session.reference
    runs: list[Run] = []
    step_times: list[float] = []
    design_secs: float | None = None
    ctrl: Any = None
    note = ""
    timer: StepTimer | None = None
    cost: StepCost | None = None
    for si, seed in enumerate(session.seeds):
        starts = session.starts(plant, key, seed, n_starts)
        if spec.learned:
            ctrl, design_secs = session.learned(spec, plant, learn_key or key, seed, v_max)
        elif ctrl is None:
            ctrl, design_secs = designed
        run_ctrl, p_run, r_run, scored_by = _as_run(session, ctrl, plant, ref)
        compiled = hasattr(run_ctrl, "compiled_layers")
        if time_steps and not compiled and timer is None:
            timer = StepTimer(run_ctrl)
        sss = [np.random.SeedSequence([int(seed), i, study_id]) for i in range(len(starts))]
        runner: Any = timer if (time_steps and not compiled) else run_ctrl
        run_starts = [ctrl.start(st) for st in starts] if isinstance(ctrl, Oracle) else list(starts)
        seed_runs = runs_from(runner, p_run, r_run, run_starts, duration=task.duration,
                              record_every=task.record_every, seeds=sss, scored_by=scored_by,
                              batching=session.batching)
        if time_steps and cost is None:  # the deployment footing, on the first seed's runs
            if session.board is not None:  # the board model's Python tick: what the emulator runs
                cost = timer.cost() if timer is not None and timer.wall else None
            else:
                cost = _step_cost(run_ctrl, seed_runs, r_run, timer)
        runs.extend(seed_runs)
    if session.board is not None:
        note = "on the emulated board (ADC, one tick of computation, latency, DAC, V-to-I)"
    row = summarise(spec.name, spec, run_ctrl, runs, step_times, design_secs, task, note)
    if cost is not None:
        _cost_columns(row, cost)
    if margins and ctrl is not None and not session.design.get("margins", True):
        row.margin_note = "not computed for this task (its design sets margins=False)"
    elif margins and ctrl is not None:
        if session.board is not None:
            row.margin_note = "on the board: no margin (the converters and latency are not linearised)"
        else:
            _margin_columns(row, p_run, run_ctrl, r_run, session.design.get("margin_scale"))
    return row, (runs[0] if runs else None)


def _as_run(session: _Session, ctrl: Any, plant: Plant,
            reference: Reference) -> tuple[Any, Plant, Reference, tuple[Plant, Reference] | None]:
    """``(controller, plant, reference, scored_by)`` a row runs with: an oracle on its
    full-state twin, scored on the task's plant and reference (``scored_by``); on the
    board the controller inside the board model, the plant's measurement noise moved to
    the ADCs (input-referred, the same level)."""
    scored_by = None
    gain = 1.0
    if isinstance(ctrl, Oracle):
        scored_by = (plant, reference)
        ctrl, plant, reference, gain = ctrl.controller, ctrl.plant, ctrl.reference, ctrl.sensor_gain or 1.0
    if session.board is None:
        return ctrl, plant, reference, scored_by
    sigma = np.broadcast_to(np.asarray(plant.measurement_noise, float), (plant.n_outputs,))
    volts = sigma * np.broadcast_to(np.asarray(gain, float), sigma.shape)
    lsb = session.board.adc().lsb
    noise = float(np.sqrt(max(float(np.mean(volts)) ** 2 - lsb ** 2 / 12.0, 0.0)))
    hw = on_board(ctrl, session.board, noise_rms=noise, sensor_gain=gain)
    return hw, plant.replace(measurement_noise=0.0), reference, scored_by


def _step_cost(controller: Any, runs: Sequence[Run], reference: Reference,
               timer: StepTimer | None) -> StepCost | None:
    """:func:`toolkit.analysis.replay_cost` on the first run that did not diverge (the
    compiled single step of a reservoir or NG-RC replays its measurements; any other
    controller's timer ran every start)."""
    from ..analysis import replay_cost

    run = next((r for r in runs if not r.diverged and len(r.t)), None)
    if run is None and (timer is None or not timer.wall):
        return None
    t, y = (run.t, run.y) if run is not None else (np.zeros(0), np.zeros((0, 1)))
    if timer is not None and timer.wall and not _replayable(controller):
        return timer.cost()
    return replay_cost(controller, t, y, reference, timer=timer)


def _replayable(controller: Any) -> bool:
    from ..rc import NGRCController

    inner = getattr(controller, "controller", controller)
    return hasattr(inner, "compiled_layers") or isinstance(inner, NGRCController)


def _cost_columns(row: CompareRow, cost: StepCost) -> None:
    """The step-cost columns from a :class:`toolkit.analysis.StepCost`."""
    row.step_seconds_median, row.step_seconds_p95 = cost.seconds_median, cost.seconds_p95
    row.step_calls, row.step_path = int(cost.steps), cost.path
    row.step_python_seconds_median = cost.python_seconds_median
    row.step_macs, row.step_iterations, row.step_dt = cost.macs, cost.iterations_mean, cost.dt


def _margin_columns(row: CompareRow, plant: Plant, controller: Any, reference: Reference,
                    scale: Any = None) -> None:
    """Fill the margin columns: the closed-loop Jacobian at the target and its simulation
    check over a horizon sized by the margin (``scale``: the states' units of the
    perturbation, the task's ``design["margin_scale"]``)."""
    from ..analysis import agrees, check_horizon, closed_loop_margin, perturbation_growth

    if not isinstance(reference, Constant):
        row.margin_note = "moving target: no equilibrium to linearise at"
        return
    try:
        m = closed_loop_margin(plant, controller, reference)
        row.margin, row.margin_kind = float(m.value), m.kind
        row.margin_horizon = check_horizon(m, h=plant.h)
        row.margin_growth = float(perturbation_growth(plant, controller, reference, m, duration=row.margin_horizon,
                                                      scale=scale))
        row.margin_agrees = agrees(m, row.margin_growth)
    except ConfigError as exc:
        row.margin_note = str(exc)


def compare(experiment: str | Experiment, *, controllers: Sequence[str] | None = None,
            seeds: Sequence[int] = (0,), n_starts: int = 5, options: CompareOptions | None = None,
            studies: Sequence[str] = STUDIES, robust_controllers: Sequence[str] | None = None,
            robust_starts: int | None = None, log: Callable[[str], None] | None = None,
            progress: bool = False, hardware: str = "none", batching: Batching | None = None) -> CompareResult:
    """Compare controllers on a task, nominally and in the robustness studies.

    Parameters
    ----------
    experiment : str or Experiment
        A name of :data:`toolkit.experiments.EXPERIMENTS` with compare settings
        (``"lorenz-uss"``, ``"lorenz-ellipse"``, ``"mg-uss"``), a user's experiment, or
        ``"my_plant.py:experiment"``.
    controllers : sequence of str, optional
        Names of :data:`toolkit.experiments.CONTROLLERS` (default: the experiment's list).
    seeds : sequence of int
        Each seed draws its own ``n_starts`` starts on the attractor and trains its own
        dESN; model-based controllers run from the starts of every seed.
    n_starts : int
        Starts per seed.
    options : CompareOptions, optional
        Overrides of the design parameters.
    studies : sequence of {"noise", "mismatch", "bounds"}
        Robustness studies to run (empty: the nominal comparison only).
    robust_controllers : sequence of str, optional
        Controllers of the studies (default: those of ``controllers`` that ran and are in
        ``task.robust_controllers``).
    robust_starts : int, optional
        Starts per seed in the studies (default ``n_starts``).
    log : callable, optional
        Receives progress lines.
    progress : bool, default False
        A progress bar over the rows (nominal and robustness) on a terminal; the lines
        sent to ``log`` then become the bar's description.
    hardware : {"none", "paper"}
        ``"paper"`` runs every row on the emulated board (:data:`toolkit.hardware.PAPER_BOARD`):
        the same ADCs (the plant's measurement noise input-referred there), one tick of
        computation, the latency line, the DAC and the V-to-I stage; learned rows train in
        floating point and run as their fixed-point twins. Nominal comparison only.
    batching : Batching, optional
        How a reservoir row's starts of one seed run (default ``Batching()``: in one
        kernel call; :data:`ONE_BY_ONE`: start by start, the same numbers within
        1e-10 relative).

    Returns
    -------
    CompareResult

    Raises
    ------
    ConfigError
        For an unknown task, controller or study, or a bad design parameter (checked by
        designing every model-based controller before any run).
    """
    tic = time.perf_counter()
    log = log or (lambda msg: None)
    experiment = get_experiment(experiment)
    task = experiment.compare
    check(task is not None, f"experiment {experiment.name!r} has no compare settings "
                            f"(Experiment(compare=CompareSettings(...)))")
    check(isinstance(n_starts, (int, np.integer)) and 1 <= n_starts <= MAX_STARTS,
          f"starts = {n_starts!r}: must be an integer in [1, {MAX_STARTS}]")
    check(robust_starts is None or (isinstance(robust_starts, (int, np.integer))
                                    and 1 <= robust_starts <= MAX_STARTS),
          f"robust starts = {robust_starts!r}: must be an integer in [1, {MAX_STARTS}]")
    check(len(list(seeds)) <= MAX_SEEDS, f"seeds: {len(list(seeds))} given; at most {MAX_SEEDS}")
    seeds = [int(s) for s in seeds]
    check(all(s >= 0 for s in seeds), f"seeds = {seeds!r}: must be integers >= 0")
    check(len(seeds) >= 1, "seeds: give at least one seed")
    for s in studies:
        check(s in STUDIES, f"study {s!r}: choose from {', '.join(STUDIES)}")
    check(hardware in HARDWARE, f"hardware = {hardware!r}: choose from {', '.join(HARDWARE)}")
    board = HARDWARE[hardware]
    batching = _batching(batching)
    names = list(controllers) if controllers is not None else list(task.controllers)
    specs = [get_controller(n) for n in names]
    options = options or CompareOptions()
    design = options.apply(task.design)
    nominal = experiment.build_plant()
    if board is not None:
        from ..sim import steps_of

        period = 1.0 / board.clock
        try:
            steps_of(period, nominal.h, "clock period")
        except ConfigError:
            raise ConfigError(f"--hardware {hardware}: the board's clock period {period:g} s is not a "
                              f"whole number of {experiment.name}'s plant step h = {nominal.h:g} s") from None
        check(not studies, f"--hardware {hardware}: runs the nominal comparison only; give --studies "
                           f"with no study")
    reference = experiment.build_reference(nominal)
    settings = list(_settings(task, nominal, studies))
    bar = _progress_bar(progress, len(specs), experiment.name)
    if bar is not None:
        log = bar.set_postfix_str  # the lines become the bar's description
    session = _Session(experiment, nominal, reference, design, seeds, n_starts, log, board=board,
                       batching=batching)
    result = CompareResult(experiment=experiment, rows=[], seeds=seeds, n_starts=n_starts)

    # design every model-based controller first: a bad option fails before any run
    designed: dict = {}
    skipped: dict = {}
    for spec in specs:
        reason = spec.applies(experiment, nominal, reference)
        if reason:
            skipped[spec.name] = f"not applicable: {reason}"
            continue
        if not spec.learned:
            ctx = BuildContext(experiment, nominal, nominal, reference, design, seeds[0])
            designed[spec.name] = build_timed(spec, ctx)
    for spec in specs:
        if bar is not None:
            bar.update()
        if spec.name in skipped:
            result.rows.append(_skipped_row(spec.name, spec, task, skipped[spec.name]))
            continue
        log(f"{experiment.name}: {spec.name}")
        try:
            row, first = _evaluate(session, spec, nominal, "nominal", designed=designed.get(spec.name),
                                   margins=True)
        except Skip as exc:
            result.rows.append(_skipped_row(spec.name, spec, task, str(exc)))
            result.notes.append(f"{spec.name}: {exc}")
            continue
        result.rows.append(row)
        result.traces[spec.name] = first

    # robustness studies
    ran = [s for s in specs if any(r.controller == s.name and r.starts for r in result.rows)]
    if robust_controllers is None:
        wanted = set(task.robust_controllers)
        rspecs = [s for s in ran if (s.name in wanted if wanted else s.robust)]
    else:
        rspecs = [get_controller(n) for n in robust_controllers]
    if bar is not None:
        bar.total += len(settings) * len(rspecs)
        bar.refresh()
    for sid, (study, setting, plant, key, learn_key, v_max) in enumerate(settings, 1):
        log(f"{experiment.name}: {study} {setting}")
        traces = {}
        for spec in rspecs:
            if bar is not None:
                bar.update()
            reason = spec.applies(experiment, nominal, reference)
            base = {"study": study, "setting": setting, "controller": spec.name}
            if reason:
                continue
            try:
                des = designed.get(spec.name)
                if study == "bounds" and not spec.learned:
                    ctx = BuildContext(experiment, nominal, nominal, reference, design, seeds[0], v_max=v_max)
                    des = build_timed(spec, ctx)
                elif des is None and not spec.learned:
                    ctx = BuildContext(experiment, nominal, nominal, reference, design, seeds[0])
                    des = designed[spec.name] = build_timed(spec, ctx)
                row, first = _evaluate(session, spec, plant, key, learn_key=learn_key,
                                       v_max=v_max if spec.learned else None,
                                       n_starts=robust_starts, designed=des, time_steps=False,
                                       study_id=sid)
            except ConfigError as exc:  # e.g. a bound below the input the target needs
                result.robustness.append({**base, "starts": 0, "successes": None, "note": f"infeasible: {exc}"})
                continue
            except Skip as exc:
                result.robustness.append({**base, "starts": 0, "successes": None, "note": str(exc)})
                continue
            traces[spec.name] = first
            result.robustness.append({**base, **{k: getattr(row, k) for k in (
                "starts", "successes", "diverged", "final_error", "mean_error", "mean_error_max",
                "settling_time", "control_rms", "control_max", "solver_failures", "needs")},
                "note": row.note if spec.learned else ""})
        result.robust_traces[(study, setting)] = traces
        xs = np.array([st.x for st in session.starts(plant, key, seeds[0], robust_starts)])
        if len(xs) > 1 and np.max(np.ptp(xs, axis=0)) < 1e-6 * max(1.0, float(np.max(np.abs(xs)))):
            result.notes.append(
                f"{study} {setting}: the free plant is not chaotic here; every start is the same "
                f"point x = {np.array2string(xs[0], precision=4, separator=', ')}")
    if bar is not None:
        bar.close()
    result.seconds = time.perf_counter() - tic
    return result


def _progress_bar(progress: bool, total: int, name: str) -> Any:
    """A ``tqdm`` bar over the comparison's rows, or None (not asked for, or not a terminal)."""
    import sys

    if not progress or not sys.stderr.isatty():
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"desn compare {name}", unit="row", leave=True, file=sys.stderr)


def _settings(task: CompareSettings, nominal: Plant,
              studies: Sequence[str]) -> Iterator[tuple[str, str, Plant, str, str, float | None]]:
    """``(study, label, true plant, starts key, training key, v_max)`` of every setting.

    Starts are drawn on the noise-free attractor of the true plant; a learned
    controller trains on the true plant, noise included.
    """
    if "noise" in studies:
        for level in task.noise_levels:
            yield ("noise", f"sigma_y = {level:g}", nominal.replace(measurement_noise=level),
                   "nominal", f"noise{level:g}", None)
    if "mismatch" in studies:
        for param, factor in task.mismatch:
            key = f"{param}x{factor:g}"
            yield ("mismatch", f"{param} x{factor:g}", perturbed(nominal, param, factor), key, key, None)
    if "bounds" in studies:
        for b in task.bounds:
            yield ("bounds", f"|v| <= {b:g}", nominal, "nominal", "nominal", float(b))
