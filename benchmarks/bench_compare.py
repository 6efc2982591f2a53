"""Wall time of ``desn compare``'s reservoir rows with their starts batched and one by one.

    python benchmarks/bench_compare.py [--experiment lorenz-uss] [--starts 5] [--repeats 2] [--full]

In one run, on one core (one BLAS thread), interleaved (batched, one by one, one by
one, batched, ...) so that a slow spell of the machine hits both:

1. the closed-loop part alone: :func:`toolkit.compare.runs_from` of the trained dESN
   (the experiment's ``learned_from`` design, seed 0) from 2, 4 and ``--starts`` starts
   of seed 0, in one batch against ``ONE_BY_ONE`` (where ``Batching.min_size`` comes
   from);
2. the library call of ``desn compare EXPERIMENT --seeds 0 --starts N`` restricted to
   the rows batching changes: the reservoir rows (``desn``, ``desn-all``,
   ``desn-layer1``) nominally and in every robustness study (their own trainings
   included, identical in both). ``--full`` runs every controller instead (the whole
   command: about 16 minutes per repeat here).

Prints the wall and CPU seconds of each, their ratio, the load average before and
after, and the largest relative difference of the rows' numbers between the two.
Prints, never asserts.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_limits

from toolkit.compare import ONE_BY_ONE, STUDIES, Batching, attractor_starts, compare, runs_from
from toolkit.experiments import get_experiment, prepare

RESERVOIR_ROWS = ("desn", "desn-all", "desn-layer1")
KEYS = ("final_error", "final_error_max", "mean_error", "mean_error_max", "control_rms", "control_max")


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _rows(result) -> list:
    rows = [r.to_json() for r in result.rows] + list(result.robustness)
    return [{k: r.get(k) for k in ("controller", "study", "setting", "starts", "successes", *KEYS)} for r in rows]


def _largest_difference(a: list, b: list) -> float:
    worst = 0.0
    for ra, rb in zip(a, b):
        for k in KEYS:
            x, y = ra.get(k), rb.get(k)
            if x is None or y is None:
                assert x is None and y is None, (ra, rb)
                continue
            worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-300))
        assert ra["successes"] == rb["successes"], (ra, rb)
    return worst


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--experiment", default="lorenz-uss")
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=2, help="pairs of runs of the compare call")
    ap.add_argument("--full", action="store_true", help="every controller (the whole desn compare command)")
    args = ap.parse_args(argv)
    exp = get_experiment(args.experiment)
    task = exp.compare
    print(f"{args.experiment}, seed 0, {args.starts} starts of {task.duration:g} time units; {os.cpu_count()} CPUs; "
          f"Python {platform.python_version()} on {platform.machine()}; load average {_load()}")
    ways = {"batched": Batching(), "one by one": ONE_BY_ONE}
    with threadpool_limits(limits=1):
        # 1. the closed loop alone
        learned = get_experiment(task.learned_from or exp.name)
        config, plant, ref, ctrl, noise = prepare(learned, seed=0)
        plant, ref = exp.build_plant(), exp.build_reference(exp.build_plant())
        ctrl.fit(plant, ref, seed=noise, record_every=config.protocol.record_every)
        starts = attractor_starts(plant, args.starts, seed=0, transient=task.transient, span=task.span)
        seeds = [np.random.SeedSequence([0, i, 0]) for i in range(len(starts))]
        for b in ways.values():  # compile both kernels
            runs_from(ctrl, plant, ref, starts, duration=10 * plant.h, record_every=1, seeds=seeds, batching=b)
        for n in sorted({2, 4, len(starts)}):  # the crossover (Batching.min_size) and the default
            loop: dict = {k: [] for k in ways}
            for rep in range(3):
                for name in (ways if rep % 2 == 0 else reversed(list(ways))):
                    batching = ways[name] if name == "one by one" else Batching(min_size=1)
                    _, wall, cpu = _timed(lambda: runs_from(ctrl, plant, ref, starts[:n], duration=task.duration,
                                                            record_every=task.record_every, seeds=seeds[:n],
                                                            batching=batching))
                    loop[name].append(cpu)
            best = {k: min(v) for k, v in loop.items()}
            print(f"closed loop alone (runs_from, {n} starts x {round(task.duration / plant.h)} steps): "
                  f"batched {best['batched']:.2f} CPU-s, one by one {best['one by one']:.2f} CPU-s (best of 3): "
                  f"x{best['one by one'] / best['batched']:.2f}", flush=True)

        # 2. the compare call
        controllers = None if args.full else list(RESERVOIR_ROWS)
        robust = None if args.full else ["desn-layer1", "desn"]
        what = "every controller" if args.full else f"rows {', '.join(RESERVOIR_ROWS)} (studies: desn-layer1, desn)"
        walls: dict = {k: [] for k in ways}
        cpus: dict = {k: [] for k in ways}
        tables: dict = {}
        for rep in range(args.repeats):
            for name in (ways if rep % 2 == 0 else reversed(list(ways))):
                result, wall, cpu = _timed(lambda: compare(exp, controllers=controllers, seeds=[0],
                                                           n_starts=args.starts, studies=STUDIES,
                                                           robust_controllers=robust, batching=ways[name]))
                walls[name].append(wall)
                cpus[name].append(cpu)
                tables[name] = _rows(result)
                print(f"  repeat {rep + 1}, {name:>10}: {wall:7.1f} s wall, {cpu:7.1f} CPU-s", flush=True)
    mb, mo = min(walls["batched"]), min(walls["one by one"])  # best of: the first run loads kernels
    cb, co = min(cpus["batched"]), min(cpus["one by one"])
    print(f"compare {args.experiment} --seeds 0 --starts {args.starts}, {what}, all studies: "
          f"batched {mb:.1f} s wall ({cb:.1f} CPU-s), one by one {mo:.1f} s wall ({co:.1f} CPU-s), "
          f"best of {args.repeats}: x{mo / mb:.2f} wall, x{co / cb:.2f} CPU; saved {mo - mb:.1f} s")
    print(f"largest relative difference of the rows' numbers, batched against one by one: "
          f"{_largest_difference(tables['batched'], tables['one by one']):.1e}")
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
