"""The margin column and its check by simulation, for the rows of lorenz-uss and lorenz-partial,
and (``--task circuit-uss``) for every row of ``desn compare circuit-uss``.

For each controller: the closed-loop Jacobian at the target from CasADi (spectral abscissa
for the reservoir controllers, spectral radius of the one-sample map for the sampled
ones) and the growth |x(T) - x_eq| / eps of a perturbation eps = 1e-3 after T in
simulation (seed 0): T = 5 or 10 on Lorenz; on the circuit the horizon the margin sizes
(toolkit.analysis.check_horizon: the slowest mode moves by 1e4), the state in (V, V, mA).

    PYTHONPATH=$PWD python studies/observers/margins.py [--task circuit-uss]
"""

from __future__ import annotations

from toolkit.experiments import fit_controller, get_experiment
from toolkit.analysis import (LORENZ_PARTIAL_DESIGN, build_ekf_linear_mpc, build_ekf_nmpc, build_lqg,
                              closed_loop_margin, lorenz_partial_task, perturbation_growth)
from toolkit.baselines import LinearMPCController, NMPCController, lqr_controller


def circuit(starts=1):
    """Every row of ``desn compare circuit-uss`` (float): its margin columns."""
    import time

    from toolkit.compare import compare

    tic = time.perf_counter()
    res = compare("circuit-uss", n_starts=starts, studies=())
    print("| row | kind | margin | rate (1/s) | check horizon | growth | agrees |")
    print("|---|---|---|---|---|---|---|")
    for r in res.rows:
        if r.margin is None:
            print(f"| {r.controller} | – | – | – | – | – | {r.margin_note} |")
            continue
        rate = r.margin if r.margin_kind == "continuous" else __import__("math").log(r.margin) / r.step_dt
        print(f"| {r.controller} | {r.margin_kind} | {r.margin:.6g} | {rate:.4g} | {r.margin_horizon * 1e6:.0f} us | "
              f"{r.margin_growth:.3g} | {r.margin_agrees} |", flush=True)
    print(f"({time.perf_counter() - tic:.0f} s, training included)")


def main():
    desn, plant, ref = fit_controller(get_experiment("lorenz-deep"), seed=0)
    rows = [
        ("lorenz-uss", "dESN 4x50 (all layers engaged)", plant, desn, ref, 5.0),
        ("lorenz-uss", "dESN layer 1", plant, desn.truncated(1), ref, 5.0),
        ("lorenz-uss", "LQR", plant, lqr_controller(plant, ref, Q=1.0, R=0.1, dt=0.01, v_max=50.0), ref, 10.0),
        ("lorenz-uss", "NMPC", plant, NMPCController(plant, horizon=20, dt=0.02, substeps=2, v_max=50.0,
                                                     Q=1.0, R=0.1, target=ref, solver="sqp"), ref, 10.0),
        ("lorenz-uss", "linear MPC", plant, LinearMPCController(plant, ref, horizon=20, dt=0.01, v_max=50.0,
                                                                Q=1.0, R=0.1), ref, 10.0),
    ]
    pp, pref = lorenz_partial_task()
    d = LORENZ_PARTIAL_DESIGN
    rows += [("lorenz-partial", "LQG", pp, build_lqg(pp, pref, d), pref, 10.0),
             ("lorenz-partial", "EKF-NMPC", pp, build_ekf_nmpc(pp, pref, d), pref, 10.0),
             ("lorenz-partial", "EKF-linear MPC", pp, build_ekf_linear_mpc(pp, pref, d), pref, 10.0)]
    print("| task | controller | kind | margin | stable | offset of the equilibrium | growth in simulation | agree |")
    print("|---|---|---|---|---|---|---|---|")
    for task, name, p, c, r, T in rows:
        m = closed_loop_margin(p, c, r)
        g = perturbation_growth(p, c, r, m, eps=1e-3, duration=T, seed=0)
        agree = (g < 1.0) == m.stable
        print(f"| {task} | {name} | {m.kind} | {m.value:.4g} | {m.stable} | {m.offset:.2g} | {g:.3g} (T = {T:g}) "
              f"| {agree} |", flush=True)


if __name__ == "__main__":
    import sys

    circuit() if "--task" in sys.argv and "circuit-uss" in sys.argv else main()
