"""Nonlinear MPC with CasADi: multiple shooting, RK4, input bounds, warm start, delays.

The optimal control problem over ``N`` samples of length ``dt``::

    min  sum_k |X_k - X^r_k|_Q^2 + |U_k - U^r_k|_R^2 + |z_N - z^r_N|_S^2
    s.t. X_0 = x(t),  X_{k+1} = F(X_k, U_k, X_{k-D}, X_{k-D+1}),  |U_k| <= v_max

``F`` is ``substeps`` RK4 steps of the full model with ``U_k`` held (zero-order hold)
and, for a delay plant, the delayed state interpolated linearly between the samples
``X_{k-D}`` and ``X_{k-D+1}`` (the measured history where ``k - D < 0``): the method
of steps, exact in the limit ``dt -> h``. ``X^r`` is the reference over the horizon,
``U^r`` the model feed-forward along it (at the middle of each hold interval), and ``S`` the Riccati matrix of the sampled
LQR at the target (the LQR cost-to-go as terminal cost; ``z_N`` is the state with its
history).

Two solvers build on the same NLP (``casadi.nlpsol``): ``"ipopt"`` (interior point)
and ``"sqp"`` (``sqpmethod`` with the active-set QP solver ``qrqp``, compiled
SX expressions, warm-started in primal and dual variables). A solve that fails is
counted in the returned state and the last feasible input is held.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .._errors import check
from ..references import Constant, Reference
from ._common import (as_target, bound_vector, check_bounds, check_stabilizable, delay_steps,
                      discretize, feedforward_function, reference_rate, sample_steps, state_map,
                      weight_matrix)

if TYPE_CHECKING:
    from ..plants import Plant

SOLVERS = ("ipopt", "sqp")


#: the SQP method's status when its step cannot improve the iterate further
_STALLED = "Search_Direction_Becomes_Too_Small"

@dataclass(frozen=True)
class NMPCState:
    """State of an :class:`NMPCController`.

    Attributes
    ----------
    w : ndarray or None
        The last optimal primal vector (``X`` then ``U``), the next warm start.
    lam_x, lam_g : ndarray or None
        Its multipliers.
    v_last : ndarray or None
        The last input of a successful solve (held when a solve fails).
    history : ndarray of shape (D + 1, n_states), or None
        Sampled state history, newest first (delay plants).
    solves, failures, iterations : int
        Solves so far, failed solves among them, and the solver iterations in all.
    solver_seconds : float
        Wall time inside the compiled solver in all (CasADi's ``t_wall_total`` of each
        solve): the step's cost without the interpreter around it.
    """

    w: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    v_last: np.ndarray | None = None
    history: np.ndarray | None = None
    solves: int = 0
    failures: int = 0
    iterations: int = 0
    solver_seconds: float = field(default=0.0, compare=False)  # a timing, not state the control reads


class NMPCController:
    """Nonlinear MPC of a plant's full CasADi model (see the module docstring).

    Parameters
    ----------
    plant : Plant
        The model (its outputs must determine its state).
    horizon : int
        ``N``, samples in the prediction horizon (> 0).
    dt : float
        Sample period, a multiple of ``plant.h`` (and ``tau`` a multiple of ``dt``).
    v_max : float or array_like of shape (n_inputs,), optional
        Input bounds ``|v_j| <= v_max``.
    Q : float or array_like, default 1
        Stage weight on the state error, symmetric positive semi-definite.
    R : float or array_like, default 0.1
        Stage weight on ``v - v_ff``, symmetric positive definite.
    target : array_like of shape (n_states,), or Reference, optional
        Where the terminal cost is designed (the sampled LQR's Riccati matrix there)
        and the bounds checked against the input it needs. Without it the terminal
        weight is ``Q``.
    solver : {"ipopt", "sqp"}
        IPOPT, or CasADi's SQP method with the ``qrqp`` QP solver.
    substeps : int, optional
        RK4 steps per sample (default ``dt / plant.h``: the simulator's own map).
    max_iter : int, default 100
    tol : float, optional
        Convergence tolerance: IPOPT's ``tol`` (default 1e-8), or the SQP method's primal
        and dual tolerances (default 1e-12; its iterations converge fast enough that the
        closed loop then reaches the simulator's rounding floor).

    Attributes
    ----------
    needs : str
        ``"full model"``.
    design_seconds : float
        Time to build the NLP and the terminal cost.
    S : ndarray, shape (n_x (D + 1), n_x (D + 1))
        Terminal weight.

    Examples
    --------
    >>> from toolkit.plants import Lorenz63
    >>> from toolkit.references import Constant
    >>> plant = Lorenz63()
    >>> mpc = NMPCController(plant, horizon=10, dt=0.02, v_max=50.0, target=plant.positive_uss().x)
    >>> v, state = mpc.step(mpc.reset(), 0.0, plant.positive_uss().x, Constant(plant.positive_uss().x))
    """

    needs = "full model"

    def __init__(self, plant: Plant, *, horizon: int = 20, dt: float, v_max: ArrayLike | None = None,
                 Q: ArrayLike = 1.0, R: ArrayLike = 0.1, target: ArrayLike | Reference | None = None,
                 solver: str = "ipopt", substeps: int | None = None,
                 max_iter: int = 100, tol: float | None = None) -> None:
        tic = time.perf_counter()
        check(isinstance(horizon, (int, np.integer)) and not isinstance(horizon, bool) and horizon > 0,
              f"horizon = {horizon!r}: must be a positive integer number of samples")
        check(solver in SOLVERS, f"solver = {solver!r}: choose one of {SOLVERS}")
        n_hold = sample_steps(plant, dt)
        if substeps is None:
            substeps = n_hold
        check(isinstance(substeps, (int, np.integer)) and substeps >= 1,
              f"substeps = {substeps!r}: must be a positive integer")
        check(isinstance(max_iter, (int, np.integer)) and max_iter >= 1,
              f"max_iter = {max_iter!r}: must be a positive integer")
        tol = (1e-8 if solver == "ipopt" else 1e-12) if tol is None else tol
        check(tol > 0, f"tol = {tol!r}: must be positive")
        self.plant, self.horizon, self.dt, self.solver = plant, int(horizon), float(dt), solver
        self.substeps, self.max_iter, self.tol = int(substeps), int(max_iter), float(tol)
        self.Cinv = state_map(plant)
        n, l = plant.n_states, plant.n_inputs
        self.Q = weight_matrix(Q, n, "Q", definite=False)
        self.R = weight_matrix(R, l, "R", definite=True)
        self.v_max = bound_vector(v_max, l)
        self.target = target
        self.D = delay_steps(plant, dt)
        if target is not None:
            x_t = as_target(plant, target)
            check_bounds(plant, target if isinstance(target, Reference) else Constant(plant.output(x_t)),
                         self.v_max)
            import control

            model = discretize(plant, x_t, plant.steady_input(x_t), dt=dt)
            check_stabilizable(model.Phi, model.Gamma, discrete=True,
                               where=f"x = {np.array2string(x_t, precision=4, separator=', ')}")
            K, S, _ = control.dlqr(model.Phi, model.Gamma, model.weight(self.Q), self.R)
            self.S, self._K = np.asarray(S), np.asarray(K)
        else:
            self.S = np.zeros((n * (self.D + 1), n * (self.D + 1)))
            self.S[:n, :n] = self.Q
            self._K = np.zeros((l, n * (self.D + 1)))
        self._build()
        self.design_seconds = time.perf_counter() - tic

    # -- protocol ---------------------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return self.plant.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.plant.n_outputs

    def reset(self, seed: int | None = None) -> NMPCState:
        """No warm start yet, no history, counters at zero (``seed`` is unused)."""
        return NMPCState()

    @staticmethod
    def stats(state: NMPCState) -> dict[str, int]:
        """``{"solves", "failures", "iterations"}`` of a run, read from its final state."""
        return {"solves": state.solves, "failures": state.failures, "iterations": state.iterations}

    def step(self, state: NMPCState, t: float, y: ArrayLike, reference: Reference) -> tuple[np.ndarray, NMPCState]:
        """Solve the OCP from the measured state; return its first input and the new state."""
        n, l, N, D = self.plant.n_states, self.plant.n_inputs, self.horizon, self.D
        x = self.Cinv @ np.asarray(y, float)
        hist = state.history
        if D > 0:
            hist = np.tile(x, (D + 1, 1)) if hist is None else np.vstack([x, hist[:-1]])
        p = self._parameters(x, hist, float(t), reference)
        v_ref0 = p[self._ur_slice][:l]
        w0 = self._warm_start(state, x, hist, p)
        args: dict[str, Any] = dict(x0=w0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=0.0, ubg=0.0)
        if state.lam_x is not None:
            args.update(lam_x0=state.lam_x, lam_g0=state.lam_g)
        ok, iters, secs = False, 0, 0.0
        try:
            sol = self._nlp(**args)
            st = self._nlp.stats()
            iters = int(st.get("iter_count", 0))
            secs = float(st.get("t_wall_total", 0.0))
            w = np.asarray(sol["x"]).ravel()
            # "search direction too small": the SQP cannot improve its iterate (its KKT
            # tolerances are absolute, out of reach near the target of an SI-scaled problem
            # such as the circuit's): a feasible iterate is the solution, not a failure
            ok = (bool(st.get("success", False)) or (st.get("return_status") == _STALLED
                                                     and self._feasible(w, np.asarray(sol["g"]).ravel()))) \
                and bool(np.all(np.isfinite(w)))
        except RuntimeError:  # an evaluation error inside the solver
            ok = False
        common: dict[str, Any] = dict(history=hist, solves=state.solves + 1, iterations=state.iterations + iters,
                      solver_seconds=state.solver_seconds + secs)
        if ok:
            v = w[self._u0]
            new = NMPCState(w=w, lam_x=np.asarray(sol["lam_x"]).ravel(),
                            lam_g=np.asarray(sol["lam_g"]).ravel(), v_last=v, **common)
            return v.copy(), new
        v = state.v_last if state.v_last is not None else self._clip(v_ref0)
        new = NMPCState(w=w0, lam_x=None, lam_g=None, v_last=v, failures=state.failures + 1, **common)
        return np.array(v, float), new

    # -- internals --------------------------------------------------------------------
    def _feasible(self, w: np.ndarray, g: np.ndarray) -> bool:
        """A stalled SQP iterate counts as the solution where it is feasible: the bounds
        hold and the model's equations are met to the solver's tolerance."""
        slack = self.tol * (1.0 + np.abs(w))
        return bool(np.all(w >= self._lbx - slack) and np.all(w <= self._ubx + slack)
                    and np.all(np.abs(g) <= self.tol))

    def _clip(self, v: np.ndarray) -> np.ndarray:
        return v if self.v_max is None else np.clip(v, -self.v_max, self.v_max)

    def _parameters(self, x: np.ndarray, hist: np.ndarray | None, t: float, reference: Reference) -> np.ndarray:
        """``(x0, H, X^r, U^r, z^r_N)`` as one vector."""
        N, D, dt = self.horizon, self.D, self.dt
        ts = t + dt * np.arange(N + 1)
        Xr = reference(ts) @ self.Cinv.T                                   # (N+1, n)
        tk = ts[:-1] + 0.5 * dt  # U_k is held over [t_k, t_k + dt]: feed-forward at the midpoint
        Xk = reference(tk) @ self.Cinv.T
        Xd = reference(tk - self.plant.delay) @ self.Cinv.T if self.plant.has_delay else Xk
        dX = reference_rate(reference, tk) @ self.Cinv.T
        Ur = np.asarray(self._ffN(Xk.T, dX.T, Xd.T)).T                    # (N, l)
        Ur = self._clip(Ur)
        H = cast(np.ndarray, hist)[:0:-1] if D > 0 else np.zeros((0, x.shape[0]))            # x_{k-D} .. x_{k-1}
        Zr = reference(t + dt * (N - np.arange(D + 1))) @ self.Cinv.T     # z^r_N, newest first
        return np.concatenate([x, H.ravel(), Xr.ravel(), Ur.ravel(), Zr.ravel()])

    def _warm_start(self, state: NMPCState, x: np.ndarray, hist: np.ndarray | None, p: np.ndarray) -> np.ndarray:
        """The shifted previous solution; after a failure or at the first sample, a
        rollout of the model under the terminal LQR law (a feasible initial guess)."""
        n, l, N = self.plant.n_states, self.plant.n_inputs, self.horizon
        if state.w is None or state.lam_x is None:
            return self._rollout(x, hist, p)
        X = state.w[: n * (N + 1)].reshape(N + 1, n)
        U = state.w[n * (N + 1):].reshape(N, l)
        X = np.vstack([X[1:], X[-1:]])
        U = np.vstack([U[1:], U[-1:]])
        X[0] = x
        return np.concatenate([X.ravel(), U.ravel()])

    def _rollout(self, x: np.ndarray, hist: np.ndarray | None, p: np.ndarray) -> np.ndarray:
        n, l, N, D = self.plant.n_states, self.plant.n_inputs, self.horizon, self.D
        o = n + n * D
        Xr = p[o:o + n * (N + 1)].reshape(N + 1, n)
        Ur = p[self._ur_slice].reshape(N, l)
        path = [h for h in (cast(np.ndarray, hist)[::-1] if D > 0 else [x])]  # oldest first, ends with x
        X, U = [x], []
        for k in range(N):
            z = np.concatenate([path[-1 - j] - Xr[max(k - j, 0)] for j in range(D + 1)])
            u = self._clip(Ur[k] - self._K @ z)
            d0 = path[-1 - D] if D else path[-1]
            d1 = path[-D] if D else path[-1]
            xn = np.asarray(self._F(path[-1], u, d0, d1)).ravel()
            if not np.all(np.isfinite(xn)) or np.max(np.abs(xn)) > self.plant.bound:
                xn = path[-1]
            path.append(xn)
            X.append(xn)
            U.append(u)
        return np.concatenate([np.ravel(X), np.ravel(U)])

    def _build(self) -> None:
        plant, N, D, M = self.plant, self.horizon, self.D, self.substeps
        n, l = plant.n_states, plant.n_inputs
        dt, hs = self.dt, self.dt / M
        pv = ca.DM(plant.p)
        xs, us = ca.SX.sym("x", n), ca.SX.sym("u", l)
        d0, d1 = ca.SX.sym("d0", n), ca.SX.sym("d1", n)

        def f(x_: ca.SX, xd_: ca.SX) -> ca.SX:
            return plant.f_fun(x_, us, xd_, pv)

        xk = xs
        for i in range(M):  # RK4 substeps; delayed state on the line from d0 to d1
            a, b = i / M, (i + 1) / M
            xa, xm, xb = (d0 + a * (d1 - d0), d0 + 0.5 * (a + b) * (d1 - d0), d0 + b * (d1 - d0))
            if D == 0:
                k1 = plant.f_fun(xk, us, xk, pv)
                k2 = plant.f_fun(xk + hs / 2 * k1, us, xk + hs / 2 * k1, pv)
                k3 = plant.f_fun(xk + hs / 2 * k2, us, xk + hs / 2 * k2, pv)
                k4 = plant.f_fun(xk + hs * k3, us, xk + hs * k3, pv)
            else:
                k1 = f(xk, xa)
                k2 = f(xk + hs / 2 * k1, xm)
                k3 = f(xk + hs / 2 * k2, xm)
                k4 = f(xk + hs * k3, xb)
            xk = xk + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [xs, us, d0, d1], [xk])
        self._F = F

        X = ca.SX.sym("X", n, N + 1)
        U = ca.SX.sym("U", l, N)
        x0 = ca.SX.sym("x0", n)
        H = ca.SX.sym("H", n, D)
        Xr = ca.SX.sym("Xr", n, N + 1)
        Ur = ca.SX.sym("Ur", l, N)
        Zr = ca.SX.sym("Zr", n, D + 1)

        def S_(j: int) -> ca.SX:  # sample j of the state path, the measured history for j < 0
            return X[:, j] if j >= 0 else H[:, j + D]

        Q, R, S = ca.DM(self.Q), ca.DM(self.R), ca.DM(self.S)
        J: Any = 0
        g = [X[:, 0] - x0]
        for k in range(N):
            ex, eu = X[:, k] - Xr[:, k], U[:, k] - Ur[:, k]
            J += ca.bilin(Q, ex, ex) + ca.bilin(R, eu, eu)
            g.append(X[:, k + 1] - F(X[:, k], U[:, k], S_(k - D) if D else X[:, k],
                                     S_(k - D + 1) if D else X[:, k]))
        zN = ca.vertcat(*[S_(N - j) for j in range(D + 1)])
        ez = zN - ca.vec(Zr)
        J += ca.bilin(S, ez, ez)
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        # the layout of _parameters: ca.vec stacks columns, i.e. one sample after another
        pvec = ca.vertcat(x0, ca.vec(H), ca.vec(Xr), ca.vec(Ur), ca.vec(Zr))
        nlp: dict[str, Any] = {"x": w, "p": pvec, "f": J, "g": ca.vertcat(*g)}
        if self.solver == "ipopt":
            opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "record_time": True,
                                    "ipopt.sb": "yes",
                    "ipopt.max_iter": self.max_iter, "ipopt.tol": self.tol, "error_on_fail": False}
        else:
            opts = {"qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False,
                                                       "print_info": False, "error_on_fail": False},
                    "print_header": False, "print_iteration": False, "print_status": False,
                    "print_time": False, "record_time": True, "max_iter": self.max_iter, "tol_pr": self.tol,
                    "tol_du": self.tol, "error_on_fail": False}
        self._nlp = ca.nlpsol("nmpc", "ipopt" if self.solver == "ipopt" else "sqpmethod", nlp, opts)
        self._ffN = feedforward_function(plant).map(N)
        inf = np.inf
        ub_u = np.full(l * N, inf) if self.v_max is None else np.tile(self.v_max, N)
        self._lbx = np.concatenate([np.full(n * (N + 1), -inf), -ub_u])
        self._ubx = np.concatenate([np.full(n * (N + 1), inf), ub_u])
        self._u0 = slice(n * (N + 1), n * (N + 1) + l)
        o = n + n * D + n * (N + 1)
        self._ur_slice = slice(o, o + l * N)
