"""Batched trials: B independent closed-loop runs of one plant in one kernel call.

The trials share the plant (structure and parameters), the integration step and the
reservoir layer sizes; each has its own state, noise streams, engagement latch and
reference, and either all share one controller (its weights broadcast: the
``desn compare`` starts, noise seeds of one trained controller) or each has its own
of the same sizes. The compiled ``run_batch`` advances them with the trial index
innermost, so the reservoir loops vectorise across trials.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Sequence, cast

import numpy as np

from .._errors import check
from .._threads import single_blas_thread
from ..references import as_reference
from ._compile import kernel_for
from ._engagement import engagement_of
from ._simulate import LoopState, Trajectory, _ensure_history, _Layers, simulate, steps_of
from ._tanh import TANH_FAST, Tanh

if TYPE_CHECKING:
    from ..plants import Plant

CHUNK_BATCH = 1024  # steps per kernel call: bounds the per-chunk reference/noise arrays
#: a shared controller's products as one gemm per layer (False: the batch kernel before,
#: a gemm of [W | W_in] and a readout product per layer; benchmarks/bench_memory.py's reference)
GEMM = True


def _gemm_pack(layers: Sequence[Any], l: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's ``G`` and ``goffs`` for one controller shared by a batch.

    Per layer the row-major ``(n + l) x (n + 2m + 1)`` matrix ``[[W, W_in, b], [W_out, 0, 0]]``
    (one BLAS ``gemm`` with the trials' ``[u; y; r; 1]`` gives their pre-activations,
    bias included, and the layer's readout), then the layers' ``1 / c``; the ``tanh``
    then runs over the layer's contiguous ``n B`` values. Measured in one run against
    the batch kernel before (a gemm of ``[W | W_in]`` and a readout product per layer,
    ``GEMM = False``), one core (``benchmarks/bench_memory.py``, load 3.2-3.5): 1.30x
    (lorenz-deep) and 1.19x (mg-uss) the trials per CPU second at B = 5, 0.90x and
    1.05x at B = 64 (the same within the machine's noise).
    """
    mats = []
    for lay in layers:
        n = lay.W.shape[0]
        M = np.zeros((n + l, n + 2 * m + 1))
        M[:n, :n], M[:n, n:n + 2 * m], M[:n, -1] = lay.W, lay.W_in, lay.b
        w = getattr(lay, "W_out_", None)  # as _Layers.build: a layer without a readout applies none
        M[n:, :n] = np.asarray(w, float).reshape(l, n) if w is not None else 0.0
        mats.append(M.ravel())
    offs = np.concatenate([[0], np.cumsum([M.size for M in mats])]).astype(np.int64)
    return np.ascontiguousarray(np.concatenate(mats + [np.array([1.0 / lay.c for lay in layers])])), offs


def _normalised(state: LoopState, D: int) -> LoopState:
    """The state with both rings rotated so that the current entry sits at index 0."""
    hx = np.roll(state.hx, -state.hx_pos, axis=0) if D > 0 else state.hx.copy()
    hy = np.roll(state.hy, -state.hy_pos, axis=0)
    return replace(state, hx=hx, hx_pos=0, hy=hy, hy_pos=0)


def simulate_batch(plant: Plant, controllers: Any, references: Any, *, duration: float,
                   states: Sequence[LoopState], record_every: int = 1, label: str = "",
                   backend: str = "numba", tanh: Tanh = TANH_FAST) -> list[Trajectory]:
    """Run B independent closed loops of one plant together; one :class:`Trajectory` each.

    Parameters
    ----------
    plant : Plant
        Shared by every trial.
    controllers : controller or sequence of controllers
        Reservoir controllers (with ``compiled_layers()``; ``None`` runs the plant
        free): one shared by all trials, or one per trial with the same layer
        sizes and ``delta``. Each may carry an ``engagement`` (the same for all).
        A shared controller is what a batch is fast for (one ``gemm`` per layer
        serves every trial: 1.1-1.6x the single-run kernel one by one at 4-5
        trials, about 2x at 8-64 on lorenz-deep, ``benchmarks/bench_memory.py`` and
        ``bench_compare.py``); one controller per trial runs through per-trial loops,
        measured 0.23-0.27x the trials one by one (``benchmarks/bench_sweep.py
        --split lorenz-deep``): run those one by one.
    references : Reference or sequence
        One for all trials or one per trial.
    duration : float
        A multiple of ``plant.h``, the same for all trials.
    states : sequence of LoopState
        Where each trial starts (``initial_state(plant, x0=..., seed=...)`` or a
        previous ``final_state``); its length is B.
    record_every : int
        Record every this many steps.
    label : str
        Name of the phase in each ``Trajectory.phases``.
    backend : {"numba", "numpy"}
        The batched compiled kernel, or the trials one by one through the NumPy
        loop (the reference).
    tanh : Tanh
        The reservoirs' ``tanh`` (see :func:`simulate`).

    Returns
    -------
    list of Trajectory
        In the order of ``states``; each equals ``simulate`` of that trial alone to
        rounding (see ``tests/test_batch.py``). A trial that diverges stops there
        (``status == "diverged"``) without stopping the others.
    """
    states = list(states)
    B = len(states)
    check(B >= 1, "states: give at least one LoopState for a batch")
    check(all(isinstance(s, LoopState) for s in states), "states: every trial needs a LoopState")
    shared = not isinstance(controllers, (list, tuple))
    ctrls = [controllers] * B if shared else list(controllers)
    check(len(ctrls) == B, f"controllers: {len(ctrls)} given for {B} states")
    refs = references if isinstance(references, (list, tuple)) else [references] * B
    check(len(refs) == B, f"references: {len(refs)} given for {B} states")
    check(isinstance(record_every, (int, np.integer)) and record_every >= 1,
          f"record_every = {record_every!r}: must be a positive integer")
    for c in ctrls:
        check(c is None or hasattr(c, "compiled_layers"),
              f"controller {type(c).__name__}: a batch takes reservoir controllers "
              "(with compiled_layers()) or None; run sampled controllers one by one")
    if backend == "numpy":
        return [cast(Trajectory, simulate(plant, c, r, duration=duration, state=s, record_every=record_every,
                                          label=label, backend="numpy")) for c, r, s in zip(ctrls, refs, states)]
    check(backend == "numba", f"backend = {backend!r}: choose 'numba' or 'numpy'")
    check(isinstance(tanh, Tanh), f"tanh = {tanh!r}: must be a toolkit.sim.Tanh (TANH_FAST, TANH_LIBM)")
    h = plant.h
    n_total = steps_of(duration, h, "duration")
    m, l, nx = plant.n_outputs, plant.n_inputs, plant.n_states
    layer_sets = [list(c.compiled_layers()) if c is not None else [] for c in ctrls]
    sizes = {tuple(lay.W.shape[0] for lay in ls) for ls in layer_sets}
    check(len(sizes) == 1, f"controllers: layer sizes {sorted(sizes)} differ; a batch needs one")
    deltas = {float(getattr(c, "delta", 0.0) or 0.0) if c is not None else 0.0 for c in ctrls}
    check(len(deltas) == 1, f"controllers: delta {sorted(deltas)} differ; a batch needs one")
    gates = {engagement_of(c) if c is not None else None for c in ctrls}
    check(len(gates) == 1, "controllers: their engagements differ; a batch needs one")
    delta, gate = deltas.pop(), gates.pop()
    has_ctrl = bool(layer_sets[0])
    if has_ctrl:
        check(all(r is not None for r in refs), "a controller needs a reference: give references=")
    refs = [as_reference(r, m) if r is not None else None for r in refs]
    d = max(steps_of(delta, h, "delta"), 1)
    D = int(round(plant.delay / h))
    sizes_l = next(iter(sizes))
    for i, s in enumerate(states):  # a state of another plant or controller: one line, before any work
        check(np.shape(s.x) == (nx,), f"states[{i}]: x has shape {np.shape(s.x)}; the plant has {nx} states")
        check(np.shape(s.hx) == (D + 1, nx) or D == 0,
              f"states[{i}]: a delay history of shape {np.shape(s.hx)}; the plant's delay needs {(D + 1, nx)}")
        check(np.ndim(s.hy) == 2 and np.shape(s.hy)[1] == m,
              f"states[{i}]: an output history of shape {np.shape(s.hy)}; the plant has {m} outputs")
        got = tuple(len(q) for q in s.u[:len(sizes_l)])
        check(got == sizes_l[:len(got)],
              f"states[{i}]: reservoir states of sizes {got}; the controller's layers have {sizes_l}")
    states = [_normalised(_ensure_history(s.copy(), d), D) for s in states]
    hy_len = {s.hy.shape[0] for s in states}
    if len(hy_len) > 1:  # grow every output ring to the longest
        d_all = max(hy_len) - 1
        states = [_normalised(_ensure_history(s, d_all), D) for s in states]
    packs = [_Layers.build(ls, [0] * len(ls), l, m) for ls in (layer_sets[:1] if shared else layer_sets)]
    pk = packs[0]

    def stack(name: str) -> np.ndarray:
        return np.ascontiguousarray(np.stack([getattr(q, name) for q in packs], axis=-1))

    Wa, bias, Wout = stack("Wa"), stack("bias"), stack("Wout")
    inv_c = stack("inv_c")
    L = len(pk.sizes)
    NU = int(pk.offs[-1])
    gemm = bool(L) and shared and GEMM  # one gemm per layer for all trials: see _gemm_pack
    G, goffs = _gemm_pack(layer_sets[0], l, m) if gemm else (np.zeros(1), pk.aoffs)
    u = np.zeros((NU, B))
    for b, s in enumerate(states):
        parts = list(s.u[:L]) + [np.zeros(n) for n in pk.sizes[len(s.u[:L]):]]
        if L:
            u[:, b] = np.concatenate(parts)
    x = np.ascontiguousarray(np.stack([s.x for s in states]))
    hx = np.ascontiguousarray(np.stack([s.hx for s in states]))
    hy = np.ascontiguousarray(np.stack([s.hy for s in states]))
    hx_pos = hy_pos = 0
    if gate is not None:
        latch = np.array([[int(s.engaged) for s in states], [int(s.steps_inside) for s in states],
                          [-1] * B], np.int64)
        gate_radius, gate_steps = gate.radius, gate.dwell_steps(h)
    else:
        latch = np.array([[1] * B, [0] * B, [-1] * B], np.int64)
        gate_radius, gate_steps = np.inf, 1
    t_engaged = [s.t_engaged for s in states]
    alive = np.ones(B, np.int64)
    status = np.zeros((2, B), np.int64)
    k_div: list[tuple[int, int, int, np.ndarray] | None] = [None] * B
    nrec_total = -(-n_total // record_every)
    rec_x = np.empty((B, nrec_total, nx))
    rec_y = np.empty((B, nrec_total, m))
    rec_v = np.empty((B, nrec_total, l))
    rec_vl = np.zeros((B, nrec_total, L, l))
    sig_x = plant.process_noise * np.sqrt(h)
    sig_y = plant.measurement_noise
    noisy_x, noisy_y = bool(np.any(sig_x > 0)), bool(np.any(sig_y > 0))
    chunk = max(record_every, (CHUNK_BATCH // record_every) * record_every)
    t0s = np.array([s.t for s in states])
    noise_cur = np.stack([s.noise_y for s in states], axis=-1)  # (m, B)
    kernel = kernel_for(plant, tanh=tanh).run_batch
    # per-chunk buffers, reused: memory is flat in the duration
    r_half = np.zeros((2 * chunk + 1, m, B))
    r_now = np.zeros((chunk, m, B))
    noise_y = np.zeros((chunk + 1, m, B))
    noise_x = np.zeros((chunk, nx, B))
    k = 0
    wall = 0.0
    with single_blas_thread():  # the gemm of a shared batch: one thread, one order of sums
        while k < n_total:
            n = min(chunk, n_total - k)
            for b in range(B):
                if refs[b] is None:
                    continue
                t_half = t0s[b] + (k + np.arange(2 * n + 1) / 2.0) * h
                r_half[: 2 * n + 1, :, b] = refs[b](t_half + delta)
                if latch[0, b] == 0:
                    r_now[:n, :, b] = refs[b](t0s[b] + (k + np.arange(n)) * h)
            noise_y[0] = noise_cur
            for b, s in enumerate(states):
                noise_y[1:n + 1, :, b] = s.rng_y.standard_normal((n, m)) * sig_y if noisy_y else 0.0
                noise_x[:n, :, b] = s.rng_x.standard_normal((n, nx)) * sig_x if noisy_x else 0.0
            pos0 = (hx_pos, hy_pos)
            was_alive = alive.copy()
            tic = time.perf_counter()
            hx_pos, hy_pos = kernel(
                x, hx, hx_pos, hy, hy_pos, u, plant.p, pk.offs, pk.aoffs, pk.oofs, Wa, bias, inv_c, Wout,
                gemm, goffs, G, n, h, plant.bound, r_half[: 2 * n + 1], noise_y[: n + 1], noise_x[:n], r_now[:n],
                gate_radius, gate_steps, latch, alive, status, k, record_every, rec_x, rec_y, rec_v, rec_vl)
            wall += time.perf_counter() - tic
            noise_cur = noise_y[n].copy()
            for b in range(B):
                if latch[2, b] >= 0:
                    t_engaged[b], latch[2, b] = t0s[b] + (k + int(latch[2, b])) * h, -1
                if was_alive[b] and not alive[b]:
                    kd = int(status[0, b])
                    k_div[b] = (k + kd, (pos0[0] + kd + 1) % (D + 1) if D > 0 else 0,
                                (pos0[1] + kd + 1) % hy.shape[1], noise_y[kd + 1, :, b].copy())
            k += n
            if not alive.any():
                break
    out = []
    for b, s in enumerate(states):
        rec = int(status[1, b])
        ref = refs[b]
        if k_div[b] is None:
            steps, hxp, hyp, ncur = min(k, n_total), hx_pos, hy_pos, noise_cur[:, b].copy()
            st, t_div = "ok", None
        else:
            kd, hxp, hyp, ncur = cast("tuple[int, int, int, np.ndarray]", k_div[b])
            steps, st, t_div = kd + 1, "diverged", s.t + (kd + 1) * h
        t_rec = s.t + np.arange(rec) * record_every * h
        r_rec = ref(t_rec) if ref is not None else np.full((rec, m), np.nan)
        u_b = tuple(u[o:o + nn, b].copy() for o, nn in zip(pk.offs[:-1], pk.sizes))
        final = LoopState(t=s.t + steps * h, x=x[b].copy(), hx=hx[b].copy(), hx_pos=int(hxp),
                          hy=hy[b].copy(), hy_pos=int(hyp), u=u_b, noise_y=ncur, rng_y=s.rng_y,
                          rng_x=s.rng_x, engaged=bool(latch[0, b]) if gate is not None else s.engaged,
                          steps_inside=int(latch[1, b]) if gate is not None else s.steps_inside,
                          t_engaged=t_engaged[b])
        out.append(Trajectory(t=t_rec, x=rec_x[b, :rec].copy(), y=rec_y[b, :rec].copy(),
                              v=rec_v[b, :rec].copy(), r=r_rec, v_layers=rec_vl[b, :rec].copy(),
                              status=st, t_diverged=t_div, final_state=final,
                              phases=[(label, s.t, s.t + steps * h)] if label else [], steps=steps,
                              wall_seconds=wall / B, t_engaged=t_engaged[b] if gate is not None else None))
    return out

