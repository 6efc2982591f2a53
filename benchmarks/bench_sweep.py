"""Throughput of the sweep engine: 40 CPU-bound trials of ~0.25 s on 1 and on 2 workers.

    python benchmarks/bench_sweep.py [--trials 40] [--seconds 0.25] [--dask] [--sleep]

Prints the wall time and throughput of each run and the ratio 2-worker / 1-worker
(target >= 1.8x on a 2-core machine), the cores the trials actually obtained (CPU time
of the trials over wall time: below 2 when other processes share the cores), and
checks that both runs give the same table.
``--dask`` adds a run on a 2-process Dask ``LocalCluster``. Prints, never asserts.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from toolkit.sweep import Registry, SweepSpec, run_sweep

REGISTRY = Registry(presets=("busy",), hyperparameters={"work": int, "x": float, "sleep": float},
                    metrics=("value", "cpu_seconds"), layer_metrics=())


def busy_trial(preset, *, seed, overrides):
    """CPU-bound stand-in: ``work`` iterations of a pure-Python recurrence."""
    cpu = time.process_time()
    rng = np.random.default_rng(seed)
    v = float(rng.random()) + overrides["x"]
    if overrides.get("sleep", 0.0) > 0:  # --sleep: the engine's own overhead, without CPU contention
        time.sleep(overrides["sleep"])
    for _ in range(overrides["work"]):
        v = (v * 1.000001 + 0.5) % 7.0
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


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not available
        return "n/a"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seconds", type=float, default=0.25, help="CPU time of one trial")
    parser.add_argument("--dask", action="store_true", help="also run on a 2-process Dask LocalCluster")
    parser.add_argument("--sleep", action="store_true",
                        help="trials sleep instead of computing: measures the engine, not the CPUs")
    args = parser.parse_args(argv)

    work = 0 if args.sleep else calibrate(args.seconds)
    fixed = {"work": work, "sleep": args.seconds if args.sleep else 0.0}
    spec = SweepSpec.from_dict({"sweep": {
        "name": "bench", "preset": "busy", "seeds": 2, "entropy": 0, "metrics": ["value", "cpu_seconds"],
        "fixed": fixed, "grid": {"x": [float(i) for i in range(args.trials // 2)]},
    }}, registry=REGISTRY)
    what = "sleeping" if args.sleep else f"CPU-bound, {work} iterations"
    print(f"{spec.n_trials} trials of ~{args.seconds} s ({what}); {os.cpu_count()} CPUs; "
          f"Python {platform.python_version()} on {platform.machine()}; load average {_load()}")

    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            result = run_sweep(spec, Path(tmp) / f"w{workers}", workers=workers, trial=busy_trial, progress=False)
            runs[f"{workers} worker{'s' if workers > 1 else ''}"] = (time.perf_counter() - t0, result)
        if args.dask:
            from distributed import LocalCluster

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
                t0 = time.perf_counter()
                result = run_sweep(spec, Path(tmp) / "dask", scheduler=cluster.scheduler_address,
                                   trial=busy_trial, progress=False)
                runs["dask 2 procs"] = (time.perf_counter() - t0, result)

    base = None
    for label, (wall, result) in runs.items():
        rate = len(result.table) / wall
        base = base or rate
        cores = sum(row["cpu_seconds"] for row in result.table) / wall
        print(f"{label:>13}: {wall:6.2f} s  {rate:6.2f} trials/s  x{rate / base:.2f}  "
              f"(trial CPU time / wall time = {cores:.2f} cores)")
    timing = ("seconds", "cpu_seconds")
    tables = [[{k: v for k, v in row.items() if k not in timing} for row in r.table] for _, r in runs.values()]
    print(f"load average after: {_load()} (other processes on the cores lower the ratio)")
    ratio = runs["1 worker"][0] / runs["2 workers"][0]
    print(f"throughput ratio 2 workers / 1 worker: {ratio:.2f}x (target >= 1.8x)")
    print(f"identical tables: {all(t == tables[0] for t in tables)}")


if __name__ == "__main__":
    main()
