"""Running a sweep: resume, dispatch, record, tabulate."""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence, cast

import numpy as np

from toolkit._errors import ConfigError

from ._backends import DEFAULT_SCHEDULER_TIMEOUT, check_timeout, make_backend, one_line
from ._metrics import is_finite_number
from ._spec import Choice, SweepSpec, Trial, Uniform, make_trial
from toolkit._io import environment

from ._store import SWEEP_FORMAT, TRIAL_FORMAT, Store, read_table

if TYPE_CHECKING:
    import distributed


def preset_trial(preset: str, *, seed: np.random.SeedSequence,
                 overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The default trial function: :func:`toolkit.experiments.run` of the experiment ``preset``.

    Parameters
    ----------
    preset : str
        Base preset name.
    seed : numpy.random.SeedSequence
        The trial's seed.
    overrides : dict
        Hyperparameter overrides.

    Returns
    -------
    dict
        The :class:`~toolkit.experiments.RunResult` as its ``result.json`` dict.

    Notes
    -----
    Each trial runs alone (one process runs several only through ``workers``): a
    trial trains its own controller, so trials share no weights for a batched kernel
    (:func:`toolkit.sim.simulate_batch`) to reuse. Measured on ``lorenz-deep``
    (``python benchmarks/bench_sweep.py --split lorenz-deep``, one core): 66-69 % of a
    trial is its training phases, and its control phases advanced as one batch of
    per-trial controllers take about 4x the CPU time of the same phases one by one.
    """
    from toolkit.experiments import get_experiment, run

    return run(get_experiment(preset), seed=seed, overrides=dict(overrides), out=None,
               progress=False).to_json()


@dataclass(frozen=True)
class SweepResult:
    """The outcome of :func:`run_sweep`, or of a sweep read back with :meth:`from_dir`.

    Parameters
    ----------
    out_dir : pathlib.Path
        The sweep's output directory.
    table : list of dict
        One row per finished trial, in trial order; the same as ``results.csv``.
    columns : tuple of str
        ``trial_id, seed_index[, draw], <hyperparameters>, status, <metrics>, seconds, message``.
    counts : dict
        Number of finished trials by status (``ok``, ``diverged``, ``failed``).
    n_trials : int
        Number of trials of the sweep (finished or not).
    ran : int
        Trials run by this call (0 for :meth:`from_dir`).
    skipped : int
        Trials already finished before this call.
    wall_seconds : float
        Wall time of this call (of all runs for :meth:`from_dir`).
    objective : str or None
        The spec's objective metric.
    direction : str
        ``"minimize"`` or ``"maximize"``.
    """

    out_dir: Path
    table: list
    columns: tuple
    counts: Mapping[str, int]
    n_trials: int
    ran: int
    skipped: int
    wall_seconds: float
    objective: str | None = None
    direction: str = "minimize"

    @property
    def table_path(self) -> Path:
        """``OUT/results.csv``."""
        return self.out_dir / "results.csv"

    @property
    def metadata_path(self) -> Path:
        """``OUT/metadata.json``."""
        return self.out_dir / "metadata.json"

    @property
    def trials_dir(self) -> Path:
        """``OUT/trials``, one JSON file per finished trial."""
        return self.out_dir / "trials"

    @property
    def complete(self) -> bool:
        """Whether every trial of the sweep has finished."""
        return len(self.table) == self.n_trials

    def best(self, metric: str | None = None, direction: str | None = None) -> dict | None:
        """The ``ok`` row with the best finite value of ``metric``.

        Parameters
        ----------
        metric : str or None, optional
            A metric column (default: the spec's ``objective``).
        direction : {"minimize", "maximize"} or None, optional
            Default: the spec's ``direction``.

        Returns
        -------
        dict or None
            The row, or None when no ok trial has a finite value.
        """
        metric = metric or self.objective
        if metric is None:
            raise ValueError("no metric given and the sweep has no objective")
        if metric not in self.columns:
            raise ValueError(f"{metric!r} is not a column; columns: {', '.join(self.columns)}")
        sign = -1.0 if (direction or self.direction) == "maximize" else 1.0
        rows = [r for r in self.table if r.get("status") == "ok" and is_finite_number(r.get(metric))]
        return min(rows, key=lambda r: sign * r[metric]) if rows else None

    @classmethod
    def from_dir(cls, out_dir: str | os.PathLike[str]) -> "SweepResult":
        """Read a sweep's ``results.csv`` and ``metadata.json`` back.

        Parameters
        ----------
        out_dir : str or pathlib.Path
            The output directory of a sweep.

        Returns
        -------
        SweepResult
        """
        out_dir = Path(out_dir)
        meta = json.loads((out_dir / "metadata.json").read_text(encoding="utf-8"))
        columns, rows = read_table(out_dir / "results.csv")
        return cls(out_dir, rows, tuple(columns), dict(meta.get("counts", {})), int(meta.get("n_trials", len(rows))),
                   0, len(rows), float(meta.get("wall_seconds", math.nan)), meta.get("objective"),
                   meta.get("direction", "minimize"))


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str], *, workers: int = 1,
              scheduler: str | distributed.Client | None = None, trial: Callable[..., Any] | None = None,
              progress: bool = True, retry_failed: bool = False,
              scheduler_timeout: float = DEFAULT_SCHEDULER_TIMEOUT) -> SweepResult:
    """Run (or resume) a sweep and write its results to ``out_dir``.

    Each trial's outcome is written to ``out_dir/trials/<trial_id>.json`` as soon as it
    ends; trials already there are skipped, so calling this again with the same spec
    and directory resumes an interrupted sweep. A trial that diverges or raises is
    recorded with its status and message and the sweep goes on. At the end
    ``results.csv`` is rebuilt from the trial files and ``metadata.json`` written.

    Parameters
    ----------
    spec : SweepSpec
        The validated sweep.
    out_dir : str or pathlib.Path
        Output directory (created if missing).
    workers : int, optional
        Local processes; ``1`` (default) runs trials in this process. Ignored with
        ``scheduler``.
    scheduler : str or distributed.Client or None, optional
        Address of a running Dask scheduler (or a client): trials then run on that
        cluster, whose workers must be able to import the toolkit and ``trial``.
    trial : callable or None, optional
        ``trial(preset, *, seed, overrides) -> dict`` (a module-level function, so that
        it can be sent to workers). Default: :func:`preset_trial`.
    progress : bool, optional
        Show a tqdm progress bar with ETA on stderr.
    retry_failed : bool, optional
        Also rerun trials recorded as ``"failed"``.
    scheduler_timeout : float, optional
        Seconds to wait for the ``scheduler`` to answer and, if it has no worker, for
        one to join (default :data:`~toolkit.sweep.DEFAULT_SCHEDULER_TIMEOUT`); past it the sweep
        stops with one line.

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        For a bad option, an output directory in use, or an unreachable scheduler --
        before any trial starts.

    Warns
    -----
    CorruptTrialWarning
        For each trial file that does not parse: it is moved to
        ``out_dir/trials/corrupt/`` (and listed under ``corrupt_trials`` in the run's
        entry of ``metadata.json``) before its trial is run again.

    Notes
    -----
    ``metadata.json`` says how each run ended: its ``status`` (and that of the run's
    entry in ``runs``) is ``"running"`` from the start, then ``"complete"``,
    ``"interrupted"`` (Ctrl-C, or SIGTERM under ``desn sweep``) or ``"error"`` (with
    the error's line). A run killed outright (SIGKILL, power loss) cannot write its
    end: it stays ``"running"`` until the next run in the same directory marks it
    ``"killed"``.

    A trial's numbers depend only on its hyperparameters and seed (see
    :class:`Trial`), so serial, multi-process and Dask runs give identical tables. For
    ``method="optuna"`` the *points* proposed depend on how many trials run at once
    (one batch per ``capacity``), so rerun an optuna sweep with the same ``workers``
    to resume it.
    """
    if not isinstance(spec, SweepSpec):
        raise TypeError(f"spec: expected a SweepSpec, got {type(spec).__name__}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ConfigError(f"workers: must be a positive integer, got {workers!r}")
    fn = preset_trial if trial is None else trial
    if not callable(fn):
        raise ConfigError(f"trial: expected a function trial(preset, *, seed, overrides), got {fn!r}")
    scheduler_timeout = check_timeout(scheduler_timeout)

    store = Store(out_dir)
    with store.open():
        previous = store.read_metadata() or {}
        runs = list(previous.get("runs", []))
        if runs and runs[-1].get("status") == "running":
            runs[-1]["status"] = "killed"  # that process ended without writing its end: we hold the lock
        env = environment()
        state = _State(spec, store, progress, retry_failed)
        backend = state.backend = make_backend(fn, int(workers), scheduler, scheduler_timeout)  # closed in `finally`
        run = {
            "started_at": _now(), "finished_at": None, "wall_seconds": None, "status": "running",
            "backend": backend.description, "workers": int(workers) if scheduler is None else None,
            "scheduler": scheduler if isinstance(scheduler, str) or scheduler is None else repr(scheduler),
            "trial_function": f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}",
            "ran": 0, "skipped": 0, "pid": os.getpid(), "host": env.get("host"), "argv": list(sys.argv),
            "corrupt_trials": list(store.moved_aside),
        }
        t0 = time.perf_counter()
        status = "error"
        extra: dict = {}
        try:
            _write_metadata(store, spec, state, runs + [run], env, extra, "running")
            if spec.method == "optuna":
                extra["optuna"] = _run_optuna(state)
            else:
                state.run(spec.trials(), initial=True)
            status = "complete"
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        except BaseException as exc:
            run["error"] = one_line(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            backend.close(wait=status == "complete")
            wall = time.perf_counter() - t0
            state.close_bar()
            run.update(finished_at=_now(), wall_seconds=wall, status=status, ran=state.ran, skipped=state.skipped)
            columns, rows = state.table()
            store.write_table(columns, rows)
            _write_metadata(store, spec, state, runs + [run], env, extra, status)
    return SweepResult(store.root, rows, tuple(columns), _counts(rows), state.n_total, state.ran, state.skipped,
                       wall, spec.objective, spec.direction)


class _State:
    """The trials of one run: their plan, records, progress bar and counters."""

    def __init__(self, spec: SweepSpec, store: Store, progress: bool, retry_failed: bool):
        self.spec, self.store = spec, store
        self.backend: Any = None  # run_sweep sets it (make_backend)
        self.progress, self.retry_failed = progress, retry_failed
        self.finished = store.finished()
        self.plan: list[Trial] = []
        self.records: dict[str, dict] = {}
        self.ran = self.skipped = 0
        self.n_total = spec.n_trials
        self.bar: Any = None  # a tqdm bar, opened by _open_bar
        self.tally = {"ok": 0, "diverged": 0, "failed": 0}

    def _is_done(self, trial: Trial) -> bool:
        record = self.finished.get(trial.trial_id)
        return record is not None and not (self.retry_failed and record.get("status") == "failed")

    def run(self, trials: Iterable[Trial], *, initial: bool = False) -> None:
        """Run the trials not yet finished; record each as it ends."""
        trials = list(trials)
        self.plan.extend(trials)
        todo = []
        for t in trials:
            if self._is_done(t):
                self.records[t.trial_id] = self.finished[t.trial_id]
                self.skipped += 1
                self._count(self.finished[t.trial_id]["status"])
            else:
                todo.append(t)
        self._open_bar(len(trials) - len(todo) if initial else 0)
        if not initial:
            self.bar.update(len(trials) - len(todo))
        by_id = {t.trial_id: t for t in todo}
        payloads = [{"trial_id": t.trial_id, "preset": t.preset, "overrides": t.overrides,
                     "entropy": t.entropy, "spawn_key": list(t.spawn_key)} for t in todo]
        for outcome in self.backend.run(payloads):
            trial = by_id[outcome["trial_id"]]
            record = _record(trial, outcome)
            self.store.write_trial(record)
            self.records[trial.trial_id] = record
            self.ran += 1
            self._count(record["status"])
            self.bar.update(1)

    def _count(self, status: str) -> None:
        self.tally[status] = self.tally.get(status, 0) + 1
        self._postfix()

    def _postfix(self) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(" ".join(f"{k}={v}" for k, v in self.tally.items()), refresh=False)

    def _open_bar(self, initial: int) -> None:
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.n_total, initial=initial, desc=self.spec.name, unit="trial",
                            disable=not self.progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
            self._postfix()

    def close_bar(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def table(self) -> tuple[list[str], list[dict]]:
        """The columns and rows of ``results.csv``: finished trials of the plan, in order."""
        spec = self.spec
        metrics = spec.metric_objects
        columns = ["trial_id", "seed_index"] + (["draw"] if spec.method != "grid" else [])
        columns += [*spec.parameters, "status", *spec.metrics, "seconds", "message"]
        rows = []
        seen = set()
        for trial in self.plan:
            record = self.records.get(trial.trial_id)
            if record is None or trial.trial_id in seen:
                continue
            seen.add(trial.trial_id)
            row = {"trial_id": trial.trial_id, "seed_index": trial.seed_index}
            if spec.method != "grid":
                row["draw"] = trial.draw
            row.update(trial.params)
            row["status"] = record.get("status")
            result = record.get("result")
            for m in metrics:
                row[m.text] = m.read(result)
            row["seconds"] = record.get("seconds")
            row["message"] = record.get("message", "")
            rows.append(row)
        return columns, rows


def _record(trial: Trial, outcome: Mapping[str, Any]) -> dict:
    """The JSON document of a finished trial."""
    return {
        "format": TRIAL_FORMAT,
        "trial_id": trial.trial_id,
        "preset": trial.preset,
        "params": dict(trial.params),
        "overrides": dict(trial.overrides),
        "seed_index": trial.seed_index,
        "draw": trial.draw,
        "seed": {"entropy": trial.entropy, "spawn_key": list(trial.spawn_key)},
        "status": outcome["status"],
        "message": outcome["message"],
        "seconds": outcome["seconds"],
        "started_at": outcome["started_at"],
        "finished_at": outcome["finished_at"],
        "host": outcome["host"],
        "pid": outcome["pid"],
        "result": outcome["result"],
        "traceback": outcome["traceback"],
    }


def _counts(rows: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    out = {"ok": 0, "diverged": 0, "failed": 0}
    for row in rows:
        out[row["status"]] = out.get(row["status"], 0) + 1
    return out


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _write_metadata(store: Store, spec: SweepSpec, state: _State, runs: list[dict[str, Any]],
                    env: Mapping[str, Any], extra: Mapping[str, Any], status: str) -> None:
    columns, rows = state.table()
    result = SweepResult(store.root, rows, tuple(columns), _counts(rows), state.n_total, 0, 0, 0.0,
                         spec.objective, spec.direction)
    store.write_metadata({
        "format": SWEEP_FORMAT,
        "name": spec.name,
        "description": spec.description,
        "status": status,
        "preset": spec.preset,
        "method": spec.method,
        "n_trials": state.n_total,
        "n_finished": len(rows),
        "counts": result.counts,
        "objective": spec.objective,
        "direction": spec.direction,
        "best": result.best() if spec.objective else None,
        "columns": columns,
        "wall_seconds": sum(r["wall_seconds"] or 0.0 for r in runs),
        "runs": runs,
        "spec": spec.to_dict(),
        "toml": spec.source,
        "environment": env,
        **extra,
    })


# ----------------------------------------------------------------------------- optuna


def _run_optuna(state: _State) -> dict:
    """Ask/tell loop: batches of ``capacity`` points, told in the order they were asked."""
    import optuna

    spec = state.spec
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler_seed = int(np.random.SeedSequence(spec.entropy).generate_state(1)[0])
    study = optuna.create_study(direction=spec.direction, sampler=optuna.samplers.TPESampler(seed=sampler_seed))
    objective = next(m for m in spec.metric_objects if m.text == spec.objective)
    state._open_bar(0)
    points: dict[int, dict] = {}  # optuna trial number (= draw) -> hyperparameters
    draw = 0
    count, seeds = cast(int, spec.count), cast("Sequence[int]", spec.seeds)  # validated: int, tuple
    while draw < count:
        batch: list[tuple[Any, list[Trial]]] = []
        for _ in range(min(state.backend.capacity, count - draw)):
            asked = study.ask()
            params = {name: _suggest(asked, name, dist) for name, dist in spec.random.items()}
            points[asked.number] = {k: [*v] if isinstance(v, tuple) else v for k, v in params.items()}
            trials = [make_trial(len(state.plan) + len(batch) * len(seeds) + i, spec.preset, spec.fixed,
                                 params, s, spec.entropy, draw + len(batch)) for i, s in enumerate(seeds)]
            batch.append((asked, trials))
        state.run([t for _, trials in batch for t in trials])
        for asked, trials in batch:
            values = [objective.read(state.records[t.trial_id].get("result")) for t in trials
                      if state.records[t.trial_id].get("status") == "ok"]
            values = [v for v in values if is_finite_number(v)]
            if values:
                study.tell(asked, float(np.mean(values)))
            else:
                study.tell(asked, state=optuna.trial.TrialState.FAIL)
        draw += len(batch)
    out = {"sampler": "TPESampler", "sampler_seed": sampler_seed, "batch": state.backend.capacity,
           "best_draw": None, "best_value": None, "best_params": None}
    try:
        best = study.best_trial
    except ValueError:  # no completed trial
        return out
    out.update(best_draw=best.number, best_value=best.value, best_params=points[best.number])
    return out


def _suggest(asked: Any, name: str, dist: Uniform | Choice) -> Any:
    if isinstance(dist, Uniform):
        if dist.integer:
            return asked.suggest_int(name, int(dist.low), int(dist.high), log=dist.log)
        return asked.suggest_float(name, dist.low, dist.high, log=dist.log)
    assert isinstance(dist, Choice)
    labels = {(json.dumps(list(v)) if isinstance(v, tuple) else v): v for v in dist.values}
    return labels[asked.suggest_categorical(name, list(labels))]
