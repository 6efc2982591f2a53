"""Peak memory of training (flat in its length) and of batched trials (per trial).

Run: ``python benchmarks/bench_memory.py`` (``--batch-only`` skips the training part).

Batched trials (``simulate_batch``): B runs of ``lorenz-deep``'s 4-layer control loop
and of ``mg-uss``'s loop, from the trained controller's final state (x perturbed,
each trial its own noise seed), for B = 1, 2, 4, 5, 8, 64: the memory per trial (the peak of
NumPy's allocations during the call, ``tracemalloc``, over B: records, per-chunk
reference and noise arrays, states; the kernel's own buffers are allocated once per
call and listed from their sizes) and trials per CPU second (one core, one BLAS
thread) against B = 1 and against the same trials one by one through the single-run
kernel (the crossover sets ``toolkit.compare.Batching.min_size``), all in this run.

Training: Each configuration runs in a fresh
subprocess that imports the toolkit, warms the compiled kernel, then trains one
200-node layer on Lorenz for ``T_train`` time units; the figure is the growth of the
peak resident set (``ru_maxrss``) during training, and the ratio between the two
lengths (1.0 = flat). A 10x longer run holds 10x more samples (225,000 vs 24,000 of
200 features: 360 MB vs 38 MB if stored).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tracemalloc
from copy import deepcopy
from dataclasses import replace

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

CHILD = r"""
import json, resource, sys
from toolkit.plants import Lorenz63
from toolkit.rc import ESNController, ReservoirSpec
T = float(sys.argv[1])
plant = Lorenz63()
spec = ReservoirSpec(N=200, rho=0.9, k=20, sigma=0.05, b_max=1.0, c=0.01)
ESNController(spec, T_init=1.0, T_train=2.0, seed=0).fit(plant)        # warm-up: compile, allocate
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
ctrl = ESNController(spec, T_init=1.0, T_train=T, seed=0).fit(plant, record_every=100)
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"T_train": T, "before_kb": before, "after_kb": after,
                  "inversion_error": ctrl.inversion_error_}))
"""


def measure(T: float) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(T)], capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def batch_rows(name, steps, overrides=None):
    """Per-trial memory and trials per CPU second of one preset's loop for B = 1 to 64."""
    from threadpoolctl import threadpool_limits

    from toolkit.experiments import get_experiment, prepare
    from toolkit.sim import TANH_FAST, TANH_LIBM, simulate, simulate_batch

    config, plant, ref, ctrl, noise = prepare(get_experiment(name), seed=0, overrides=overrides or {})
    ctrl.fit(plant, ref, seed=noise, record_every=config.protocol.record_every)
    start = ctrl.history_.final_state
    dur = steps * plant.h
    rows = []
    for B in (1, 2, 4, 5, 8, 64):  # 5: desn compare's default starts
        states = []
        for b in range(B):
            ss = np.random.SeedSequence(100 + b).spawn(2)
            x = start.x * (1 + 1e-3 * b / max(B, 1))
            states.append(replace(start.copy(), x=x, rng_y=np.random.default_rng(ss[0]),
                                  rng_x=np.random.default_rng(ss[1])))
        simulate_batch(plant, ctrl, ref, duration=10 * plant.h, states=deepcopy(states))  # compile
        tracemalloc.start()
        simulate_batch(plant, ctrl, ref, duration=dur, states=deepcopy(states), record_every=10)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        with threadpool_limits(limits=1):
            best = np.inf
            for _ in range(3 if B >= 64 else 5):  # best of: the machine is shared
                tic = time.process_time()
                out = simulate_batch(plant, ctrl, ref, duration=dur, states=deepcopy(states), record_every=10)
                best = min(best, time.process_time() - tic)
        ok = sum(t.status == "ok" for t in out)
        sizes = [lay.W.shape[0] for lay in ctrl.compiled_layers()]
        nx, m, l, NU = plant.n_states, plant.n_outputs, plant.n_inputs, sum(sizes)
        # run_batch's buffers per trial: RK4 stages and delayed states of x (8 nx), of
        # u (5 NU), v, y, the layer outputs, the product's pre-activation and input
        kernel_bytes = 8 * (8 * nx + 5 * NU + l + m + len(sizes) * l + 2 * max(sizes) + 2 * m)
        rows.append(dict(B=B, per_trial=peak / B, kernel=kernel_bytes, trials_per_s=B / best, ok=ok))
    prior = {}  # the batch kernel before one gemm per layer (B = 5, 64; the last row's starts)
    from toolkit.sim import _batch

    with threadpool_limits(limits=1):
        for B in (5, 64):
            sts = states[:B]
            _batch.GEMM = False
            try:
                simulate_batch(plant, ctrl, ref, duration=10 * plant.h, states=deepcopy(sts))
                best = np.inf
                for _ in range(3 if B >= 64 else 5):
                    tic = time.process_time()
                    simulate_batch(plant, ctrl, ref, duration=dur, states=deepcopy(sts), record_every=10)
                    best = min(best, time.process_time() - tic)
                prior[B] = B / best
            finally:
                _batch.GEMM = True
    one_by_one = {}
    with threadpool_limits(limits=1):  # the same 8 trials one by one through the single-run kernel
        for tanh in (TANH_FAST, TANH_LIBM):  # this kernel, and the kernel before (the reference)
            simulate(plant, ctrl, ref, duration=10 * plant.h, state=deepcopy(states[0]), tanh=tanh)
            best = np.inf
            for _ in range(3):
                sts = deepcopy(states[:8])
                tic = time.process_time()
                for st in sts:
                    simulate(plant, ctrl, ref, duration=dur, state=st, record_every=10, tanh=tanh)
                best = min(best, time.process_time() - tic)
            one_by_one[tanh.name] = 8 / best
    single, before = one_by_one["fast"], one_by_one["libm"]
    base = rows[0]["trials_per_s"]
    print(f"{name}: {steps} steps per trial, {len(ctrl.compiled_layers())} layer(s), load {os.getloadavg()[0]:.2f}; "
          f"one by one through simulate: {single:.2f} trials per CPU second "
          f"(the kernel before, TANH_LIBM: {before:.2f})")
    for r in rows:
        print(f"  B = {r['B']:>2}: {r['per_trial'] / 1024:7.1f} KiB per trial (NumPy peak / B; + {r['kernel']} B "
              f"of kernel buffers), {r['trials_per_s']:8.2f} trials per CPU second = "
              f"{r['trials_per_s'] / base:5.2f}x B = 1, {r['trials_per_s'] / single:5.2f}x one by one, "
              f"{r['trials_per_s'] / before:5.2f}x the kernel before ({r['ok']}/{r['B']} ok)")
    for B, rate in prior.items():
        now = next(r["trials_per_s"] for r in rows if r["B"] == B)
        print(f"  B = {B:>2}, the batch kernel before (gemm of [W | W_in] + readout product per layer): "
              f"{rate:8.2f} trials per CPU second; one gemm per layer: {now / rate:5.2f}x that")
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch-only", action="store_true", help="skip the training-memory part")
    args = ap.parse_args(argv)
    batch_rows("lorenz-deep", 2000)
    batch_rows("mg-uss", 2000, {"T_train": 300.0})
    if args.batch_only:
        return
    rows = [measure(T) for T in (25.0, 250.0)]
    for r in rows:
        print(f"T_train = {r['T_train']:>5.0f}: peak RSS {r['after_kb'] / 1024:7.1f} MB "
              f"(+{(r['after_kb'] - r['before_kb']) / 1024:5.1f} MB during training)")
    growth = [max(r["after_kb"] - r["before_kb"], 1) for r in rows]
    print(f"peak RSS ratio 250 / 25: {rows[1]['after_kb'] / rows[0]['after_kb']:.3f}; "
          f"training growth ratio: {growth[1] / growth[0]:.2f} (samples ratio 10)")


if __name__ == "__main__":
    main()
