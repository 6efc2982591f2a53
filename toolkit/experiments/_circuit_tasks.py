"""The three circuit tasks of Kent, Barbosa and Gauthier (2024) for every controller.

``circuit-uss``
    Hold the positive nonzero USS ``(V1ss, V2ss)`` (``path=uss``).
``circuit-switch``
    The paper's switching task (Sec. VIII; :mod:`toolkit.experiments._circuit`): a
    raised-cosine switch between the two nonzero USSs every half ``period``. Kent et al.
    also switch between the two nonzero USSs ("rapid switching"); the text we could
    reach gives neither their switching rate nor the shape of the change, so the paper's
    path keeps the name. A faster, sharper switch is ``--set period=P transition=T``.
``circuit-track``
    A random band-limited trajectory within the attractor's range
    (:func:`tracking_reference`): ``V1`` is the dESN's exploration signal (cut-off
    ``1 / track_lambda``, peak ``track_amplitude``), ``V2`` the circuit's own response to
    it; every controller reads the reference one step ahead where it can (the NG-RC's
    ``r_{n+1}``).

Every task runs with ``V1, V2`` measured and ``v1`` actuated (no current sensor), in
floating point (``board=none``: white measurement noise at the noise floor) or on the
emulated board (``board=paper``: :class:`toolkit.hardware.Board` with the ``--set`` board
fields, the noise input-referred at the ADCs, one tick of computation plus the board's
latency for every controller). ``controller`` picks the family:

- ``desn``: the paper's layered protocol (:func:`run_circuit`): layer 1 and layer 2 rows;
  on the board trained in the emulated loop (``train=hardware``) or in float
  (``train=float``).
- ``ngrc``: :data:`toolkit.rc.CIRCUIT_NGRC`, trained in float on the noisy circuit; on the
  board its fixed-point twin :class:`toolkit.hardware.FixedPointNGRC`. ``ngrc_delay``
  (ticks) makes its law delay-aware (:class:`DelayAwareNGRC`): it predicts the
  measurement ``ngrc_delay`` steps ahead with its own model and the inputs still in
  flight, then applies the law there.
- ``lqg``, ``ekf-nmpc``: the observer-fed model-based rows
  (:func:`toolkit.analysis.build_lqg`, :func:`toolkit.analysis.build_ekf_nmpc`) on the
  nominal circuit, :data:`toolkit.analysis.CIRCUIT_DESIGN`.

The score is the circuit's one RMSE (:data:`RMSE_DEFINITION`) over ``repetitions``
windows of ``period`` after ``settle``, for ``realisations`` realisations per seed.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Mapping, cast

import numpy as np

from .._errors import check
from ..references import Constant
from ._circuit import (CIRCUIT_DEFAULTS, CIRCUIT_PARAMETERS, PAPER, TABLE3, _to_result, board_of,
                       build_hardware, circuit_settings, measure_noise_floor, noise_sigma,
                       period_scores, positive_uss, run_circuit, switching_reference, _stats,
                       _uncontrolled_rmse, RMSE_DEFINITION, PeriodicTable)
from ._experiment import Experiment, Protocol
from ..plants import circuit_plant

if TYPE_CHECKING:
    import os

    from numpy.typing import ArrayLike

    from ..hardware import Board, HardwareModel
    from ..plants import DoubleScroll, Plant
    from ..rc import NGRCController
    from ..references import Reference
    from ..sim import LoopState, Trajectory
    from ._comparison import CompareSettings
    from ._experiment import Limits
    from ._results import RunResult

#: the controllers a circuit task runs through ``desn run`` (``--set controller=``)
TASK_CONTROLLERS = ("desn", "ngrc", "lqg", "ekf-nmpc")


# ------------------------------------------------------------------------- references
def tracking_reference(plant: DoubleScroll | None = None, seed: int = 0, *, duration: float = 8192e-6, lam: float = 100e-6,
                       amplitude: float = 0.6, per_knot: int = 25) -> PeriodicTable:
    """``circuit-track``: a random band-limited path within the attractor's range.

    ``V1`` is :func:`toolkit.rc.exploration_signal` (cut-off ``1 / lam``, peak
    ``amplitude``, inside the attractor's ``|V1| <= 0.8 V``) on knots about ``lam / 16`` apart,
    linear between them and periodic over ``duration``; ``V2`` is the circuit's own
    response to that ``V1`` (the zero dynamics of ``(V2, I)`` with ``V1`` prescribed,
    integrated from the CasADi model by CVODES to its periodic orbit), a path the single
    input ``v1`` can follow.

    Parameters
    ----------
    plant : DoubleScroll, optional
        The nominal circuit (default :func:`toolkit.plants.circuit_plant`).
    seed : int, default 0
        Draws the path (``SeedSequence([seed, 11])``).
    duration : float, default 8192e-6
        Period of the path (s).
    lam : float, default 100e-6
        Time scale of ``V1`` (s): cut-off ``1 / lam``.
    amplitude : float, default 0.6
        Peak ``|V1|`` (V).
    per_knot : int, default 25
        Table rows per knot (linear interpolation between rows).

    Returns
    -------
    PeriodicTable
        ``r(t) = (V1, V2)``.
    """
    import casadi as ca

    from ..rc import exploration_signal

    plant = plant or circuit_plant()
    check(isinstance(seed, (int, np.integer)) and seed >= 0, f"track_seed = {seed!r}: must be an integer >= 0")
    for name, v in (("track_duration", duration), ("track_lambda", lam), ("track_amplitude", amplitude)):
        check(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, f"{name} = {v!r}: must be > 0")
    check(amplitude < 2.0, f"track_amplitude = {amplitude!r}: must be below the ADC range 2 V")
    nc = int(round(duration / (lam / 16)))
    check(nc >= 4, f"track_duration = {duration!r}: must hold at least 4 knots of lambda / 16 = {lam / 16:g} s")
    coarse = duration / nc  # knots about lambda / 16 apart, a whole number per period
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 11]))
    v1c = exploration_signal(nc, coarse, lam, amplitude, 1, rng)[:, 0]
    tc = np.r_[np.arange(nc) * coarse, duration]
    knots = np.r_[v1c, v1c[0]]
    per = int(per_knot)
    n = nc * per
    ts = np.arange(n + 1) * (duration / n)
    interp = ca.interpolant("v1", "linear", [tc], knots)
    x = ca.MX.sym("x", 3)  # (V2, I, t)
    full = ca.vertcat(interp(x[2]), x[0], x[1])
    f = plant.f_fun(full, ca.DM.zeros(plant.n_inputs), full, ca.DM(plant.p))
    F = ca.integrator("zero_dynamics", "cvodes", {"x": x, "ode": ca.vertcat(f[1], f[2], 1)}, 0.0, ts[1:],
                      {"abstol": 1e-11, "reltol": 1e-8})
    z = np.zeros(2)
    for _ in range(2):  # the zero dynamics are stable: the second pass is periodic
        z0 = z
        out = F(x0=np.r_[z0, 0.0])["xf"].full()
        z = out[:2, -1]
    v2 = np.r_[z0[0], out[0, :-1]]  # the orbit at ts[:-1]
    values = np.column_stack([np.interp(ts[:-1], tc, knots), v2])
    return PeriodicTable(period=duration, values=values)


def task_reference(plant: DoubleScroll, settings: dict) -> Reference:
    """The reference of a circuit task's settings (``path``: uss, natural, straight, track).

    Parameters
    ----------
    plant : DoubleScroll
        The nominal circuit.
    settings : dict
        :func:`circuit_settings` of the experiment.
    """
    s = settings
    if s["path"] == "track":
        return tracking_reference(plant, s["track_seed"], duration=s["track_duration"],
                                  lam=s["track_lambda"], amplitude=s["track_amplitude"])
    return switching_reference(plant, period=s["period"], transition=s["transition"], path=s["path"])


# ---------------------------------------------------------------- delay-aware NG-RC
@dataclass(frozen=True)
class DelayAwareNGRC:
    """An NG-RC whose law looks ``delay`` control steps ahead (a Smith predictor).

    On the board the command computed from ``y_n`` reaches the circuit ``delay`` steps
    later (one tick of computation plus the latency line). The fitted one-step model
    ``y_{n+1} = y_n + W O_n + W_u u_n`` (``u_n`` the input *applied* over step ``n``) is
    iterated over the ``delay`` inputs still in flight to predict ``y_{n+delay}``, and the
    law of :class:`toolkit.rc.NGRCController` is applied at the prediction:
    ``u = pinv(W_u) [r_{n+delay+1} + K (y^_{n+delay} - r_{n+delay}) - y^_{n+delay} - W O^]``.
    ``delay = 0`` is the plain law.

    Parameters
    ----------
    ngrc : NGRCController
        Fitted (float arithmetic).
    delay : int
        Steps between a measurement and the input it produces (``>= 0``).
    """

    ngrc: NGRCController
    delay: int
    if TYPE_CHECKING:  # set in __post_init__ (not dataclass fields at run time)
        _idx: np.ndarray = field(init=False)
        _pinv: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        check(isinstance(self.delay, (int, np.integer)) and 0 <= self.delay <= 64,
              f"ngrc_delay = {self.delay!r}: must be an integer number of ticks in [0, 64]")
        check(hasattr(self.ngrc, "W_out_"), "DelayAwareNGRC: fit the NGRCController first")
        f = self.ngrc.features_
        d = f.n_linear
        idx = np.full((len(f.exponents), max(1, f.order)), d, dtype=np.intp)
        for i, e in enumerate(f.exponents):
            idx[i, :len(e)] = e
        object.__setattr__(self, "_idx", idx)  # monomials as one gather: ext[idx].prod(1)
        object.__setattr__(self, "_pinv", np.linalg.pinv(self.ngrc.W_u_))

    def _features(self, Y: np.ndarray) -> np.ndarray:
        """``O`` of the newest row of ``Y`` (history + 1 rows, oldest first)."""
        f = self.ngrc.features_
        lin = f.linear(Y)[-1]
        ext = np.append(lin, 1.0)
        mono = ext[self._idx].prod(axis=1)
        return np.concatenate([[1.0] if f.constant else [], lin, mono])

    @property
    def dt(self) -> float:
        return self.ngrc.dt

    @property
    def n_inputs(self) -> int:
        return self.ngrc.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.ngrc.n_outputs

    @property
    def needs(self) -> str:
        return "nothing"

    def reset(self, seed: int | None = None) -> tuple[None, np.ndarray]:
        """``(None, inputs in flight)``: no measurement yet, zero inputs in flight.

        Parameters
        ----------
        seed : int, optional
            Unused (the law is deterministic).
        """
        return (None, np.zeros((self.delay, self.n_inputs)))

    def step(self, state: tuple[np.ndarray | None, np.ndarray], t: float, y: ArrayLike,
             reference: Callable[[np.ndarray], ArrayLike]) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """One control step: predict ``delay`` steps ahead, then the feedback-linearising law.

        Parameters
        ----------
        state : tuple
            ``(measurements oldest first or None, inputs in flight oldest first)``.
        t : float
        y : array_like, shape (m,)
        reference : callable

        Returns
        -------
        v : ndarray, shape (l,)
        state : tuple
        """
        ng, f = self.ngrc, self.ngrc.features_
        hist, flight = state
        y = np.asarray(y, float).reshape(self.n_outputs)
        H = f.history
        hist = np.tile(y, (H + 1, 1)) if hist is None else np.vstack([hist[1:], y[None, :]])
        W, W_u = ng.W_, ng.W_u_
        pred = hist
        for j in range(self.delay):  # the inputs in flight, oldest first
            O = self._features(pred)
            pred = np.vstack([pred[1:], (pred[-1] + W @ O + W_u @ flight[j])[None, :]])
        d = self.delay * self.dt
        O = self._features(pred)
        r = np.asarray(reference(np.array([t + d, t + d + self.dt])), float).reshape(2, self.n_outputs)
        y_hat = pred[-1]
        u = self._pinv @ (r[1] + ng.K * (y_hat - r[0]) - y_hat - W @ O)
        if ng.u_max is not None:
            u = np.clip(u, -ng.u_max, ng.u_max)
        if self.delay:
            flight = np.vstack([flight[1:], u[None, :]])
        return u, (hist, flight)


# --------------------------------------------------------------- comparison helpers
def circuit_state_path(plant: DoubleScroll, reference: Reference) -> tuple[Any, np.ndarray]:
    """``(state reference, design point)`` of a moving circuit reference, for the
    observer and oracle rows: :func:`toolkit.analysis.circuit_state_reference` and the
    positive USS.

    Parameters
    ----------
    plant : DoubleScroll
        The nominal circuit (outputs ``V1, V2``).
    reference : Reference
    """
    from ..analysis import circuit_state_reference

    return circuit_state_reference(plant, reference), positive_uss(plant).x


@dataclass(frozen=True)
class Oracle:
    """A row that runs on the plant's full-state twin (every state measured): the oracle.

    ``desn compare`` runs ``controller`` on ``plant`` towards ``reference`` from the
    same starts as the other rows (:meth:`start`) and scores it on the measured plant's
    outputs against the task's reference, as the other rows are scored.

    Parameters
    ----------
    controller : Controller
        A full-state design (reads ``y = x``).
    plant : Plant
        The twin, its noise per state set (:func:`toolkit.analysis.oracle_plant`).
    reference : Reference
        The reference in the state space.
    n_scored : int
        Outputs of the measured plant (the first states of the twin).
    sensor_gain : tuple of float
        Volts per unit of each state at the ADCs, on the board (a current through a
        sense resistor: its ohms).
    """

    controller: Any
    plant: Plant
    reference: Reference
    n_scored: int
    sensor_gain: tuple[float, ...] = ()

    @property
    def needs(self) -> str:
        return getattr(self.controller, "needs", "state")

    def start(self, state: LoopState) -> LoopState:
        """A start of the measured plant as a start of the twin (its output ring holds ``x``).

        Parameters
        ----------
        state : LoopState
        """
        hy = np.tile(state.x, (state.hy.shape[0], 1))
        return dataclasses.replace(state.copy(), hy=hy, hy_pos=state.hy_pos,
                                   noise_y=np.zeros(self.plant.n_outputs))


def oracle_of(build: Callable[..., Any], plant: Plant, reference: Reference, design: Mapping[str, Any], *,
              v_max: float | None = None) -> Oracle:
    """The :class:`Oracle` row of a full-state ``build`` (``build_oracle_lqr`` / ``_nmpc``).

    The twin's noise: the measured outputs keep theirs; an unmeasured state gets the
    outputs' mean noise divided by its ``design["oracle_sensor_gain"]`` (a sense
    resistor into an ADC of the same noise).

    Parameters
    ----------
    build : callable
        ``build(plant, reference, design, v_max=, state_reference=, design_point=)``.
    plant : Plant
        The nominal plant as measured.
    reference : Reference
    design : mapping
    v_max : float, optional
    """
    from ..analysis import oracle_plant
    from ..baselines import lift_reference

    kw = state_path_of(plant, reference, design)
    ctrl = build(plant, reference, design, v_max=v_max, **kw)
    xref = kw.get("state_reference") or lift_reference(plant, reference)
    twin = oracle_plant(plant)
    gain = np.broadcast_to(np.asarray(design.get("oracle_sensor_gain", 1.0), float), (twin.n_outputs,))
    sig = np.broadcast_to(np.asarray(plant.measurement_noise, float), (plant.n_outputs,))
    noise = np.array([sig[list(plant.outputs).index(st)] if st in plant.outputs else float(np.mean(sig)) / g
                      for st, g in zip(twin.outputs, gain)])
    return Oracle(ctrl, twin.replace(measurement_noise=noise), xref, plant.n_outputs, tuple(gain))


def state_path_of(plant: Plant, reference: Reference, design: Mapping[str, Any]) -> dict[str, Any]:
    """``{}`` for a constant reference, else ``state_reference``/``design_point`` from
    ``design["state_path"]`` (e.g. :func:`circuit_state_path`); one line if it has none.

    Parameters
    ----------
    plant : Plant
    reference : Reference
    design : mapping
    """
    if isinstance(reference, Constant):
        return {}
    path = design.get("state_path")
    check(path is not None, "a model-based design on a moving reference needs its state path "
                            "(CompareSettings design['state_path'])")
    xref, xd = cast("Callable[..., tuple[Any, Any]]", path)(plant, reference)
    return dict(state_reference=xref, design_point=xd)


# ------------------------------------------------------------------------- boards
def on_board(controller: Any, board: Board, *, noise_rms: float = 0.0, sensor_gain: ArrayLike = 1.0,
             ngrc_delay: int = 0) -> HardwareModel:
    """``controller`` on the emulated board: a :class:`~toolkit.hardware.HardwareModel`.

    A :class:`~toolkit.rc.DeepESNController` becomes its fixed-point twin
    (:class:`~toolkit.hardware.FixedPointController`, the compiled loop), an
    :class:`~toolkit.rc.NGRCController` its :class:`~toolkit.hardware.FixedPointNGRC`
    (or, with ``ngrc_delay``, the float :class:`DelayAwareNGRC`); any other sampled
    controller runs as it is. Every controller but the reservoir's pipeline gets one tick
    of computation (``solve_time``) before the board's latency line.

    Parameters
    ----------
    controller : Controller
    board : Board
    noise_rms : float, default 0
        Input-referred ADC noise (V).
    sensor_gain : float or array_like, default 1
        Front end before the ADC per output (V per unit: 1e3 for a 1 kOhm current sense).
    ngrc_delay : int, default 0
        Look-ahead of a delay-aware NG-RC (ticks); 0 runs the fixed-point twin.

    Returns
    -------
    HardwareModel
    """
    from ..baselines import Saturated
    from ..hardware import FixedPointController, FixedPointESN, FixedPointNGRC, weight_format
    from ..rc import DeepESNController, NGRCController

    hw, state_fmt, lut, out_fmt = board.build(noise_rms=noise_rms)
    hw = hw.replace(sensor_gain=sensor_gain)
    inner = controller.controller if isinstance(controller, Saturated) else controller
    tick = 1.0 / board.clock
    if isinstance(inner, DeepESNController):
        layers = [lay.layer_ for lay in inner.layers_]
        wf = weight_format(layers, state_fmt.word_bits, state_fmt, hw.period)
        esn = FixedPointESN.from_layers(layers, state_fmt=state_fmt, weight_fmt=wf, out_fmt=out_fmt,
                                        lut=lut, dt_clk=hw.period)
        return hw.with_controller(FixedPointController(esn, inner.layers_[0].delta))
    if isinstance(inner, NGRCController):
        ctrl = (DelayAwareNGRC(inner, int(ngrc_delay)) if ngrc_delay
                else FixedPointNGRC.from_controller(inner, state_fmt=state_fmt))
        return hw.replace(controller=ctrl, solve_time=tick)
    return hw.replace(controller=controller, solve_time=tick)


# ---------------------------------------------------------------- single-phase runs
def _ngrc_design() -> dict[str, Any]:
    from ..rc import CIRCUIT_NGRC

    return dict(CIRCUIT_NGRC)


def _build(name: str, s: dict, nominal: Plant, plant_train: Plant | None, reference: Reference,
           seed: np.random.SeedSequence | None) -> tuple[Any, dict[str, Any]]:
    """``(controller, fitted info)`` of a single-phase row: NG-RC or an observer design."""
    from ..analysis import CIRCUIT_DESIGN, build_ekf_nmpc, build_lqg, circuit_state_reference

    if name == "ngrc":
        from ..rc import fit_ngrc

        assert plant_train is not None  # a learned row trains on its plant
        ctrl: Any = fit_ngrc(plant_train, reference, _ngrc_design(), seed)  # or an observer design below
        return ctrl, {"nodes": int(ctrl.features_.n_features), "inversion_error": ctrl.inversion_error_,
                      "train_seconds": ctrl.train_seconds_}
    moving = not isinstance(reference, Constant)
    d = dict(CIRCUIT_DESIGN, nonlinear_prediction=moving)
    kw: dict[str, Any] = {}
    if moving:
        kw = dict(state_reference=circuit_state_reference(nominal, reference),
                  design_point=positive_uss(nominal).x)
    tic = time.perf_counter()
    build = {"lqg": build_lqg, "ekf-nmpc": build_ekf_nmpc}[name]
    ctrl = build(nominal, reference, d, **kw)
    return ctrl, {"nodes": nominal.n_states, "inversion_error": None,
                  "train_seconds": time.perf_counter() - tic}


def _single_realisation(config: Experiment, s: dict, name: str, index: int, seed: np.random.SeedSequence, *,
                        plant: Plant, nominal: Plant, reference: Reference, board: Board | None,
                        built: tuple[Any, dict[str, Any]] | None = None) -> dict[str, Any]:
    from ..sim import initial_state, simulate

    c_fit, c_run = seed.spawn(2)
    period, reps = s["period"], s["repetitions"]
    control_time = s["settle"] + (reps + 1) * period
    sigma = noise_sigma(s["noise_floor"])
    free = plant.replace(measurement_noise=0.0)
    first = cast("Trajectory", simulate(free, None, None, duration=config.protocol.free_time, record_every=10_000,
                                        seed=0))
    assert first.final_state is not None
    start = first.final_state.x
    ctrl, info = built or _build(name, s, nominal.replace(measurement_noise=sigma),
                                 plant.replace(measurement_noise=sigma * s["train_noise"]), reference, c_fit)
    tic = time.perf_counter()
    if board is None:
        p_run = plant.replace(measurement_noise=sigma)
        state = initial_state(p_run, x0=start, seed=c_run)
        traj = cast("Trajectory", simulate(p_run, ctrl, reference, duration=control_time, state=state,
                                           record_every=10, label="control"))
    else:
        hw0, _, _, _ = board.build()
        hw = on_board(ctrl, board, noise_rms=noise_sigma(s["noise_floor"], hw0.adc),
                      ngrc_delay=s["ngrc_delay"] if name == "ngrc" else 0)
        traj = hw.run(free, reference, duration=control_time, x0=start, seed=c_run, record_every=1,
                      label="control")
    wall = time.perf_counter() - tic
    scores = [] if traj.diverged else period_scores(traj, period=period, start=s["settle"], repetitions=reps)
    row = {"layer": 1, **info, "scores": scores}
    return dict(index=index, rows=[row], status="diverged" if traj.diverged else "ok",
                t_diverged=traj.t_diverged if traj.diverged else None, phase=traj,
                simulated_seconds=float(control_time), wall_seconds=wall, controller=ctrl)


def run_single(config: Experiment, s: dict, name: str, *, seed: int | np.random.SeedSequence = 0,
               out: str | os.PathLike[str] | None = None, progress: bool = False, figures: bool = True,
               plant: Any = None, nominal: Any = None, reference: Any = None,
               board: Board | None = None) -> RunResult:
    """A circuit task with a single-phase controller (NG-RC, LQG, EKF-NMPC): fit or design,
    control for ``settle + (repetitions + 1) period``, score (see the module docstring).

    Parameters
    ----------
    config : Experiment
    s : dict
        :func:`circuit_settings` of the experiment.
    name : {"ngrc", "lqg", "ekf-nmpc"}
    seed : int or numpy.random.SeedSequence
    out : path, optional
    progress, figures : bool
    plant, nominal : DoubleScroll
        The circuit as it is (mismatch applied) and the nominal model.
    reference : Reference
    board : Board or None
        ``None``: floating point.

    Returns
    -------
    RunResult
    """
    from pathlib import Path

    from ._run import seed_repr

    tic = time.perf_counter()
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    reals: list[dict[str, Any]] = []
    built = None
    if name != "ngrc":  # a model-based design does not depend on the realisation: once
        sigma = noise_sigma(s["noise_floor"])
        built = _build(name, s, nominal.replace(measurement_noise=sigma), None, reference, None)
    for r, child in enumerate(ss.spawn(s["realisations"])):
        real = _single_realisation(config, s, name, r, child, plant=plant, nominal=nominal,
                                   reference=reference, board=board, built=built)
        reals.append(real)
        if progress:
            sc = real["rows"][0]["scores"]
            txt = f"{1e3 * np.mean([x['rmse'] for x in sc]):.1f} mV" if sc else "no score"
            print(f"  realisation {r + 1}/{s['realisations']} ({name}): {real['status']}; RMSE {txt}",
                  file=sys.stderr)
    rmses = [x["rmse"] for real in reals for x in real["rows"][0]["scores"]]
    means = [float(np.mean([x["rmse"] for x in real["rows"][0]["scores"]]))
             if real["rows"][0]["scores"] else None for real in reals]
    scored = [x for real in reals for x in real["rows"][0]["scores"]]
    m, sd = _stats(rmses)
    rm = [x for x in means if x is not None]
    first = reals[0]["rows"][0]
    layer = {"layer": 1, "nodes": first["nodes"], "inversion_error": first["inversion_error"],
             "control_error": _stats([x["error"] for x in scored])[0],
             "control_rms": _stats([x["v_rms"] for x in scored])[0],
             "control_max": float(np.max([x["v_max"] for x in scored])) if scored else None,
             "train_seconds": _stats([real["rows"][0]["train_seconds"] for real in reals])[0],
             "control_rmse_mean": m, "control_rmse_std": sd, "n_periods": len(rmses),
             "control_rmse_realisations": means,
             "control_rmse_realisation_std": float(np.std(rm)) if rm else None}
    status = "ok" if all(r["status"] == "ok" for r in reals) else "diverged"
    floor = measure_noise_floor(s, board=board is not None, seed=int(ss.generate_state(1)[0]))
    free = _uncontrolled_rmse(plant, reference, s)
    sim_s = sum(r["simulated_seconds"] for r in reals)
    wall = sum(r["wall_seconds"] for r in reals)
    result = {
        "preset": config.name, "seed": seed_repr(seed), "status": status,
        "t_diverged": next((r["t_diverged"] for r in reals if r["status"] != "ok"), None),
        "config": {"task": config.name, "controller": name,
                   "board": "none" if board is None else dataclasses.asdict(board),
                   **{k: s[k] for k in ("period", "transition", "path", "repetitions", "realisations",
                                        "settle", "noise_floor", "train_noise", "mismatch")},
                   **({"ngrc": _ngrc_design(), "ngrc_delay": s["ngrc_delay"]} if name == "ngrc" else {}),
                   **({k: s[k] for k in ("track_seed", "track_lambda", "track_amplitude",
                                         "track_duration")} if s["path"] == "track" else {}),
                   "free_time": config.protocol.free_time, "h": plant.h},
        "rmse_definition": RMSE_DEFINITION, "layers": [layer], "noise_floor_rmse": floor,
        "noise_floor_target": s["noise_floor"], "uncontrolled_error": free,
        "sim_steps_per_second": (sim_s / plant.h) / wall if wall > 0 else None,
        "emulation": {"simulated_seconds": sim_s, "wall_seconds": wall,
                      "real_time_factor": sim_s / wall if wall > 0 else None},
        "realisations": [{"index": r["index"], "status": r["status"], "t_diverged": r["t_diverged"],
                          "rmse_mean": mm} for r, mm in zip(reals, means)],
        "paper": {},  # the paper's figures are the dESN's (layers 1 and 2)
    }
    result["controlled"] = bool(status == "ok" and m is not None and free and m < 0.5 * free)
    result["wall_seconds"] = time.perf_counter() - tic
    if progress and m is not None:
        print(f"  {name}: RMSE {1e3 * m:.1f} +- {1e3 * cast(float, sd):.1f} mV over {len(rmses)} periods; noise floor "
              f"{1e3 * floor:.1f} mV; RMSE = {RMSE_DEFINITION}", file=sys.stderr)
    res = _to_result(result)
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        if reals[0]["controller"] is not None and name == "ngrc":
            from ..rc import save_controller

            save_controller(reals[0]["controller"], out / "controller")
            res.controller = "controller.json"
        if figures and reals[0]["phase"] is not None and len(reals[0]["phase"].t):
            from ..figures import plot_trajectory, save_figure

            fig = plot_trajectory(reals[0]["phase"], reference=reference, names=plant.outputs,
                                  title=f"{config.name}: {name}{' on the board' if board else ''}")
            res.figures = [save_figure(fig, out / "trajectory.png").name]
        res.write(out)
    return res


def run_circuit_task(config: Experiment, *, seed: int | np.random.SeedSequence = 0,
                     out: str | os.PathLike[str] | None = None, progress: bool = False, figures: bool = True,
                     on_layer: Callable[[int, dict[str, Any]], None] | None = None,
                     limits: Limits | None = None) -> RunResult:
    """The runner of ``circuit-uss``, ``circuit-switch`` and ``circuit-track``.

    ``controller=desn`` runs the paper's layered protocol (:func:`run_circuit`, float or
    board); ``ngrc``, ``lqg`` and ``ekf-nmpc`` one control phase (:func:`run_single`).

    Parameters
    ----------
    config : Experiment
        With overrides applied.
    seed : int or numpy.random.SeedSequence
    out : path, optional
    progress, figures : bool
    on_layer : callable, optional
        ``on_layer(i, row)`` per layer at the end.
    limits : Limits, optional

    Returns
    -------
    RunResult
    """
    from ..sim import steps_of
    from ._circuit import circuit_cost
    from ._experiment import Limits

    s = circuit_settings(config)
    if s["controller"] == "desn":
        return run_circuit(config, seed=seed, out=out, progress=progress, figures=figures,
                           on_layer=on_layer, limits=limits)
    (limits or Limits()).check(circuit_cost(config, s), f"experiment {config.name!r}")
    nominal = circuit_plant()
    plant = circuit_plant(**s["mismatch_params"])
    for name in ("period", "transition", "settle"):
        steps_of(s[name], plant.h, name)
    board = board_of(s) if s["board"] == "paper" else None
    if board is not None:
        from ..hardware import ticks_of

        build_hardware(s)
        ticks_of(s["period"], 1.0 / s["clock"], "period")
    reference = task_reference(nominal, s)
    res = run_single(config, s, s["controller"], seed=seed, out=out, progress=progress,
                     figures=figures, plant=plant, nominal=nominal, reference=reference, board=board)
    if on_layer is not None:
        for i, row in enumerate(res.layers):
            on_layer(i, row.to_json())
    return res


def _task_plant() -> DoubleScroll:
    """The circuit as ``desn compare`` sees it: white noise at the noise floor on ``V1, V2``."""
    return circuit_plant(measurement_noise=noise_sigma(CIRCUIT_DEFAULTS["noise_floor"]))


def _uss_reference(plant: DoubleScroll) -> Constant:
    return Constant(positive_uss(plant).y)


def _switch_reference(plant: DoubleScroll) -> Reference:
    s = CIRCUIT_DEFAULTS
    return switching_reference(plant, period=s["period"], transition=s["transition"], path="natural")


def _track_reference(plant: DoubleScroll) -> PeriodicTable:
    s = CIRCUIT_DEFAULTS
    return tracking_reference(plant, s["track_seed"], duration=s["track_duration"], lam=s["track_lambda"],
                              amplitude=s["track_amplitude"])


#: delayed feedback on V1 for the circuit's USS: the gain from the sampled linearisation's
#: spectral radius (0.9945 per 1 us sample at K = +3e-3 A/V, T = 20 us; -1e-3 A/V gave 1.03,
#: unstable), switched on within 50 mV of the reference (4 of 5 attractor starts held, seed 0)
CIRCUIT_ETDAS = dict(K=[[3e-3, 0.0]], T=20e-6, R_e=0.0, dt=1e-6, switch_on="near", radius=0.05)


def _compare_settings(reference_moves: bool, duration: float, window: float) -> CompareSettings:
    from ..analysis import CIRCUIT_DESIGN
    from ._comparison import CompareSettings

    design = dict(CIRCUIT_DESIGN, nonlinear_prediction=reference_moves, ngrc=_ngrc_design(),
                  state_path=circuit_state_path, oracle_sensor_gain=(1.0, 1.0, 1e3),
                  margin_scale=(1.0, 1.0, 1e-3),  # V, V, mA: the current is ~1e-3 of the volts
                  etdas=CIRCUIT_ETDAS)
    return CompareSettings(
        duration=duration, window=window, success_tol=30e-3, transient=200e-6, span=2000e-6,
        record_every=10,
        controllers=("desn", "desn-layer1", "ngrc", "lqg", "ekf-nmpc", "etdas", "lqr-oracle",
                     "nmpc-oracle"),
        design=design, noise_levels=(), mismatch=(), bounds=(), robust_controllers=())


_TASK_PROTOCOL = Protocol(free_time=1e-3, control_time=2048e-6, window=2048e-6)
CIRCUIT_USS = Experiment(
    "circuit-uss", "Kent et al.'s first circuit task: hold the positive USS (V1, V2 measured, v1 "
    "actuated); --set controller=desn|ngrc|lqg|ekf-nmpc board=none|paper",
    plant=_task_plant, reference=_uss_reference, design=dict(TABLE3, path="uss"), protocol=_TASK_PROTOCOL,
    paper=PAPER, runner=run_circuit_task, parameters=CIRCUIT_PARAMETERS,
    compare=_compare_settings(False, 1024e-6, 512e-6))
CIRCUIT_SWITCH = Experiment(
    "circuit-switch", "Sec. VIII in floating point: the dESN switches the circuit between its "
    "nonzero USSs (circuit integrated at 0.1 µs); --set controller=, board=paper for the board",
    plant=_task_plant, reference=_switch_reference, design=TABLE3, protocol=_TASK_PROTOCOL, paper=PAPER,
    runner=run_circuit_task, parameters=CIRCUIT_PARAMETERS,
    compare=_compare_settings(True, 2 * 2048e-6, 2048e-6))
CIRCUIT_TRACK = Experiment(
    "circuit-track", "Kent et al.'s third circuit task: follow a random band-limited trajectory "
    "within the attractor's range (V2 the circuit's own response)",
    plant=_task_plant, reference=_track_reference, design=dict(TABLE3, path="track"),
    protocol=_TASK_PROTOCOL, paper={}, runner=run_circuit_task, parameters=CIRCUIT_PARAMETERS,
    compare=_compare_settings(True, 2 * 2048e-6, 2048e-6))

__all__ = ["CIRCUIT_USS", "CIRCUIT_SWITCH", "CIRCUIT_TRACK", "TASK_CONTROLLERS", "tracking_reference",
           "task_reference", "DelayAwareNGRC", "on_board", "run_single", "run_circuit_task", "Oracle",
           "oracle_of", "state_path_of", "circuit_state_path"]
