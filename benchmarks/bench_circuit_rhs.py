"""What a cheaper circuit step would buy the board emulator (measurements, not the default).

Run: ``python benchmarks/bench_circuit_rhs.py [--ticks 100000]`` (about 30 s).

The board emulator's floor is the circuit: ten RK4 steps of 0.1 us per 1 us tick, each
stage one chain of dependent operations (an exponential and three divisions by
component values) -- ``bench_circuit.py`` measures it as "circuit alone". This script
times the same kernel code (``plant_steps``) on variants of the RHS that the
toolkit generates from the CasADi model, transformed as text:

- ``reciprocals``: every division (in this model always by a component value) becomes
  a multiplication by the reciprocal, computed once (not bit-identical: ~1 ulp per
  operation, which the chaotic circuit amplifies, so every stored circuit result would
  change);
- ``two exps``: ``sinh(a)`` as ``(exp(a) - exp(-a)) / 2`` (two independent exponentials
  instead of one and a division);
- ``h = 0.2 us``: five RK4 steps per tick instead of ten (changes the discretisation).

It also prints the stiffest eigenvalue of the circuit's Jacobian along a free run and
``h |lambda|`` for both steps (RK4 is stable on the real axis up to 2.785): the margin a
coarser step would leave. Nothing here changes the toolkit.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numba
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from toolkit.experiments import circuit_plant  # noqa: E402
from toolkit.sim import simulate  # noqa: E402

_STEPS = '''
@numba.njit(fastmath=False, error_model="numpy")
def plant_steps(x, cur, p, nsub, h, k1, k2, k3, k4, xs):
    nx = x.shape[0]
    for s in range(nsub):
        plant_f(x, cur, x, p, k1)
        for j in range(nx):
            xs[j] = x[j] + 0.5 * h * k1[j]
        plant_f(xs, cur, xs, p, k2)
        for j in range(nx):
            xs[j] = x[j] + 0.5 * h * k2[j]
        plant_f(xs, cur, xs, p, k3)
        for j in range(nx):
            xs[j] = x[j] + h * k3[j]
        plant_f(xs, cur, xs, p, k4)
        for j in range(nx):
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit
def loop(x, cur, p, n, nsub, h):
    k1, k2, k3, k4, xs = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for _ in range(n):
        plant_steps(x, cur, p, nsub, h, k1, k2, k3, k4, xs)


@numba.njit(fastmath=True, inline="always", error_model="numpy")
def _sinh(a):  # the emulator's (toolkit.hardware._emulate._inline_sinh)
    e = math.exp(a)
    return 0.5 * (e - 1.0 / e)


@numba.njit(fastmath=True, inline="always", error_model="numpy")
def _sinh2(a):
    return 0.5 * (math.exp(a) - math.exp(-a))
'''
_DECORATOR = '@numba.njit(cache=False, fastmath=True, inline="always", error_model="numpy")'


def _loop(plant, sinh: str, reciprocal: bool):
    src = plant.kernel_source(_DECORATOR).replace("math.sinh(", sinh + "(")
    if reciprocal:
        src = src.replace(" / ", " * ")
    ns = {"math": math, "numba": numba, "np": np}
    exec(_STEPS + "\n" + src, ns)
    return ns["loop"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=100_000)
    ap.add_argument("--reps", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"# load {os.getloadavg()[0]:.2f}")
    plant = circuit_plant()
    p = np.asarray(plant.p, float).ravel()
    # the divisors: work variables holding a component value (``wK = in3[i]``) when a
    # division reads them, found in the generated code rather than stated here
    holds: dict[str, int] = {}
    div_by = set()
    n_div = n_div_param = 0
    for line in plant.kernel_source().splitlines():
        line = line.strip()
        if not line.startswith("w") or "=" not in line:
            continue
        target, expr = (s.strip() for s in line.split("=", 1))
        if " / " in expr:
            n_div += 1
            den = expr.split(" / ")[1].rstrip(")").strip()
            if den in holds:
                div_by.add(holds[den])
                n_div_param += 1
        if expr.startswith("in3["):
            holds[target] = int(expr[4:expr.index("]")])
        else:
            holds.pop(target, None)
    if n_div != n_div_param:
        print(f"# {n_div - n_div_param} divisions are not by a component value: no reciprocal variant")
        return 1
    names = list(plant.params.__dataclass_fields__)
    q = p.copy()
    for i in div_by:
        q[i] = 1.0 / p[i]
    print(f"# the RHS divides by {', '.join(names[i] for i in sorted(div_by))}")
    x0, cur = np.array([0.3, 0.05, 1e-4]), np.array([1e-5])
    variants = [("as generated (the emulator's)", "_sinh", False, p),
                ("reciprocals", "_sinh", True, q),
                ("two exps", "_sinh2", False, p),
                ("reciprocals + two exps", "_sinh2", True, q)]
    ref_x = None
    print(f"{'RHS':32s} {'steps/tick':>10s} {'us cpu/tick':>11s} {'x(2 ms) rel. to as generated':>30s}")
    for name, sinh, rec, pp in variants:
        loop = _loop(plant, sinh, rec)
        for nsub in (10, 5):
            h = 1e-6 / nsub
            loop(x0.copy(), cur, pp, 10, nsub, h)
            best = math.inf
            for _ in range(args.reps):
                c = time.process_time()
                loop(x0.copy(), cur, pp, args.ticks, nsub, h)
                best = min(best, time.process_time() - c)
            x = x0.copy()
            loop(x, cur, pp, 2000, nsub, h)
            if ref_x is None:
                ref_x = x.copy()
            print(f"{name:32s} {nsub:10d} {best / args.ticks * 1e6:11.3f} "
                  f"{np.max(np.abs(x - ref_x) / np.abs(ref_x)):30.2e}")
    # stiffness along a free run: the fastest decaying mode of df/dx
    tr = simulate(plant, None, None, duration=2e-3, record_every=10)
    lam = max(float(np.max(-np.linalg.eigvals(plant.jacobians(x)[0]).real)) for x in tr.x)
    dv = float(np.max(np.abs(tr.x[:, 0] - tr.x[:, 1])))
    print(f"free run, 2 ms: max |V1 - V2| = {dv:.3f} V, stiffest decay rate {lam:.3g} /s: "
          f"h |lambda| = {0.1e-6 * lam:.2f} at h = 0.1 us, {0.2e-6 * lam:.2f} at 0.2 us "
          f"(RK4 real-axis limit 2.785)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
