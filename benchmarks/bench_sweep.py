"""Throughput of the sweep engine: a 40-trial sweep on 1 and on 2 local workers.

    python benchmarks/bench_sweep.py [--trials 40] [--seconds 0.25] [--repeats 3]
    python benchmarks/bench_sweep.py --preset lorenz-deep [--set T_train=10 ...] [--repeats 1]
    python benchmarks/bench_sweep.py --sleep | --dask
    python benchmarks/bench_sweep.py --split lorenz-deep [--trials 6] [--set ...]

Default trials are a CPU-bound pure-Python stand-in of ``--seconds`` each; ``--preset``
runs real trials instead (``desn sweep``'s default trial function, one seed per trial),
the sweep a user runs. Each repeat runs the sweep on 1 worker (in this process) and on
2 worker processes, interleaved so that a slow spell of the machine hits both; the
ratio of their wall times is printed per repeat and as the median (target >= 1.8x on a
2-core machine). Start-up of the worker processes is inside the 2-worker time.

The reference, measured in the same run: two bare processes running the stand-in's
loop side by side against one after the other -- what the cores themselves give
(shared caches, frequency, a virtual machine's neighbours). ``--sleep`` makes the
trials sleep instead of compute: the engine's own overhead without any CPU contention.
``--dask`` adds a run on a 2-process Dask ``LocalCluster``.

``--split PRESET`` asks whether a sweep of real trials is worth batching: it runs a
serial sweep of ``--trials`` seeds of the preset (one worker, one BLAS thread) and
prints where a trial's time goes (from each trial's ``result.json``: the layers'
training phases -- exploration through the single-run kernel with the training layer,
and the ridge fit -- against the rest: the free run, the control phases, the
uncontrolled reference run, scoring), then, in the same run, the trials per CPU second
of those trials' control phases advanced as one batch (each trial its own trained
controller, of the same sizes) against one by one -- the most batching them could
give. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from toolkit.sweep import Registry, SweepSpec, preset_trial, run_sweep

REGISTRY = Registry(presets=("busy",), hyperparameters={"work": int, "x": float, "sleep": float},
                    metrics=("value", "cpu_seconds"), layer_metrics=())


def _spin(work: int, v: float) -> float:
    for _ in range(work):
        v = (v * 1.000001 + 0.5) % 7.0
    return v


def busy_trial(preset, *, seed, overrides):
    """CPU-bound stand-in: ``work`` iterations of a pure-Python recurrence."""
    cpu = time.process_time()
    rng = np.random.default_rng(seed)
    v = float(rng.random()) + overrides["x"]
    if overrides.get("sleep", 0.0) > 0:  # --sleep: the engine's own overhead, without CPU contention
        time.sleep(overrides["sleep"])
    v = _spin(overrides["work"], v)
    return {"status": "ok", "value": v, "cpu_seconds": time.process_time() - cpu}


def calibrate(seconds: float) -> int:
    """Iterations of :func:`busy_trial` that take about ``seconds`` here."""
    work = 200_000
    while True:
        t0 = time.perf_counter()
        busy_trial("busy", seed=np.random.SeedSequence(0), overrides={"work": work, "x": 0.0})
        elapsed = time.perf_counter() - t0
        if elapsed > 0.05:
            return int(work * seconds / elapsed)
        work *= 4


def hardware_scaling(work: int) -> float:
    """Wall time of two runs of the loop one after the other over two side by side."""
    t0 = time.perf_counter()
    _spin(work, 0.1)
    _spin(work, 0.2)
    serial = time.perf_counter() - t0
    ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
    procs = [ctx.Process(target=_spin, args=(work, 0.1 * (i + 1))) for i in range(2)]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    return serial / (time.perf_counter() - t0)


def _numbers(result) -> list:
    """The table without timings: what must not depend on how the sweep ran."""
    return [{k: v for k, v in row.items() if k not in ("seconds", "cpu_seconds")} for row in result.table]


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not available
        return "n/a"


def _spec(args):
    if args.preset:
        from toolkit.experiments import get_experiment

        overrides = get_experiment(args.preset).parse(args.set)
        fixed = {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}
        spec = SweepSpec.from_dict({"sweep": {
            "name": "bench", "preset": args.preset, "seeds": args.trials, "entropy": 0,
            "metrics": ["control_error@-1"], "fixed": fixed,
        }})
        return spec, preset_trial, f"{args.preset} trials" + (f" with {' '.join(args.set)}" if args.set else "")
    work = 0 if args.sleep else calibrate(args.seconds)
    fixed = {"work": work, "sleep": args.seconds if args.sleep else 0.0}
    spec = SweepSpec.from_dict({"sweep": {
        "name": "bench", "preset": "busy", "seeds": 2, "entropy": 0, "metrics": ["value", "cpu_seconds"],
        "fixed": fixed, "grid": {"x": [float(i) for i in range(args.trials // 2)]},
    }}, registry=REGISTRY)
    what = "sleeping" if args.sleep else f"CPU-bound, {work} iterations"
    return spec, busy_trial, f"trials of ~{args.seconds} s ({what})"


def split(preset: str, trials: int, sets: list) -> None:
    """``--split``: a serial sweep's time split and its control phases batched against one by one."""
    import json
    from copy import deepcopy

    from threadpoolctl import threadpool_limits

    from toolkit.experiments import fit_controller, get_experiment
    from toolkit.sim import simulate

    exp = get_experiment(preset)
    fixed = {k: list(v) if isinstance(v, tuple) else v for k, v in exp.parse(sets).items()}
    spec = SweepSpec.from_dict({"sweep": {"name": "split", "preset": preset, "seeds": trials, "entropy": 0,
                                          "metrics": ["control_error@-1"], "fixed": fixed}})
    print(f"{trials} {preset} trials (one seed each), serial; load average {_load()}")
    preset_trial(preset, seed=np.random.SeedSequence(99), overrides=spec.fixed)  # compile, as a user's earlier run
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = run_sweep(spec, Path(tmp) / "s", workers=1, progress=False)
        wall = time.perf_counter() - t0
        docs = [json.loads(p.read_text()) for p in sorted((Path(tmp) / "s" / "trials").glob("*.json"))]
    runs = [d["result"] for d in docs if d.get("result")]
    total = sum(r["wall_seconds"] for r in runs)
    train = sum(lay["train_seconds"] or 0.0 for r in runs for lay in r["layers"])
    print(f"sweep of {spec.n_trials} trials: {wall:.1f} s wall ({result.counts}); inside the trials {total:.1f} s: "
          f"training phases {train:.1f} s ({train / total:.0%}), the rest {total - train:.1f} s "
          f"({1 - train / total:.0%}: free run, control phases, uncontrolled run, scoring)")
    # the control phases of B trials, each its own controller: one batch against one by one
    B = min(trials, 8)
    fitted = [fit_controller(exp, seed=np.random.SeedSequence(0, spawn_key=(i,)), overrides=spec.fixed)
              for i in range(B)]
    plant, ref = fitted[0][1], fitted[0][2]
    ctrls = [c for c, _, _ in fitted]
    states = [c.history_.final_state for c in ctrls]
    dur = exp.with_overrides(spec.fixed).protocol.control_time
    with threadpool_limits(limits=1):
        simulate(plant, ctrls, ref, duration=10 * plant.h, state=deepcopy(states))  # compile
        t0 = time.process_time()
        simulate(plant, ctrls, ref, duration=dur, state=deepcopy(states), record_every=10)
        batched = time.process_time() - t0
        t0 = time.process_time()
        for c, st in zip(ctrls, deepcopy(states)):
            simulate(plant, c, ref, duration=dur, state=st, record_every=10)
        single = time.process_time() - t0
    print(f"their control phases ({B} trials x {dur:g} time units, each its own controller): batched "
          f"{batched:.2f} CPU-s, one by one {single:.2f} CPU-s: x{single / batched:.2f} "
          f"(> 1: batching would help; the rest is at most {1 - train / total:.0%} of a trial)")
    print(f"load average after: {_load()}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seconds", type=float, default=0.25, help="CPU time of one stand-in trial")
    parser.add_argument("--repeats", type=int, default=None, help="default: 3 (stand-in), 1 (--preset)")
    parser.add_argument("--preset", help="run real trials of this preset, one seed each")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="with --preset: overrides fixed for every trial")
    parser.add_argument("--dask", action="store_true", help="also run on a 2-process Dask LocalCluster")
    parser.add_argument("--sleep", action="store_true",
                        help="trials sleep instead of computing: measures the engine, not the CPUs")
    parser.add_argument("--split", metavar="PRESET",
                        help="where a PRESET trial's time goes, and its control phases batched vs one by one")
    args = parser.parse_args(argv)
    if args.split:
        return split(args.split, args.trials if args.trials != 40 else 6, args.set)
    repeats = args.repeats or (1 if args.preset else 3)

    spec, trial, what = _spec(args)
    print(f"{spec.n_trials} {what}; {os.cpu_count()} CPUs; Python {platform.python_version()} on "
          f"{platform.machine()}; load average {_load()}")
    if args.preset:  # load the compiled kernel here first, as a user's earlier run would have
        preset_trial(args.preset, seed=np.random.SeedSequence(99), overrides=spec.fixed)

    hw_work = 0 if args.sleep else calibrate(1.0)
    ratios, hw, tables = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(repeats):
            walls = {}
            for workers in ((1, 2) if rep % 2 == 0 else (2, 1)):
                t0 = time.perf_counter()
                result = run_sweep(spec, Path(tmp) / f"r{rep}w{workers}", workers=workers, trial=trial,
                                   progress=False)
                walls[workers] = time.perf_counter() - t0
                tables.append(_numbers(result))
                bad = [row for row in result.table if row["status"] != "ok"]
                if bad:
                    print(f"  {len(bad)} trials not ok, e.g. {bad[0]['status']}: {bad[0]['message']}")
            ratios.append(walls[1] / walls[2])
            line = (f"repeat {rep + 1}: 1 worker {walls[1]:6.2f} s, 2 workers {walls[2]:6.2f} s "
                    f"({spec.n_trials / walls[2]:.2f} trials/s): x{ratios[-1]:.2f}")
            if not args.sleep:
                hw.append(hardware_scaling(hw_work))
                line += f"   two bare processes: x{hw[-1]:.2f}"
            print(line)
        if args.dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
                t0 = time.perf_counter()
                result = run_sweep(spec, Path(tmp) / "dask", scheduler=cluster.scheduler_address,
                                   trial=trial, progress=False)
                wall = time.perf_counter() - t0
            tables.append(_numbers(result))
            print(f"dask, 2 processes: {wall:6.2f} s ({spec.n_trials / wall:.2f} trials/s, cluster start-up excluded)")

    print(f"load average after: {_load()} (other processes on the cores lower the ratio)")
    print(f"throughput ratio 2 workers / 1 worker, median of {repeats}: {statistics.median(ratios):.2f}x "
          f"(target >= 1.8x; each: {', '.join(f'{r:.2f}' for r in ratios)})")
    if hw:
        print(f"reference, two bare processes / one: median {statistics.median(hw):.2f}x; "
              f"engine efficiency {statistics.median(ratios) / statistics.median(hw):.0%}")
    print(f"identical tables: {all(t == tables[0] for t in tables)}")


if __name__ == "__main__":
    main()
