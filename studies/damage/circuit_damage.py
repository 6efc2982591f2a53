"""Damage event on the double-scroll circuit: a resistor of the model steps +-20 % mid-run.

The issue names "R1 or R4"; our circuit model (toolkit.plants.DoubleScroll, the paper's
Fig. 8) has three resistors: ``R_n`` (the negative resistor), ``R_m`` (the inductor's
series resistance R_L + R_s) and ``R_d`` (the diode pair's resistance). Each of them
steps by +20 % or -20 % at ``--time`` (default 1 ms) of a ``--duration`` (3 ms) run that
holds the positive USS ``(V1, V2)`` measured (V1, V2 through noise of the circuit
experiment's floor, 9.26 mV per channel), ``v1`` actuated, no current sensor.

Rows:
- dESN frozen / dESN online RLS: the float circuit dESN (Table 3, 2 x 30, realisation 0
  of ``circuit-switch`` with ``path=uss``) through :class:`toolkit.rc.OnlineESN`, without
  and with recursive ridge on its stacked readout (forgetting 0.998 per update, an update
  every 10 steps of 0.1 us: a memory of 500 us) and a small exploration (1/20 of the
  training amplitude, same cut-off);
- LQG (stale model): designed on the nominal circuit;
- EKF-NMPC (stale model) and EKF-NMPC re-designed on the damaged circuit at the event
  (oracle), both only with ``--nmpc`` (each run is ~3000 Python NMPC steps).

Score (toolkit.analysis.recovery): the mean |y - r| of the true output over the 0.5 ms
before the event, over the last 1 ms, the peak after it, and the recovery time: until
the 50 us running mean stays below 2 x the pre-event error.

    PYTHONPATH=$PWD python studies/damage/circuit_damage.py [--out studies/damage/out/circuit] [--nmpc]

Writes damage.json, damage.md and damage.png. A damage time outside the run is refused in
one line (exit 2) before anything is trained.

Why the online RLS does not return to 2 x its pre-event error within 2 ms
(``studies/damage/circuit_rls_why.py``, R_n +20 %, seed 0; output in
``out/circuit/rls_why.txt``): the trade-off of exponential forgetting on a poorly excited
regressor (60 reservoir states resting near a fixed point), not the window or the
exploration. With this study's forgetting 0.998 (500 us memory) the error falls from 15.3
(first 250 us after the event) to 11.3 mV and stalls there (the mean input reaches 23.6 uA
of the 33.0 uA the damaged circuit needs at the USS), then drifts up as the RLS covariance
winds up in the unexcited directions (trace P 697 at the event, 2.3e4 at 3 ms): 13.4 mV at
3 ms, diverged at 6.0 ms of an 8 ms run. With 0.99 (100 us) P had wound up to 1.2e6 before
the event and the readout recovers within 250 us (1.3-2.1 mV, 33.3 uA), then diverges at
2.25 ms (trace 2e11). With 0.9995 (2 ms) it is slow: 18.5 -> 7.3 mV at 3 ms, still falling.
The exploration amplitude changes nothing (none / p/20 / p/5: 15.3 / 15.3 / 15.1 mV over the
first 250 us): the measurement noise, not the exploration, is what excites the regressor. A
constant-trace bound (trace P <= 1e4) stops the divergence (0.998: 12-16 mV to 6 ms) but
takes away the gain the fast recovery came from (0.99: 24-55 mV). Both layers' readouts move
(|dW| 8e-4 and 5e-4 at 0.998).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from toolkit import ConfigError
from toolkit._io import write_json
from toolkit.analysis import (CIRCUIT_DESIGN, Damage, build_ekf_nmpc, build_lqg, recovery, run_with_damage,
                              with_controller_state)
from toolkit.experiments import (EXPERIMENTS, circuit_plant, circuit_settings, noise_sigma, positive_uss,
                                 run_realisation)
from toolkit.rc import ExplorationInput, OnlineESN, RecursiveRidge
from toolkit.references import Constant

RESISTORS = ("R_n", "R_m", "R_d")
FACTORS = (1.2, 0.8)
FORGETTING, REGULARIZATION, EVERY = 0.998, 1.0, 10
PRE, POST, SMOOTH = 0.5e-3, 1e-3, 50e-6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("studies/damage/out/circuit"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=1e-3, help="damage time in s (default 1 ms)")
    ap.add_argument("--duration", type=float, default=3e-3, help="run length in s (default 3 ms)")
    ap.add_argument("--resistors", default=",".join(RESISTORS))
    ap.add_argument("--nmpc", action="store_true", help="add the EKF-NMPC rows (slow)")
    a = ap.parse_args(argv)
    plant = circuit_plant()
    try:
        names = [r for r in a.resistors.split(",") if r]
        for r in names:
            if r not in RESISTORS:
                raise ConfigError(f"--resistors {r!r}: choose from {', '.join(RESISTORS)}")
        Damage(a.time).check_within(a.duration, plant.h)
        a.out.mkdir(parents=True, exist_ok=True)
    except (ConfigError, OSError) as exc:
        print(f"circuit_damage: error: {exc}", file=sys.stderr)
        return 2
    run(a, plant, names)
    return 0


def run(a, plant, names):
    config = EXPERIMENTS["circuit-switch"].with_overrides({"realisations": 1, "repetitions": 1, "path": "uss"})
    s = circuit_settings(config)
    tic = time.perf_counter()
    real = run_realisation(config, s, 0, np.random.SeedSequence(a.seed))
    fit_s = time.perf_counter() - tic
    desn = real.design
    sigma = noise_sigma(s["noise_floor"])
    noisy = plant.replace(measurement_noise=sigma)
    ref = Constant(positive_uss(plant).y)
    start = replace(real.phases[-1].final_state, t=0.0)
    p_train = float(config.design["p"])
    lam = float(config.design["lambda"])
    print(f"dESN fitted in {fit_s:.0f} s (status {real.status}); noise {sigma * 1e3:.2f} mV", flush=True)
    rows, trajs = [], {}

    def online(learn):
        expl = ExplorationInput(a.duration, lam, p_train / 20, plant.n_inputs, np.random.default_rng(a.seed + 1))
        return OnlineESN(desn, learner=RecursiveRidge(FORGETTING, REGULARIZATION) if learn else None,
                         exploration=expl if learn else None, every=EVERY)

    for name in names:
        for factor in FACTORS:
            damage = Damage(a.time, {name: getattr(plant.params, name) * factor})
            damaged = damage.apply(plant)
            specs = [("dESN frozen", lambda: online(False), None),
                     ("dESN online RLS", lambda: online(True), None),
                     ("LQG (stale model)", lambda: build_lqg(plant, ref, CIRCUIT_DESIGN), None)]
            if a.nmpc:
                specs += [("EKF-NMPC (stale model)", lambda: build_ekf_nmpc(plant, ref, CIRCUIT_DESIGN), None),
                          ("EKF-NMPC re-designed (oracle)", lambda: build_ekf_nmpc(plant, ref, CIRCUIT_DESIGN),
                           lambda: build_ekf_nmpc(damaged, ref, CIRCUIT_DESIGN))]
            for label, build, build_after in specs:
                ctrl = build()
                # the same noise streams for every row (common random numbers)
                sy, sx = np.random.SeedSequence([a.seed, 1]).spawn(2)
                state = replace(start.copy(), rng_y=np.random.default_rng(sy), rng_x=np.random.default_rng(sx))
                if isinstance(ctrl, OnlineESN):
                    state = with_controller_state(state, ctrl, ctrl.from_loop(start.u))
                else:
                    state = replace(state, controller_state=None)
                t0 = time.perf_counter()
                traj = run_with_damage(noisy, ctrl, ref, Damage(a.time, damage.params), duration=a.duration,
                                       state=state, after=build_after() if build_after else None,
                                       record_every=10)
                rec = recovery(_true(traj, plant), a.time, pre_window=PRE, post_window=POST, smooth=SMOOTH)
                row = {"resistor": name, "factor": factor, "controller": label, **asdict(rec),
                       "wall_seconds": time.perf_counter() - t0}
                rows.append(row)
                trajs[(name, factor, label)] = _true(traj, plant)
                print(f"{name} x{factor:g} {label:30s} pre {1e3 * rec.pre_error:.2f} mV  post "
                      f"{_mv(rec.post_error)}  recovery {_us(rec.recovery_time)}  ({row['wall_seconds']:.0f} s)",
                      flush=True)
    result = {"task": "circuit-uss", "damage_time": a.time, "duration": a.duration, "seed": a.seed,
              "resistor_mapping": "the issue's R1/R4 do not exist in the model; R_n (negative resistor), "
                                  "R_m (inductor series resistance), R_d (diode-pair resistance) do",
              "noise_sigma": sigma, "desn_fit_seconds": fit_s,
              "online": {"forgetting": FORGETTING, "regularization": REGULARIZATION, "every": EVERY,
                         "exploration_p": p_train / 20, "lambda": lam},
              "score": f"pre: mean |y-r| (true output) over {PRE * 1e3:g} ms before the event; post: "
                       f"over the last {POST * 1e3:g} ms; recovery: until the {SMOOTH * 1e6:g} us running "
                       "mean stays below 2 x pre", "rows": rows}
    write_json(a.out / "damage.json", result)
    lines = ["| resistor | step | controller | pre-event error (mV) | error after, last 1 ms (mV) | peak (mV) "
             "| recovery time (to 2x pre) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['resistor']} | {100 * (r['factor'] - 1):+.0f} % | {r['controller']} | "
                     f"{1e3 * r['pre_error']:.2f} | {_mv(r['post_error'])} | {_mv(r['peak_error'])} | "
                     f"{_us(r['recovery_time'])} |")
    (a.out / "damage.md").write_text("\n".join(lines) + "\n")
    _figure(trajs, names, a.time, a.out / "damage.png")


def _true(traj, plant):
    """The trajectory with ``y`` the true output ``g(x)`` (noise excluded), for the score."""
    return replace(traj, y=traj.x[:, :plant.n_outputs].copy())


def _mv(x):
    return "diverged" if x is None else ("inf" if not np.isfinite(x) else f"{1e3 * x:.2f}")


def _us(x):
    return "never" if x is None else f"{1e6 * x:.0f} us"


def _figure(trajs, names, t_damage, path: Path) -> None:
    from toolkit.figures import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(len(names), len(FACTORS), figsize=(10, 2.6 * len(names)), squeeze=False,
                             sharex=True)
    for i, name in enumerate(names):
        for j, factor in enumerate(FACTORS):
            ax = axes[i, j]
            for (n, f, label), tr in trajs.items():
                if n == name and f == factor:
                    ax.semilogy(tr.t * 1e3, np.maximum(np.linalg.norm(tr.y - tr.r, axis=1), 1e-6) * 1e3,
                                lw=0.8, label=label)
            ax.axvline(t_damage * 1e3, color="k", ls="--", lw=0.8)
            ax.set_title(f"{name} {100 * (factor - 1):+.0f} % at t = {t_damage * 1e3:g} ms", fontsize=9)
            ax.set_ylabel("|y - r| (mV)")
    for ax in axes[-1]:
        ax.set_xlabel("t (ms)")
    axes[0, -1].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
