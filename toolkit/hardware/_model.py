"""The hardware loop around any controller: ADC, DAC (zero-order hold), latency, V-to-I.

:class:`HardwareModel` wraps a controller of the shared protocol and is itself one: it
ticks at the global clock, samples the measurement with its :class:`ADC`, steps the
wrapped controller at that controller's own rate, sends the command through the
:class:`DAC` and a :class:`Latency` of whole ticks, and returns the current of the
:class:`VoltageToCurrent` stage, held over the tick. LQR, NMPC, delayed feedback and
the fixed-point deep ESN therefore run under the same sampling and quantisation.

Timeline of tick ``k`` (period ``T = 1 / clock``, time ``t_k``)::

    y_k   = ADC(y(t_k) + noise)                 every clock / sample_rate ticks, else held
    v_k   = controller.step(state, t_k, y_k, r) every controller.dt / T ticks, else held
    code  = DAC(v_k / gain)                     latched into the latency line
    i_k   = gain * DAC volts of the code that entered ``latency`` ticks earlier

and ``i_k`` drives the plant over ``[t_k, t_k + T)``. A non-finite measurement or
command never reaches a converter: the tick returns a non-finite current, and the
simulator ends the run as ``"diverged"`` at that tick (``t_diverged``). A :class:`FixedPointController`
adds one tick of its own: its output ``W_out u`` reads the registers the tick starts
from, so ``y_k`` reaches ``i`` at tick ``k + 1 + latency``.

For a :class:`FixedPointController`, and for a :class:`FixedPointNGRC` (state words up
to 32 bits, ``solve_time`` ``None`` or seconds), :meth:`HardwareModel.run` uses a
compiled kernel of the whole loop (:mod:`toolkit.hardware._emulate`); any other
controller runs through :func:`toolkit.sim.simulate` with this model as a sampled
controller (a Python call per tick).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable, Sequence, cast

import numpy as np
from numpy.typing import ArrayLike

from toolkit._errors import check
from toolkit.hardware._converters import ADC, DAC, VoltageToCurrent
from toolkit.hardware._fixed import QFormat
from toolkit.hardware._fpga_esn import FixedPointESN, FixedPointState
from toolkit.hardware._latency import Latency, LatencyState
from toolkit.hardware._lut import TanhLUT

if TYPE_CHECKING:
    from toolkit.plants import Plant
    from toolkit.protocol import Controller
    from toolkit.references import Reference
    from toolkit.sim import LoopState, Trajectory

#: the most RK4 steps per clock tick a loop may take (``plant_substeps``)
MAX_SUBSTEPS = 10_000


def _is_real(value: object) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)) and math.isfinite(float(value)))


def ticks_of(duration: float, period: float, what: str) -> int:
    """``duration / period`` as a non-negative integer, or a one-line :class:`ConfigError`.

    Parameters
    ----------
    duration : float
        Seconds.
    period : float
        Seconds per tick.
    what : str
        Name of the quantity, for the message.

    Returns
    -------
    int
    """
    check(_is_real(duration) and duration >= 0, f"{what} = {duration!r}: must be a time >= 0 s")
    n = duration / period
    check(abs(n - round(n)) <= 1e-6 * max(1.0, n),
          f"{what} = {duration!r} s is not a whole number of clock ticks of {period:g} s")
    return int(round(n))


# ------------------------------------------------------------------ fixed-point controller
@dataclass(frozen=True, eq=False)
class FixedPointController:
    """A :class:`FixedPointESN` as a controller of the shared protocol.

    One :meth:`step` is one clock tick: the output ``W_out u`` of the registers the tick
    starts from, then the forward-Euler update with ``y`` and ``r(t + delta)``.

    Parameters
    ----------
    esn : FixedPointESN
        The design (all its layers are in control).
    delta : float
        Look-ahead in seconds, a whole number ``>= 1`` of clock ticks.

    Attributes
    ----------
    n_inputs, n_outputs : int
    dt : float
        The clock period ``esn.dt_clk``.
    needs : str
        ``"data only"``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> layer = dict(W=0.1 * rng.standard_normal((4, 4)), W_in=rng.standard_normal((4, 2)),
    ...              b=np.zeros(4), c=24e-6, W_out=1e-5 * rng.standard_normal((1, 4)))
    >>> ctrl = FixedPointController.from_layers([layer], delta=8e-6)
    >>> v, state = ctrl.step(ctrl.reset(), 0.0, [0.5], lambda t: np.array([0.4]))
    >>> v.shape
    (1,)
    """

    esn: FixedPointESN
    delta: float
    needs = "data only"

    def __post_init__(self) -> None:
        check(isinstance(self.esn, FixedPointESN),
              f"FixedPointController esn = {type(self.esn).__name__} must be a FixedPointESN")
        check(_is_real(self.delta) and self.delta > 0,
              f"FixedPointController delta = {self.delta!r} must be a time > 0 s")
        d = ticks_of(float(self.delta), self.esn.dt_clk, "delta")
        check(d >= 1, f"delta = {self.delta!r} s is shorter than one clock tick ({self.esn.dt_clk:g} s)")
        object.__setattr__(self, "delta", float(self.delta))

    @classmethod
    def from_layers(cls, layers: Sequence[Any], *, delta: float, state_fmt: QFormat | None = None,
                    weight_fmt: QFormat | None = None, out_fmt: QFormat | None = None,
                    lut: TanhLUT | None = None, dt_clk: float = 1e-6) -> "FixedPointController":
        """Quantise float layers (``W, W_in, b, c, W_out``) into a controller.

        Parameters
        ----------
        layers : sequence
            Layers as :meth:`FixedPointESN.from_layers` reads them (e.g. the
            ``compiled_layers()`` of a fitted :class:`~toolkit.rc.DeepESNController`).
        delta : float
            Look-ahead in seconds.
        state_fmt, weight_fmt, out_fmt : QFormat, optional
            Formats (defaults of :meth:`FixedPointESN.from_layers`).
        lut : TanhLUT, optional
            The tanh table.
        dt_clk : float, default 1e-6
            Clock period in seconds.

        Returns
        -------
        FixedPointController
        """
        kw: dict[str, QFormat] = {} if state_fmt is None else {"state_fmt": state_fmt}
        esn = FixedPointESN.from_layers(list(layers), weight_fmt=weight_fmt, out_fmt=out_fmt,
                                        lut=lut, dt_clk=dt_clk, **kw)
        return cls(esn, delta)

    @property
    def n_inputs(self) -> int:
        return self.esn.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.esn.n_outputs

    @property
    def dt(self) -> float:
        return self.esn.dt_clk

    def reset(self, seed: int | None = None) -> FixedPointState:
        """All state words zero (the design is deterministic: ``seed`` is unused).

        Parameters
        ----------
        seed : int, optional
            Unused.

        Returns
        -------
        FixedPointState
        """
        return self.esn.reset()

    def step(self, state: FixedPointState, t: float, y: ArrayLike,
             reference: Reference) -> tuple[np.ndarray, FixedPointState]:
        """One tick: ``v = W_out u`` (amperes, say), then the update with ``y`` and ``r(t + delta)``.

        Parameters
        ----------
        state : FixedPointState
        t : float
            Time of the tick.
        y : array_like, shape (n_outputs,)
            The measurement (floats are quantised to the state format).
        reference : callable
            ``r(t)``, shape ``(n_outputs,)``.

        Returns
        -------
        v : ndarray, shape (n_inputs,)
        state : FixedPointState
        """
        r = np.asarray(reference(t + self.delta), dtype=np.float64).reshape(self.n_outputs)
        return self.esn.step(state, np.asarray(y, dtype=np.float64).reshape(self.n_outputs), r)

    def with_esn(self, esn: FixedPointESN) -> "FixedPointController":
        """The same controller around another design (e.g. new readout weights).

        Parameters
        ----------
        esn : FixedPointESN

        Returns
        -------
        FixedPointController
        """
        return replace(self, esn=esn)


# ----------------------------------------------------------------------- hardware model
@dataclass(frozen=True)
class HardwareState:
    """Everything a :class:`HardwareModel` carries from one tick to the next.

    Attributes
    ----------
    inner : object
        The wrapped controller's state.
    tick : int
        Ticks since :meth:`HardwareModel.reset`.
    y_volts : ndarray of shape (n_outputs,), or None
        The last ADC reading in the plant's units (ADC volts / sensor gain; ``None``
        before the first sample).
    v_cmd : ndarray, shape (n_inputs,)
        The command the DAC is being fed.
    line : LatencyState
        DAC codes in flight.
    pending : tuple of (int, ndarray)
        Commands waiting for their solve time to pass: ``(due tick, v)``.
    busy_until : int
        A controller whose solve time is counted cannot start a new solve before this tick.
    rng : numpy.random.Generator
        The ADC noise stream.
    solves : int
        Steps of the wrapped controller.
    solve_seconds, max_solve_seconds : float
        Their measured wall-clock time, in total and the longest.
    max_latency_ticks : int
        The longest delay counted for a command (``solve_time``), in ticks.
    """

    inner: Any
    tick: int
    y_volts: np.ndarray | None
    v_cmd: np.ndarray
    line: LatencyState
    pending: tuple
    busy_until: int
    rng: np.random.Generator
    solves: int = 0
    solve_seconds: float = 0.0
    max_solve_seconds: float = 0.0
    max_latency_ticks: int = 0


@dataclass(frozen=True, eq=False)
class HardwareModel:
    """Run any controller of the protocol under the FPGA's sampling and quantisation.

    Parameters
    ----------
    controller : Controller or None
        Any controller of :mod:`toolkit.protocol` with a sample period ``dt`` that is a
        whole number of clock ticks (a :class:`FixedPointController` has ``dt`` = one
        tick and runs in the compiled loop). ``None`` makes a template of the hardware
        alone (see :meth:`with_controller`); it cannot run.
    adc : ADC, default ADC(12, (-2, 2), 1 MHz)
        Converter of the measurement; its ``noise_rms`` is the input-referred noise.
    dac : DAC, default DAC(16, (-1, 1))
        Converter of the command (zero-order hold over each tick).
    latency : Latency or int, default Latency(1)
        Extra register stages between ADC and DAC, in clock ticks (``>= 0``).
    clock : float, default 1e6
        The global clock in Hz; ``adc.sample_rate`` must divide it.
    v2i : VoltageToCurrent, default VoltageToCurrent(1e-3)
        The transconductance after the DAC: 1 mA/V, so the default DAC spans +-1 mA.
    sensor_gain : float or array_like of shape (n_outputs,), default 1
        Analogue front end before the ADC, volts per unit of each measured output (e.g.
        a sense resistor and amplifier turning a current into volts); the controller
        receives ADC volts divided by it, in the plant's units.
    solve_time : {None, "measured"} or float, default None
        How the wrapped controller's computation delays its command: ``None`` (no
        delay), ``"measured"`` (the wall-clock time of each ``step``, e.g. an NMPC
        solve, rounded up to whole ticks; no new solve starts while one is running)
        or a fixed number of seconds.
    plant_substeps : int or None, default None
        RK4 steps of the plant per clock tick (input held); ``None``: the plant's own
        step ``h``, which must then divide the clock period.

    Raises
    ------
    ConfigError
        For a sample rate above the clock, a negative latency, a controller period that
        is not a whole number of ticks, or any other bad field; one line naming the value.

    See Also
    --------
    HardwareModel.run : the closed loop with a plant.
    """

    controller: Any
    adc: ADC = field(default_factory=lambda: ADC(12, (-2.0, 2.0), 1e6))
    dac: DAC = field(default_factory=lambda: DAC(16, (-1.0, 1.0)))
    latency: Latency = field(default_factory=lambda: Latency(1))
    clock: float = 1e6
    v2i: VoltageToCurrent = field(default_factory=lambda: VoltageToCurrent(1e-3))
    solve_time: Any = None
    sensor_gain: Any = 1.0
    plant_substeps: int | None = None

    def __post_init__(self) -> None:
        check(_is_real(self.clock) and self.clock > 0,
              f"HardwareModel clock = {self.clock!r} must be a finite rate > 0 Hz")
        object.__setattr__(self, "clock", float(self.clock))
        check(isinstance(self.adc, ADC), f"HardwareModel adc = {self.adc!r} must be an ADC")
        check(isinstance(self.dac, DAC), f"HardwareModel dac = {self.dac!r} must be a DAC")
        check(isinstance(self.v2i, VoltageToCurrent),
              f"HardwareModel v2i = {self.v2i!r} must be a VoltageToCurrent")
        if not isinstance(self.latency, Latency):
            check(isinstance(self.latency, (int, np.integer)) and not isinstance(self.latency, bool),
                  f"latency = {self.latency!r} is not allowed; use an integer number of ticks >= 0")
            object.__setattr__(self, "latency", Latency(int(self.latency)))
        self.adc.decimation(self.clock)  # a sample rate above the clock is refused here
        st = self.solve_time
        check(st is None or st == "measured" or (_is_real(st) and st >= 0),
              f"solve_time = {st!r}: use None, 'measured' or a time >= 0 s")
        ns = self.plant_substeps
        check(ns is None or (isinstance(ns, (int, np.integer)) and not isinstance(ns, bool)
                             and 1 <= ns <= MAX_SUBSTEPS),
              f"plant_substeps = {ns!r}: use None (the plant's own step) or an integer 1..{MAX_SUBSTEPS}")
        g = np.atleast_1d(np.asarray(self.sensor_gain, dtype=float))
        check(g.ndim == 1 and np.all(np.isfinite(g)) and np.all(g > 0),
              f"sensor_gain = {self.sensor_gain!r} must be finite, positive volts per unit")
        if self.controller is None:  # a template: the hardware without its controller yet
            return
        for name in ("n_inputs", "n_outputs", "reset", "step"):
            check(hasattr(self.controller, name),
                  f"HardwareModel controller {type(self.controller).__name__} has no {name!r}; "
                  f"it must follow toolkit.protocol.Controller")
        dt = getattr(self.controller, "dt", None)
        check(dt is not None and _is_real(dt) and dt > 0,
              f"HardwareModel controller {type(self.controller).__name__} has dt = {dt!r}; "
              f"a sampled controller (dt > 0) is needed -- quantise a reservoir controller "
              f"with FixedPointController")
        n = ticks_of(float(cast(float, dt)), self.period, f"{type(self.controller).__name__}.dt")
        check(n >= 1, f"controller dt = {dt!r} s is shorter than the clock period {self.period:g} s")

    # ------------------------------------------------------------------ the protocol
    @property
    def period(self) -> float:
        """The clock period ``1 / clock`` in seconds."""
        return 1.0 / self.clock

    @property
    def dt(self) -> float:
        return self.period

    @property
    def n_inputs(self) -> int:
        return self.controller.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.controller.n_outputs

    @property
    def needs(self) -> str:
        return getattr(self.controller, "needs", "nothing")

    @property
    def adc_decimation(self) -> int:
        """Clock ticks per ADC conversion."""
        return self.adc.decimation(self.clock)

    @property
    def controller_ticks(self) -> int:
        """Clock ticks per step of the wrapped controller."""
        return ticks_of(float(self.controller.dt), self.period, "controller dt")

    @property
    def solve_ticks(self) -> int:
        """Whole clock ticks a command waits for a fixed ``solve_time`` (0 for ``None``).

        Raises
        ------
        ConfigError
            For ``solve_time="measured"``, whose delay is known only per step.
        """
        check(self.solve_time != "measured", "solve_ticks: a measured solve_time has no fixed delay")
        secs = 0.0 if self.solve_time is None else float(self.solve_time)
        return int(math.ceil(secs * self.clock - 1e-9)) if secs > 0 else 0

    def with_controller(self, controller: Any) -> "HardwareModel":
        """The same hardware around another controller.

        Parameters
        ----------
        controller : Controller

        Returns
        -------
        HardwareModel
        """
        return replace(self, controller=controller)

    def replace(self, **changes: Any) -> "HardwareModel":
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        changes : keyword arguments
            Fields and their new values, e.g. ``latency=Latency(3)``.

        Returns
        -------
        HardwareModel
        """
        return replace(self, **changes)

    def plant_step(self, plant: Plant) -> tuple[int, float]:
        """``(steps per tick, step in s)`` with which the loop integrates ``plant``.

        Parameters
        ----------
        plant : Plant

        Returns
        -------
        tuple of (int, float)
            ``plant_substeps`` and ``period / plant_substeps``, or, when it is ``None``,
            ``period / plant.h`` and ``plant.h`` (a :class:`ConfigError` when ``h``
            does not divide the period).
        """
        from toolkit.sim import steps_of

        if self.plant_substeps is None:
            return steps_of(self.period, plant.h, "clock period"), float(plant.h)
        return int(self.plant_substeps), self.period / int(self.plant_substeps)

    def gains(self) -> np.ndarray:
        """The sensor gains, shape ``(n_outputs,)``."""
        return np.broadcast_to(np.asarray(self.sensor_gain, float), (self.n_outputs,)).copy()

    def zero_code(self) -> np.ndarray:
        """DAC codes of zero current, shape ``(n_inputs,)``."""
        return self.dac.to_code(np.zeros(self.n_inputs))

    def reset(self, seed: int | np.random.SeedSequence | None = None) -> HardwareState:
        """Power-on state: the wrapped controller's reset, zero current in the latency line.

        Parameters
        ----------
        seed : int or numpy.random.SeedSequence, optional
            Seeds the ADC noise and the wrapped controller.

        Returns
        -------
        HardwareState
        """
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        s_adc, s_inner = ss.spawn(2)
        inner_seed = int(s_inner.generate_state(1)[0])
        return HardwareState(
            inner=self.controller.reset(inner_seed), tick=0, y_volts=None,
            v_cmd=np.zeros(self.n_inputs), line=self.latency.reset(self.zero_code()),
            pending=(), busy_until=0, rng=np.random.default_rng(s_adc))

    def _solve_seconds(self, wall: float) -> float:
        if self.solve_time is None:
            return 0.0
        if self.solve_time == "measured":
            return wall
        return float(self.solve_time)

    def step(self, state: HardwareState, t: float, y: ArrayLike,
             reference: Reference) -> tuple[np.ndarray, HardwareState]:
        """One clock tick (see the module docstring).

        Parameters
        ----------
        state : HardwareState
        t : float
            Time of the tick.
        y : array_like, shape (n_outputs,)
            The analogue measurement (volts) at ``t``.
        reference : callable
            ``r(t)``.

        Returns
        -------
        current : ndarray, shape (n_inputs,)
            The V-to-I output held over ``[t, t + T)``.
        state : HardwareState
        """
        k = state.tick
        y_volts = state.y_volts
        y = np.asarray(y, float)
        if not np.all(np.isfinite(y)):
            return self._failed(state)
        if y_volts is None or k % self.adc_decimation == 0:
            g = self.gains()
            y_volts = self.adc.to_volts(self.adc.sample(g * y, state.rng)) / g
        inner, v_cmd = state.inner, state.v_cmd
        pending, busy = state.pending, state.busy_until
        stats: dict[str, Any] = dict(solves=state.solves, solve_seconds=state.solve_seconds,
                     max_solve_seconds=state.max_solve_seconds,
                     max_latency_ticks=state.max_latency_ticks)
        if k % self.controller_ticks == 0 and k >= busy:
            tic = time.perf_counter()
            v_new, inner = self.controller.step(inner, t, y_volts, reference)
            wall = time.perf_counter() - tic
            v_new = np.asarray(v_new, float).reshape(self.n_inputs)
            if not np.all(np.isfinite(v_new)):
                return self._failed(state)
            secs = self._solve_seconds(wall)
            extra = int(math.ceil(secs * self.clock - 1e-9)) if secs > 0 else 0
            stats["solves"] += 1
            stats["solve_seconds"] += wall
            stats["max_solve_seconds"] = max(stats["max_solve_seconds"], wall)
            stats["max_latency_ticks"] = max(stats["max_latency_ticks"], extra)
            if extra == 0:
                v_cmd = v_new
            else:
                pending = pending + ((k + extra, v_new),)
                busy = k + extra
        if pending:
            due = [p for p in pending if p[0] <= k]
            if due:
                v_cmd = due[-1][1]
                pending = tuple(p for p in pending if p[0] > k)
        code = self.dac.to_code(self.v2i.voltage(v_cmd))
        code, line = self.latency.step(state.line, code)
        current = self.v2i(self.dac.to_volts(code))
        new = HardwareState(inner=inner, tick=k + 1, y_volts=y_volts, v_cmd=v_cmd, line=line,
                            pending=pending, busy_until=busy, rng=state.rng, **stats)
        return current, new

    def _failed(self, state: HardwareState) -> tuple[np.ndarray, HardwareState]:
        """A non-finite measurement or command: no converter can take it, so the tick
        returns a non-finite current, and the simulator ends the run as diverged (with
        its ``t_diverged``) instead of a converter raising."""
        return np.full(self.n_inputs, np.nan), replace(state, tick=state.tick + 1)

    def solve_report(self, state: HardwareState | LoopState) -> dict[str, Any]:
        """Solve-time statistics of a run of the wrapped controller.

        Parameters
        ----------
        state : HardwareState or LoopState
            The final state of a Python-path run (``trajectory.final_state``).

        Returns
        -------
        dict
            ``solves``, ``mean_solve_seconds`` and ``max_solve_seconds`` (measured wall
            clock), ``mean_solve_ticks`` (the mean converted to clock ticks) and
            ``max_latency_ticks`` (the longest delay counted, by ``solve_time``).
        """
        carried = getattr(state, "controller_state", None)
        if isinstance(carried, tuple):
            state = carried[1]
        check(isinstance(state, HardwareState), "solve_report needs the final state of a run")
        state = cast(HardwareState, state)
        n = state.solves
        mean = state.solve_seconds / n if n else None
        return {"solves": n, "mean_solve_seconds": mean, "max_solve_seconds": state.max_solve_seconds,
                "mean_solve_ticks": mean * self.clock if mean is not None else None,
                "max_latency_ticks": state.max_latency_ticks}

    # ----------------------------------------------------------------------- the loop
    def run(self, plant: Plant, reference: Reference | ArrayLike | Callable[..., Any], *, duration: float,
            state: Any = None, x0: ArrayLike | None = None, seed: int | np.random.SeedSequence | None = None,
            record_every: int = 1, explore: Callable[[np.ndarray], ArrayLike] | None = None,
            modes: Sequence[int] | None = None, tap: Any = None, label: str = "",
            progress: bool = False) -> Trajectory:
        """Run the closed loop of ``plant`` and this hardware for ``duration`` seconds.

        Parameters
        ----------
        plant : Plant
            The analogue world, integrated by RK4 with the input held over each tick
            (``plant_substeps`` steps per tick, or its own step ``h``). Its
            ``measurement_noise`` adds to the ADC noise.
        reference : Reference or callable
            ``r(t)``.
        duration : float
            Seconds, a whole number of ticks.
        state : EmulatorState or LoopState, optional
            Continue a previous run (``trajectory.final_state``).
        x0 : array_like, shape (n_states,), optional
            Initial plant state (default ``plant.x0``).
        seed : int or numpy.random.SeedSequence, optional
            Noise streams of a fresh run.
        record_every : int, default 1
            Record every this many ticks.
        explore : callable, optional
            Compiled path only (a FixedPointController or FixedPointNGRC):
            ``explore(t) -> (n, n_inputs)`` amperes added to the command before the DAC,
            ``t`` measured from the start of this run.
        modes : sequence of {0, 1, 2}, optional
            Compiled path only: per layer, 0 in control, 1 training (its output is not
            applied; it sees ``y(t - delta)`` and ``y(t)``), 2 switched off (frozen).
        tap : object, optional
            Compiled path only: receives ``tap.consume(k0, words)`` with the training
            layer's state words before each tick, shape ``(n, N)``.
        label : str
            Phase label of the trajectory.
        progress : bool
            Unused (runs report their speed in ``wall_seconds``).

        Returns
        -------
        toolkit.sim.Trajectory
            ``y`` is what the ADC read, ``v`` the current applied; ``final_state``
            continues the run.
        """
        check(isinstance(record_every, (int, np.integer)) and record_every >= 1,
              f"record_every = {record_every!r}: must be a positive integer")
        check(self.controller is not None, "HardwareModel has no controller: use with_controller")
        from toolkit.hardware._emulate import EmulatorState, compiled_ngrc

        if isinstance(self.controller, FixedPointController) or (
                compiled_ngrc(self) and (state is None or isinstance(state, EmulatorState))):
            from toolkit.hardware._emulate import emulate

            return emulate(self, plant, reference, duration=duration, state=state, x0=x0,
                           seed=seed, record_every=int(record_every), explore=explore,
                           modes=modes, tap=tap, label=label)
        check(explore is None and modes is None and tap is None,
              "explore, modes and tap need a FixedPointController (the compiled loop)")
        return _run_python(self, plant, reference, duration=duration, state=state, x0=x0,
                           seed=seed, record_every=int(record_every), label=label)


class _Recorder:
    """The hardware model as a sampled controller that also keeps the ADC readings.

    ``reset`` returns the state it was given, so a run is seeded (and continued) here
    rather than by the simulator, which resets sampled controllers without a seed.
    """

    def __init__(self, hw: HardwareModel, every: int, start: HardwareState):
        self.y: list[np.ndarray | None] = []
        self.hw, self.every, self.start, self.calls = hw, every, start, 0
        self.n_inputs, self.n_outputs = hw.n_inputs, hw.n_outputs
        self.dt, self.needs = hw.dt, hw.needs

    def reset(self, seed: int | None = None) -> HardwareState:
        return self.start

    def step(self, state: HardwareState, t: float, y: ArrayLike,
             reference: Reference) -> tuple[np.ndarray, HardwareState]:
        v, new = self.hw.step(state, t, y, reference)
        if self.calls % self.every == 0:
            self.y.append(new.y_volts)
        self.calls += 1
        return v, new


def _run_python(hw: HardwareModel, plant: Plant, reference: Any, *, duration: float, state: Any,
                x0: ArrayLike | None, seed: int | np.random.SeedSequence | None, record_every: int,
                label: str) -> Trajectory:
    from toolkit.sim import simulate

    nsub, h = hw.plant_step(plant)
    if h != plant.h:
        plant = plant.replace(h=h)
    ticks_of(duration, hw.period, "duration")
    if state is None:
        from toolkit.sim import initial_state

        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        s_loop, s_hw = ss.spawn(2)
        state = initial_state(plant, x0=x0, seed=s_loop)
        start = hw.reset(s_hw)
    else:
        carried = getattr(state, "controller_state", None)  # (id(controller), state)
        start = cast(HardwareState, carried[1] if isinstance(carried, tuple) and len(carried) == 2 else None)
        check(isinstance(start, HardwareState),
              "state: continue a HardwareModel run with its own final_state")
    rec = _Recorder(hw, record_every, start)
    traj = cast("Trajectory", simulate(plant, cast("Controller", rec), reference, duration=duration,
                                       state=state, record_every=record_every * nsub, label=label))
    n = len(traj.t)
    if len(rec.y) >= n and n:
        traj.y = np.asarray(rec.y[:n])
    return traj
