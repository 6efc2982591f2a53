"""The NG-RC evaluation as logic: one multiplier, a static program, bit for bit the fixed point.

:class:`~toolkit.hardware.FixedPointNGRC` evaluates (its module docstring)::

    z    = fit(round(sigma * [y_n, r_{n+1}, r_n] >> fw))      3m products
    lin  = taps of z_y: [z_y(n), z_y(n - s), ..., z_y(n - (k-1) s)]
    mono = fit(round(prefix * lin_j >> fs))                    one product per monomial
    u    = clip(fit(round(G [1, lin, mono, z_r] >> shift)), -u_max, u_max)

:class:`NGRCDesign` turns that into a *program* of steps for one multiply-accumulate unit:
``z`` (``3m`` products with ``sigma``), ``taps`` (the ring of measurement words shifts,
or fills on the first evaluation), ``mono`` (one product per monomial, in degree order),
``law`` (``l x (n_features + 2m)`` products summed exactly into one wide accumulator),
``dac`` (the output word times the DAC map's ``K``, :class:`~toolkit.hardware.hdl.DacMap`)
and ``nop`` (a bubble where a step would read a result not yet written).

The unit is a three-stage pipeline: stage 1 of step ``t`` registers its two operands
(a multiplexer over the words, selected by the step), stage 2 (the next cycle) the
exact product, stage 3 writes the step's destination; so a step's operands may not come
from either of the two steps before it, which the program checks and pads with ``nop``.
An evaluation takes ``len(program) + PIPELINE - 1`` clock cycles from ``start`` to
``done``.

Ports of the generated module (:mod:`toolkit.hardware.hdl._ngrc_rtl`): ``adc_code[m]``
(held ADC codes), ``ref_word[2m]`` (``r(t + dt)`` then ``r(t)``, state-format words),
``start``; ``done`` (one cycle), ``u_word[l]`` (output words), ``dac_code[l]``,
``overflows`` (events since reset), ``filled`` (the tap ring has its first sample).
The ADC codes become words through :class:`~toolkit.hardware.hdl.AdcMap`, proved equal
to the emulator's float conversion at every code.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from toolkit._errors import check
from toolkit.hardware import FixedPointNGRC, HardwareModel, Latency, OverflowCounter
from toolkit.hardware.hdl._maps import AdcMap, DacMap

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from toolkit.plants import Plant
    from toolkit.references import Reference


@dataclass(frozen=True)
class NGRCStep:
    """One step of the NG-RC program.

    Attributes
    ----------
    kind : {"z", "taps", "mono", "law", "dac", "nop"}
    index : int
        ``z``: input word (``< m``: measurement, then references); ``mono``: monomial;
        ``law``: feature column; ``dac``: output.
    row : int
        ``law``: the output row of ``G``.
    first, last : bool
        ``law``: the first / last product of the row's sum.
    """

    kind: str
    index: int = 0
    row: int = 0
    first: bool = False
    last: bool = False


#: stages of the multiply-accumulate unit (operands, product, destination)
PIPELINE = 3


def _program(ngrc: FixedPointNGRC) -> tuple[NGRCStep, ...]:
    """The static program, with ``nop`` where a step would read the previous step's result."""
    m, l = ngrc.n_outputs, ngrc.n_inputs
    d = ngrc.k * m
    c0 = int(ngrc.constant)
    n_feat = ngrc.n_features
    wanted: list[tuple[NGRCStep, set, set]] = []  # (step, registers read at stage 1, written)
    for j in range(3 * m):
        wanted.append((NGRCStep("z", j), set(), {("z", j)}))
    wanted.append((NGRCStep("taps"), {("z", j) for j in range(m)}, {"taps"}))
    for j, (pre, _) in enumerate(ngrc.prefixes):
        wanted.append((NGRCStep("mono", j), {"taps"} | ({("mono", pre)} if pre >= 0 else set()), {("mono", j)}))
    for i in range(l):
        cols = n_feat + 2 * m
        for j in range(cols):
            reads: set
            if j < c0:
                reads = set()
            elif j < c0 + d:
                reads = {"taps"}
            elif j < n_feat:
                reads = {("mono", j - c0 - d)}
            else:
                reads = {("z", m + j - n_feat)}
            wanted.append((NGRCStep("law", j, i, j == 0, j == cols - 1), reads,
                           {("u", i)} if j == cols - 1 else set()))
        wanted.append((NGRCStep("dac", i), {("u", i)}, {("code", i)}))  # u x K on the multiplier
    prog: list[NGRCStep] = []
    written_at: dict[Any, int] = {}  # register -> the step index that writes it
    for step, reads, writes in wanted:
        # a result written (in the last stage) by step t' is visible to stage 1 from step
        # t' + PIPELINE on; the "taps" step reads in the last stage: from t' + 1 on
        gap = 1 if step.kind == "taps" else PIPELINE
        while any(r in written_at and len(prog) < written_at[r] + gap for r in reads):
            prog.append(NGRCStep("nop"))
        for w in writes:
            written_at[w] = len(prog)
        prog.append(step)
    return tuple(prog)


@dataclass(frozen=True, eq=False)
class NGRCDesign:
    """What the generated NG-RC logic computes (built by :func:`build_ngrc_design`).

    Attributes
    ----------
    ngrc : FixedPointNGRC
        The controller, words and formats.
    adc : tuple of AdcMap
        Code-to-word map of each measured channel.
    dac : DacMap
        Output-word-to-code map (every output).
    program : tuple of NGRCStep
        The static schedule of the multiply-accumulate unit.
    """

    ngrc: FixedPointNGRC
    adc: tuple
    dac: DacMap
    program: tuple

    @property
    def m(self) -> int:
        """Measured outputs."""
        return self.ngrc.n_outputs

    @property
    def l(self) -> int:  # noqa: E743 - the paper's name for the number of inputs
        """Actuated inputs."""
        return self.ngrc.n_inputs

    @property
    def cycles_per_eval(self) -> int:
        """Clock cycles from ``start`` to ``done``: one per step, then the last step's
        remaining stages."""
        return len(self.program) + PIPELINE - 1

    @property
    def multiplies(self) -> int:
        """Products per evaluation (the steps that use the multiplier)."""
        return sum(s.kind in ("z", "mono", "law", "dac") for s in self.program)

    def elaboratable(self) -> Any:
        """The Amaranth module (needs the ``fpga`` extra).

        Returns
        -------
        NGRCTick
        """
        from toolkit.hardware.hdl._ngrc_rtl import NGRCTick

        return NGRCTick(self)


def build_ngrc_design(ngrc: FixedPointNGRC, hardware: HardwareModel | None = None) -> NGRCDesign:
    """The logic of ``ngrc`` on ``hardware``'s converters (default :class:`HardwareModel`'s).

    Parameters
    ----------
    ngrc : FixedPointNGRC
        The quantised controller (:meth:`FixedPointNGRC.from_controller`).
    hardware : HardwareModel, optional
        Its ADC (with the sensor gains) and DAC behind the V-to-I stage.

    Returns
    -------
    NGRCDesign

    Raises
    ------
    ConfigError
        For a controller that is not a :class:`FixedPointNGRC`, or words wider than the
        logic's 32 x 32-bit multiplier.
    """
    check(isinstance(ngrc, FixedPointNGRC),
          f"build_ngrc_design needs a FixedPointNGRC, got {type(ngrc).__name__}")
    check(ngrc.state_fmt.word_bits <= 32 and ngrc.weight_fmt.word_bits <= 32,
          f"build_ngrc_design: state_fmt {ngrc.state_fmt} and weight_fmt {ngrc.weight_fmt} must be "
          f"at most 32 bits (one 32 x 32 multiplier)")
    hw = HardwareModel(ngrc) if hardware is None else hardware
    gains = np.broadcast_to(np.asarray(hw.sensor_gain, float), (ngrc.n_outputs,))
    adc = tuple(AdcMap.from_board(hw.adc, float(g), ngrc.state_fmt) for g in gains)
    dac = DacMap.from_board(hw.dac, hw.v2i.gain, ngrc.out_fmt)
    return NGRCDesign(ngrc=ngrc, adc=adc, dac=dac, program=_program(ngrc))


def write_ngrc_hdl(design: NGRCDesign, directory: str | os.PathLike[str], *, name: str = "ngrc_eval") -> Path:
    """Write the NG-RC logic: ``NAME.v`` (Amaranth's Verilog back end), ``design.json`` (formats,
    program, cycles) and a ``README.md`` of its ports and timing.

    Parameters
    ----------
    design : NGRCDesign
    directory : path-like
        Created if missing.
    name : str, default "ngrc_eval"
        Top module and file name.

    Returns
    -------
    pathlib.Path
        The folder.
    """
    from toolkit._io import write_json
    from toolkit.hardware.hdl._ngrc_rtl import NGRCTick  # noqa: F401 - one-line error without amaranth

    from amaranth.back import verilog  # type: ignore[import-untyped]

    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    dut = design.elaboratable()
    (folder / f"{name}.v").write_text(verilog.convert(dut, name=name, ports=dut.ports()))
    ng = design.ngrc
    kinds = [s.kind for s in design.program]
    write_json(folder / "design.json", {
        "module": name, "m": design.m, "l": design.l, "k": ng.k, "s": ng.s, "constant": ng.constant,
        "monomials": [list(e) for e in ng.exponents], "state_fmt": str(ng.state_fmt),
        "weight_fmt": str(ng.weight_fmt), "out_fmt": str(ng.out_fmt), "u_max": ng.u_max,
        "cycles_per_eval": design.cycles_per_eval, "multiplies": design.multiplies,
        "program": {k: kinds.count(k) for k in ("z", "taps", "mono", "law", "dac", "nop")},
        "adc_affine": [a.is_affine for a in design.adc],
        "dac_map": {"K": design.dac.K, "C": design.dac.C, "S": design.dac.S,
                    "corrections": [list(c) for c in design.dac.corrections]}})
    sf, of = ng.state_fmt, ng.out_fmt
    (folder / "README.md").write_text(f"""# {name}: the NG-RC evaluation (generated by toolkit.hardware.hdl)

One multiply-accumulate unit runs a static program of {len(design.program)} steps
({', '.join(f"{kinds.count(k)} {k}" for k in ("z", "taps", "mono", "law", "dac", "nop"))}):
{design.multiplies} products per evaluation, {design.cycles_per_eval} clock cycles from `start` to `done`.
Bit for bit `toolkit.hardware.FixedPointNGRC.step_words` (tests/test_hdl_ngrc.py).

| port | width | meaning |
|---|---|---|
| `clk`, `rst` | 1 | clock, synchronous reset |
| `adc_code0..{design.m - 1}` | {design.adc[0].bits} | the held ADC codes (read during the evaluation) |
| `ref_word0..{2 * design.m - 1}` | {sf.word_bits} | `r(t + dt)` then `r(t)`, {sf} words |
| `start` | 1 | one cycle: evaluate (ignored while busy) |
| `done` | 1 | one cycle: `u_word` and `dac_code` hold the new command |
| `u_word0..{design.l - 1}` | {of.word_bits} | the command, {of} words{'' if ng.u_max is None else f', clipped to +-{ng.u_max}'} |
| `dac_code0..{design.l - 1}` | {design.dac.bits} | its DAC code (`clip(floor((u K + C) / 2^S))`, K = {design.dac.K}, C = {design.dac.C}, S = {design.dac.S}) |
| `overflows` | 32 | fixed-point overflow events since reset |
| `filled` | 1 | the tap ring holds its first sample (the first evaluation fills every tap) |

The board's timing (the controller period, one tick of solve time, the DAC's latency
line) is outside this module, as `toolkit.hardware.HardwareModel` keeps it.
""")
    return folder


@dataclass(frozen=True)
class NGRCTrace:
    """What the generated NG-RC logic produced, evaluation by evaluation.

    Attributes
    ----------
    u_words : ndarray of int64, shape (T, l)
    dac_codes : ndarray of int64, shape (T, l)
    overflows : ndarray of int64, shape (T,)
        The counter after each evaluation.
    cycles_per_eval : int
    wall_seconds : float
    """

    u_words: np.ndarray
    dac_codes: np.ndarray
    overflows: np.ndarray
    cycles_per_eval: int
    wall_seconds: float


class _Bench:
    """The NG-RC logic inside Amaranth's simulator."""

    def __init__(self, design: NGRCDesign, dut: Any, ctx: Any) -> None:
        self.design, self.dut, self.ctx = design, dut, ctx

    async def evaluate(self, adc_codes: Any, ref_words: Any) -> tuple[list[int], list[int], int]:
        ctx, dut = self.ctx, self.dut
        for port, c in zip(dut.adc_code, adc_codes):
            ctx.set(port, int(c))
        for port, r in zip(dut.ref_word, ref_words):
            ctx.set(port, int(r))
        ctx.set(dut.start, 1)
        await ctx.tick()
        ctx.set(dut.start, 0)
        for _ in range(self.design.cycles_per_eval + 2):
            if ctx.get(dut.done):
                break
            await ctx.tick()
        check(ctx.get(dut.done) == 1, "the NG-RC logic did not finish its evaluation")  # pragma: no cover
        out = ([ctx.get(p) for p in dut.u_word], [ctx.get(p) for p in dut.dac_code], ctx.get(dut.overflows))
        await ctx.tick()
        return out


def _run(design: NGRCDesign, loop: Any) -> float:
    from amaranth.sim import Simulator  # type: ignore[import-untyped]

    dut = design.elaboratable()
    sim = Simulator(dut)
    sim.add_clock(1e-8)

    async def testbench(ctx: Any) -> None:
        await loop(_Bench(design, dut, ctx))

    sim.add_testbench(testbench)
    tic = time.perf_counter()
    sim.run()
    return time.perf_counter() - tic


def simulate_ngrc_rtl(design: NGRCDesign, adc_codes: ArrayLike, ref_words: ArrayLike) -> NGRCTrace:
    """Simulate the NG-RC logic on given inputs, one evaluation per row (open loop).

    Parameters
    ----------
    design : NGRCDesign
    adc_codes : array_like of int, shape (T, m)
        The held ADC codes at each evaluation.
    ref_words : array_like of int, shape (T, 2m)
        ``r(t + dt)`` then ``r(t)`` as state-format words.

    Returns
    -------
    NGRCTrace

    Raises
    ------
    ConfigError
        For inputs of the wrong shape or range, or without the ``fpga`` extra.
    """
    from toolkit.hardware.hdl._ngrc_rtl import NGRCTick  # noqa: F401 - one-line error without amaranth

    codes, refs = np.asarray(adc_codes), np.asarray(ref_words)
    m, l = design.m, design.l
    check(codes.ndim == 2 and codes.shape[1] == m and refs.shape == (codes.shape[0], 2 * m),
          f"simulate_ngrc_rtl needs adc_codes of shape (T, {m}) and ref_words of shape (T, {2 * m}); "
          f"got {codes.shape} and {refs.shape}")
    top = (1 << design.adc[0].bits) - 1
    check(codes.size == 0 or (codes.min() >= 0 and codes.max() <= top), f"adc_codes must lie in 0..{top}")
    sf = design.ngrc.state_fmt
    check(refs.size == 0 or (refs.min() >= sf.min_word and refs.max() <= sf.max_word),
          f"ref_words must be words of {sf}")
    T = codes.shape[0]
    u = np.zeros((T, l), dtype=np.int64)
    dac = np.zeros((T, l), dtype=np.int64)
    over = np.zeros(T, dtype=np.int64)

    async def loop(bench: _Bench) -> None:
        for k in range(T):
            u[k], dac[k], over[k] = await bench.evaluate(codes[k], refs[k])

    wall = _run(design, loop)
    return NGRCTrace(u, dac, over, design.cycles_per_eval, wall)


@dataclass(frozen=True)
class NGRCCosimResult:
    """The closed loop with the NG-RC logic beside the emulator's own fixed-point loop.

    Attributes
    ----------
    adc_rtl, adc_emulator : ndarray of int64, shape (T, m)
        ADC codes held at each tick.
    dac_rtl, dac_emulator : ndarray of int64, shape (T, l)
        DAC codes driving the circuit during each tick.
    overflows_rtl, overflows_emulator : int
        Overflow events (the logic's counter plus the host's reference quantisation).
    evaluations : int
        Evaluations the logic made.
    ticks : int
    rtl_wall_seconds : float
    """

    adc_rtl: np.ndarray
    adc_emulator: np.ndarray
    dac_rtl: np.ndarray
    dac_emulator: np.ndarray
    overflows_rtl: int
    overflows_emulator: int
    evaluations: int
    ticks: int
    rtl_wall_seconds: float

    @property
    def identical(self) -> bool:
        """Whether every ADC and DAC code and the overflow counts agree."""
        return (np.array_equal(self.adc_rtl, self.adc_emulator)
                and np.array_equal(self.dac_rtl, self.dac_emulator)
                and self.overflows_rtl == self.overflows_emulator)


def cosimulate_ngrc(design: NGRCDesign, hardware: HardwareModel, plant: Plant,
                    reference: ArrayLike | Reference, *, ticks: int, x0: ArrayLike | None = None,
                    seed: int | np.random.SeedSequence | None = None) -> NGRCCosimResult:
    """Run the circuit with the NG-RC logic as its controller, and the emulator's loop beside it.

    The host keeps the board's timing as :class:`HardwareModel` does for a sampled
    controller (an evaluation every controller period once the last one is done, its
    command applied after the solve time, then the DAC's latency line); the logic
    computes every command and its DAC code. The circuit is integrated and sampled by the
    emulator itself (its compiled loop, the controller's command entering as an input
    current), from the same state and ADC noise as the emulator's own run.

    Parameters
    ----------
    design : NGRCDesign
        Built from ``hardware.controller``.
    hardware : HardwareModel
        The board with its :class:`~toolkit.hardware.FixedPointNGRC` (a fixed
        ``solve_time``, state words of at most 32 bits: the emulator's compiled path).
    plant : Plant
    reference : Reference or callable
    ticks : int
        Clock ticks, ``>= 1``.
    x0 : array_like, optional
        Initial plant state.
    seed : int or SeedSequence, optional
        The noise streams (both loops draw the same).

    Returns
    -------
    NGRCCosimResult
    """
    from toolkit.hardware import EmulatorState, compiled_ngrc, initial_emulator_state
    from toolkit.hardware.hdl._ngrc_rtl import NGRCTick  # noqa: F401 - one-line error without amaranth
    from toolkit.references import as_reference

    ctrl = hardware.controller
    check(ctrl is design.ngrc, "cosimulate_ngrc: the design was not built from this board's controller")
    check(compiled_ngrc(hardware), "cosimulate_ngrc needs the emulator's compiled NG-RC path "
                                   "(state words <= 32 bits, a fixed solve_time)")
    check(isinstance(ticks, (int, np.integer)) and ticks >= 1, f"ticks = {ticks!r} must be an integer >= 1")
    ticks = int(ticks)
    T = hardware.period
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    own = hardware.run(plant, reference, duration=ticks * T, x0=x0, seed=ss, record_every=1)
    check(own.status == "ok", f"the emulator's loop {own.status} within {ticks} ticks")
    gains = hardware.gains()
    adc_e = np.rint((own.y - np.asarray(hardware.adc.v_range[0]) / gains)
                    / (hardware.adc.lsb / gains)).astype(np.int64)
    dac_e = hardware.dac.to_code(hardware.v2i.voltage(own.v))
    ct, extra, lat = hardware.controller_ticks, hardware.solve_ticks, hardware.latency.ticks
    check(extra + lat >= 1, "cosimulate_ngrc: with no solve time and no latency the command of a tick "
                            "depends on that tick's own ADC sample; give solve_time or latency >= 1 tick")
    # the circuit and converters of the same board, the controller's command replaced by an
    # input current (an NG-RC whose law is zero) that enters at once (no latency line: the
    # host holds the board's)
    idle = FixedPointNGRC(G=np.zeros_like(ctrl.G), scale=ctrl.scale, u_max=ctrl.u_max,
                          exponents=ctrl.exponents, n_outputs=ctrl.n_outputs, k=ctrl.k, s=ctrl.s,
                          constant=ctrl.constant, state_fmt=ctrl.state_fmt, weight_fmt=ctrl.weight_fmt,
                          out_fmt=ctrl.out_fmt, dt=hardware.period)
    plant_hw = hardware.replace(controller=idle, solve_time=None, latency=Latency(0))
    state = initial_emulator_state(plant_hw, plant, x0=x0, seed=ss)
    ref = as_reference(reference, plant.n_outputs)
    sf = ctrl.state_fmt
    counter = OverflowCounter()
    l, m = design.l, design.m
    adc_r = np.zeros((ticks, m), dtype=np.int64)
    dac_r = np.zeros((ticks, l), dtype=np.int64)
    out: dict[str, Any] = {"evaluations": 0, "o": 0}
    gain, lo, lsb = hardware.v2i.gain, hardware.dac.v_range[0], hardware.dac.lsb
    zero = np.asarray(hardware.zero_code(), dtype=np.int64)

    async def loop(bench: _Bench) -> None:
        nonlocal state
        cmd, pend = zero.copy(), zero.copy()  # DAC codes of the held and the pending command
        busy = due = 0
        pending = False
        codes: list[np.ndarray] = []  # the code of the command held at each tick
        for k in range(ticks):
            if pending and due <= k:  # a solve finished: its command from this tick on
                cmd, pending = pend, False
            # the code on the DAC during tick k: the command of tick k - latency (with no
            # latency, tick k's own command, which then is a pending one: extra >= 1)
            applied = (cmd if lat == 0 else codes[k - lat]) if k >= lat else zero
            dac_r[k] = applied
            current = gain * (lo + applied * lsb)
            tr = plant_hw.run(plant, ref, duration=T, state=state,
                              explore=lambda t, c=current: np.tile(c, (np.size(t), 1)))  # type: ignore[misc]
            state = cast(EmulatorState, tr.final_state)
            adc_r[k] = state.y_code  # sampled at the start of tick k, before the circuit moved
            if k % ct == 0 and k >= busy:
                t = k * T
                r_w = sf.to_words(np.concatenate([np.asarray(ref(np.array([t + ctrl.dt])))[0],
                                                  np.asarray(ref(np.array([t])))[0]]), counter)
                _, code, out["o"] = await bench.evaluate(adc_r[k], r_w)
                out["evaluations"] += 1
                if extra == 0:
                    cmd = np.array(code, dtype=np.int64)
                else:
                    pend, due, pending, busy = np.array(code, dtype=np.int64), k + extra, True, k + extra
            codes.append(cmd.copy())

    wall = _run(design, loop)
    return NGRCCosimResult(adc_rtl=adc_r, adc_emulator=adc_e, dac_rtl=dac_r, dac_emulator=dac_e,
                           overflows_rtl=out["o"] + counter.count,
                           overflows_emulator=int(cast(EmulatorState, own.final_state).overflows),
                           evaluations=out["evaluations"], ticks=ticks, rtl_wall_seconds=wall)
