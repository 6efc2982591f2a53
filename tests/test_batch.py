"""Batched trials: B runs in one kernel call equal the runs one by one."""

from copy import deepcopy

import numpy as np
import pytest

from toolkit import ConfigError, Constant, simulate
from toolkit.plants import Lorenz63, MackeyGlass
from toolkit.rc import FittedLayer, Reservoir, ReservoirSpec
from toolkit.sim import Engagement, initial_state, simulate_batch


class Deep:
    def __init__(self, layers, delta, engagement=None):
        self._layers, self.delta, self.engagement = tuple(layers), delta, engagement

    def compiled_layers(self):
        return self._layers


def layers(seed, sizes, m, l, c=0.01, scale=0.01):
    out = []
    for i, n in enumerate(sizes):
        res = Reservoir.generate(ReservoirSpec(N=n, rho=0.9, k=5, sigma=0.05, b_max=1.0, c=c * 2**i), m,
                                 seed * 10 + i)
        W_out = scale * np.random.default_rng(seed * 10 + i).standard_normal((l, n))
        out.append(FittedLayer(W=res.W, W_in=res.W_in, b=res.b, c=res.c, W_out_=W_out))
    return out


# the batched kernel sums in another order than the single-run kernel (trial-
# innermost loops, column by column): rounding differences of 1e-16 relative per
# step, carried by a contracting closed loop over 1,000 steps stay below 1e-10
CLOSE = dict(rtol=1e-10, atol=1e-10)


def assert_same(a, b):
    assert a.status == b.status and a.steps == b.steps
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)
    for f in ("x", "y", "v", "v_layers"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), **CLOSE)
    np.testing.assert_allclose(a.final_state.x, b.final_state.x, **CLOSE)
    for ua, ub in zip(a.final_state.u, b.final_state.u):
        np.testing.assert_allclose(ua, ub, **CLOSE)
    d = a.final_state.hy.shape[0] - 1
    np.testing.assert_allclose(a.final_state.y_history(d), b.final_state.y_history(d), **CLOSE)
    assert a.final_state.t == pytest.approx(b.final_state.t, abs=1e-12)
    assert a.final_state.engaged == b.final_state.engaged
    assert (a.t_engaged is None) == (b.t_engaged is None)
    if a.t_engaged is not None:
        assert a.t_engaged == pytest.approx(b.t_engaged, abs=1e-12)


@pytest.mark.parametrize("shared", [True, False])
def test_batch_equals_one_by_one_lorenz_with_gate(shared):
    L = Lorenz63(measurement_noise=0.05, process_noise=0.02)
    r = Constant(L.positive_uss().y)
    eng = Engagement(radius=19.0, dwell=0.02)  # some trials come this near within 1 time unit
    ctrls = ([Deep(layers(0, (20, 12), 3, 3), 0.05, eng)] * 5 if shared else
             [Deep(layers(s, (20, 12), 3, 3), 0.05, eng) for s in range(5)])
    starts = [initial_state(L, x0=L.x0 + [s, -s, 0.5 * s], seed=s, history=50) for s in range(5)]
    batch = simulate_batch(L, ctrls[0] if shared else ctrls, r, duration=1.0, states=deepcopy(starts),
                           record_every=3)  # deepcopy: each run its own noise streams
    assert len(batch) == 5
    assert 0 < sum(t.t_engaged is not None for t in batch) < 5
    for c, s, got in zip(ctrls, starts, batch):
        assert_same(got, simulate(L, c, r, duration=1.0, state=s, record_every=3))


def test_batch_on_a_delay_plant_and_split_runs():
    M = MackeyGlass(measurement_noise=0.01)
    r = Constant([0.9])
    ctrl = Deep(layers(1, (30,), 1, 1, c=0.6, scale=0.05), 0.6)
    starts = [initial_state(M, x0=[0.5 + 0.2 * s], seed=s, history=6) for s in range(4)]
    whole = simulate(M, ctrl, r, duration=30.0, state=deepcopy(starts))
    first = simulate(M, ctrl, r, duration=12.0, state=deepcopy(starts))
    second = simulate(M, ctrl, r, duration=18.0, state=[t.final_state for t in first])
    for s, w, b in zip(starts, whole, second):
        assert_same(w, simulate(M, ctrl, r, duration=30.0, state=s))
        np.testing.assert_allclose(b.final_state.x, w.final_state.x, **CLOSE)


def test_a_diverging_trial_stops_alone():
    L = Lorenz63()
    r = Constant(L.positive_uss().y)
    calm = Deep(layers(2, (10,), 3, 3), 0.05)
    wild = Deep(layers(2, (10,), 3, 3, scale=1e9), 0.05)  # input 1e9: leaves the bound
    starts = [initial_state(L, seed=s) for s in range(3)]
    out = simulate_batch(L, [calm, wild, calm], r, duration=2.0, states=deepcopy(starts))
    single = simulate(L, wild, r, duration=2.0, state=starts[1])
    assert single.status == "diverged"
    assert out[1].status == "diverged" and out[1].t_diverged == pytest.approx(single.t_diverged)
    assert out[1].steps == single.steps and len(out[1].t) == len(single.t)
    assert out[0].status == out[2].status == "ok" and out[0].steps == 2000


def test_a_diverging_trial_of_a_shared_controller_stops_alone():
    """The one-gemm path (one controller for all trials): a start far off the attractor
    leaves the plant's bound; its column of the product does not touch the others."""
    L = Lorenz63(measurement_noise=0.01)
    r = Constant(L.positive_uss().y)
    ctrl = Deep(layers(3, (16, 8), 3, 3), 0.05)
    starts = [initial_state(L, seed=0), initial_state(L, x0=[3500.0, 0.0, 0.0], seed=1),
              initial_state(L, x0=[2.0, -1.0, 20.0], seed=2)]
    out = simulate_batch(L, ctrl, r, duration=1.0, states=deepcopy(starts), record_every=2)
    alone = [simulate(L, ctrl, r, duration=1.0, state=s, record_every=2) for s in starts]
    assert alone[1].status == "diverged" and 3 < alone[1].steps < 1000
    for got, ref in zip(out, alone):
        assert_same(got, ref)


def test_batch_errors_are_one_line():
    L = Lorenz63()
    s = [initial_state(L) for _ in range(2)]
    with pytest.raises(ConfigError, match="layer sizes"):
        simulate_batch(L, [Deep(layers(0, (10,), 3, 3), 0.05), Deep(layers(0, (12,), 3, 3), 0.05)],
                       Constant(np.zeros(3)), duration=0.1, states=s)
    with pytest.raises(ConfigError, match="controllers: 1 given"):
        simulate_batch(L, [Deep(layers(0, (10,), 3, 3), 0.05)], Constant(np.zeros(3)), duration=0.1, states=s)
    with pytest.raises(ConfigError, match="x0 or seed"):
        simulate(L, None, None, duration=0.1, state=s, seed=1)


def assert_same_runs(batched, single):
    assert len(batched) == len(single)
    for a, b in zip(batched, single):
        assert a.diverged == b.diverged and a.failures == b.failures == 0
        np.testing.assert_allclose(a.t, b.t, rtol=0, atol=1e-12)
        for f in ("error", "y", "v"):
            np.testing.assert_allclose(getattr(a, f), getattr(b, f), **CLOSE)


def test_compare_starts_batched_equal_the_runs_one_by_one(lorenz_task, small_lorenz_esn):
    from toolkit.compare import ONE_BY_ONE, Batching, attractor_starts, run_from, runs_from

    plant, _, ref = lorenz_task
    starts = attractor_starts(plant, 9, seed=3, transient=5.0, span=20.0)
    seeds = [np.random.SeedSequence([3, i]) for i in range(9)]
    single = [run_from(small_lorenz_esn, plant, ref, s, duration=10.0, record_every=20, ss=ss)
              for s, ss in zip(starts, seeds)]
    # the default: the 5 starts of `desn compare --starts 5` in one kernel call; groups of
    # 4 + 4 + 1 (the last alone); and the reference path
    assert Batching().groups(5) == [(0, 5, True)]
    assert Batching(size=4).groups(9) == [(0, 4, True), (4, 8, True), (8, 9, False)]
    assert ONE_BY_ONE.groups(2) == [(0, 1, False), (1, 2, False)]
    for batching in (None, Batching(size=4), ONE_BY_ONE):
        for n in (5, 9):
            got = runs_from(small_lorenz_esn, plant, ref, starts[:n], duration=10.0, record_every=20,
                            seeds=seeds[:n], batching=batching)
            assert_same_runs(got, single[:n])
    # the controller holds the target from these starts: the comparison is of controlled runs
    assert all(r.final_error() < 0.05 for r in single) and max(r.error[0] for r in single) > 10
    with pytest.raises(ConfigError, match="one per start"):
        runs_from(small_lorenz_esn, plant, ref, starts, duration=1.0, record_every=20, seeds=seeds[:2])


def test_a_comparison_batched_equals_it_one_by_one():
    """``desn compare``'s dESN row (4 layers of 50 trained on Lorenz, engagement latch)
    from 4 starts of one seed in one kernel call, against the starts one by one."""
    from toolkit.compare import ONE_BY_ONE, compare
    from toolkit.experiments import get_experiment

    exp = get_experiment("lorenz-uss")
    exp = exp.replace(compare=exp.compare.replace(duration=6.0, window=2.0, span=60.0))
    rows = {}
    for name, batching in (("batched", None), ("one by one", ONE_BY_ONE)):
        result = compare(exp, controllers=["desn"], n_starts=4, seeds=[1], studies=(), batching=batching)
        rows[name] = result.rows[0].to_json()
    a, b = rows["batched"], rows["one by one"]
    assert a["starts"] == b["starts"] == 4 and a["successes"] == b["successes"] and a["diverged"] == b["diverged"]
    for key in ("final_error", "final_error_max", "mean_error", "mean_error_max", "control_rms", "control_max"):
        assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12), key
    assert (a["settling_time"] is None) == (b["settling_time"] is None)
    if a["settling_time"] is not None:  # a time on the record grid: the same sample
        assert a["settling_time"] == pytest.approx(b["settling_time"], abs=1e-9)
    assert a["mean_error"] < 1.0  # controlled runs (the row is not comparing two failures)


@pytest.mark.parametrize("make, words", [
    (lambda B: B(size=0), "Batching size = 0: must be an integer in [1, 1000]"),
    (lambda B: B(min_size=2.5), "Batching min_size = 2.5: must be an integer"),
    (lambda B: B(size=True), "Batching size = True"),
])
def test_bad_batching_is_one_line(make, words):
    from toolkit.compare import Batching

    with pytest.raises(ConfigError) as exc:
        make(Batching)
    assert words in str(exc.value) and "\n" not in str(exc.value)


def test_a_bad_batch_is_one_line_before_any_work():
    from toolkit.compare import compare

    L, M = Lorenz63(), MackeyGlass()
    r = Constant(L.positive_uss().y)
    ctrl = Deep(layers(0, (10,), 3, 3), 0.05)
    good = initial_state(L)
    cases = [
        ([good, initial_state(M)], "states[1]: x has shape (1,); the plant has 3 states"),
        ([good, simulate(L, Deep(layers(0, (12,), 3, 3), 0.05), r, duration=0.01, state=initial_state(L)).final_state],
         "states[1]: reservoir states of sizes (12,); the controller's layers have (10,)"),
    ]
    for states, words in cases:
        with pytest.raises(ConfigError) as exc:
            simulate_batch(L, ctrl, r, duration=0.1, states=states)
        assert words in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(ConfigError, match="batching = 'yes': give a toolkit.compare.Batching"):
        compare("lorenz-uss", controllers=["desn"], studies=(), batching="yes")


def test_cli_bad_batch_is_one_line_and_exit_2(capsys, tmp_path):
    from toolkit.cli import main

    assert main(["compare", "lorenz-uss", "--batch", "0", "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "desn compare: error: --batch 0: must be an integer in [1, 1000] (1: one by one)"
