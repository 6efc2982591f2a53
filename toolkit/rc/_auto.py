"""Hyperparameters from data: one rule from a plant's free run to the paper's symbols.

The rule
--------
From the free run (the plant uncontrolled, on its attractor) take, per output ``y_i``,
its standard deviation ``s_i`` and the RMS of its rate of change ``g_i`` (central
differences of the recorded run), and the RMS norm ``A = sqrt(mean |y|^2)`` of the
raw outputs. Then

* the dominant time scale ``T = 2 pi (prod_i s_i / g_i)^(1/m)`` (geometric mean over
  the ``m`` outputs; for a sinusoid ``s / g = 1 / omega``, so ``T`` is its period);
* ``c = delta = lambda = T / 80``: node time constant, look-ahead and exploration time
  scale in one ratio to the attractor's time scale;
* ``h`` = the largest ``{1, 2, 5} x 10^k`` not above ``T / 500`` (and, for a plant, not
  above ``1 / max |eig(df/dx)|`` along the free run, so RK4 stays stable; lowered to
  divide a delay); a plant with measurement noise keeps its own step instead
  (:func:`own_step`: its noise is per step, so its step is its sensor's sample rate);
  ``delta``, ``T_init`` and ``T_train`` rounded to whole steps;
* ``sigma = sqrt(3/2) / A``: the input weights (uniform in ``[-sigma, sigma]``) give
  the pre-activation ``W_in [y; r]`` a standard deviation of about 1 for ``|y| ~ |r| ~ A``;
  from a plant, this ``sigma`` is then refined on the ladder ``sigma * 2^j`` by the first
  layer's plant-inversion error on exploration runs of the plant (:func:`refine_sigma`:
  the walk stops at the first ladder step that does not lower it);
* ``p = G / (4 b)`` with ``G = sqrt(sum_i g_i^2 / m)``, the RMS speed per output, and
  ``b = ||df/dv||_F / sqrt(l)`` the rate a unit input causes (1 for additive actuation):
  the exploration input moves the plant at a fixed fraction of its own rate of change,
  in the input's units (the circuit's input is a current into ``C1``: ``b = 1 / C1``
  gives ``p = 15 uA``, Table 3's hand value is 22.5 uA);
* ``T_init = T``, ``T_train = 30 T`` (per layer); ``N = 50`` per layer for a deep ESN
  (100 for one layer), ``rho = 0.9``, ``k = 10``, ``b_mean = 0``, ``b_max = 1``,
  ``beta = 1e-8``, ``c_growth = 2`` for more than one layer (the toolkit's per-layer
  study) and 1 otherwise.

The same run designs the other families of the benchmark (:func:`auto_designs`): the
NG-RC (:func:`ngrc_from_hyperparameters`: ``dt = delta``, training ``30 T``) and the
LQR's weights and sample period (:func:`lqr_from_stats`, :func:`lqr_period`).

Why these constants (the paper's hand values, Tables 1-3)
---------------------------------------------------------
Measured with this rule's ``T``: Lorenz ``T = 0.86`` (the orbit around a leaf, the
paper's ~0.75), Mackey-Glass (``tau = 17``) ``T = 43``. The paper's ``c`` is T/86 for
Lorenz (0.01) and T/72 for Mackey-Glass (0.6): one ratio, ``c = T / 80``, fits both.
Table 1 (Mackey-Glass) sets ``delta = lambda = c``; Table 2 (Lorenz) ``delta = lambda =
5 c``; Table 3 (the circuit) ``delta = c / 3``, ``lambda = c`` (8 and 24 us). The rule
takes Table 1's ``delta = lambda = c`` for every plant: with it Lorenz's final error is
lower than with Table 2's 5 c (seeds 0-1 of ``lorenz-deep``: 5.1e-5 and 2.2e-5 against
1.3e-3 and 1.9e-4; ``lorenz-uss``: 4.6e-3 and 3.0e-3 against 0.046 and 0.106), while
``4 c`` on Mackey-Glass is 20x worse than its ``c``. Lorenz's ``sigma = 0.05`` with
``A = 28`` and Mackey-Glass's ``sigma = 1`` with ``A = 0.96`` both give ``sigma A`` of
order 1 (1.4 and 0.96); the rule's ``sqrt(3/2)`` gives 1.22. The paper's ``p`` is 1/6 of
Lorenz's speed per output (10 vs 65) but 3x Mackey-Glass's (0.1 vs 0.033): no
dimensionally consistent rule from the free run gives both, and ``p = G / 4`` lies
between (Lorenz 16, Mackey-Glass 0.008); on Mackey-Glass 0.008 and 0.03 gave the same
errors within the seed-to-seed spread. The constants were fixed on those two plants
and are the same for every plant: nothing is tuned per flow.

Validation (``toolkit.benchmark.validate_auto``: each preset's own protocol and
architecture, only ``c, delta, lambda, sigma, p, h`` swapped for the rule's; seeds 0-7).
Issue 14 asks for the rule "within 3x of the presets' errors, seeds 0-7"; both readings
are measured: per seed (``auto_error <= 3 preset_error``) and over the seeds (geometric
means). With the refinement and the noisy plant's own step (2026-12-16, load 2-3):

=================  ========  ==================  ==================  =====================
preset             per seed  preset (geo. mean)  rule (geo. mean)    sigma refined (rule)
=================  ========  ==================  ==================  =====================
``lorenz-deep``    8 / 8     2.7e-3              4.9e-5              0.022 (0.044)
``lorenz-uss``     8 / 8     3.8e-2              1.8e-3              0.022 (0.044)
``mg-uss``         5 / 8     1.5e-5              1.8e-5              1.28 (1.28)
``circuit-switch`` 8 / 8     1.6e-2              3.1e-2              0.25 (1.99)
=================  ========  ==================  ==================  =====================

* Mackey-Glass, seeds 0, 2, 4 (ratios 4.1, 66, 13): the final error is a static offset
  (constant over the last 900 time units, ``|e| = 2 |v|``), the readout's residual bias
  at ``x = 1``. The preset's is bimodal over the seeds (6e-7 to 2e-6 on 0, 2, 4; ~1e-4 on
  1, 3, 5, 6), the rule's 7e-6 to 5e-5 on all. The preset's good seeds do not survive
  any single change of its values (seeds 0, 2, 4, measured: ``sigma = 1.28`` 4e-6, 3e-5,
  6e-5; ``p = 0.008`` 5e-6, 1.5e-5, 1.5e-5; ``c = lambda = 0.537``, 7 % below Table 1,
  6e-5, 5e-5, 1e-4; the step alone, ``h = 0.05``, moves seed 2 by 3.6x): at this level a
  seed's offset is a draw, and the geometric means (1.2x apart) compare the two.
* The circuit: the rule's ``sigma`` from the amplitude alone (1.99; Table 3 0.95) gives
  0.08 to 0.63 V (no control), and so does a quarter of it while the rule coarsens the
  step to 0.5 us (0.10 - 0.33 V on seeds 0-2; the 9 mV per sample then carries 5x the
  noise power per unit bandwidth; 0.026 - 0.031 V at 0.1 us). With the circuit's own 0.1 us step and the
  refined ``sigma = 0.25`` the rule's ``c = delta = lambda = 4.7 us`` (Table 3: 24, 8,
  24 us) controls within 1.5x - 2.9x of the preset on every seed; ``desn run
  circuit-switch --auto`` (seed 0, 5 realisations x 30 periods): layer 2 32.1 mV, the
  preset 16.7 mV, the paper 26.9 mV.
* The refinement's inversion errors (the ladder from the rule's ``sigma``, seed 0):
  Lorenz 0.672 (x1), 0.641 (x1/2), 0.654 (x1/4); Mackey-Glass 0.745, 0.804 (x1/2), 0.808
  (x2); the circuit 0.974, 0.964, 0.958, 0.957 (x1/8), 0.963 (x1/16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, cast

import numpy as np

from .._errors import ConfigError, check

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from ..plants import Plant
    from ..sim import Trajectory
    from ._esn import ESNController

#: c = delta = lambda = T / C_PER_PERIOD
C_PER_PERIOD = 80.0
#: h <= T / STEPS_PER_PERIOD
STEPS_PER_PERIOD = 500.0
#: p = P_FRACTION * G (G the RMS speed per output)
P_FRACTION = 0.25
#: the NG-RC's exploration amplitude, as a fraction of the deep ESN's p
NGRC_P_FRACTION = 0.25
#: T_init = T_INIT_PERIODS T, T_train = T_TRAIN_PERIODS T
T_INIT_PERIODS = 1.0
T_TRAIN_PERIODS = 30.0
#: sigma is refined on the ladder ``sigma_rule * SIGMA_FACTOR**j`` (see :func:`refine_sigma`)
SIGMA_FACTOR = 2.0
#: at most this many ladder steps down from the rule's sigma, and as many up
SIGMA_STEPS = 6
#: free-run length the time scale is measured over, in units of T (at most MAX_FREE_STEPS)
FREE_PERIODS = 40.0
MAX_FREE_STEPS = 400_000


@dataclass(frozen=True)
class FreeRunStats:
    """What the rule reads from a free run.

    Attributes
    ----------
    T : float
        Dominant time scale ``2 pi geomean_i(s_i / g_i)``.
    amplitude : float
        ``A``, RMS norm of the raw outputs.
    std : ndarray, shape (m,)
        ``s_i``.
    speed : ndarray, shape (m,)
        ``g_i``, RMS of ``dy_i/dt``.
    duration : float
        Length of the run the statistics come from.
    max_rate : float or None
        Largest ``|eig(df/dx)|`` along the run (plants only; bounds the RK4 step).
    input_gain : float
        ``b = ||B||_F / sqrt(l)`` (``B = df/dv``, ``l`` inputs; RMS over the run): the
        rate of change of the states that a unit input on one channel causes. 1 for
        additive actuation (and for a recording, where ``B`` is unknown).
    """

    T: float
    amplitude: float
    std: np.ndarray
    speed: np.ndarray
    duration: float
    max_rate: float | None = None
    input_gain: float = 1.0


def free_run_stats(t: ArrayLike, y: ArrayLike, *, max_rate: float | None = None) -> FreeRunStats:
    """The statistics of the rule from a recorded free run.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniformly spaced times.
    y : array_like, shape (n, m)
        Outputs.
    max_rate : float, optional
        Largest Jacobian eigenvalue modulus along the run, if known.

    Returns
    -------
    FreeRunStats

    Raises
    ------
    ConfigError
        Fewer than 10 samples, non-finite values, or an output that does not move
        (a free run that settled has no time scale).
    """
    t = np.asarray(t, float).ravel()
    y = np.asarray(y, float)
    y = y.reshape(len(t), -1) if y.ndim == 1 else y
    check(len(t) >= 10 and y.shape[0] == len(t),
          f"free run: {len(t)} samples of shape {y.shape}; give at least 10 samples, y of shape (n, m)")
    check(bool(np.all(np.isfinite(y))), "free run: y holds NaN or infinity; give a finite run")
    dt = np.diff(t)
    check(bool(np.all(dt > 0)) and np.ptp(dt) <= 1e-6 * dt.mean(),
          "free run: t must be increasing and uniformly spaced")
    dy = (y[2:] - y[:-2]) / (t[2:] - t[:-2])[:, None]
    s = y.std(axis=0)
    g = np.sqrt(np.mean(dy**2, axis=0))
    still = [i for i in range(y.shape[1]) if not (s[i] > 1e-12 * (1 + abs(y[:, i]).max()) and g[i] > 0)]
    check(not still, f"free run: output(s) {still} do not move (std {s[still]}); the plant settles, "
                     "so there is no time scale to derive; give the hyperparameters by hand")
    T = 2 * math.pi * float(np.exp(np.mean(np.log(s / g))))
    A = float(np.sqrt(np.mean(np.sum(y**2, axis=1))))
    return FreeRunStats(T=T, amplitude=A, std=s, speed=g, duration=float(t[-1] - t[0]), max_rate=max_rate)


def plant_free_run(plant: Plant, *, seed: int | np.random.SeedSequence | None = 0) -> FreeRunStats:
    """Run ``plant`` free from its ``x0`` and measure :class:`FreeRunStats`.

    The run grows in pieces until it spans :data:`FREE_PERIODS` time scales after a
    transient of the same length as the first piece (at most :data:`MAX_FREE_STEPS`).

    Parameters
    ----------
    plant : Plant
    seed : int
        Process-noise stream of the plant. Its measurement noise is left out: the time
        scale, amplitude and speed are those of the dynamics, and a speed estimated by
        differencing noisy samples would measure the sensor instead (the circuit's 9 mV
        at a 0.1 µs step would give a p seven times Table 3's).

    Raises
    ------
    ConfigError
        If the free run diverges or settles.
    """
    from ..sim import simulate

    plant = plant.replace(measurement_noise=0.0)
    h = plant.h
    piece = 20_000
    traj = cast("Trajectory", simulate(plant, None, None, duration=piece * h, record_every=1, seed=seed))
    check(not traj.diverged, f"free run of {plant.name!r} diverged at t = {traj.t_diverged}; "
                             "give x0 on the attractor or hyperparameters by hand")
    state = traj.final_state
    ts: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    xs: list[np.ndarray] = []
    total = piece
    while True:
        traj = cast("Trajectory", simulate(plant, None, None, duration=piece * h, record_every=1, state=state))
        check(not traj.diverged, f"free run of {plant.name!r} diverged at t = {traj.t_diverged}")
        state = traj.final_state
        ts.append(traj.t)
        ys.append(traj.y)
        xs.append(traj.x[::max(1, piece // 50)])
        total += piece
        stats = free_run_stats(np.concatenate(ts), np.concatenate(ys))
        if stats.duration >= FREE_PERIODS * stats.T or total >= MAX_FREE_STEPS:
            break
    rate, gains = 0.0, []
    for x in np.concatenate(xs):
        A, Ad, B, _ = plant.jacobians(x)
        rate = max(rate, float(np.max(np.abs(np.linalg.eigvals(A + Ad)))))
        gains.append(float(np.sum(B**2)) / plant.n_inputs)
    gain = math.sqrt(float(np.mean(gains)))
    check(gain > 0, f"plant {plant.name!r}: its inputs do not act on it (df/dv = 0 along the free run)")
    return FreeRunStats(**{**stats.__dict__, "max_rate": rate, "input_gain": gain})


def auto_hyperparameters(plant_or_trajectory: Plant | Trajectory | tuple[ArrayLike, ArrayLike], *,
                         layers: int = 4, seed: int | np.random.SeedSequence | None = 0,
                         refine: bool = True) -> dict[str, Any]:
    """Hyperparameters in the paper's symbols (and the step ``h``) from a free run.

    Parameters
    ----------
    plant_or_trajectory : Plant, Trajectory, or (t, y)
        A plant (run free from its ``x0``, see :func:`plant_free_run`), a recorded
        :class:`~toolkit.sim.Trajectory` of the free plant, or its times and outputs.
    layers : int, default 4
        Reservoir layers (``N = 50`` each for a deep ESN, 100 for one layer).
    seed : int
        Noise stream of the free run and of the ``sigma`` refinement (plants only).
    refine : bool, default True
        For a plant, refine ``sigma`` by :func:`refine_sigma` (exploration runs of the
        plant: model-free, as training is); a recording has no input to invert, so its
        ``sigma`` is the rule's.

    Returns
    -------
    dict
        ``N, rho, k, sigma, b_mean, b_max, c, delta, lambda, p, T_init, T_train, beta,
        layers, c_growth, h`` by the rule of this module's docstring (and, after a
        refinement, ``sigma_rule`` and ``sigma_search``: the ladder's ``(sigma,
        inversion error)`` pairs).

    Raises
    ------
    ConfigError
        For ``layers < 1`` or a free run that diverges or settles.

    Examples
    --------
    >>> from toolkit.plants import Lorenz63
    >>> hp = auto_hyperparameters(Lorenz63())                      # doctest: +SKIP
    >>> hp["c"], hp["delta"], hp["h"]                              # doctest: +SKIP
    """
    check(isinstance(layers, (int, np.integer)) and not isinstance(layers, bool) and layers >= 1,
          f"layers = {layers!r}: must be an integer >= 1")
    src: Any = plant_or_trajectory  # told apart by its attributes (duck typing)
    if hasattr(src, "rhs") and hasattr(src, "n_states"):
        stats = plant_free_run(src, seed=seed)
        hp = hyperparameters_from_stats(stats, layers=int(layers), delay=src.delay, h=own_step(src))
        return refine_sigma(src.replace(h=hp["h"]), hp, seed=seed) if refine else hp
    if hasattr(src, "t") and hasattr(src, "y"):
        stats = free_run_stats(src.t, src.y)
    elif isinstance(plant_or_trajectory, (tuple, list)) and len(plant_or_trajectory) == 2:
        stats = free_run_stats(*plant_or_trajectory)
    else:
        raise ConfigError(f"auto_hyperparameters: got {type(plant_or_trajectory).__name__}; give a "
                          "Plant, a Trajectory of its free run, or (t, y)")
    return hyperparameters_from_stats(stats, layers=int(layers))


def own_step(plant: Plant) -> float | None:
    """The step the rule must keep: a plant with measurement noise keeps its own ``h``.

    Its noise is drawn per integration step, so its step is the rate at which its sensor
    delivers independent samples: another step would be another sensor (at the rule's
    5x coarser step the circuit's 9 mV per sample carries 5x the noise power per unit
    bandwidth, and the rule's deep ESN no longer controls it). A noise-free plant's step is
    only numerical, and the rule chooses it (``None``).

    Parameters
    ----------
    plant : Plant
    """
    return float(plant.h) if bool(np.any(np.asarray(plant.measurement_noise) > 0)) else None


def hyperparameters_from_stats(stats: FreeRunStats, *, layers: int = 4, delay: float = 0.0,
                               h: float | None = None) -> dict:
    """The rule (module docstring) applied to measured :class:`FreeRunStats`.

    Parameters
    ----------
    stats : FreeRunStats
    layers : int
    delay : float
        The plant's delay (the step must divide it).
    h : float, optional
        A step to keep (:func:`own_step`); default the rule's.
    """
    from ..plants import nice_step, step_dividing

    T = stats.T
    if h is None:
        bound = T / STEPS_PER_PERIOD
        if stats.max_rate:
            bound = min(bound, 1.0 / stats.max_rate)
        h = step_dividing(nice_step(bound), delay)

    def steps(value: float, minimum: int = 1) -> float:
        return max(minimum, int(round(value / h))) * h

    c = T / C_PER_PERIOD
    lam = max(c, 2 * h)
    delta = steps(c)
    m = len(stats.speed)
    G = float(np.sqrt(np.sum(stats.speed**2) / m))
    T_init = steps(T_INIT_PERIODS * T)
    T_init = max(T_init, delta)
    T_train = steps(T_TRAIN_PERIODS * T, minimum=int(round(T_init / h)) + 1)
    return {
        "N": 50 if layers > 1 else 100, "rho": 0.9, "k": 10.0,
        "sigma": math.sqrt(1.5) / stats.amplitude, "b_mean": 0.0, "b_max": 1.0,
        "c": c, "delta": _clean(delta), "lambda": lam, "p": P_FRACTION * G / stats.input_gain,
        "T_init": _clean(T_init), "T_train": _clean(T_train), "beta": 1e-8,
        "layers": int(layers), "c_growth": 2.0 if layers > 1 else 1.0, "h": h,
    }


def ngrc_from_hyperparameters(hp: dict, *, delay: float = 0.0) -> dict:
    """The NG-RC design of the same rule: its interval, exploration and training from ``T``.

    ``dt = delta`` (``c = T / 80`` in whole steps; for a delay plant the largest multiple
    of ``h`` not above it that divides the delay, and a second tap one delay back:
    ``k = 2``, ``s dt = tau``; else ``k = 1``), cubic monomials (``order = 3``, all),
    ``input_scale = sigma`` (features of order one), ``lambda = 2 dt`` (the held input
    changes from one sample to the next, not faster), ``p / 4`` of the rule's ``p`` (the
    NG-RC explores the free plant for its whole training, with no earlier layer holding
    it: at the deep ESN's ``p`` the free Rossler flow leaves its basin within 20 T,
    measured), dead-beat ``K = 0``, ``u_max = 40 p`` (ten times the plant's RMS speed per
    output, in input units), ``T_init = max(T, (k - 1) s dt)`` and ``T_train = T_init +
    30 T`` in whole intervals, ``beta = 1e-8``.

    Parameters
    ----------
    hp : dict
        :func:`hyperparameters_from_stats` output (``T`` is ``80 c``).
    delay : float
        The plant's delay.

    Returns
    -------
    dict
        :class:`~toolkit.rc.NGRCController` keyword arguments.
    """
    h, T = hp["h"], hp["c"] * C_PER_PERIOD
    n = max(1, int(round(hp["delta"] / h)))
    k, s = 1, 1
    if delay > 0:
        n_tau = int(round(delay / h))
        n = max([d for d in range(1, n + 1) if n_tau % d == 0] or [1])
        k, s = 2, n_tau // n
    dt = n * h

    def intervals(value: float, minimum: int = 1) -> float:
        return _clean(max(minimum, int(math.ceil(value / dt - 1e-9))) * dt)

    T_init = intervals(max(T_INIT_PERIODS * T, (k - 1) * s * dt))
    return dict(dt=_clean(dt), k=k, s=s, order=3, monomials="all", input_scale=hp["sigma"], K=0.0,
                u_max=40.0 * hp["p"], lam=_clean(2 * dt), p=NGRC_P_FRACTION * hp["p"], T_init=T_init,
                T_train=_clean(T_init + intervals(T_TRAIN_PERIODS * T)), beta=1e-8)


def lqr_period(T: float, h: float, delay: float = 0.0) -> float:
    """The LQR's sample period: the largest multiple of ``h`` not above ``T / 200``
    (at least ``h``); for a delay plant, a whole number of steps that divides the delay
    and is not above ``T / 100`` (the method-of-steps model then has ``tau / dt`` states).

    Parameters
    ----------
    T : float
        The time scale.
    h : float
        The plant's step.
    delay : float
        The plant's delay (0: none).
    """
    if delay <= 0:
        return max(1, int(T / 200 / h)) * h
    n_tau = int(round(delay / h))
    d = max([d for d in range(1, n_tau + 1) if n_tau % d == 0 and d * h <= T / 100] or [1])
    return d * h


def lqr_from_stats(plant: Plant, stats: FreeRunStats, h: float) -> dict:
    """The model-based LQR's design from the same free run: ``Q = diag(1 / s_i^2)``
    (states in units of their spread; ``Q = 1`` when not every state is measured),
    ``R = I / (G / b)^2`` (inputs in units of the input that moves a state at the
    plant's RMS speed per output), ``lqr_dt`` = :func:`lqr_period`.

    Parameters
    ----------
    plant : Plant
    stats : FreeRunStats
    h : float
        The step the plant runs at (the rule's).

    Returns
    -------
    dict
        ``{"Q", "R", "lqr_dt"}``.
    """
    std = np.maximum(stats.std, 1e-12)
    Q = np.diag(1.0 / std**2) if plant.n_outputs == plant.n_states else 1.0
    G = float(np.sqrt(np.mean(stats.speed**2)))
    R = np.eye(plant.n_inputs) * (stats.input_gain / G) ** 2
    return {"Q": Q, "R": R, "lqr_dt": lqr_period(stats.T, h, plant.delay)}


def auto_designs(plant: Plant, stats: FreeRunStats, *, layers: int = 4,
                 seed: int | np.random.SeedSequence | None = 0, refine: bool = True) -> dict:
    """Every data-derived design of one free run, as a controller table's ``design``.

    The deep ESN's hyperparameters (:func:`hyperparameters_from_stats`, ``sigma``
    refined by :func:`refine_sigma`) at the top level, the NG-RC's under ``"ngrc"``
    (:func:`ngrc_from_hyperparameters`, from the rule's ``sigma``: its input scale only
    normalises the features), the LQR's ``Q, R, lqr_dt`` (:func:`lqr_from_stats`), and
    ``T``.

    Parameters
    ----------
    plant : Plant
    stats : FreeRunStats
    layers : int
    seed : int or SeedSequence
        Stream of the refinement's exploration runs.
    refine : bool, default True
    """
    hp = hyperparameters_from_stats(stats, layers=layers, delay=plant.delay, h=own_step(plant))
    ngrc = ngrc_from_hyperparameters(hp, delay=plant.delay)
    if refine:
        hp = refine_sigma(plant.replace(h=hp["h"]), hp, seed=seed)
    return {**hp, "T": stats.T, "ngrc": ngrc, **lqr_from_stats(plant, stats, hp["h"])}


def refine_sigma(plant: Plant, hp: Mapping[str, Any], *,
                 seed: int | np.random.SeedSequence | None = 0) -> dict[str, Any]:
    """The rule's ``sigma`` refined by the first layer's plant-inversion error.

    The rule sets ``sigma`` from the outputs' amplitude alone, and the right input
    scale also depends on how the outputs respond to the input: on the circuit (one
    input, two outputs, 9 mV of sensor noise) the rule's ``sigma`` is 8-16x too large
    (the deep ESN does not control; measured in ``toolkit.benchmark.validate_auto``).
    So the first layer is trained by its own exploration protocol (``T_init``,
    ``T_train``, ``lambda``, ``p`` of ``hp``) on the free plant, for ``sigma`` on the
    ladder ``sigma_rule * SIGMA_FACTOR**j``: down from ``j = 0`` while the inversion
    error (the NRMSE of the readout's fit, the paper's Fig. 5 measure) falls, up if the
    first step down did not improve, at most :data:`SIGMA_STEPS` steps. Every candidate
    sees the same reservoir draw (scaled), exploration signal and noise (``seed``), so
    they differ only in ``sigma``. A candidate whose exploration diverges counts as
    infinitely bad. The exploration runs the plant, as training does: the refinement is
    model-free. It starts from a free run of ``T_init`` after the plant's ``x0``.

    Parameters
    ----------
    plant : Plant
        At the step the design uses.
    hp : mapping
        :func:`hyperparameters_from_stats` output.
    seed : int or SeedSequence

    Returns
    -------
    dict
        ``hp`` with the chosen ``sigma``, the rule's as ``sigma_rule`` and the ladder
        as ``sigma_search`` (``[(sigma, inversion error), ...]`` in the order tried).
    """
    from ..sim import simulate
    from ._esn import _TrainingDiverged

    base = float(hp["sigma"])
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    s_free, s_layer = ss.spawn(2)
    free = cast("Trajectory", simulate(plant, None, None, duration=hp["T_init"],
                                       record_every=max(1, int(round(hp["T_init"] / plant.h))), seed=s_free))
    check(not free.diverged, f"free run of {plant.name!r} diverged at t = {free.t_diverged}; give x0 "
                             "on the attractor or hyperparameters by hand")
    assert free.final_state is not None
    x0 = free.final_state.x
    tried: dict[int, float] = {}

    def error(j: int) -> float:
        if j not in tried:
            (layer,) = layers_from_hyperparameters({**hp, "layers": 1, "sigma": base * SIGMA_FACTOR**j},
                                                   seed=np.random.SeedSequence(s_layer.entropy,
                                                                               spawn_key=s_layer.spawn_key))
            try:
                layer.fit(plant, x0=x0)
                e = float(layer.inversion_error_)
            except _TrainingDiverged:
                e = math.inf
            tried[j] = e if math.isfinite(e) else math.inf
        return tried[j]

    best = 0
    for direction in (-1, 1):
        j = best + direction
        while abs(j) <= SIGMA_STEPS and error(j) < error(best):
            best, j = j, j + direction
        if best != 0:
            break
    return {**hp, "sigma": base * SIGMA_FACTOR**best, "sigma_rule": base,
            "sigma_search": [(base * SIGMA_FACTOR**j, tried[j]) for j in tried]}


def _clean(x: float) -> float:
    return float(f"{x:.12g}")


def layers_from_hyperparameters(hp: Mapping[str, Any],
                                seed: int | np.random.SeedSequence | None = None) -> list[ESNController]:
    """Unfitted :class:`~toolkit.rc.ESNController` layers of a hyperparameter dict.

    Layer ``i`` (from 0) gets ``c * c_growth**i`` and the ``i``-th child of ``seed``
    (as the experiments seed their layers).

    Parameters
    ----------
    hp : dict
        In the paper's symbols, as :func:`auto_hyperparameters` returns.
    seed : int or numpy.random.SeedSequence, optional

    Returns
    -------
    list of ESNController
    """
    from ._esn import ESNController
    from ._reservoir import ReservoirSpec

    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    out: list[ESNController] = []
    for i, child in enumerate(ss.spawn(int(hp["layers"]))):
        spec = ReservoirSpec(N=int(hp["N"]), rho=hp["rho"], k=hp["k"], sigma=hp["sigma"], b_mean=hp["b_mean"],
                             b_max=hp["b_max"], c=hp["c"] * hp["c_growth"] ** i)
        out.append(ESNController(spec, delta=hp["delta"], lam=hp["lambda"], p=hp["p"], T_init=hp["T_init"],
                                 T_train=hp["T_train"], beta=hp["beta"], seed=child))
    return out
