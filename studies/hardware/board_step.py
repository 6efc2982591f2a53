"""How coarse may the board emulator integrate the circuit? (``Board.plant_substeps``)

Run: ``python studies/hardware/board_step.py [--seeds 8] [--substeps 10 2 1]`` (about
5 minutes on one core: 8 seeds x 3 steps of ``desn run circuit-fpga``); writes
``results/board_step.json`` and prints the tables of the README's "Board step" section.

On the board the noise enters at the ADC and the DAC holds the current over the 1 us
tick, so the RK4 steps of the circuit inside a tick are purely numerical. Measured here:

1. **One-tick error.** Along 8192 ticks of ``circuit-fpga`` under control (seed 0's
   trained controller, layer 2), each tick is integrated again from the recorded state
   with the recorded current held, by ``n`` RK4 steps, against 500 steps: the largest
   and the RMS error per tick, beside the ADC LSB and the ADC noise.
2. **Stiffness.** The fastest eigenvalue of the circuit's Jacobian (CasADi) along that
   run and along a 2 ms free run, times each step, beside RK4's real-axis limit 2.785.
3. **Closed loop.** The whole preset (5 realisations x 30 periods) for seeds 0 ..
   ``--seeds - 1`` at each ``plant_substeps``: layer 1 and layer 2 RMSE, the paired
   differences against the finest step, and the emulation's real-time factor.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import toolkit.experiments as circuit  # noqa: E402
from toolkit.experiments import get_experiment, run  # noqa: E402
from toolkit.hardware import emulator_kernel, kernel_parameters  # noqa: E402
from toolkit.sim import simulate  # noqa: E402

RK4_LIMIT = 2.785  # RK4's stability interval on the negative real axis
REFERENCE_STEPS = 500


def _tick(kernel, p, x, current, n):
    buf = [np.empty(x.shape[0]) for _ in range(5)]
    x = np.array(x, float)
    kernel.plant_steps(x, np.atleast_1d(np.asarray(current, float)), p, n, 1e-6 / n, *buf)
    return x


def _stiffest(plant, X) -> float:
    return max(float(np.max(np.abs(np.linalg.eigvals(plant.jacobians(x)[0])))) for x in X)


def one_tick(substeps, ticks: int = 8192) -> dict:
    """Parts 1 and 2: the closed-loop trajectory of seed 0, one tick at a time."""
    exp = get_experiment("circuit-fpga")
    config = exp.with_overrides({"realisations": 1, "repetitions": 1})
    s = circuit.circuit_settings(config)
    real = circuit.run_realisation(config, s, 0, np.random.SeedSequence(0))
    board = circuit.board_of({**s, "plant_substeps": 10})  # the run itself at the circuit's 0.1 us
    hw, *_ = board.build()
    hw, *_ = board.build(noise_rms=circuit.noise_sigma(s["noise_floor"], hw.adc))
    hw = hw.with_controller(real.design)
    plant = circuit.circuit_plant()
    ref = circuit.switching_reference(plant)
    tr = hw.run(plant, ref, duration=ticks * 1e-6, state=real.phases[-1].final_state)
    kernel, p = emulator_kernel(plant), kernel_parameters(plant)
    errs = {n: [] for n in substeps}
    for i in range(len(tr.t) - 1):
        exact = _tick(kernel, p, tr.x[i], tr.v[i], REFERENCE_STEPS)
        for n in substeps:
            errs[n].append(np.abs(_tick(kernel, p, tr.x[i], tr.v[i], n) - exact))
    free = simulate(plant, None, np.zeros(2), duration=2e-3, record_every=10)
    lam_loop = _stiffest(plant, tr.x[::4])
    lam_free = _stiffest(plant, free.x)
    lsb = hw.adc.lsb
    rows = {}
    for n in substeps:
        e = np.array(errs[n])[:, :2]  # V1, V2: what the ADCs read
        h = 1e-6 / n
        rows[str(n)] = {"h_us": h * 1e6, "max_error_mV": float(e.max() * 1e3),
                        "rms_error_mV": float(np.sqrt((e ** 2).mean()) * 1e3),
                        "max_error_lsb": float(e.max() / lsb),
                        "h_lambda_loop": h * lam_loop, "h_lambda_free": h * lam_free}
    return {"ticks": ticks, "reference_steps": REFERENCE_STEPS, "adc_lsb_mV": lsb * 1e3,
            "adc_noise_mV": hw.adc.noise_rms * 1e3, "stiffest_loop_per_s": lam_loop,
            "stiffest_free_per_s": lam_free, "rk4_limit": RK4_LIMIT,
            "v1_range_V": [float(tr.x[:, 0].min()), float(tr.x[:, 0].max())], "rows": rows}


def closed_loop(substeps, seeds: int) -> dict:
    """Part 3: the preset per seed and step."""
    exp = get_experiment("circuit-fpga")
    out = {}
    for n in substeps:
        for seed in range(seeds):
            res = run(exp, seed=seed, overrides={"plant_substeps": n}, figures=False)
            d = res.to_json()
            L = d["layers"]
            out[f"{n}/{seed}"] = {"status": d["status"], "layer1_rmse": L[0]["control_rmse_mean"],
                                  "layer2_rmse": L[1]["control_rmse_mean"],
                                  "real_time_factor": d["emulation"]["real_time_factor"],
                                  "realisations": [{"status": r["status"],
                                                    "rmse": [lay["rmse_mean"] for lay in r["layers"]]}
                                                   for r in d["realisations"]]}
            print(f"# plant_substeps={n} seed {seed}: {out[f'{n}/{seed}']}", flush=True)
    return out


def summary(substeps, seeds, loop) -> dict:
    """Per step: realisations that held (of all), the layers' RMSE over those (median and
    quartiles), and the seeds' means with the paired differences against the first step."""
    fine = substeps[0]
    rows = {}
    for n in substeps:
        reals = [r for s in range(seeds) for r in loop[f"{n}/{s}"]["realisations"]]
        held = [r for r in reals if r["status"] == "ok" and len(r["rmse"]) == 2]
        per_layer = [np.array([r["rmse"][i] for r in held]) * 1e3 for i in (0, 1)]
        r = [loop[f"{n}/{s}"] for s in range(seeds)]
        l1 = np.array([x["layer1_rmse"] for x in r]) * 1e3
        l2 = np.array([x["layer2_rmse"] for x in r]) * 1e3
        f1 = np.array([loop[f"{fine}/{s}"]["layer1_rmse"] for s in range(seeds)]) * 1e3
        f2 = np.array([loop[f"{fine}/{s}"]["layer2_rmse"] for s in range(seeds)]) * 1e3
        rtf = [x["real_time_factor"] for x in r if x["real_time_factor"]]
        rows[str(n)] = {"realisations_held": [len(held), len(reals)],
                        "held_layer1_mV_quartiles": [float(q) for q in np.percentile(per_layer[0], [25, 50, 75])],
                        "held_layer2_mV_quartiles": [float(q) for q in np.percentile(per_layer[1], [25, 50, 75])],
                        "layer1_mV": [float(l1.mean()), float(l1.std())],
                        "layer2_mV": [float(l2.mean()), float(l2.std())],
                        "paired_diff_layer1_mV": [float((l1 - f1).mean()), float((l1 - f1).std())],
                        "paired_diff_layer2_mV": [float((l2 - f2).mean()), float((l2 - f2).std())],
                        "median_real_time_factor": float(np.median(rtf)) if rtf else None,
                        "all_ok": all(x["status"] == "ok" for x in r)}
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--substeps", type=int, nargs="+", default=[10, 2, 1])
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("results") / "board_step.json")
    args = ap.parse_args(argv)
    if args.seeds < 1 or any(n < 1 for n in args.substeps):
        print(f"board_step: --seeds {args.seeds} and --substeps {args.substeps} must be positive integers")
        return 2
    load0 = os.getloadavg()
    tick = one_tick(sorted(set(args.substeps) | {1, 2, 4, 5, 10}))
    loop = closed_loop(args.substeps, args.seeds)
    result = {"load_before": load0, "load_after": os.getloadavg(), "one_tick": tick,
              "closed_loop": loop, "summary": summary(args.substeps, args.seeds, loop)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    print(f"# load {load0[0]:.2f} -> {result['load_after'][0]:.2f}; stiffest |lambda| under control "
          f"{tick['stiffest_loop_per_s']:.3g} /s, free run {tick['stiffest_free_per_s']:.3g} /s")
    print("| RK4 steps per tick | h (us) | max one-tick error (mV) | in ADC LSB | h lambda (loop / free) |")
    print("|---|---|---|---|---|")
    for n, r in tick["rows"].items():
        print(f"| {n} | {r['h_us']:.2f} | {r['max_error_mV']:.2e} | {r['max_error_lsb']:.1e} | "
              f"{r['h_lambda_loop']:.2f} / {r['h_lambda_free']:.2f} |")
    print(f"\n| plant_substeps | realisations held | layer 1, held: median (quartiles) mV | layer 2, held: "
          f"median (quartiles) mV | seeds' means: layer 1 / layer 2 mV | paired diff. vs {args.substeps[0]}: "
          f"layer 1 / layer 2 mV | emulation RTF |")
    print("|---|---|---|---|---|---|---|")
    for n, r in result["summary"].items():
        rtf = r["median_real_time_factor"]
        q1, q2 = r["held_layer1_mV_quartiles"], r["held_layer2_mV_quartiles"]
        print(f"| {n} | {r['realisations_held'][0]}/{r['realisations_held'][1]} | {q1[1]:.1f} ({q1[0]:.1f}-{q1[2]:.1f}) "
              f"| {q2[1]:.1f} ({q2[0]:.1f}-{q2[2]:.1f}) | {r['layer1_mV'][0]:.1f} ± {r['layer1_mV'][1]:.1f} / "
              f"{r['layer2_mV'][0]:.1f} ± {r['layer2_mV'][1]:.1f} | {r['paired_diff_layer1_mV'][0]:+.1f} ± "
              f"{r['paired_diff_layer1_mV'][1]:.1f} / {r['paired_diff_layer2_mV'][0]:+.1f} ± "
              f"{r['paired_diff_layer2_mV'][1]:.1f} | {'-' if rtf is None else f'{rtf:.3f}'} |")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
