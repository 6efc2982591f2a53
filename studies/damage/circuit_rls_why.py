"""Why the online-RLS dESN does not recover after R_n +20 % on the circuit (one experiment).

The fitted dESN of studies/damage/circuit_damage.py (seed 0, 2 x 30, noise 9.26 mV), R_n x1.2
at 1 ms, the run cut in 250 us chunks to follow the error (true output), the mean input
against the 33.0 uA the damaged circuit needs at the USS, each layer's readout change and
the trace of the RLS inverse covariance P. Variants: forgetting 0.998 (the study's, a
memory of 500 updates = 500 us), 0.99 (100 us), 0.9995 (2 ms); exploration none, p/20, p/5;
an 8 ms run; P's trace capped at 1e4 (variants 7, 8).

    PYTHONPATH=$PWD python studies/damage/circuit_rls_why.py [INDEXES, e.g. 7,8]

Output: the table printed (studies/damage/out/circuit/rls_why.txt) and
studies/damage/out/circuit/rls_why[INDEXES with _].json.
"""
import sys, time, json
from dataclasses import replace
import numpy as np
from toolkit.analysis import Damage, with_controller_state
from toolkit.experiments import EXPERIMENTS, circuit_plant, circuit_settings, noise_sigma, positive_uss, run_realisation
from toolkit.rc import ExplorationInput, OnlineESN, RecursiveRidge
from toolkit.references import Constant
from toolkit.sim import simulate

plant = circuit_plant()
config = EXPERIMENTS["circuit-switch"].with_overrides({"realisations": 1, "repetitions": 1, "path": "uss"})
s = circuit_settings(config)
tic = time.perf_counter()
real = run_realisation(config, s, 0, np.random.SeedSequence(0))
print(f"fit {time.perf_counter() - tic:.0f} s status {real.status}", flush=True)
desn = real.design
sigma = noise_sigma(s["noise_floor"])
noisy = plant.replace(measurement_noise=sigma)
ref = Constant(positive_uss(plant).y)
start = replace(real.phases[-1].final_state, t=0.0)
p_train, lam = float(config.design["p"]), float(config.design["lambda"])
t_dmg, chunk = 1e-3, 250e-6
damaged = Damage(t_dmg, {"R_n": plant.params.R_n * 1.2}).apply(plant).replace(measurement_noise=sigma)
# the input that holds the USS (V1, V2) on the damaged circuit: v = g(V1 - V2) - V1 / R_n'
V1, V2 = positive_uss(plant).x[:2]
p = plant.params
g = (V1 - V2) / p.R_d + 2 * p.I_r * np.sinh(p.alpha * (V1 - V2) / p.V_d)
v_need = g - V1 / (1.2 * p.R_n)
print(f"input needed at the USS after R_n x1.2: {v_need * 1e6:.1f} uA (before: {(g - V1 / p.R_n) * 1e6:.2f} uA)")
sizes = [lay.W.shape[0] for lay in desn.compiled_layers()]
print("layers", sizes, "delta", desn.delta, "h", desn.h_)

from dataclasses import dataclass as _dc


@_dc(frozen=True)
class CappedRidge(RecursiveRidge):
    """RLS whose inverse covariance is scaled back to a trace of ``cap`` (constant-trace
    bound against wind-up in the directions the regressor does not excite)."""
    cap: float = 1e4

    def update(self, W, P, phi, target):
        W, P = RecursiveRidge.update(self, W, P, phi, target)
        tr = float(np.trace(P))
        return W, (P * (self.cap / tr) if tr > self.cap else P)


variants = [("frozen", None, 0.0, 3e-3), ("0.998, p/20 (study)", 0.998, 1 / 20, 3e-3),
            ("0.998, p/20, 8 ms", 0.998, 1 / 20, 8e-3), ("0.99, p/20", 0.99, 1 / 20, 3e-3),
            ("0.9995, p/20", 0.9995, 1 / 20, 3e-3), ("0.998, p/5", 0.998, 1 / 5, 3e-3),
            ("0.998, no exploration", 0.998, 0.0, 3e-3), ("0.99, p/20, trace P <= 1e4, 6 ms", 0.99, 1 / 20, 6e-3),
            ("0.998, p/20, trace P <= 1e4, 6 ms", 0.998, 1 / 20, 6e-3)]
if len(sys.argv) > 1:
    variants = [variants[int(i)] for i in sys.argv[1].split(",")]
out = []
for label, forget, frac, dur in variants:
    expl = ExplorationInput(dur, lam, p_train * frac, plant.n_inputs, np.random.default_rng(1)) if frac else None
    ctrl = OnlineESN(desn, learner=(CappedRidge(forget, 1.0) if "trace" in label else RecursiveRidge(forget, 1.0)) if forget else None, exploration=expl, every=10)
    sy, sx = np.random.SeedSequence([0, 1]).spawn(2)
    state = replace(start.copy(), rng_y=np.random.default_rng(sy), rng_x=np.random.default_rng(sx))
    state = with_controller_state(state, ctrl, ctrl.from_loop(start.u))
    W0 = state.controller_state[1].W.copy()
    rows, tic, t = [], time.perf_counter(), 0.0
    while t < dur - 1e-12:
        pl = noisy if t < t_dmg - 1e-12 else damaged
        tr = simulate(pl, ctrl, ref, duration=chunk, state=state, record_every=10)
        if tr.diverged:
            rows.append(dict(t=t, diverged=True)); break
        state = tr.final_state
        cs = state.controller_state[1]
        err = float(np.mean(np.linalg.norm(tr.x[:, :2] - ref.value, axis=1)))
        dW = [float(np.linalg.norm(cs.W[:, a:b] - W0[:, a:b])) for a, b in zip(np.cumsum([0] + sizes[:-1]), np.cumsum(sizes))]
        Pn = float(np.trace(cs.P)) if cs.P.size else 0.0
        rows.append(dict(t=t, err_mV=1e3 * err, v_mean_uA=1e6 * float(np.mean(tr.v)), v_std_uA=1e6 * float(np.std(tr.v)),
                         dW=dW, trP=Pn, updates=cs.updates))
        t += chunk
    print(f"== {label}  ({time.perf_counter() - tic:.0f} s)", flush=True)
    for r in rows:
        if r.get("diverged"):
            print(f"  t {r['t']*1e3:.2f} ms diverged"); continue
        print(f"  t {r['t']*1e3:5.2f}-{(r['t']+chunk)*1e3:5.2f} ms  err {r['err_mV']:6.2f} mV  v {r['v_mean_uA']:7.2f} +- {r['v_std_uA']:5.2f} uA"
              f"  |dW| layers {', '.join(f'{x:.3g}' for x in r['dW'])}  tr P {r['trP']:.3g}", flush=True)
    out.append(dict(label=label, forgetting=forget, exploration_fraction=frac, duration=dur, rows=rows))
json.dump(dict(v_need_uA=v_need * 1e6, variants=out), open(f"studies/damage/out/circuit/rls_why{sys.argv[1].replace(',', '_') if len(sys.argv) > 1 else ''}.json", "w"), indent=1)
