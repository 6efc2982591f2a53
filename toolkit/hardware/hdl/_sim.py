# mypy: disable-error-code="import-untyped, import-not-found"
# (amaranth and yowasp, the optional fpga extra, ship no type information)
"""Cycle-accurate simulation of the generated logic (Amaranth's simulator).

:func:`simulate_rtl` drives the ports with given ADC codes and reference words, one
``start`` every ``cycles_per_tick`` clocks (the fastest the design allows, so the
cycle count is tested too), and records what the tick produced.
:func:`cosimulate` closes the loop: the board emulator integrates the circuit and
converts with its ADC, the RTL computes, its DAC codes drive the circuit; the
emulator's own fixed-point run from the same state and noise is recorded beside it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from toolkit._errors import check
from toolkit.hardware import (FixedPointController, FixedPointESN, HardwareModel, Latency,
                              OverflowCounter, initial_emulator_state)

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from toolkit.hardware import EmulatorState
    from toolkit.hardware.hdl._design import Design
    from toolkit.plants import Plant
    from toolkit.references import Reference

#: what a bench loop is: ``async def loop(bench)``, given a ``_PysimBench`` or ``_CxxrtlBench``
BenchLoop = Callable[[Any], Coroutine[Any, Any, None]]


@dataclass(frozen=True)
class RtlTrace:
    """What the generated tick did, tick by tick.

    Attributes
    ----------
    states : ndarray of int64, shape (T, sum N)
        State words after each tick (``u(k + 1)``).
    lut_addresses : ndarray of int64, shape (T, sum N)
        The tanh-ROM address each neuron read during each tick.
    dac_codes : ndarray of int64, shape (T, l)
        The ``dac_code`` port during each tick.
    overflows : ndarray of int64, shape (T,)
        The overflow counter after each tick.
    cycles_per_tick : int
        Clock cycles between ``start`` pulses.
    wall_seconds : float
        Time the simulation took.
    """

    states: np.ndarray
    lut_addresses: np.ndarray
    dac_codes: np.ndarray
    overflows: np.ndarray
    cycles_per_tick: int
    wall_seconds: float


class _PysimBench:
    """The generated tick inside Amaranth's simulator (methods awaited in a testbench)."""

    def __init__(self, design: Design, dut: Any, ctx: Any) -> None:
        self.design, self.dut, self.ctx = design, dut, ctx

    async def tick(self, adc_codes: Any, ref_words: Any) -> list[int]:
        ctx, dut, T = self.ctx, self.dut, self.design.cycles_per_tick
        for port, c in zip(dut.adc_code, adc_codes):
            ctx.set(port, int(c))
        for port, r in zip(dut.ref_word, ref_words):
            ctx.set(port, int(r))
        ctx.set(dut.start, 1)
        await ctx.tick()
        ctx.set(dut.start, 0)
        dac = [ctx.get(p) for p in dut.dac_code]
        await ctx.tick().repeat(T - 1)
        return dac

    def dac_next(self) -> list[int]:
        return [self.ctx.get(s) for s in self.dut.dac_next]

    def read(self) -> tuple[list[int], list[int], int]:
        ctx, dut = self.ctx, self.dut
        return ([ctx.get(s) for s in dut.u_next], [ctx.get(s) for s in dut.lut_addr],
                ctx.get(dut.overflows))


class _CxxrtlBench:
    """The same methods on a compiled CXXRTL model."""

    def __init__(self, design: Design, model: Any) -> None:
        self.design, self.model = design, model
        self.n, self.m, self.l = design.n_total, design.m, design.l

    async def tick(self, adc_codes: Any, ref_words: Any) -> list[int]:
        md = self.model
        for j in range(self.m):
            md.set(f"adc_code{j}", int(adc_codes[j]))
            md.set(f"ref_word{j}", int(ref_words[j]))
        md.set("start", 1)
        md.cycles(1)
        md.set("start", 0)
        dac = [md.get(f"dac_code{j}") for j in range(self.l)]
        md.cycles(self.design.cycles_per_tick - 1)
        return dac

    def dac_next(self) -> list[int]:
        return [self.model.get(f"dac_next{j}") for j in range(self.l)]

    def read(self) -> tuple[list[int], list[int], int]:
        md = self.model
        return ([md.get(f"u_next{r}", True) for r in range(self.n)],
                [md.get(f"lut_addr{r}") for r in range(self.n)], md.get("overflows"))


@dataclass(frozen=True)
class AmaranthSimulator:
    """Amaranth's own (Python) simulator: no compiler needed, slow for large designs."""

    def run(self, design: Any, loop: BenchLoop, bench: Callable[..., Any] | None = None) -> float:
        """Run ``await loop(bench)`` on a fresh simulation; returns the wall seconds.

        Parameters
        ----------
        design : Design or NGRCDesign
            The logic.
        loop : async callable
            Receives the bench (``tick``, ``dac_next``, ``read`` for a deep ESN's tick).
        bench : callable, optional
            ``bench(design, dut, ctx)`` builds the object ``loop`` receives (default the
            deep ESN's tick bench).
        """
        from amaranth.sim import Simulator

        make = _PysimBench if bench is None else bench
        dut = design.elaboratable(trace=True)
        sim = Simulator(dut)
        sim.add_clock(1e-8)

        async def testbench(ctx: Any) -> None:
            await loop(make(design, dut, ctx))

        sim.add_testbench(testbench)
        tic = time.perf_counter()
        sim.run()
        return time.perf_counter() - tic


@dataclass(frozen=True)
class CxxrtlSimulator:
    """Yosys' CXXRTL: the netlist compiled to C++ (cached; needs g++ or clang++)."""

    def run(self, design: Design, loop: BenchLoop) -> float:
        """Run ``await loop(bench)`` on a fresh compiled model; returns the wall seconds.

        Parameters
        ----------
        design : Design
            The logic.
        loop : async callable
            Receives the bench (``tick``, ``dac_next``, ``read``).
        """
        from amaranth.back import rtlil

        from toolkit.hardware.hdl._cxxrtl import CxxrtlModel, compile_cxxrtl, design_key

        def text() -> str:  # elaborated only when the compiled model is not cached
            dut = design.elaboratable(trace=True)
            return rtlil.convert(dut, name="top",
                                 ports=dut.ports() + dut.u_next + dut.lut_addr + dut.dac_next)

        model = CxxrtlModel(compile_cxxrtl(text, key=design_key(design)))
        tic = time.perf_counter()
        coro = loop(_CxxrtlBench(design, model))
        try:
            coro.send(None)  # nothing suspends: the model advances synchronously
        except StopIteration:
            pass
        else:  # pragma: no cover - a loop that awaited something foreign
            raise RuntimeError("the CXXRTL bench loop suspended")
        return time.perf_counter() - tic


def simulate_rtl(design: Design, adc_codes: ArrayLike, ref_words: ArrayLike, *,
                 simulator: AmaranthSimulator | CxxrtlSimulator | None = None) -> RtlTrace:
    """Simulate the generated tick with given inputs (open loop).

    Parameters
    ----------
    design : Design
        From :func:`~toolkit.hardware.hdl.build_design`.
    adc_codes : array_like of int, shape (T, m)
        ADC codes of each tick.
    ref_words : array_like of int, shape (T, m)
        Reference words ``r(t + delta)`` (state format) of each tick.
    simulator : AmaranthSimulator or CxxrtlSimulator, optional
        Default :class:`AmaranthSimulator`.

    Returns
    -------
    RtlTrace

    Raises
    ------
    ConfigError
        For inputs of the wrong shape or outside the converters' range, or when
        Amaranth is not installed.
    """
    from toolkit.hardware.hdl._rtl import DesnTick  # noqa: F401 - one-line error without amaranth

    adc_codes, ref_words = np.asarray(adc_codes), np.asarray(ref_words)
    m = design.m
    check(adc_codes.ndim == 2 and adc_codes.shape[1] == m and ref_words.shape == adc_codes.shape,
          f"simulate_rtl needs adc_codes and ref_words of shape (T, {m}); got {adc_codes.shape} "
          f"and {ref_words.shape}")
    top = (1 << design.adc[0].bits) - 1
    check(adc_codes.size == 0 or (adc_codes.min() >= 0 and adc_codes.max() <= top),
          f"adc_codes must lie in 0..{top}")
    sf = design.esn.state_fmt
    check(ref_words.size == 0 or (ref_words.min() >= sf.min_word and ref_words.max() <= sf.max_word),
          f"ref_words must be words of {sf}")
    simulator = AmaranthSimulator() if simulator is None else simulator
    n_ticks, n = adc_codes.shape[0], design.n_total
    states = np.zeros((n_ticks, n), dtype=np.int64)
    addrs = np.zeros((n_ticks, n), dtype=np.int64)
    dacs = np.zeros((n_ticks, design.l), dtype=np.int64)
    overs = np.zeros(n_ticks, dtype=np.int64)

    async def loop(bench: Any) -> None:
        for k in range(n_ticks):
            dacs[k] = await bench.tick(adc_codes[k], ref_words[k])
            u, a, o = bench.read()
            states[k], addrs[k], overs[k] = u, a, o

    wall = simulator.run(design, loop)
    return RtlTrace(states, addrs, dacs, overs, design.cycles_per_tick, wall)


@dataclass(frozen=True)
class CosimResult:
    """The closed loop with the RTL beside the emulator's own fixed-point loop.

    Attributes
    ----------
    adc_rtl, adc_emulator : ndarray of int64, shape (T, m)
        ADC codes of each tick (RTL loop / emulator loop).
    dac_rtl, dac_emulator : ndarray of int64, shape (T, l)
        DAC codes driving the circuit during each tick.
    states_rtl, states_emulator : ndarray of int64, shape (sum N,)
        State words after the last tick.
    overflows_rtl, overflows_emulator : int
        Overflow events (the RTL's counter plus the host's reference quantisation).
    x_rtl, x_emulator : ndarray, shape (T, n_states)
        Circuit states at each tick.
    ticks : int
    rtl_wall_seconds : float
        Time of the RTL loop (simulator and circuit).
    """

    adc_rtl: np.ndarray
    adc_emulator: np.ndarray
    dac_rtl: np.ndarray
    dac_emulator: np.ndarray
    states_rtl: np.ndarray
    states_emulator: np.ndarray
    overflows_rtl: int
    overflows_emulator: int
    x_rtl: np.ndarray
    x_emulator: np.ndarray
    ticks: int
    rtl_wall_seconds: float

    @property
    def identical(self) -> bool:
        """Whether every ADC and DAC code, the final states and the overflow counts agree."""
        return (np.array_equal(self.adc_rtl, self.adc_emulator)
                and np.array_equal(self.dac_rtl, self.dac_emulator)
                and np.array_equal(self.states_rtl, self.states_emulator)
                and self.overflows_rtl == self.overflows_emulator)


def _idle_controller(ctrl: FixedPointController) -> FixedPointController:
    """A one-neuron, all-zero design in ``ctrl``'s formats: the emulator then only
    integrates the circuit and converts (its layer is switched off)."""
    esn = ctrl.esn
    z = np.zeros((1, 1), dtype=np.int64)
    tiny = FixedPointESN(W=(z,), W_in=(np.zeros((1, 2 * esn.n_outputs), dtype=np.int64),),
                         b=(np.zeros(1, dtype=np.int64),), a=(1,),
                         W_out=(np.zeros((esn.n_inputs, 1), dtype=np.int64),), state_fmt=esn.state_fmt,
                         weight_fmt=esn.weight_fmt, out_fmt=esn.out_fmt, lut=esn.lut, dt_clk=esn.dt_clk)
    return FixedPointController(tiny, ctrl.delta)


def _codes_of_currents(hw: HardwareModel, current: np.ndarray) -> np.ndarray:
    return hw.dac.to_code(hw.v2i.voltage(current))


def cosimulate(design: Design, hardware: HardwareModel, plant: Plant, reference: ArrayLike | Reference, *,
               ticks: int, x0: ArrayLike | None = None, seed: int | np.random.SeedSequence | None = None,
               simulator: AmaranthSimulator | CxxrtlSimulator | None = None) -> CosimResult:
    """Run the circuit with the RTL as its controller, and the emulator's loop beside it.

    Parameters
    ----------
    design : Design
        The logic of ``hardware.controller``'s design.
    hardware : HardwareModel
        The board with its :class:`~toolkit.hardware.FixedPointController` (the one the
        design was built from).
    plant : Plant
        The circuit.
    reference : Reference or callable
        ``r(t)``.
    ticks : int
        Control ticks to run, ``>= 1``.
    x0 : array_like, optional
        Initial circuit state.
    seed : int or SeedSequence, optional
        ADC noise; both loops draw the same stream.
    simulator : AmaranthSimulator or CxxrtlSimulator, optional
        Default :class:`AmaranthSimulator`.

    Returns
    -------
    CosimResult
    """
    from toolkit.references import as_reference

    from toolkit.hardware.hdl._rtl import DesnTick  # noqa: F401 - one-line error without amaranth

    ctrl = hardware.controller
    check(isinstance(ctrl, FixedPointController),
          "cosimulate needs a HardwareModel around a FixedPointController")
    check(ctrl.esn is design.esn, "cosimulate: the design was not built from this controller's design")
    check(isinstance(ticks, (int, np.integer)) and ticks >= 1, f"ticks = {ticks!r} must be an integer >= 1")
    ticks = int(ticks)
    T = hardware.period
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    # the emulator's own loop
    ref_run = hardware.run(plant, reference, duration=ticks * T, x0=x0, seed=ss, record_every=1)
    check(ref_run.status == "ok", f"the emulator's loop {ref_run.status} within {ticks} ticks")
    adc_e = np.rint((ref_run.y - np.asarray(hardware.adc.v_range[0]) / hardware.gains())
                    / (hardware.adc.lsb / hardware.gains())).astype(np.int64)
    dac_e = _codes_of_currents(hardware, ref_run.v)
    # the RTL loop: the emulator with every layer switched off integrates the circuit and
    # samples the ADC; the RTL's code enters as the whole command (latency 0 there: the
    # RTL's DAC line holds the board's latency)
    plant_hw = hardware.replace(latency=Latency(0), controller=_idle_controller(ctrl))
    state = initial_emulator_state(plant_hw, plant, x0=x0, seed=ss)
    sf = design.esn.state_fmt
    ref = as_reference(reference, plant.n_outputs)
    counter = OverflowCounter()
    simulator = AmaranthSimulator() if simulator is None else simulator
    adc_r = np.zeros((ticks, design.m), dtype=np.int64)
    dac_r = np.zeros((ticks, design.l), dtype=np.int64)
    x_r = np.zeros((ticks, plant.n_states))
    out: dict[str, Any] = {}
    gain = hardware.v2i.gain
    lo, lsb = hardware.dac.v_range[0], hardware.dac.lsb

    async def loop(bench: Any) -> None:
        nonlocal state
        for k in range(ticks):
            code = np.array(bench.dac_next(), dtype=np.int64)
            current = gain * (lo + code * lsb)
            x_r[k] = state.x
            tr = plant_hw.run(plant, ref, duration=T, state=state, modes=[2],
                              explore=lambda t, c=current: np.tile(c, (np.size(t), 1)))  # type: ignore[misc]
            state = cast("EmulatorState", tr.final_state)
            adc_r[k] = state.y_code
            r_w = sf.to_words(ref(np.array([k * T + ctrl.delta]))[0], counter)
            dac_r[k] = await bench.tick(state.y_code, r_w)
        u, _, o = bench.read()
        out["u"], out["o"] = np.array(u, dtype=np.int64), int(o)

    wall = simulator.run(design, loop)
    final = cast("EmulatorState", ref_run.final_state)
    return CosimResult(adc_rtl=adc_r, adc_emulator=adc_e, dac_rtl=dac_r, dac_emulator=dac_e,
                       states_rtl=out["u"], states_emulator=np.concatenate(final.u),
                       overflows_rtl=out["o"] + counter.count,
                       overflows_emulator=int(final.overflows),
                       x_rtl=x_r, x_emulator=ref_run.x, ticks=ticks, rtl_wall_seconds=wall)
