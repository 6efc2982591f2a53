"""Local stability of a closed loop at its target: the closed-loop Jacobian from CasADi.

The paper's first "future direction" (Sec. VII): a local stability analysis of the
learned controller. For every controller family the closed loop around the target is
linearised with everything that carries state:

- **Reservoir controllers** (ESN, deep ESN; continuous time): the plant ODE and the
  reservoir ODEs ``c_i du_i/dt = -u_i + tanh(W_i u_i + W_in_i [g(x); r] + b_i)`` with
  ``v = sum_i W_out_i u_i``. The closed loop's equilibrium nearest the target is found
  by a Newton rootfinder (a learned controller holds a point near, not at, its
  target); the **spectral abscissa** ``max Re(lambda)`` of the Jacobian there is the
  margin (stable if negative). A deep ESN with an engagement latch has all layers
  engaged at the target, so all are included.
- **Sampled controllers** (LQR, NMPC, linear MPC, and their observer-fed versions):
  the discrete closed loop over one sample, the plant's zero-order-hold map (RK4 steps
  of ``h`` with ``v`` held, as the simulator integrates) and the controller's own
  linear dynamics (the Kalman filter's prediction). NMPC and linear MPC are linearised
  through their finite-horizon Riccati recursion with their terminal weight, which is
  the sensitivity of the optimiser's solution at the target when no bound is active.
  The **spectral radius** is the margin (stable if below 1).
- **Sampled learned and model-free laws**: the NG-RC (its law as a polynomial of the
  measurement and its delay taps, the taps part of the loop's state; a learned law
  holds a point near, not at, the target, found by a Newton rootfinder as for the
  reservoirs) and delayed feedback (Pyragas / ETDAS: the delay lines of ``y`` and ``F``
  are the loop's state; it holds any steady state of the free plant).

Which families are linearised, and how, is one table (:data:`LINEARISERS`).

**The check against simulation** (:func:`perturbation_growth`) runs the loop from its
equilibrium plus a small perturbation for a horizon sized by the margin itself
(:func:`check_horizon`): long enough that the slowest mode, ``exp(rate T)`` with
``rate`` the abscissa or ``ln(radius) / dt``, has shrunk or grown by ``factor``
(default :data:`CHECK_FACTOR` = 1e4). A loop agrees with its margin
(:func:`agrees`) when the perturbation shrank below ``factor ** -0.5`` (stable) or grew
beyond ``factor ** 0.5`` (unstable): the square root leaves a factor 100 either way
for the perturbation's projection on the slowest mode and for the transient gain of a
non-normal loop. Reservoir loops run in the compiled kernel, sampled ones through
the simulator's zero-order hold; neither pays for more than the margin asks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .._errors import ConfigError, check
from ..baselines import (DelayedFeedbackController, ExtendedKalman, LinearMPCController, LQRController,
                         NMPCController, ObservedController, Saturated, SteadyStateKalman, lift_reference)
from ..rc import NGRCController
from ..references import Constant, Reference

if TYPE_CHECKING:
    from ..plants import Plant
    from ..protocol import Controller
    from ..sim import LoopState, Trajectory


@dataclass(frozen=True)
class Margin:
    """The local stability of a closed loop at its target.

    Attributes
    ----------
    kind : {"continuous", "discrete"}
    value : float
        Spectral abscissa (continuous) or spectral radius (discrete) of the Jacobian.
    stable : bool
        ``value < 0`` (continuous) or ``value < 1`` (discrete).
    eigenvalues : ndarray, shape (n,)
    jacobian : ndarray, shape (n, n)
        Over the plant state followed by the controller's internal state.
    x_eq : ndarray, shape (n_states,)
        The plant state the loop is linearised at.
    z_eq : ndarray
        The controller's internal state there (reservoir states, or the observer's
        prediction error, zero).
    offset : float
        ``|g(x_eq) - r|``: how far from the target the closed loop's equilibrium is.
    controller : str
        The controller's type name.
    dt : float or None
        The sample period of a discrete margin (``None`` for a continuous one).
    """

    kind: str
    value: float
    stable: bool
    eigenvalues: np.ndarray = field(repr=False)
    jacobian: np.ndarray = field(repr=False)
    x_eq: np.ndarray = field(repr=False)
    z_eq: np.ndarray = field(repr=False)
    offset: float
    controller: str
    dt: float | None = None

    @property
    def n_internal(self) -> int:
        """Dimension of the controller's internal state in the Jacobian."""
        return len(self.z_eq)

    @property
    def rate(self) -> float:
        """The slowest mode's exponential rate per unit time: the abscissa, or
        ``ln(radius) / dt`` (negative: stable)."""
        if self.kind == "continuous":
            return float(self.value)
        assert self.dt is not None
        return float(np.log(max(self.value, 1e-300)) / self.dt)


def _target_output(plant: Plant, target: ArrayLike | Reference) -> np.ndarray:
    if isinstance(target, Constant):
        r = target.value
    elif isinstance(target, Reference):
        raise ConfigError(f"target = {type(target).__name__}: the margin is taken at a constant target")
    else:
        r = np.atleast_1d(np.asarray(target, float))
    check(r.shape == (plant.n_outputs,) and bool(np.all(np.isfinite(r))),
          f"target = {target!r}: must be a finite output of length {plant.n_outputs}")
    return r


def _target_state(plant: Plant, r: np.ndarray) -> np.ndarray:
    if plant.n_outputs == plant.n_states:
        C = plant.jacobians(plant.x0)[3]
        if np.linalg.matrix_rank(C) == plant.n_states:
            return np.linalg.solve(C, r)
    return lift_reference(plant, Constant(r)).value


# -- continuous: reservoir controllers -------------------------------------------------

def _reservoir_margin(plant: Plant, controller: Any, r: np.ndarray, x_t: np.ndarray) -> Margin:
    layers = controller.compiled_layers()
    n = plant.n_states
    x = ca.SX.sym("x", n)
    us = [ca.SX.sym(f"u{i}", lay.W.shape[0]) for i, lay in enumerate(layers)]
    pv = ca.DM(plant.p)
    y = plant.g_fun(x, pv)
    z = ca.vertcat(y, ca.DM(r))
    v: Any = 0
    du = []
    for lay, u in zip(layers, us):
        v = v + ca.DM(np.asarray(lay.W_out_, float)) @ u
        pre = ca.DM(lay.W) @ u + ca.DM(lay.W_in) @ z + ca.DM(lay.b)
        du.append((ca.tanh(pre) - u) / float(lay.c))
    dx = plant.f_fun(x, v, x, pv)
    w = ca.vertcat(x, *us)
    rhs = ca.vertcat(dx, *du)
    F = ca.Function("cl", [w], [rhs])
    J = ca.Function("J", [w], [ca.jacobian(rhs, w)])
    # start: the target, each reservoir at its fixed point with y = r
    u0 = []
    for lay in layers:
        u_fix = np.zeros(lay.W.shape[0])
        drive = lay.W_in @ np.concatenate([r, r]) + lay.b
        for _ in range(500):
            u_fix = np.tanh(lay.W @ u_fix + drive)
        u0.append(u_fix)
    w0 = np.concatenate([x_t, *u0])
    solver = ca.rootfinder("eq", "newton", F, {"abstol": 1e-12, "max_iter": 100, "error_on_fail": False})
    w_eq = np.asarray(solver(w0)).ravel()
    res = float(np.max(np.abs(np.asarray(F(w_eq)).ravel()))) if np.all(np.isfinite(w_eq)) else np.inf
    check(res < 1e-8 and np.linalg.norm(w_eq[:n] - x_t) < 0.5 * max(1.0, float(np.linalg.norm(x_t))),
          f"closed_loop_margin: the closed loop of {type(controller).__name__} has no equilibrium "
          f"near the target (Newton residual {res:.3g}); the margin is undefined")
    Jm = np.asarray(J(w_eq))
    eig = np.linalg.eigvals(Jm)
    value = float(np.max(eig.real))
    offset = float(np.linalg.norm(plant.output(w_eq[:n]) - r))
    return Margin(kind="continuous", value=value, stable=value < 0, eigenvalues=eig, jacobian=Jm,
                  x_eq=w_eq[:n], z_eq=w_eq[n:], offset=offset, controller=type(controller).__name__)


# -- discrete: sampled controllers -------------------------------------------------------

def rk4_map(plant: Plant, dt: float, substeps: int) -> ca.Function:
    """CasADi ``F(x, v) -> x(t + dt)``: ``substeps`` RK4 steps with ``v`` held.

    Parameters
    ----------
    plant : Plant
    dt : float
    substeps : int

    Returns
    -------
    casadi.Function
        Inputs ``x`` (n_states), ``v`` (n_inputs); outputs ``x+``, ``dx+/dx``, ``dx+/dv``.
    """
    from ..baselines import rk4_map as step_map

    x, v = ca.SX.sym("x", plant.n_states), ca.SX.sym("v", plant.n_inputs)
    xk = step_map(plant, dt, substeps)(x, v)
    return ca.Function("F", [x, v], [xk, ca.jacobian(xk, x), ca.jacobian(xk, v)])


def _riccati_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray,
                  N: int) -> np.ndarray:
    """First gain of the finite-horizon LQ problem with terminal weight ``S``."""
    P = S
    K = None
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
    return cast(np.ndarray, K)


@dataclass(frozen=True)
class _Law:
    """A sampled controller linearised at the target, in deviations:
    ``s+ = Ac s + Bc dy``, ``dv = Cc s + Dc dy``."""

    Ac: np.ndarray
    Bc: np.ndarray
    Cc: np.ndarray
    Dc: np.ndarray
    v_t: np.ndarray
    x_eq: np.ndarray | None = None  # the loop's equilibrium when it is not the target


def _static(K_state: np.ndarray, Cinv: np.ndarray, v_t: ArrayLike) -> _Law:
    l, m = K_state.shape[0], Cinv.shape[1]
    return _Law(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((l, 0)), -K_state @ Cinv, np.asarray(v_t))


def _state_gain(ctrl: Any, x_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(K, v_t)`` of a full-state design's law ``v = v_t - K (x - x_t)`` near the target."""
    if isinstance(ctrl, LQRController):
        check(ctrl.D == 0, "closed_loop_margin: delay designs are not linearised here")
        return ctrl.K, ctrl.v_target
    if isinstance(ctrl, NMPCController):
        check(ctrl.D == 0, "closed_loop_margin: delay designs are not linearised here")
        v_t = ctrl.plant.steady_input(x_t)
        _, A, B = (np.asarray(a) for a in rk4_map(ctrl.plant, ctrl.dt, ctrl.substeps)(x_t, v_t))
        return _riccati_gain(A, B, ctrl.Q, ctrl.R, ctrl.S, ctrl.horizon), v_t
    if isinstance(ctrl, LinearMPCController):
        check(ctrl.D == 0, "closed_loop_margin: delay designs are not linearised here")
        m = ctrl.model
        return _riccati_gain(m.Phi, m.Gamma, ctrl.Q, ctrl.R, ctrl.S, ctrl.horizon), m.v_bar
    raise ConfigError(f"closed_loop_margin: no linearisation of {type(ctrl).__name__}")


def _full_state_law(plant: Plant, ctrl: Any, x_t: np.ndarray, r: np.ndarray) -> _Law:
    K, v_t = _state_gain(ctrl, x_t)
    return _static(K, ctrl.Cinv, v_t)


def _observed_law(plant: Plant, ctrl: ObservedController, x_t: np.ndarray, r: np.ndarray) -> _Law:
    K, v_t = _state_gain(ctrl.controller, x_t)
    obs = ctrl.observer
    if isinstance(obs, SteadyStateKalman):
        Phi, Gamma, C, M = obs.Phi, obs.Gamma, obs.C, obs.M
    elif isinstance(obs, ExtendedKalman):
        Phi, Gamma, C, M = obs.steady_state(x_t)
    else:
        raise ConfigError(f"closed_loop_margin: no linearisation of the observer {type(obs).__name__}")
    n = Phi.shape[0]
    IMC = np.eye(n) - M @ C
    # x_f = (I - M C) xp + M dy;  dv = -K x_f;  xp+ = Phi x_f + Gamma dv
    G = Phi - Gamma @ K
    return _Law(Ac=G @ IMC, Bc=G @ M, Cc=-K @ IMC, Dc=-K @ M, v_t=np.asarray(v_t))


def _equilibrium(plant: Plant, v_of_y: ca.Function | None, x_t: np.ndarray, who: str) -> np.ndarray:
    """The plant state nearest ``x_t`` where ``f(x, v(g(x))) = 0``: the sampled loop's
    fixed point (the input held over a sample is the same at every sample there)."""
    x = ca.SX.sym("x", plant.n_states)
    pv = ca.DM(plant.p)
    v = v_of_y(plant.g_fun(x, pv)) if v_of_y is not None else ca.DM.zeros(plant.n_inputs)
    fx = plant.f_fun(x, v, x, pv)
    F = ca.Function("eq", [x], [fx])
    J = ca.Function("J", [x], [ca.jacobian(fx, x)])
    x_eq = np.asarray(ca.rootfinder("eq", "newton", F, {"abstol": 1e-300, "max_iter": 50,
                                                          "error_on_fail": False})(x_t)).ravel()
    res = np.inf
    if np.all(np.isfinite(x_eq)):  # the next Newton correction, in the state's own units
        with np.errstate(all="ignore"):
            dx = np.linalg.lstsq(np.asarray(J(x_eq)), np.asarray(F(x_eq)).ravel(), rcond=None)[0]
        res = float(np.max(np.abs(dx)) / (float(np.max(np.abs(x_t))) or 1.0))
    check(res < 1e-9 and np.linalg.norm(x_eq - x_t) < 0.5 * max(1e-9, float(np.linalg.norm(x_t))),
          f"closed_loop_margin: the closed loop of {who} has no equilibrium near the target "
          f"(Newton residual {res:.3g}); the margin is undefined")
    return x_eq


def _shift(blocks: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A delay line of ``blocks`` samples of length ``m``, oldest first: ``(S, E, P0)``
    with ``line+ = S line + E y`` and ``P0 line`` the oldest sample."""
    N = blocks * m
    S = np.eye(N, k=m)
    E = np.zeros((N, m))
    P0 = np.zeros((m, N))
    if blocks:  # an NG-RC with one tap (k = 1) keeps no line
        E[N - m:] = np.eye(m)
        P0[:, :m] = np.eye(m)
    return S, E, P0


def _ngrc_law(plant: Plant, ctrl: Any, x_t: np.ndarray, r: np.ndarray) -> _Law:
    """The NG-RC's law ``u = G [O(y_n, y_{n-s}, ...), r, r]`` linearised in the current
    measurement and its delay taps (the taps are the loop's state), at the loop's own
    fixed point (a learned model holds a point near the target)."""
    f = ctrl.features_
    m, H = f.n_outputs, f.history
    y = ca.SX.sym("y", m)
    past = ca.SX.sym("past", H * m)  # y_{n-H} .. y_{n-1}, oldest first
    rows = [past[i * m:(i + 1) * m] for i in range(H)] + [y]
    lin = ca.vertcat(*[rows[H - j * f.s] for j in range(f.k)]) * float(f.input_scale)
    parts: list[Any] = [ca.DM.ones(1)] if f.constant else []
    parts.append(lin)
    for idx in f.exponents:
        term: Any = 1
        for i in idx:
            term = term * lin[i]
        parts.append(term)
    G = np.asarray(ctrl.gain_matrix_, float)
    nf = f.n_features
    v = ca.DM(G[:, :nf]) @ ca.vertcat(*parts) + ca.DM(G[:, nf:nf + m] @ r + G[:, nf + m:nf + 2 * m] @ r)
    law = ca.Function("law", [y, past], [v, ca.jacobian(v, y), ca.jacobian(v, past)])
    static = ca.Function("static", [y], [law(y, ca.repmat(y, H, 1))[0]])
    x_eq = _equilibrium(plant, static, x_t, type(ctrl).__name__)
    y_eq = plant.output(x_eq)
    v_eq, Dv, Cv = (np.asarray(a) for a in law(y_eq, np.tile(y_eq, H)))
    v_eq = v_eq.ravel()
    if ctrl.u_max is not None:  # a clipped component does not respond
        free = (np.abs(v_eq) < float(ctrl.u_max)).astype(float)[:, None]
        Dv, Cv, v_eq = free * Dv, free * Cv, np.clip(v_eq, -ctrl.u_max, ctrl.u_max)
    S, E, _ = _shift(H, m)
    return _Law(Ac=S, Bc=E, Cc=Cv.reshape(len(v_eq), H * m), Dc=Dv, v_t=v_eq, x_eq=x_eq)


def _delayed_feedback_law(plant: Plant, ctrl: DelayedFeedbackController, x_t: np.ndarray,
                          r: np.ndarray) -> _Law:
    """Pyragas / ETDAS: ``F = (1 - R) y(t - T) + R F(t - T)``, ``v = K (F - y)``, with
    the delay lines of ``y`` and ``F`` (``T / dt`` samples each) as the loop's state. The
    feedback vanishes at every steady state of the free plant: it is linearised at the
    one nearest the target, switched on (``switch_on="near"`` is on there)."""
    m, nT, R = ctrl.n_outputs, ctrl.n_T, float(ctrl.R_e)
    K = np.asarray(ctrl.K, float)
    x_eq = _equilibrium(plant, None, x_t, type(ctrl).__name__)
    S, E, P0 = _shift(nT, m)
    Z = np.zeros_like(S)
    Ac = np.block([[S, Z], [(1.0 - R) * E @ P0, S + R * E @ P0]])
    Bc = np.vstack([E, np.zeros_like(E)])
    Cc = K @ np.hstack([(1.0 - R) * P0, R * P0])
    return _Law(Ac=Ac, Bc=Bc, Cc=Cc, Dc=-K, v_t=np.zeros(K.shape[0]), x_eq=x_eq)


#: controller type -> how its law is linearised (sampled) ; reservoir controllers are
#: recognised by ``compiled_layers()``
LINEARISERS: dict[type, Callable[..., _Law]] = {
    LQRController: _full_state_law,
    NMPCController: _full_state_law,
    LinearMPCController: _full_state_law,
    ObservedController: _observed_law,
    NGRCController: _ngrc_law,
    DelayedFeedbackController: _delayed_feedback_law,
}


def _sampled_margin(plant: Plant, controller: Any, r: np.ndarray, x_t: np.ndarray) -> Margin:
    lin = next((fn for typ, fn in LINEARISERS.items() if isinstance(controller, typ)), None)
    if lin is None:
        raise ConfigError(f"closed_loop_margin: no linearisation of {type(controller).__name__}; "
                          f"linearised: reservoir controllers, {', '.join(t.__name__ for t in LINEARISERS)}")
    check(not plant.has_delay, "closed_loop_margin: delay plants are not linearised here")
    law = lin(plant, controller, x_t, r)
    x_eq = x_t if law.x_eq is None else law.x_eq
    dt = float(controller.dt)
    n_hold = int(round(dt / plant.h))
    check(n_hold >= 1 and abs(n_hold * plant.h - dt) < 1e-9 * dt,
          f"controller dt = {dt}: must be a multiple of the plant step h = {plant.h}")
    _, Ap, Bp = (np.asarray(a) for a in rk4_map(plant, dt, n_hold)(x_eq, law.v_t))
    C = plant.jacobians(x_eq)[3]
    ns = law.Ac.shape[0]
    J = np.block([[Ap + Bp @ law.Dc @ C, Bp @ law.Cc],
                  [law.Bc @ C, law.Ac]]) if ns else Ap + Bp @ law.Dc @ C
    eig = np.linalg.eigvals(J)
    value = float(np.max(np.abs(eig)))
    offset = float(np.linalg.norm(plant.output(x_eq) - r))
    return Margin(kind="discrete", value=value, stable=value < 1, eigenvalues=eig, jacobian=J,
                  x_eq=x_eq, z_eq=np.zeros(ns), offset=offset, controller=type(controller).__name__, dt=dt)


def closed_loop_margin(plant: Plant, controller: Controller, target: ArrayLike | Reference) -> Margin:
    """The closed-loop Jacobian at the target and its stability margin.

    Parameters
    ----------
    plant : Plant
        The plant as it is (not necessarily the model a design used).
    controller : Controller
        A reservoir controller (``compiled_layers()``), or a sampled design of
        :data:`LINEARISERS` (a :class:`~toolkit.baselines.Saturated` wrapper is
        looked through: no bound is active at the target).
    target : Constant or array_like of shape (n_outputs,)
        The output the loop holds.

    Returns
    -------
    Margin
        Continuous (spectral abscissa) for a reservoir controller, discrete (spectral
        radius of the one-sample map) for a sampled one.

    Raises
    ------
    ConfigError
        For a moving target, a controller family without a linearisation, a delay
        plant, or a reservoir loop without an equilibrium near the target.

    Examples
    --------
    >>> from toolkit.plants import Lorenz63
    >>> from toolkit.baselines import lqr_controller
    >>> plant = Lorenz63()
    >>> ctrl = lqr_controller(plant, plant.positive_uss().x, Q=1.0, R=0.1, dt=0.01)
    >>> closed_loop_margin(plant, ctrl, plant.positive_uss().y).stable
    True
    """
    r = _target_output(plant, target)
    while isinstance(controller, Saturated):
        controller = controller.controller
    x_t = _target_state(plant, r)
    if getattr(controller, "compiled_layers", None) is not None:
        return _reservoir_margin(plant, controller, r, x_t)
    return _sampled_margin(plant, controller, r, x_t)


#: how far the check's horizon lets the slowest mode shrink or grow (see the module docstring)
CHECK_FACTOR = 1e4


def check_horizon(margin: Margin, factor: float = CHECK_FACTOR, *, h: float, max_steps: int = 2_000_000) -> float:
    """The simulation horizon of the check: ``ln(factor) / |rate|``, whole samples.

    Parameters
    ----------
    margin : Margin
    factor : float, default :data:`CHECK_FACTOR`
        How much the slowest mode ``exp(rate T)`` shrinks (stable) or grows (unstable) over
        the horizon; ``> 1``.
    h : float
        The plant step (the horizon is a whole number of steps, and of samples for a
        discrete margin).
    max_steps : int, default 2_000_000
        The longest horizon in plant steps (a margin within ``ln(factor) / (max_steps h)``
        of neutral is not separated; :func:`agrees` says so).

    Returns
    -------
    float
        The horizon, at least ten samples (discrete) or 100 plant steps (continuous).
    """
    check(np.isfinite(factor) and factor > 1, f"factor = {factor!r}: must be > 1")
    unit = float(margin.dt) if margin.kind == "discrete" and margin.dt else h
    n_min = 10 if margin.kind == "discrete" else 100
    rate = abs(margin.rate)
    n_max = max(n_min, int(max_steps * h / unit))
    n = n_max if rate * n_max * unit <= np.log(factor) else int(np.ceil(np.log(factor) / (rate * unit)))
    steps = max(n_min, n) * unit / h
    return float(round(steps) * h)


def agrees(margin: Margin, growth: float, factor: float = CHECK_FACTOR) -> bool | None:
    """Whether the simulated growth of a perturbation over :func:`check_horizon` agrees
    with the margin: ``growth < factor ** -0.5`` for a stable margin, ``> factor ** 0.5``
    for an unstable one; ``None`` where it falls in between (not separated).

    Parameters
    ----------
    margin : Margin
    growth : float
        From :func:`perturbation_growth` (``inf``: the loop diverged).
    factor : float, default :data:`CHECK_FACTOR`

    Returns
    -------
    bool or None
    """
    lo, hi = factor ** -0.5, factor ** 0.5
    if growth < lo:
        return bool(margin.stable)
    if growth > hi:
        return not margin.stable
    return None


def perturbation_growth(plant: Plant, controller: Controller, target: ArrayLike | Reference,
                        margin: Margin | None = None, *, eps: float = 1e-3,
                        duration: float | None = None, factor: float = CHECK_FACTOR,
                        scale: ArrayLike | None = None, seed: int = 0) -> float:
    """Simulate the loop from its equilibrium plus a small perturbation; return the growth.

    The plant starts at ``x_eq + eps * scale * d`` (``d`` a random unit vector from
    ``seed``), a reservoir controller at its equilibrium state ``z_eq`` with every layer
    engaged, a sampled one from its reset (an observer from its prior at the target, a
    delay line or NG-RC taps filled with the first measurement); the plant's noise is
    switched off (the margin is that of the deterministic loop). The result is
    ``|(x(duration) - x_eq) / scale| / eps``. A stable margin should give a ratio well
    below 1, an unstable one well above (:func:`agrees`; the check
    :func:`closed_loop_margin` is tested by). Reservoir loops run in the compiled
    kernel; sampled ones through the simulator's zero-order hold.

    Parameters
    ----------
    plant : Plant
    controller : Controller
    target : Constant or array_like
    margin : Margin, optional
        Its :func:`closed_loop_margin` (computed if not given).
    eps : float, default 1e-3
        Size of the perturbation of the plant state (in units of ``scale``).
    duration : float, optional
        A multiple of ``plant.h``; default :func:`check_horizon` of the margin and
        ``factor``.
    factor : float, default :data:`CHECK_FACTOR`
        See :func:`check_horizon` (used when ``duration`` is not given).
    scale : array_like, shape (n_states,), optional
        The states' units for the perturbation and its norm (default 1 each: e.g.
        ``(1, 1, 1e-3)`` puts the circuit's current in mA beside its volts).
    seed : int, default 0

    Returns
    -------
    float
        ``inf`` if the loop diverged.
    """
    from dataclasses import replace

    from ..sim import initial_state, simulate

    check(eps > 0 and np.isfinite(eps), f"eps = {eps!r}: must be positive")
    margin = closed_loop_margin(plant, controller, target) if margin is None else margin
    w = np.ones(plant.n_states) if scale is None else np.broadcast_to(np.asarray(scale, float), (plant.n_states,))
    check(bool(np.all(np.isfinite(w)) and np.all(w > 0)), f"scale = {scale!r}: must be positive, one per state")
    if duration is None:
        duration = check_horizon(margin, factor, h=plant.h)
    if np.any(plant.measurement_noise) or np.any(plant.process_noise):
        plant = plant.replace(measurement_noise=0.0, process_noise=0.0)
    rng = np.random.default_rng(seed)
    d = rng.standard_normal(plant.n_states)
    x0 = margin.x_eq + eps * w * d / np.linalg.norm(d)
    ref = Constant(_target_output(plant, target))
    state = initial_state(plant, x0=x0, seed=seed,
                          history=max(1, int(round(float(getattr(controller, "delta", 0.0) or 0.0) / plant.h))))
    if margin.kind == "continuous":
        inner: Any = controller
        while isinstance(inner, Saturated):
            inner = inner.controller
        sizes = np.cumsum([0] + [lay.W.shape[0] for lay in inner.compiled_layers()])
        state = replace(state, u=tuple(margin.z_eq[a:b].copy() for a, b in zip(sizes[:-1], sizes[1:])),
                        engaged=True)
    every = max(1, min(10_000, int(round(duration / plant.h))))
    traj = cast("Trajectory", simulate(plant, controller, ref, duration=duration, state=state, record_every=every))
    if traj.diverged:
        return float("inf")
    return float(np.linalg.norm((cast("LoopState", traj.final_state).x - margin.x_eq) / w) / eps)
