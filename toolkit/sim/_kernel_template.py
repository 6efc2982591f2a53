# The closed-loop RK4 kernel, compiled by numba once per plant structure.
#
# This file is a *template*: toolkit.sim._compile appends the plant's generated
# ``plant_f(x, v, xd, p, out)`` and ``plant_g(x, p, out)`` (derived from its CasADi
# model) and imports the result from a cache directory, so that numba's on-disk
# cache serves later processes. It is never imported on its own.
#
# State conventions (all float64 unless noted):
#   x        (nx,)        plant state at t_k
#   hx       (D+1, nx)    ring of past plant states at the step points (delay plants)
#   hy       (d+1, m)     ring of past measured outputs (the training layer's y(t - delta))
#   u        (NU,)        all reservoir states, layer i in u[offs[i]:offs[i+1]]
#   mode     (L,) int64   0: control (sees y(t), r(t + delta)); 1: training (sees
#                         y(t - delta), y(t); its output is not applied); 2: switched off
#   r_half   (2n+1, m)    r(t + delta) at t_k + j h / 2 (the RK4 stage times)
#   ve_half  (2n+1, l)    input added to the controller's: exploration, or a held
#                         sampled-data input
#   noise_y  (n+1, m)     measurement noise of step k (held over the step); row n is
#                         the next chunk's row 0
#   noise_x  (n, nx)      process noise increment of step k (added after the step)
#   r_now    (n, m)       r(t_k), read by the engagement gate (rows unused once engaged)
#   latch    (3,) int64   engagement gate: engaged, step points inside in a row, step
#                         of this chunk at which it engaged (-1: not in this chunk).
#                         Layers 1.. (0-based) in control mode are applied only while
#                         engaged; gate_steps = step points in a row needed.
# Outputs of one call: features (n, N_train) = training-layer state at t_k, the
# records every ``rec_every`` steps, and the status (0 ok, 1 diverged) with the step.
import math

import numba
import numpy as np


# ``FLAGS`` (numba's options of every function below) and ``_tanh(a)`` come from
# a toolkit.sim.Tanh (TANH_FAST by default), written in place of the next line.
# @TANH@


@numba.njit(**FLAGS)
def _reservoir_rhs(u, du, a_in, b_in, offs, aoffs, Wa, bias, inv_c, i, m, pre, z):
    """du = (tanh(W u + W_in^y a + W_in^r b + bias) - u) / c for layer i.

    ``Wa`` holds each layer's ``[W | W_in]`` *transposed*, shape ``(n + 2m, n)``: the
    pre-activation is accumulated column by column (``pre += A[c] * z[c]``), a
    contiguous, vectorised update with no horizontal sums (measured 1.5x faster than
    row-wise dot products for 4 x 50 nodes). ``pre`` is allocated here, not passed
    in: a fresh array cannot alias the weights, which is what lets LLVM vectorise.

    With ``MATVEC_BLAS`` (set by the Tanh block, a compile-time constant) the
    product is one BLAS ``gemv`` of ``[W | W_in]`` with ``z = [u; a; b]`` into the
    buffers ``pre`` and ``z`` (allocated once per kernel call), and the tanh loop,
    free of calls, vectorises.
    """
    o0 = offs[i]
    n = offs[i + 1] - o0
    ul = u[o0:o0 + n]
    dul = du[o0:o0 + n]
    At = Wa[aoffs[i]:aoffs[i] + (n + 2 * m) * n].reshape((n + 2 * m, n))
    ic = inv_c[i]
    if MATVEC_BLAS:
        zl = z[:n + 2 * m]
        for c in range(n):
            zl[c] = ul[c]
        for c in range(m):
            zl[n + c] = a_in[c]
            zl[n + m + c] = b_in[c]
        pl = pre[:n]
        np.dot(At.T, zl, pl)
        bl = bias[o0:o0 + n]
        for r in range(n):
            dul[r] = (_tanh(pl[r] + bl[r]) - ul[r]) * ic
        return
    pre = np.empty(n)
    for r in range(n):
        pre[r] = bias[o0 + r]
    for c in range(n):
        uc = ul[c]
        for r in range(n):
            pre[r] += At[c, r] * uc
    for c in range(m):
        ac = a_in[c]
        bc = b_in[c]
        for r in range(n):
            pre[r] += At[n + c, r] * ac + At[n + m + c, r] * bc
    for r in range(n):
        dul[r] = (_tanh(pre[r]) - ul[r]) * ic


@numba.njit(**FLAGS)
def _rows(M, mo, R, K, z, zo, out):
    """out[r] = A[r] . z[zo : zo + K] for r < R, A = M[mo : mo + R K] as (R, K).

    The row-major layout of ``MATVEC_ROWS``: four rows at a time share each load of
    ``z``, and each row's contiguous dot product is vectorised by LLVM (``K`` is a
    multiple of 4, so no scalar remainder runs). Indices are a 2-D view's and a
    slice's, never ``M[base + c]``: with a computed base numba's negative-index
    wraparound stays in the loop and nothing vectorises (4x slower, measured).
    Against BLAS ``gemv`` and the column-wise loops for 4 x 50 nodes, measured:
    1.5-2x faster than either (no call overhead, four accumulators per pass).
    """
    A = M[mo:mo + R * K].reshape((R, K))
    zl = z[zo:zo + K]
    r = 0
    while r + 4 <= R:
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        a3 = 0.0
        for c in range(K):
            zc = zl[c]
            a0 += A[r, c] * zc
            a1 += A[r + 1, c] * zc
            a2 += A[r + 2, c] * zc
            a3 += A[r + 3, c] * zc
        out[r] = a0
        out[r + 1] = a1
        out[r + 2] = a2
        out[r + 3] = a3
        r += 4
    while r < R:
        acc = 0.0
        for c in range(K):
            acc += A[r, c] * zl[c]
        out[r] = acc
        r += 1


@numba.njit(**FLAGS)
def _deriv_rows(x, u, xd, ydel, rr, ve, noise, p, offs, aoffs, Wa, bias, icv, mode, engaged,
                dx, du, v, y, vl, pre, z, P):
    """``_deriv`` for the ``MATVEC_ROWS`` layout: ``Wa`` holds, per layer, the
    ``(n + l) x K`` row-major matrix ``[[W, W_in, 0], [W_out, 0, 0]]`` (``K`` =
    ``n + 2m`` rounded up to a multiple of 4), so one pass gives the pre-activation
    and the layer's readout; ``z`` holds ``[u; a; b; 0]`` per layer (the padding
    stays zero)."""
    L = mode.shape[0]
    m = y.shape[0]
    l = v.shape[0]
    plant_g(x, p, y)
    for j in range(m):
        y[j] += noise[j]
    for j in range(l):
        v[j] = ve[j]
    zo = 0
    for i in range(L):
        o0 = offs[i]
        n = offs[i + 1] - o0
        K = (n + 2 * m + 3) // 4 * 4
        md = mode[i]
        # slices, not u[o0 + c]: see _rows (wraparound checks stop vectorisation)
        ul = u[o0:o0 + n]
        if md == 2:
            Pl = P[o0:o0 + n]
            for c in range(n):
                Pl[c] = 0.0
            for j in range(l):
                vl[i, j] = 0.0
            zo += K
            continue
        zl = z[zo:zo + K]
        for c in range(n):
            zl[c] = ul[c]
        za = zl[n:n + m]
        zb = zl[n + m:n + 2 * m]
        if md == 0:
            for c in range(m):
                za[c] = y[c]
                zb[c] = rr[c]
        else:
            for c in range(m):
                za[c] = ydel[c]
                zb[c] = y[c]
        _rows(Wa, aoffs[i], n + l, K, z, zo, pre)
        applied = md == 0 and (i == 0 or engaged != 0)
        for j in range(l):
            acc = pre[n + j] if applied else 0.0
            v[j] += acc
            vl[i, j] = acc
        bl = bias[o0:o0 + n]
        Pl = P[o0:o0 + n]
        for r in range(n):
            Pl[r] = pre[r] + bl[r]
        zo += K
    # every layer's tanh in one loop (no remainder per layer); icv = 1 / c per node,
    # 0 for a switched-off layer (P = 0 there: du = 0)
    for j in range(u.shape[0]):
        du[j] = (_tanh(P[j]) - u[j]) * icv[j]
    plant_f(x, v, xd, p, dx)


@numba.njit(**FLAGS)
def _deriv(x, u, xd, ydel, rr, ve, noise, p, offs, aoffs, oofs, Wa, bias, inv_c,
           Wout, mode, engaged, dx, du, v, y, vl, pre, z):
    """Right-hand side of the whole loop at one stage; fills dx, du, v, y and vl."""
    L = mode.shape[0]
    m = y.shape[0]
    l = v.shape[0]
    plant_g(x, p, y)
    for j in range(m):
        y[j] += noise[j]
    for j in range(l):
        v[j] = ve[j]
    for i in range(L):
        o0 = offs[i]
        n = offs[i + 1] - o0
        ul = u[o0:o0 + n]
        Wo = Wout[oofs[i]:oofs[i] + l * n].reshape((l, n))
        applied = mode[i] == 0 and (i == 0 or engaged != 0)
        for j in range(l):
            acc = 0.0
            if applied:
                for c in range(n):
                    acc += Wo[j, c] * ul[c]
                v[j] += acc
            vl[i, j] = acc
        if mode[i] == 0:
            _reservoir_rhs(u, du, y, rr, offs, aoffs, Wa, bias, inv_c, i, m, pre, z)
        elif mode[i] == 1:
            _reservoir_rhs(u, du, ydel, y, offs, aoffs, Wa, bias, inv_c, i, m, pre, z)
        else:
            for c in range(n):
                du[o0 + c] = 0.0
    plant_f(x, v, xd, p, dx)


@numba.njit(cache=True)  # no fastmath: the sum must not be reassociated
def _gate(x, noise, r, p, radius, steps, latch, k, y):
    # twin of toolkit.sim._engagement.Engagement.update (same order of arithmetic)
    plant_g(x, p, y)
    s = 0.0
    for j in range(y.shape[0]):
        e = (y[j] + noise[j]) - r[j]
        s += e * e
    if math.sqrt(s) < radius:
        latch[1] += 1
        if latch[1] >= steps:
            latch[0] = 1
            latch[2] = k
    else:
        latch[1] = 0


@numba.njit(**FLAGS)
def run_chunk(x, hx, hx_pos, hy, hy_pos, u, p, offs, aoffs, oofs, Wa, bias, inv_c,
              Wout, mode, train_layer, n, h, bound, r_half, ve_half, noise_y, noise_x,
              r_now, gate_radius, gate_steps, latch,
              features, k0, rec_every, rec_x, rec_y, rec_v, rec_vl):
    nx = x.shape[0]
    m = hy.shape[1]
    l = ve_half.shape[1]
    L = mode.shape[0]
    NU = u.shape[0]
    D = hx.shape[0] - 1
    d = hy.shape[0] - 1
    k1x = np.empty(nx); k2x = np.empty(nx); k3x = np.empty(nx); k4x = np.empty(nx)
    k1u = np.empty(NU); k2u = np.empty(NU); k3u = np.empty(NU); k4u = np.empty(NU)
    xs = np.empty(nx); us = np.empty(NU)
    xd0 = np.empty(nx); xdm = np.empty(nx); xd1 = np.empty(nx)
    yd0 = np.empty(m); ydm = np.empty(m); yd1 = np.empty(m)
    v = np.empty(l); y = np.empty(m); vl = np.zeros((max(L, 1), l))
    nmax = 1
    for i in range(L):
        nmax = max(nmax, offs[i + 1] - offs[i])
    pre = np.empty(nmax + l); z = np.empty(nmax + 2 * m)  # the step loop allocates nothing more
    zr = np.zeros(NU + L * (2 * m + 3))  # MATVEC_ROWS: [u; a; b; 0] per layer, padding zero
    P = np.zeros(NU)  # MATVEC_ROWS: pre-activations of every layer
    icv = np.zeros(NU)  # 1 / c per node, 0 in a switched-off layer
    for i in range(L):
        for j in range(offs[i], offs[i + 1]):
            icv[j] = inv_c[i] if mode[i] != 2 else 0.0
    t0 = 0
    if train_layer >= 0:
        t0 = offs[train_layer]
    nt = features.shape[1]
    rec = 0
    for k in range(n):
        # delayed plant state at the stage times (linear interpolation at mid-step)
        if D > 0:
            a = (hx_pos + 1) % (D + 1)     # x_{k-D}
            b = (hx_pos + 2) % (D + 1)     # x_{k-D+1}
            for j in range(nx):
                xd0[j] = hx[a, j]
                xd1[j] = hx[b, j]
                xdm[j] = 0.5 * (xd0[j] + xd1[j])
        # delayed measurement y(t - delta) for the training layer
        a = (hy_pos + 1) % (d + 1)
        b = (hy_pos + 2) % (d + 1)
        for j in range(m):
            yd0[j] = hy[a, j]
            yd1[j] = hy[b, j]
            ydm[j] = 0.5 * (yd0[j] + yd1[j])
        for j in range(nt):
            features[k, j] = u[t0 + j]
        ny = noise_y[k]
        if latch[0] == 0:
            _gate(x, ny, r_now[k], p, gate_radius, gate_steps, latch, k, y)
        eng = latch[0]
        # stage 1
        if MATVEC_ROWS:
            _deriv_rows(x, u, xd0 if D > 0 else x, yd0, r_half[2 * k], ve_half[2 * k], ny, p, offs, aoffs, Wa, bias, icv, mode, eng, k1x, k1u, v, y, vl, pre, zr, P)
        else:
            _deriv(x, u, xd0 if D > 0 else x, yd0, r_half[2 * k], ve_half[2 * k], ny, p, offs, aoffs,
               oofs, Wa, bias, inv_c, Wout, mode, eng, k1x, k1u, v, y, vl, pre, z)
        if rec_every > 0 and (k0 + k) % rec_every == 0:
            for j in range(nx):
                rec_x[rec, j] = x[j]
            for j in range(m):
                rec_y[rec, j] = y[j]
            for j in range(l):
                rec_v[rec, j] = v[j]
            for i in range(L):
                for j in range(l):
                    rec_vl[rec, i, j] = vl[i, j]
            rec += 1
        # stage 2
        for j in range(nx):
            xs[j] = x[j] + 0.5 * h * k1x[j]
        for j in range(NU):
            us[j] = u[j] + 0.5 * h * k1u[j]
        if MATVEC_ROWS:
            _deriv_rows(xs, us, xdm if D > 0 else xs, ydm, r_half[2 * k + 1], ve_half[2 * k + 1], ny, p, offs, aoffs, Wa, bias, icv, mode, eng, k2x, k2u, v, y, vl, pre, zr, P)
        else:
            _deriv(xs, us, xdm if D > 0 else xs, ydm, r_half[2 * k + 1], ve_half[2 * k + 1], ny, p,
               offs, aoffs, oofs, Wa, bias, inv_c, Wout, mode, eng, k2x, k2u, v, y, vl, pre, z)
        # stage 3
        for j in range(nx):
            xs[j] = x[j] + 0.5 * h * k2x[j]
        for j in range(NU):
            us[j] = u[j] + 0.5 * h * k2u[j]
        if MATVEC_ROWS:
            _deriv_rows(xs, us, xdm if D > 0 else xs, ydm, r_half[2 * k + 1], ve_half[2 * k + 1], ny, p, offs, aoffs, Wa, bias, icv, mode, eng, k3x, k3u, v, y, vl, pre, zr, P)
        else:
            _deriv(xs, us, xdm if D > 0 else xs, ydm, r_half[2 * k + 1], ve_half[2 * k + 1], ny, p,
               offs, aoffs, oofs, Wa, bias, inv_c, Wout, mode, eng, k3x, k3u, v, y, vl, pre, z)
        # stage 4
        for j in range(nx):
            xs[j] = x[j] + h * k3x[j]
        for j in range(NU):
            us[j] = u[j] + h * k3u[j]
        if MATVEC_ROWS:
            _deriv_rows(xs, us, xd1 if D > 0 else xs, yd1, r_half[2 * k + 2], ve_half[2 * k + 2], ny, p, offs, aoffs, Wa, bias, icv, mode, eng, k4x, k4u, v, y, vl, pre, zr, P)
        else:
            _deriv(xs, us, xd1 if D > 0 else xs, yd1, r_half[2 * k + 2], ve_half[2 * k + 2], ny, p,
               offs, aoffs, oofs, Wa, bias, inv_c, Wout, mode, eng, k4x, k4u, v, y, vl, pre, z)
        ok = True
        for j in range(nx):
            x[j] += h / 6.0 * (k1x[j] + 2.0 * k2x[j] + 2.0 * k3x[j] + k4x[j]) + noise_x[k, j]
            if not (abs(x[j]) <= bound):
                ok = False
        for j in range(NU):
            u[j] += h / 6.0 * (k1u[j] + 2.0 * k2u[j] + 2.0 * k3u[j] + k4u[j])
            if not (abs(u[j]) <= 1e6):
                ok = False
        for j in range(l):
            if not (abs(v[j]) < 1e300):
                ok = False
        # push the new step point into the rings
        if D > 0:
            hx_pos = (hx_pos + 1) % (D + 1)
            for j in range(nx):
                hx[hx_pos, j] = x[j]
        plant_g(x, p, y)
        hy_pos = (hy_pos + 1) % (d + 1)
        for j in range(m):
            hy[hy_pos, j] = y[j] + noise_y[k + 1, j]
        if not ok:
            return 1, k, hx_pos, hy_pos, rec
    return 0, n, hx_pos, hy_pos, rec


# ---- batched trials --------------------------------------------------------------
# B independent control runs of one plant and one set of layer sizes, advanced
# together with the trial index innermost, so that the reservoir loops vectorise
# across trials. Arrays (trial index last where the reservoirs read them):
#   x, xd    (B, nx)        plant state, delayed state at the stage time
#   hx       (B, D+1, nx)   rings of past plant states (common position hx_pos)
#   hy       (B, d+1, m)    rings of past measured outputs (common position hy_pos)
#   u, du    (NU, B)        reservoir states
#   Wa       (K, Bw)        [W | W_in]^T of every layer, flattened as in run_chunk;
#   bias     (NU, Bw)       Bw = 1: one controller shared by all trials (its weights
#   inv_c    (L, Bw)        broadcast), Bw = B: one controller per trial
#   Wout     (KO, Bw)
#   r_half   (2n+1, m, B)   r(t + delta) at the stage times
#   r_now    (n, m, B)      r(t_k), read by the gates
#   noise_y  (n+1, m, B), noise_x (n, nx, B)
#   latch    (3, B) int64   as run_chunk's, per trial; gate_radius, gate_steps shared
#   alive    (B,) int64     1 until the trial diverges; stepped no further then
#   status   (2, B) int64   out: step of divergence (-1: none), records taken
#   rec_x (B, R, nx), rec_y (B, R, m), rec_v (B, R, l), rec_vl (B, R, L, l)
#   gemm     bool           one shared controller through _deriv_batch_gemm: G (flat)
#                           holds per layer, from goffs[i], [[W, W_in, b], [W_out, 0, 0]]
#                           row-major, then the L values 1 / c (Wa, bias, inv_c and Wout
#                           are then unused); otherwise _deriv_batch
@numba.njit(**FLAGS)
def _deriv_batch(x, xd, u, rr, noise, p, offs, aoffs, oofs, Wa, bias, inv_c, Wout, latch,
                 dx, du, v, y, vl, pre, z, xb, yb, vb, ob):
    B = x.shape[0]
    L = offs.shape[0] - 1
    m = y.shape[0]
    l = v.shape[0]
    nx = x.shape[1]
    shared = Wa.shape[1] == 1
    for b in range(B):
        for j in range(nx):
            xb[j] = x[b, j]
        plant_g(xb, p, yb)
        for j in range(m):
            y[j, b] = yb[j] + noise[j, b]
    for j in range(l):
        vj = v[j]
        for b in range(B):
            vj[b] = 0.0
    for i in range(L):
        o0 = offs[i]
        n = offs[i + 1] - o0
        ao = aoffs[i]
        oo = oofs[i]
        if shared and MATVEC_BLAS:
            Wo = Wout.reshape(Wout.shape[0])[oo:oo + l * n].reshape((l, n))  # Bw = 1: flat
            np.dot(Wo, u[o0:o0 + n], vl[i])
        for j in range(l):
            acc = vl[i, j]
            if not (shared and MATVEC_BLAS):
                for b in range(B):
                    acc[b] = 0.0
            for c in range(n if not (shared and MATVEC_BLAS) else 0):
                uc = u[o0 + c]
                if shared:
                    w = Wout[oo + j * n + c, 0]
                    for b in range(B):
                        acc[b] += w * uc[b]
                else:
                    wk = Wout[oo + j * n + c]
                    for b in range(B):
                        acc[b] += wk[b] * uc[b]
            vj = v[j]
            if i == 0:
                for b in range(B):
                    vj[b] += acc[b]
            else:
                eng = latch[0]
                for b in range(B):
                    acc[b] = acc[b] if eng[b] != 0 else 0.0
                    vj[b] += acc[b]
        if shared and MATVEC_BLAS:
            # one gemm for all trials: pre = [W | W_in] [u; y; r] (z is (n + 2m, B))
            zl = z[:n + 2 * m]
            for c in range(n):
                zc = zl[c]
                uc = u[o0 + c]
                for b in range(B):
                    zc[b] = uc[b]
            for c in range(m):
                zc = zl[n + c]
                zr = zl[n + m + c]
                yc = y[c]
                rc = rr[c]
                for b in range(B):
                    zc[b] = yc[b]
                    zr[b] = rc[b]
            At = Wa.reshape(Wa.shape[0])[ao:ao + (n + 2 * m) * n].reshape((n + 2 * m, n))
            pl = pre[:n]
            np.dot(At.T, zl, pl)
            ic = inv_c[i, 0]
            for r in range(n):
                pr = pl[r]
                ur = u[o0 + r]
                dr = du[o0 + r]
                w = bias[o0 + r, 0]
                for b in range(B):
                    dr[b] = (_tanh(pr[b] + w) - ur[b]) * ic
            continue
        for r in range(n):
            pr = pre[r]
            if shared:
                w = bias[o0 + r, 0]
                for b in range(B):
                    pr[b] = w
            else:
                wk = bias[o0 + r]
                for b in range(B):
                    pr[b] = wk[b]
        for c in range(n + 2 * m):
            if c < n:
                zc = u[o0 + c]
            elif c < n + m:
                zc = y[c - n]
            else:
                zc = rr[c - n - m]
            base = ao + c * n
            for r in range(n):
                pr = pre[r]
                if shared:
                    w = Wa[base + r, 0]
                    for b in range(B):
                        pr[b] += w * zc[b]
                else:
                    wk = Wa[base + r]
                    for b in range(B):
                        pr[b] += wk[b] * zc[b]
        for r in range(n):
            pr = pre[r]
            ur = u[o0 + r]
            dr = du[o0 + r]
            if shared:
                ic = inv_c[i, 0]
                for b in range(B):
                    dr[b] = (_tanh(pr[b]) - ur[b]) * ic
            else:
                icb = inv_c[i]
                for b in range(B):
                    dr[b] = (_tanh(pr[b]) - ur[b]) * icb[b]
    for b in range(B):
        for j in range(l):
            vb[j] = v[j, b]
        for j in range(nx):
            xb[j] = x[b, j]
        plant_f(xb, vb, xd[b], p, ob)
        for j in range(nx):
            dx[b, j] = ob[j]


@numba.njit(**FLAGS)
def _deriv_batch_gemm(x, xd, u, rr, noise, p, offs, aoffs, G, latch,
                      dx, du, v, y, vl, zg, pg, xb, yb, vb, ob):
    """``_deriv_batch`` for one controller shared by the trials, one BLAS ``gemm`` per
    layer: ``G`` holds, per layer from ``aoffs[i]``, the row-major ``(n + l) x (n + 2m + 1)``
    matrix ``[[W, W_in, b], [W_out, 0, 0]]``, ``zg`` the trials' ``[u; y; r; 1]`` (trial
    index innermost), so one product gives every trial's pre-activation (bias
    included) and the layer's readout; the ``tanh`` then runs over the layer's
    ``n B`` contiguous values (vectorised whatever B is)."""
    B = x.shape[0]
    L = offs.shape[0] - 1
    m = y.shape[0]
    l = v.shape[0]
    nx = x.shape[1]
    for b in range(B):
        for j in range(nx):
            xb[j] = x[b, j]
        plant_g(xb, p, yb)
        for j in range(m):
            y[j, b] = yb[j] + noise[j, b]
    for j in range(l):
        vj = v[j]
        for b in range(B):
            vj[b] = 0.0
    eng = latch[0]
    for i in range(L):
        o0 = offs[i]
        n = offs[i + 1] - o0
        Kg = n + 2 * m + 1
        R = n + l
        zl = zg[:Kg]
        zl[:n] = u[o0:o0 + n]
        zl[n:n + m] = y
        zl[n + m:n + 2 * m] = rr
        zl[n + 2 * m] = 1.0
        Gi = G[aoffs[i]:aoffs[i] + R * Kg].reshape((R, Kg))
        pl = pg[:R]
        np.dot(Gi, zl, pl)
        for j in range(l):
            acc = pl[n + j]
            vj = v[j]
            vlj = vl[i, j]
            if i == 0:
                for b in range(B):
                    vlj[b] = acc[b]
                    vj[b] += acc[b]
            else:
                for b in range(B):
                    a = acc[b] if eng[b] != 0 else 0.0
                    vlj[b] = a
                    vj[b] += a
        pf = pg[:n].reshape(n * B)
        uf = u[o0:o0 + n].reshape(n * B)
        df = du[o0:o0 + n].reshape(n * B)
        ic = G[aoffs[L] + i]
        for q in range(n * B):
            df[q] = (_tanh(pf[q]) - uf[q]) * ic
    for b in range(B):
        for j in range(l):
            vb[j] = v[j, b]
        for j in range(nx):
            xb[j] = x[b, j]
        plant_f(xb, vb, xd[b], p, ob)
        for j in range(nx):
            dx[b, j] = ob[j]


@numba.njit(**FLAGS)
def run_batch(x, hx, hx_pos, hy, hy_pos, u, p, offs, aoffs, oofs, Wa, bias, inv_c, Wout,
              gemm, goffs, G, n, h, bound, r_half, noise_y, noise_x, r_now, gate_radius, gate_steps, latch,
              alive, status, k0, rec_every, rec_x, rec_y, rec_v, rec_vl):
    B, nx = x.shape
    m = hy.shape[2]
    l = rec_v.shape[2]
    L = offs.shape[0] - 1
    NU = u.shape[0]
    D = hx.shape[1] - 1
    d = hy.shape[1] - 1
    nmax = 1
    for i in range(L):
        nmax = max(nmax, offs[i + 1] - offs[i])
    # every buffer is allocated here, once per call: the step loop allocates nothing
    k1x = np.empty((B, nx)); k2x = np.empty((B, nx)); k3x = np.empty((B, nx)); k4x = np.empty((B, nx))
    k1u = np.empty((NU, B)); k2u = np.empty((NU, B)); k3u = np.empty((NU, B)); k4u = np.empty((NU, B))
    xs = np.empty((B, nx)); us = np.empty((NU, B))
    xd0 = np.empty((B, nx)); xdm = np.empty((B, nx)); xd1 = np.empty((B, nx))
    v = np.empty((l, B)); y = np.empty((m, B)); vl = np.zeros((max(L, 1), l, B))
    pre = np.empty((nmax, B)); z = np.empty((nmax + 2 * m, B))
    xb = np.empty(nx); yb = np.empty(m); vb = np.empty(l); ob = np.empty(nx)
    zg = np.empty((nmax + 2 * m + 1, B)); pg = np.empty((nmax + l, B))  # gemm: [u; y; r; 1], products
    uf = u.reshape(NU * B); usf = us.reshape(NU * B)
    k1uf = k1u.reshape(NU * B); k2uf = k2u.reshape(NU * B); k3uf = k3u.reshape(NU * B)
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(n):
        if D > 0:
            a = (hx_pos + 1) % (D + 1)
            c = (hx_pos + 2) % (D + 1)
            for b in range(B):
                for j in range(nx):
                    xd0[b, j] = hx[b, a, j]
                    xd1[b, j] = hx[b, c, j]
                    xdm[b, j] = 0.5 * (xd0[b, j] + xd1[b, j])
        ny = noise_y[k]
        for b in range(B):
            if latch[0, b] == 0 and alive[b] != 0:
                for j in range(nx):
                    xb[j] = x[b, j]
                _gate_batch(xb, ny, r_now[k], p, gate_radius, gate_steps, latch, k, b, yb)
        if gemm and MATVEC_BLAS:
            _deriv_batch_gemm(x, xd0 if D > 0 else x, u, r_half[2 * k], ny, p, offs, goffs, G, latch, k1x, k1u,
                              v, y, vl, zg, pg, xb, yb, vb, ob)
        else:
            _deriv_batch(x, xd0 if D > 0 else x, u, r_half[2 * k], ny, p, offs, aoffs, oofs, Wa, bias,
                         inv_c, Wout, latch, k1x, k1u, v, y, vl, pre, z, xb, yb, vb, ob)
        if rec_every > 0 and (k0 + k) % rec_every == 0:
            for b in range(B):
                if alive[b] != 0:
                    rec = status[1, b]
                    for j in range(nx):
                        rec_x[b, rec, j] = x[b, j]
                    for j in range(m):
                        rec_y[b, rec, j] = y[j, b]
                    for j in range(l):
                        rec_v[b, rec, j] = v[j, b]
                    for i in range(L):
                        for j in range(l):
                            rec_vl[b, rec, i, j] = vl[i, j, b]
                    status[1, b] = rec + 1
        for b in range(B):
            for j in range(nx):
                xs[b, j] = x[b, j] + hh * k1x[b, j]
        for q in range(NU * B):  # flat: (NU, B) is contiguous, the loop vectorises
            usf[q] = uf[q] + hh * k1uf[q]
        if gemm and MATVEC_BLAS:
            _deriv_batch_gemm(xs, xdm if D > 0 else xs, us, r_half[2 * k + 1], ny, p, offs, goffs, G, latch, k2x, k2u,
                              v, y, vl, zg, pg, xb, yb, vb, ob)
        else:
            _deriv_batch(xs, xdm if D > 0 else xs, us, r_half[2 * k + 1], ny, p, offs, aoffs, oofs, Wa, bias,
                         inv_c, Wout, latch, k2x, k2u, v, y, vl, pre, z, xb, yb, vb, ob)
        for b in range(B):
            for j in range(nx):
                xs[b, j] = x[b, j] + hh * k2x[b, j]
        for q in range(NU * B):  # flat: (NU, B) is contiguous, the loop vectorises
            usf[q] = uf[q] + hh * k2uf[q]
        if gemm and MATVEC_BLAS:
            _deriv_batch_gemm(xs, xdm if D > 0 else xs, us, r_half[2 * k + 1], ny, p, offs, goffs, G, latch, k3x, k3u,
                              v, y, vl, zg, pg, xb, yb, vb, ob)
        else:
            _deriv_batch(xs, xdm if D > 0 else xs, us, r_half[2 * k + 1], ny, p, offs, aoffs, oofs, Wa, bias,
                         inv_c, Wout, latch, k3x, k3u, v, y, vl, pre, z, xb, yb, vb, ob)
        for b in range(B):
            for j in range(nx):
                xs[b, j] = x[b, j] + h * k3x[b, j]
        for q in range(NU * B):  # flat: (NU, B) is contiguous, the loop vectorises
            usf[q] = uf[q] + h * k3uf[q]
        if gemm and MATVEC_BLAS:
            _deriv_batch_gemm(xs, xd1 if D > 0 else xs, us, r_half[2 * k + 2], ny, p, offs, goffs, G, latch, k4x, k4u,
                              v, y, vl, zg, pg, xb, yb, vb, ob)
        else:
            _deriv_batch(xs, xd1 if D > 0 else xs, us, r_half[2 * k + 2], ny, p, offs, aoffs, oofs, Wa, bias,
                         inv_c, Wout, latch, k4x, k4u, v, y, vl, pre, z, xb, yb, vb, ob)
        for j in range(NU):
            for b in range(B):
                if alive[b] != 0:
                    u[j, b] += h6 * (k1u[j, b] + 2.0 * k2u[j, b] + 2.0 * k3u[j, b] + k4u[j, b])
        nxt = noise_y[k + 1]
        for b in range(B):
            if alive[b] == 0:
                continue
            ok = True
            for j in range(nx):
                x[b, j] += h6 * (k1x[b, j] + 2.0 * k2x[b, j] + 2.0 * k3x[b, j] + k4x[b, j]) + noise_x[k, j, b]
                if not (abs(x[b, j]) <= bound):
                    ok = False
            for j in range(NU):
                if not (abs(u[j, b]) <= 1e6):
                    ok = False
            for j in range(l):
                if not (abs(v[j, b]) < 1e300):
                    ok = False
            if D > 0:
                nxp = (hx_pos + 1) % (D + 1)
                for j in range(nx):
                    hx[b, nxp, j] = x[b, j]
            for j in range(nx):
                xb[j] = x[b, j]
            plant_g(xb, p, yb)
            nyp = (hy_pos + 1) % (d + 1)
            for j in range(m):
                hy[b, nyp, j] = yb[j] + nxt[j, b]
            if not ok:
                alive[b] = 0
                status[0, b] = k
        if D > 0:
            hx_pos = (hx_pos + 1) % (D + 1)
        hy_pos = (hy_pos + 1) % (d + 1)
    return hx_pos, hy_pos


@numba.njit(cache=True)  # no fastmath: the twin of _gate, trial b of a batch
def _gate_batch(xb, noise, r, p, radius, steps, latch, k, b, yb):
    plant_g(xb, p, yb)
    s = 0.0
    for j in range(yb.shape[0]):
        e = (yb[j] + noise[j, b]) - r[j, b]
        s += e * e
    if math.sqrt(s) < radius:
        latch[1, b] += 1
        if latch[1, b] >= steps:
            latch[0, b] = 1
            latch[2, b] = k
    else:
        latch[1, b] = 0
