"""Emulation speed of the board loop: simulated seconds per CPU second on one core.

Run: ``python benchmarks/bench_circuit.py [--seconds 0.2] [--baseline REV]`` (about a
minute). Every figure is measured in this run; ratios are against references run
alongside (with ``--baseline REV``, the same measurements of the toolkit at git revision
``REV``, in a subprocess of this run, first).

One clock tick of the board (1 MHz) is one ADC sample, one controller evaluation in
fixed point, the DAC, the latency ring and the board's RK4 steps of the double-scroll
circuit (``Board.plant_substeps``: two of 0.5 us; the circuit's own step, ten of 0.1 us,
is measured alongside as the reference, ``--substeps`` sets another). Measured, each over ``--seconds`` of circuit time unless said otherwise,
CPU time of this process (the kernel is one thread, so CPU time is its time on one
core even when the machine is shared), the least of ``--reps`` runs for the compiled
loops:

- the compiled loop (``HardwareModel.run`` of a ``FixedPointController``) controlling
  the circuit with the two trained 30-node layers of ``circuit-fpga``, records every tick;
- the same loop with ten RK4 steps of 0.1 us per tick (the circuit's own step, the
  board's step before ``plant_substeps``);
- the same loop with the reservoirs switched off (the circuit, converters and records);
- the circuit alone: the kernel's ``plant_steps`` (the board's RK4 steps per tick) in a
  compiled loop, the floor of any controller's tick;
- the Python path of the dESN loop (``FixedPointESN`` stepped through
  ``toolkit.sim.simulate``), over 2 ms;
- the floating-point twin (``circuit-switch``: toolkit.rc's compiled kernel, reservoirs
  integrated with the circuit at 0.1 us), over 2 ms;
- the NG-RC on the board (``HardwareModel`` of a ``FixedPointNGRC`` of
  ``CIRCUIT_NGRC`` trained for ``--ngrc-train`` s, one tick of solve time): the compiled
  loop, and its Python path (``HardwareModel.step`` per tick) over 2 ms;
- unless ``--no-preset``, the whole ``desn run circuit-fpga`` preset (5 realisations x
  30 periods): its ``emulation.real_time_factor`` and total time.

Issue #11 asks for 1.0x real time (one simulated second per CPU second on one core) for
the 2 x 30 dESN and for the NG-RC. Prints the load before and after, a table, and
whether each reaches 1.0x; ``--json PATH`` writes the figures; exits 1 if the compiled
dESN loop is below 0.1x.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

_ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, os.environ.get("DESN_BENCH_TREE") or _ROOT)

import toolkit.experiments as circuit  # noqa: E402
from toolkit.experiments import EXPERIMENTS as PRESETS  # noqa: E402
from toolkit.experiments import get_experiment, run  # noqa: E402
from toolkit.sim import simulate  # noqa: E402


class _Shim:
    """A controller hidden from the compiled path (its Python ``step`` per tick)."""

    def __init__(self, ctrl):
        self.c, self.n_inputs, self.n_outputs = ctrl, ctrl.n_inputs, ctrl.n_outputs
        self.dt, self.needs = ctrl.dt, ctrl.needs

    def reset(self, seed=None):
        return self.c.reset(seed)

    def step(self, state, t, y, reference):
        return self.c.step(state, t, y, reference)


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def best_of(fn, reps):
    """``(output, wall, cpu)`` of the run with the least CPU time of ``reps`` runs (on a
    shared machine the fastest run is the one least disturbed by the others)."""
    runs = [timed(fn) for _ in range(reps)]
    return min(runs, key=lambda r: r[2])


def _plant_alone(plant, T, reps, nsub):
    """``(wall, cpu)`` of the kernel's ``nsub`` RK4 steps per tick over ``T`` circuit seconds."""
    import numba

    from toolkit.hardware import emulator_kernel as kernel_for, kernel_parameters

    steps = kernel_for(plant).plant_steps

    @numba.njit
    def loop(x, cur, p, n, nsub, h):
        k1, k2, k3, k4, xs = (np.empty(x.shape[0]), np.empty(x.shape[0]), np.empty(x.shape[0]),
                              np.empty(x.shape[0]), np.empty(x.shape[0]))
        for _ in range(n):
            steps(x, cur, p, nsub, h, k1, k2, k3, k4, xs)

    h = 1e-6 / nsub
    args = (np.array([0.3, 0.05, 1e-4]), np.array([1e-5]), kernel_parameters(plant))
    loop(args[0].copy(), args[1], args[2], 10, nsub, h)
    n = int(round(T / 1e-6))
    _, w, c = best_of(lambda: loop(args[0].copy(), args[1], args[2], n, nsub, h), reps)
    return w, c


def measure(T: float, ngrc_train: float, reps: int = 3, substeps: int | None = None) -> dict:
    """The rows of the table: ``name -> (circuit seconds, wall s, cpu s)``."""
    from toolkit.hardware import FixedPointNGRC, HardwareModel
    from toolkit.rc import CIRCUIT_NGRC, fit_ngrc

    config = PRESETS["circuit-fpga"].with_overrides({"realisations": 1, "repetitions": 1})
    s = circuit.circuit_settings(config)
    real = circuit.run_realisation(config, s, 0, np.random.SeedSequence(0))
    ctrl = real.design
    board = circuit.board_of(s)
    if substeps is not None:
        board = board.replace(plant_substeps=substeps)
    hw, *_ = board.build()
    hw, *_ = board.build(noise_rms=circuit.noise_sigma(s["noise_floor"], hw.adc))
    hw = hw.with_controller(ctrl)
    nsub = hw.plant_step(circuit.circuit_plant())[0] if hasattr(hw, "plant_step") else 10
    plant = circuit.circuit_plant()
    ref = circuit.switching_reference(plant)
    state = real.phases[-1].final_state
    hw.run(plant, ref, duration=1e-4, state=state)  # compiled and cached
    rows = {}
    tr, w, c = best_of(lambda: hw.run(plant, ref, duration=T, state=state), reps)
    assert tr.status == "ok"
    rows["dESN 2 x 30, compiled loop"] = (T, w, c)
    if nsub != 10:
        fine = hw.replace(plant_substeps=10)
        fine.run(plant, ref, duration=1e-4, state=state)
        _, w, c = best_of(lambda: fine.run(plant, ref, duration=T, state=state), reps)
        rows["dESN 2 x 30, compiled loop, 10 RK4 steps of 0.1 us"] = (T, w, c)
    _, w, c = best_of(lambda: hw.run(plant, ref, duration=T, state=state, modes=[2, 2]), reps)
    rows["reservoirs off (circuit, converters, records)"] = (T, w, c)
    rows["circuit alone: plant_steps in a compiled loop"] = (T, *_plant_alone(plant, T, reps, nsub))
    Tp = 2e-3
    py = hw.with_controller(_Shim(ctrl))
    _, w, c = timed(lambda: py.run(plant, ref, duration=Tp, x0=tr.final_state.x, seed=0))
    rows["dESN, Python path (FixedPointESN via simulate)"] = (Tp, w, c)
    float_ctrl = circuit.run_realisation(PRESETS["circuit-switch"].with_overrides(
        {"realisations": 1, "repetitions": 1}), s, 0, np.random.SeedSequence(0)).design
    p_noisy = plant.replace(measurement_noise=circuit.noise_sigma(s["noise_floor"]))
    simulate(p_noisy, float_ctrl, ref, duration=1e-4, record_every=10)
    _, w, c = timed(lambda: simulate(p_noisy, float_ctrl, ref, duration=Tp, record_every=10))
    rows["float twin (circuit-switch kernel, h = 0.1 us)"] = (Tp, w, c)
    ngrc = fit_ngrc(p_noisy, ref, {**CIRCUIT_NGRC, "T_train": ngrc_train}, seed=0)
    fx = FixedPointNGRC.from_controller(ngrc)
    hw_ngrc = (board.hardware_model(fx).replace(solve_time=1e-6) if hasattr(hw, "plant_step")
               else HardwareModel(fx, solve_time=1e-6))
    hw_ngrc.run(p_noisy, ref, duration=1e-5, seed=0)
    Tn = T if _compiled_ngrc(hw_ngrc, p_noisy) else Tp  # a tree without the compiled NG-RC: 2 ms
    _, w, c = best_of(lambda: hw_ngrc.run(p_noisy, ref, duration=Tn, seed=0), reps if Tn == T else 1)
    rows["NG-RC on the board, HardwareModel.run"] = (Tn, w, c)
    py_ngrc = hw_ngrc.with_controller(_Shim(fx))
    _, w, c = timed(lambda: py_ngrc.run(p_noisy, ref, duration=Tp, seed=0))
    rows["NG-RC, Python path (FixedPointNGRC via step)"] = (Tp, w, c)
    return rows


def _compiled_ngrc(hw, plant) -> bool:
    """Whether this tree runs the NG-RC on the board in the compiled loop."""
    from toolkit.hardware import EmulatorState

    tr = hw.run(plant, np.zeros(2), duration=2e-6, seed=0)
    return isinstance(tr.final_state, EmulatorState)


def _baseline(rev: str, args) -> dict | None:
    """The rows measured at git revision ``rev`` (a subprocess on its exported tree)."""
    with tempfile.TemporaryDirectory() as tmp:
        tree = os.path.join(tmp, "tree")
        os.mkdir(tree)
        archive = subprocess.run(["git", "-C", _ROOT, "archive", rev], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", tree], input=archive.stdout, check=True)
        out = os.path.join(tmp, "base.json")
        env = {**os.environ, "DESN_BENCH_TREE": tree, "PYTHONPATH": tree}
        cmd = [sys.executable, os.path.abspath(__file__), "--seconds", str(args.seconds), "--no-preset",
               "--reps", str(args.reps),
               "--ngrc-train", str(args.ngrc_train), "--json", out, "--quiet"]
        done = subprocess.run(cmd, env=env, cwd=tmp)
        if done.returncode not in (0, 1):
            print(f"# baseline {rev}: the benchmark failed (exit {done.returncode})")
            return None
        with open(out) as fh:
            return json.load(fh)["rows"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=0.1, help="circuit seconds of each kernel run")
    ap.add_argument("--reps", type=int, default=3, help="runs of each compiled loop (the least CPU counts)")
    ap.add_argument("--no-preset", action="store_true", help="skip the whole-preset run")
    ap.add_argument("--ngrc-train", type=float, default=2048e-6, help="NG-RC training length in s")
    ap.add_argument("--baseline", metavar="REV", help="also measure git revision REV (first)")
    ap.add_argument("--json", metavar="PATH", help="write the figures to PATH")
    ap.add_argument("--substeps", type=int, default=None, metavar="N",
                    help="RK4 steps of the circuit per tick (default: the board's plant_substeps)")
    ap.add_argument("--quiet", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"Python {platform.python_version()}, load {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}",
          flush=True)
    base = _baseline(args.baseline, args) if args.baseline else None
    if args.substeps is not None and args.substeps < 1:
        print(f"bench_circuit: --substeps {args.substeps}: must be a positive integer")
        return 2
    rows = measure(args.seconds, args.ngrc_train, args.reps, args.substeps)
    if not args.quiet:
        print(f"{'loop':50s} {'circuit s':>9s} {'wall s':>8s} {'cpu s':>8s} {'RTF cpu':>8s} "
              f"{'us cpu/tick':>11s}" + (f" {'baseline RTF':>12s} {'speed-up':>8s}" if base else ""))
        for name, (sim, w_, c_) in rows.items():
            line = f"{name:50s} {sim:9.4f} {w_:8.3f} {c_:8.3f} {sim / c_:8.3f} {c_ / sim:11.3f}"
            if base and name in base:
                bs, _, bc = base[name]
                line += f" {bs / bc:12.4f} {(sim / c_) / (bs / bc):7.2f}x"
            print(line)
        if base:
            # a row that runs the same work in both trees measures the machine's drift: the
            # dESN at ten steps per tick against a baseline that has only that step, else the
            # circuit alone
            fine = "dESN 2 x 30, compiled loop, 10 RK4 steps of 0.1 us"
            name, bname = ((fine, "dESN 2 x 30, compiled loop") if fine in rows and fine not in base
                           else ("circuit alone: plant_steps in a compiled loop",) * 2)
            print(f"# '{name}' here and '{bname}' in the baseline do the same work: their ratio "
                  f"{(rows[name][0] / rows[name][2]) / (base[bname][0] / base[bname][2]):.2f}x is the "
                  f"drift of the machine between the two measurements (if the code of that loop "
                  f"did not change)")
    get = lambda name: rows[name][0] / rows[name][2]  # noqa: E731
    rtf_desn, rtf_ngrc = get("dESN 2 x 30, compiled loop"), get("NG-RC on the board, HardwareModel.run")
    plant_us = rows["circuit alone: plant_steps in a compiled loop"][2] / rows["circuit alone: plant_steps in a compiled loop"][0]
    if not args.quiet:
        print(f"per tick (us of CPU): dESN loop {1 / rtf_desn:.3f}, reservoirs off "
              f"{1 / get('reservoirs off (circuit, converters, records)'):.3f}, circuit alone {plant_us:.3f}, "
              f"NG-RC loop {1 / rtf_ngrc:.3f}")
        print(f"compiled / Python path: dESN {rtf_desn / get('dESN, Python path (FixedPointESN via simulate)'):.0f}x, "
              f"NG-RC {rtf_ngrc / get('NG-RC, Python path (FixedPointNGRC via step)'):.0f}x; "
              f"dESN loop / float twin: {rtf_desn / get('float twin (circuit-switch kernel, h = 0.1 us)'):.2f}x")
    fine_name = "dESN 2 x 30, compiled loop, 10 RK4 steps of 0.1 us"
    if not args.quiet and fine_name in rows:
        print(f"dESN loop, the board's step / the circuit's 0.1 us step: {rtf_desn / get(fine_name):.2f}x")
    if not args.no_preset:
        r, w, c = timed(lambda: run(get_experiment("circuit-fpga"), seed=0, figures=False))
        e = r["emulation"]
        print(f"desn run circuit-fpga (5 x 30 periods): {e['simulated_seconds']:.3f} circuit s, "
              f"emulation RTF {e['real_time_factor']:.3f} (wall of the kernel calls), whole run "
              f"{w:.1f} s wall / {c:.1f} s cpu -> {e['simulated_seconds'] / c:.3f} circuit s per cpu s")
    if not args.quiet:
        for name, r in (("dESN 2 x 30 (compiled loop)", rtf_desn), ("NG-RC (board)", rtf_ngrc)):
            print(f"target >= 1.0 simulated s per CPU second, {name}: "
                  f"{'met' if r >= 1.0 else 'NOT met'} ({r:.3f})")
    load1 = os.getloadavg()
    print(f"# load after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows, "load": [load0, load1]}, fh, indent=1)
    return 0 if rtf_desn >= 0.1 else 1


if __name__ == "__main__":
    sys.exit(main())
