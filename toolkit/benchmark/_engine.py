"""The cross-system benchmark: every usable dysts flow, controlled to an unstable steady state.

For each flow (traced, with an unstable steady state: :func:`toolkit.plants.dysts_corpus`)
and seed, the plant starts on its attractor (dysts' initial condition run free for a
seed-dependent ``(5 + 5 u) T``, ``u`` uniform from the seed) and each controller with an
``auto`` design in :data:`toolkit.experiments.CONTROLLERS` (:func:`controller_names`:
the deep ESN, the NG-RC and LQR) drives it to the target: the unstable steady state
nearest the attractor's mean (distance in units of the attractor's standard deviation).
``T``, the step ``h`` and every design come from the flow's free run by the one rule of
:func:`toolkit.rc.auto_designs`; the protocol is in units of ``T``:

* ``desn``: the auto-configured deep ESN, 4 layers, each trained for ``T_train = 30 T``
  on the loop already controlled by the earlier layers, then ``10 T`` of control
  (the paper's Fig. 6); all layers act from the start of each control phase.
* ``ngrc``: the auto-configured NG-RC, trained on ``T_init + 30 T`` of exploration.
* A learned design whose exploration drives the flow out of bounds is trained again at
  ``p / 2``, ``p / 4``, ``p / 8`` (:data:`toolkit.experiments.EXPLORATION_RETRIES`), from the
  same start with the same streams.
* ``lqr``: model-based LQR on the CasADi linearisation at the target, sampled (zero-order
  hold; a delay flow keeps its delay by the method of steps), switched on at the
  attractor start.

Then every controller runs one scored control phase of ``20 T`` from where its design
left the loop (the learned ones: the end of their training; LQR: the attractor start);
the **final error** is the mean ``|y - r|`` over its last ``5 T``.

A flow counts as **controlled** by a controller when the final error is below
:data:`CONTROLLED_FRACTION` (1 %) of its uncontrolled error (the free plant's mean
``|y - r|`` over ``20 T``). Each (flow, controller, seed) gives one
:class:`BenchmarkRow`, written atomically to ``DIR/rows/`` as soon as it finishes, so
that a rerun skips what is done. A row that did not control records its cause
(:data:`CAUSES`).
"""

from __future__ import annotations

import json
import time
import zlib
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np

from .._errors import ConfigError, check
from .._io import write_json

if TYPE_CHECKING:
    import os

    from ..plants import DystsPlant, SteadyState
    from ..sim import Trajectory

#: final error / uncontrolled error below which a flow counts as controlled
CONTROLLED_FRACTION = 0.01
#: why a row did not control (``None`` when it did)
CAUSES = {
    "not traced": "the flow's code could not be traced symbolically",
    "no unstable steady state": "the rootfinder found no steady state with a positive growth rate",
    "stiff": "RK4 needs a step below T / 20000 (or the run would exceed the step budget)",
    "blew up during exploration": ("a layer's exploration drove the plant out of bounds at the rule's amplitude p "
                                   "and at p / 2, p / 4, p / 8"),
    "controller failed": "the controller ran but the final error stayed above 1 % of the uncontrolled error, "
                         "the loop diverged under control, or the design was refused",
}
#: the seeds of the whole benchmark and of --quick
SEEDS = (0, 1, 2)
QUICK_SEEDS = (0,)
#: about 20 usable flows of different kinds: the --quick subset
QUICK_FLOWS = ("Lorenz", "Rossler", "Chen", "LuChen", "Chua", "Arneodo", "Halvorsen", "Thomas",
               "Rucklidge", "ShimizuMorioka", "SprottB", "SprottC", "SprottF", "Dadras", "Finance",
               "GenesioTesi", "HyperRossler", "Aizawa", "Lorenz84", "MackeyGlass")
#: the one protocol, in units of the flow's time scale T
PROTOCOL = dict(start_min=5.0, start_spread=5.0, control=10.0, window=5.0, uncontrolled=20.0, final=20.0)
#: the finest step allowed, as a fraction of T, and the step budget of one row
MIN_STEP_FRACTION = 1.0 / 20000
MAX_STEPS = 2_000_000
#: base entropy of the benchmark's seeds (a row's stream: (crc32(flow), seed))
ENTROPY = 20261216


@dataclass(frozen=True)
class BenchmarkRow:
    """One (flow, controller, seed) of the benchmark.

    Attributes
    ----------
    flow, controller : str
    seed : int
    controlled : bool
    cause : str or None
        A key of :data:`CAUSES`, ``None`` when controlled.
    message : str
        One line on what happened.
    final_error, uncontrolled_error : float or None
        Mean ``|y - r|`` over the final window, and of the free plant.
    relative_error : float or None
        ``final_error / uncontrolled_error``.
    dimension : int or None
    target : list of float
    growth_rate : float or None
        Of the target's linearisation.
    T, h : float or None
        The flow's time scale and the step used.
    hyperparameters : dict
        What the auto rule gave (``desn`` rows).
    exploration_p : float or None
        The exploration amplitude the learned design trained at: the rule's ``p``, or
        after a retry ``p / 2``, ``p / 4``, ... (``None`` for a model-based row or a
        design that was not built).
    compile_seconds : float or None
        Time to build the flow's kernel and run its first step in this worker: numba's
        compilation the first time, a load from the on-disk cache (``toolkit.sim.cache_dir``)
        after that.
    seconds : float
        Wall time of the row.
    cpu_seconds : float
        CPU time of the row in its worker (on a shared machine the wall time is not the
        cost).
    """

    flow: str
    controller: str
    seed: int
    controlled: bool
    cause: str | None
    message: str = ""
    final_error: float | None = None
    uncontrolled_error: float | None = None
    relative_error: float | None = None
    dimension: int | None = None
    target: list = field(default_factory=list)
    growth_rate: float | None = None
    T: float | None = None
    h: float | None = None
    hyperparameters: dict = field(default_factory=dict)
    exploration_p: float | None = None
    compile_seconds: float | None = None
    seconds: float = 0.0
    cpu_seconds: float = 0.0

    @classmethod
    def from_dict(cls, data: dict) -> "BenchmarkRow":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def controller_names() -> tuple:
    """The benchmark's controllers: the entries of :data:`toolkit.experiments.CONTROLLERS`
    with an ``auto`` design, in the table's order.
    """
    from ..experiments import CONTROLLERS

    return tuple(name for name, spec in CONTROLLERS.items() if spec.auto is not None)


def _steps(value: float, h: float, minimum: int = 1) -> float:
    return max(minimum, int(round(value / h))) * h


def choose_target(plant: DystsPlant) -> tuple[SteadyState, float] | None:
    """The unstable steady state nearest the attractor's mean (in units of its std).

    Parameters
    ----------
    plant : DystsPlant

    Returns
    -------
    (SteadyState, growth rate) or None
    """
    eq = [e for e in plant.equilibria() if e.unstable]
    if not eq:
        return None
    scale = np.maximum(plant.info.std, 1e-12)
    best = min(eq, key=lambda e: float(np.linalg.norm((e.state.x - plant.info.mean) / scale)))
    return best.state, best.growth_rate


def row_seed(flow: str, seed: int) -> np.random.SeedSequence:
    """The stream of a (flow, seed): the same for every controller and every subset.

    Parameters
    ----------
    flow : str
    seed : int
    """
    return np.random.SeedSequence(ENTROPY, spawn_key=(zlib.crc32(flow.encode()), int(seed)))


def run_row(flow: str, controller: str, seed: int) -> BenchmarkRow:
    """Run one (flow, controller, seed) and return its row (never raises for the flow's failures).

    Parameters
    ----------
    flow : str
        A dysts flow name.
    controller : str
        One of :func:`controller_names`.
    seed : int
    """
    from .._threads import single_blas_thread

    names = controller_names()
    check(controller in names, f"controller {controller!r}: choose from {', '.join(names)}")
    tic, cpu = time.perf_counter(), time.process_time()
    with single_blas_thread():
        row = _run_row(flow, controller, int(seed))
    return BenchmarkRow(**{**asdict(row), "seconds": time.perf_counter() - tic,
                           "cpu_seconds": time.process_time() - cpu})


@lru_cache(maxsize=8)
def _setup_flow(flow: str) -> tuple[Any, ...]:
    """``(plant at the auto step, target, growth rate, stats, hp, compile seconds)`` or a
    ``(cause, message, info)`` triple; cached per worker process, shared by the controllers."""
    from ..plants import from_dysts
    from ..rc import auto_designs, plant_free_run
    from ..sim import kernel_for, simulate

    try:
        plant = from_dysts(flow)
    except ConfigError as exc:
        return ("not traced", str(exc), {})
    target = choose_target(plant)
    if target is None:
        return ("no unstable steady state", f"{len(plant.equilibria())} steady state(s), none unstable",
                {"dimension": plant.n_states})
    ss, rate = target
    info = dict(dimension=plant.n_states, target=[float(v) for v in ss.x], growth_rate=float(rate))
    tic = time.perf_counter()
    kernel_for(plant)  # builds the module; numba compiles (or loads its disk cache) at the first call:
    simulate(plant, None, None, duration=plant.h)
    info["compile_seconds"] = time.perf_counter() - tic
    try:
        stats = plant_free_run(plant)
    except ConfigError as exc:
        return ("controller failed", f"free run: {exc}", info)
    hp = auto_designs(plant, stats, layers=4)
    T = stats.T
    info.update(T=float(T), h=float(hp["h"]), hyperparameters={k: v for k, v in hp.items() if k not in ("Q", "R")})
    total = (hp["layers"] * (hp["T_train"] + PROTOCOL["control"] * T)
             + (PROTOCOL["start_min"] + PROTOCOL["start_spread"] + PROTOCOL["uncontrolled"] + PROTOCOL["final"]) * T)
    if hp["h"] < MIN_STEP_FRACTION * T or total / hp["h"] > MAX_STEPS:
        return ("stiff", f"h = {hp['h']:.3g} for T = {T:.3g} ({total / hp['h']:.3g} steps)", info)
    return plant.replace(h=hp["h"]), ss, stats, hp, info


@lru_cache(maxsize=8)
def _setup_start(flow: str, seed: int) -> tuple[Any, ...]:
    """``(start state, uncontrolled error, controller stream)`` of a (flow, seed), or a failure."""
    from ..metrics import control_error
    from ..references import Constant
    from ..sim import simulate

    plant, ss, stats, _, _ = _setup_flow(flow)
    T = stats.T
    s_start, s_ctrl = row_seed(flow, seed).spawn(2)
    u = np.random.default_rng(s_start).random()
    free = cast("Trajectory", simulate(plant, None, None,
                                       duration=_steps((PROTOCOL["start_min"] + PROTOCOL["start_spread"] * u) * T,
                                                       plant.h), record_every=100))
    if free.diverged:
        return ("stiff", f"the free run diverged at t = {free.t_diverged:.4g} with h = {plant.h:.3g}")
    assert free.final_state is not None
    unc = cast("Trajectory", simulate(plant, None, Constant(ss.y), duration=_steps(PROTOCOL["uncontrolled"] * T, plant.h),
                                      state=free.final_state.copy(), record_every=10))
    return free.final_state, control_error(unc), s_ctrl


def _run_row(flow: str, controller: str, seed: int) -> BenchmarkRow:
    from ..experiments import CONTROLLERS, BuildContext, Skip
    from ..metrics import control_error
    from ..references import Constant
    from ..sim import simulate

    base: dict[str, Any] = dict(flow=flow, controller=controller, seed=seed)
    setup = _setup_flow(flow)
    if len(setup) == 3:
        cause, message, info = setup
        return BenchmarkRow(**base, **info, controlled=False, cause=cause, message=message)
    plant, ss, stats, hp, info = setup
    start = _setup_start(flow, seed)
    if len(start) == 2:
        return BenchmarkRow(**base, **info, controlled=False, cause=start[0], message=start[1])
    state, uncontrolled, s_ctrl = start
    info = {**info, "uncontrolled_error": uncontrolled}
    # a fresh copy: SeedSequence.spawn counts its children, and the cached one is shared by
    # every row of the flow in this process, so the streams must not depend on the row order
    fresh = np.random.SeedSequence(s_ctrl.entropy, spawn_key=s_ctrl.spawn_key)
    T, h = stats.T, plant.h
    design = {**hp, "control_time": _steps(PROTOCOL["control"] * T, h), "window": _steps(PROTOCOL["window"] * T, h)}
    reference = Constant(ss.y)
    ctx = BuildContext(experiment=None, nominal=plant, plant=plant, reference=reference, design=design, seed=fresh)

    def failed(cause: str, message: str, **extra: Any) -> BenchmarkRow:
        return BenchmarkRow(**base, **info, **extra, controlled=False, cause=cause, message=message)

    try:
        auto = CONTROLLERS[controller].auto
        assert auto is not None  # controller_names(): the families with an auto design
        ctrl, loop = auto(ctx, state.x)
    except Skip as exc:
        return failed("blew up during exploration", str(exc))
    except ConfigError as exc:
        return failed("controller failed", str(exc))
    layers = getattr(ctrl, "layers", None)
    p_used = getattr(ctrl, "p", None) if not layers else getattr(layers[0], "p", None)
    info = {**info, "exploration_p": None if p_used is None else float(p_used)}
    traj = cast("Trajectory", simulate(plant, ctrl, reference, duration=_steps(PROTOCOL["final"] * T, h), state=loop,
                                       x0=state.x if loop is None else None, record_every=10, seed=fresh.spawn(1)[0]))
    if traj.diverged:
        return failed("controller failed", f"diverged under control at t = {traj.t_diverged:.4g}")
    assert traj.final_state is not None
    err = control_error(traj.window(traj.final_state.t - design["window"]))
    rel = err / uncontrolled if uncontrolled else None
    controlled = rel is not None and rel < CONTROLLED_FRACTION
    message = _describe(ctrl)
    if not controlled:
        message = (f"final error {err:.3g} = {rel:.3g} x uncontrolled; " if rel is not None else "") + message
    return BenchmarkRow(**base, **info, controlled=controlled, cause=None if controlled else "controller failed",
                        message=message, final_error=err, relative_error=rel)


def _describe(ctrl: Any) -> str:
    """One line on a designed controller (its training error or its gain)."""
    if hasattr(ctrl, "report_"):
        return "control error per layer " + ", ".join(f"{r['control_error']:.3g}" for r in ctrl.report_)
    if hasattr(ctrl, "inversion_error_"):
        return f"NG-RC dt = {ctrl.dt:.3g}, {ctrl.features_.n_features} features, one-step error {ctrl.inversion_error_:.3g}"
    inner = getattr(ctrl, "controller", ctrl)
    K = getattr(inner, "K", None)
    return f"LQR dt = {inner.dt:.3g}" + (f", gain norm {np.linalg.norm(K):.3g}" if K is not None else "")


# ---------------------------------------------------------------- the store
def row_path(out: Path, flow: str, controller: str, seed: int) -> Path:
    """Where the row of (flow, controller, seed) is stored.

    Parameters
    ----------
    out : path
    flow, controller : str
    seed : int
    """
    return Path(out) / "rows" / f"{flow}__{controller}__seed{int(seed)}.json"


def load_rows(out: Path) -> list[BenchmarkRow]:
    """Every finished row under ``out``.

    Parameters
    ----------
    out : path
    """
    rows = []
    for path in sorted((Path(out) / "rows").glob("*.json")):
        rows.append(BenchmarkRow.from_dict(json.loads(path.read_text())))
    return rows


# ---------------------------------------------------------------- the run
@dataclass(frozen=True)
class BenchmarkSpec:
    """What to run.

    Attributes
    ----------
    flows : tuple of str
    controllers : tuple of str
    seeds : tuple of int
    """

    flows: tuple
    controllers: tuple = field(default_factory=controller_names)
    seeds: tuple = SEEDS

    @classmethod
    def build(cls, systems: Sequence[str] | None = None, *, controllers: Sequence[str] | None = None,
              seeds: Sequence[int] | None = None, quick: bool = False, target: str = "uss") -> BenchmarkSpec:
        """Validate the command's choices before any work starts.

        Parameters
        ----------
        systems : sequence of str, optional
            Flow names (default: every flow of the corpus, or :data:`QUICK_FLOWS`).
        controllers : sequence of str, optional
        seeds : sequence of int, optional
        quick : bool
        target : {"uss"}
            What to control to: an unstable steady state. A flow named in ``systems``
            that has none is refused.

        Raises
        ------
        ConfigError
            Unknown flow (close names listed), a named flow without an unstable steady
            state, an unknown controller or target.
        """
        from ..plants import dysts_names, from_dysts

        check(target == "uss", f"target = {target!r}: choose 'uss' (an unstable steady state)")
        names = controller_names()
        controllers = tuple(controllers or names)
        for c in controllers:
            check(c in names, f"controller {c!r}: choose from {', '.join(names)}")
        seeds = tuple(int(s) for s in (seeds if seeds is not None else (QUICK_SEEDS if quick else SEEDS)))
        check(len(seeds) > 0 and all(s >= 0 for s in seeds), f"seeds = {seeds!r}: give non-negative integers")
        if systems:
            flows = []
            for name in systems:
                plant = from_dysts(name)  # unknown names and untraceable flows: one line each
                if choose_target(plant) is None:
                    raise ConfigError(
                        f"flow {plant.flow!r} has no unstable steady state ({len(plant.equilibria())} steady "
                        f"state(s) found from {64} starts, none with a positive growth rate); --target uss needs one")
                flows.append(plant.flow)
        else:
            flows = list(QUICK_FLOWS if quick else dysts_names())
        return cls(flows=tuple(flows), controllers=controllers, seeds=seeds)

    def rows(self) -> list[tuple[str, str, int]]:
        """Every (flow, controller, seed), flows outermost."""
        return [(f, c, s) for f in self.flows for s in self.seeds for c in self.controllers]


def benchmark_trial(flow: str, *, seed: np.random.SeedSequence, overrides: dict[str, Any]) -> dict[str, Any]:
    """The sweep engine's trial function: one row as a dict (module level, picklable).

    Parameters
    ----------
    flow : str
    seed : numpy.random.SeedSequence
        Unused: the row's stream comes from :func:`row_seed` (the same on every backend).
    overrides : dict
        ``{"controller", "seed"}``.
    """
    return asdict(run_row(flow, overrides["controller"], overrides["seed"]))


def run_benchmark(spec: BenchmarkSpec, out: str | os.PathLike[str], *, workers: int = 1, scheduler: str | None = None,
                  on_row: Callable[[BenchmarkRow, int, int], None] | None = None) -> list[BenchmarkRow]:
    """Run the rows of ``spec`` not yet stored under ``out`` and return all of them.

    Rows run on the sweep engine's backends (this process, ``workers`` local processes, or
    the Dask cluster at ``scheduler``); each is written to ``out/rows/`` when it finishes.

    Parameters
    ----------
    spec : BenchmarkSpec
    out : path
    workers : int
    scheduler : str, optional
        A Dask scheduler address.
    on_row : callable, optional
        ``on_row(row, done, total)`` after each new row.

    Returns
    -------
    list of BenchmarkRow
        The rows of ``spec`` (finished before and now).
    """
    from ..sweep import make_backend

    check(isinstance(workers, int) and workers >= 1, f"workers = {workers!r}: must be an integer >= 1")
    out = Path(out)
    todo = [r for r in spec.rows() if not row_path(out, *r).exists()]
    payloads = [{"trial_id": i, "preset": f, "overrides": {"controller": c, "seed": s}, "entropy": ENTROPY,
                 "spawn_key": [zlib.crc32(f.encode()), s]} for i, (f, c, s) in enumerate(todo)]
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "spec.json", {"flows": list(spec.flows), "controllers": list(spec.controllers),
                                   "seeds": list(spec.seeds), "protocol": PROTOCOL,
                                   "controlled_fraction": CONTROLLED_FRACTION})
    backend = make_backend(benchmark_trial, workers, scheduler)
    done = 0
    try:
        for outcome in backend.run(payloads):
            f, c, s = todo[outcome["trial_id"]]
            if outcome["status"] == "ok" and outcome["result"] is not None:
                row = BenchmarkRow.from_dict(outcome["result"])
            else:  # the worker failed outside the row's own error handling
                row = BenchmarkRow(flow=f, controller=c, seed=s, controlled=False, cause="controller failed",
                                   message=outcome.get("message") or "the trial failed",
                                   seconds=outcome.get("seconds") or 0.0)
            path = row_path(out, f, c, s)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, asdict(row))
            done += 1
            if on_row is not None:
                on_row(row, done, len(todo))
    finally:
        backend.close()
    wanted = set(spec.rows())
    return [r for r in load_rows(out) if (r.flow, r.controller, r.seed) in wanted]
