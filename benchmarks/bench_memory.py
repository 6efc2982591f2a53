"""Peak memory of training: streamed ridge keeps it flat in the training length.

Run: ``python benchmarks/bench_memory.py``. Each configuration runs in a fresh
subprocess that imports the toolkit, warms the compiled kernel, then trains one
200-node layer on Lorenz for ``T_train`` time units; the figure is the growth of the
peak resident set (``ru_maxrss``) during training, and the ratio between the two
lengths (1.0 = flat). A 10x longer run holds 10x more samples (225,000 vs 24,000 of
200 features: 360 MB vs 38 MB if stored).
"""

from __future__ import annotations

import json
import subprocess
import sys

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


def main():
    rows = [measure(T) for T in (25.0, 250.0)]
    for r in rows:
        print(f"T_train = {r['T_train']:>5.0f}: peak RSS {r['after_kb'] / 1024:7.1f} MB "
              f"(+{(r['after_kb'] - r['before_kb']) / 1024:5.1f} MB during training)")
    growth = [max(r["after_kb"] - r["before_kb"], 1) for r in rows]
    print(f"peak RSS ratio 250 / 25: {rows[1]['after_kb'] / rows[0]['after_kb']:.3f}; "
          f"training growth ratio: {growth[1] / growth[0]:.2f} (samples ratio 10)")


if __name__ == "__main__":
    main()
