"""The NG-RC evaluation as logic: multiply-accumulate lanes, a static program, bit for bit.

:class:`~toolkit.hardware.FixedPointNGRC` evaluates (its module docstring)::

    z    = fit(round(sigma * [y_n, r_{n+1}, r_n] >> fw))      3m products
    lin  = taps of z_y: [z_y(n), z_y(n - s), ..., z_y(n - (k-1) s)]
    mono = fit(round(prefix * lin_j >> fs))                    one product per monomial
    u    = clip(fit(round(G [1, lin, mono, z_r] >> shift)), -u_max, u_max)

:class:`NGRCDesign` turns that into a *program* of steps for ``lanes``
multiply-accumulate units: ``z`` (``3m`` products with ``sigma``), ``taps`` (the ring of
measurement words shifts, or fills on the first evaluation), ``mono`` (one product per
monomial, in degree order), ``law`` (``l x (n_features + 2m)`` products, column ``j`` on
lane ``j % lanes``, summed exactly into that lane's accumulator), ``sum`` (the lanes'
accumulators added, rounded, fitted and clipped into the output word) and ``dac`` (the
output word times the DAC map's ``K``, :class:`~toolkit.hardware.hdl.DacMap`).

Each lane is a three-stage pipeline: stage 1 registers a step's two operands (a
multiplexer over the words, selected by the cycle), stage 2 the exact product, stage 3
writes the step's destination. The program issues up to ``lanes`` steps per cycle in
order, each in the first cycle where its operands are written (a result of cycle ``b`` is
an operand from cycle ``b + 3`` on) and a lane is free; a cycle with nothing to issue is a
bubble. An evaluation takes ``len(program) + 2`` clock cycles from ``start`` to ``done``.

Ports of the generated module (:mod:`toolkit.hardware.hdl._ngrc_rtl`): ``adc_code[m]``
(held ADC codes), ``ref_word[2m]`` (``r(t + dt)`` then ``r(t)``, state-format words),
``start``; ``done`` (one cycle), ``u_word[l]`` (output words), ``dac_code[l]``,
``overflows`` (events since reset), ``filled`` (the tap ring has its first sample).
The ADC codes become words through :class:`~toolkit.hardware.hdl.AdcMap`, proved equal
to the emulator's float conversion at every code.
"""

from __future__ import annotations

import os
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
    kind : {"z", "taps", "mono", "law", "sum", "dac"}
    index : int
        ``z``: input word (``< m``: measurement, then references); ``mono``: monomial;
        ``law``: feature column; ``sum``, ``dac``: output.
    row : int
        ``law``: the output row of ``G``.
    first : bool
        ``law``: the lane's first product of the row's sum (its accumulator restarts).
    lane : int
        The multiply-accumulate unit that runs it.
    """

    kind: str
    index: int = 0
    row: int = 0
    first: bool = False
    lane: int = 0


#: stages of each multiply-accumulate unit (operands, product, destination)
PIPELINE = 3
#: the most multiply-accumulate units a design may have
MAX_LANES = 16
#: steps that use their lane's multiplier (the others ride in a lane's last stage)
MULTIPLY = ("z", "mono", "law", "dac")


def _program(ngrc: FixedPointNGRC, lanes: int) -> tuple[tuple[NGRCStep, ...], ...]:
    """The static program: bundles of at most ``lanes`` steps issued in one cycle, in
    program order, each step in the first bundle where its operands are written and a
    lane is free (an empty bundle is a bubble).

    A result written in the last stage of bundle ``b`` is read by a later step's first
    stage from bundle ``b + PIPELINE`` on, and by the last stage of ``taps`` and ``sum``
    from ``b + 1`` on. Law column ``j`` runs on lane ``j % lanes`` into that lane's
    accumulator; ``sum`` adds the lanes' accumulators, rounds and fits the output.
    """
    m, l = ngrc.n_outputs, ngrc.n_inputs
    d = ngrc.k * m
    c0 = int(ngrc.constant)
    n_feat = ngrc.n_features
    cols = n_feat + 2 * m
    wanted: list[tuple[NGRCStep, set, set, int | None]] = []  # (step, reads, writes, fixed lane)
    for j in range(3 * m):
        wanted.append((NGRCStep("z", j), set(), {("z", j)}, None))
    wanted.append((NGRCStep("taps"), {("z", j) for j in range(m)}, {"taps"}, None))
    for j, (pre, _) in enumerate(ngrc.prefixes):
        wanted.append((NGRCStep("mono", j), {"taps"} | ({("mono", pre)} if pre >= 0 else set()),
                       {("mono", j)}, None))
    for i in range(l):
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
            lane = j % lanes
            wanted.append((NGRCStep("law", j, i, j < lanes, lane), reads, {("acc", lane, i)}, lane))
        wanted.append((NGRCStep("sum", i), {("acc", k, i) for k in range(min(lanes, cols))}, {("u", i)}, None))
        wanted.append((NGRCStep("dac", i), {("u", i)}, {("code", i)}, None))  # u x K on a multiplier
    bundles: list[list[NGRCStep]] = []
    written_at: dict[Any, int] = {}  # register -> the bundle that writes it
    last = 0  # in-order issue: no step before the previous one's bundle
    for step, reads, writes, fixed in wanted:
        gap = 1 if step.kind in ("taps", "sum") else PIPELINE
        b = max([last] + [written_at[r] + gap for r in reads if r in written_at])
        while True:
            while len(bundles) <= b:
                bundles.append([])
            used = {s.lane for s in bundles[b]}
            free = [k for k in range(lanes) if k not in used and (fixed is None or k == fixed)]
            if free:
                break
            b += 1
        placed = NGRCStep(step.kind, step.index, step.row, step.first, free[0])
        bundles[b].append(placed)
        for w in writes:
            written_at[w] = b
        last = b
    return tuple(tuple(bd) for bd in bundles)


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
    program : tuple of tuple of NGRCStep
        The static schedule: one bundle of steps per cycle, one step per lane.
    lanes : int
        Multiply-accumulate units.
    clock : float
        The board's control rate in Hz (what :func:`~toolkit.hardware.hdl.synthesize`
        compares the evaluation rate with).
    """

    ngrc: FixedPointNGRC
    adc: tuple
    dac: DacMap
    program: tuple
    lanes: int = 1
    clock: float = 1e6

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
        """Clock cycles from ``start`` to ``done``: one per bundle, then the last bundle's
        remaining stages."""
        return len(self.program) + PIPELINE - 1

    @property
    def steps(self) -> tuple:
        """Every step, in issue order."""
        return tuple(s for bundle in self.program for s in bundle)

    @property
    def multiplies(self) -> int:
        """Products per evaluation (the steps that use a multiplier)."""
        return sum(s.kind in MULTIPLY for s in self.steps)

    @property
    def cycles_per_tick(self) -> int:
        """``cycles_per_eval``: one evaluation per control tick (the name
        :func:`~toolkit.hardware.hdl.synthesize` reads)."""
        return self.cycles_per_eval

    @property
    def schedule(self) -> Any:
        """The label :func:`~toolkit.hardware.hdl.synthesize` reports (``ngrc-lanes-L``)."""
        from types import SimpleNamespace

        return SimpleNamespace(label=f"ngrc-lanes-{self.lanes}")

    def summary(self) -> dict:
        """Sizes and timing as plain numbers (for reports and JSON)."""
        ng = self.ngrc
        kinds = [s.kind for s in self.steps]
        return {"controller": "ngrc", "m": self.m, "l": self.l, "k": ng.k, "s": ng.s,
                "monomials": len(ng.exponents), "features": ng.n_features, "lanes": self.lanes,
                "program": {k: kinds.count(k) for k in ("z", "taps", "mono", "law", "sum", "dac")},
                "cycles_per_tick": self.cycles_per_eval, "multiplies": self.multiplies,
                "state_format": str(ng.state_fmt), "weight_format": str(ng.weight_fmt),
                "out_format": str(ng.out_fmt), "adc_affine": all(a.is_affine for a in self.adc),
                "dac_corrections": len(self.dac.corrections)}

    def elaboratable(self, trace: bool = False) -> Any:
        """The Amaranth module (needs the ``fpga`` extra).

        Parameters
        ----------
        trace : bool, default False
            Unused (the NG-RC's registers are all visible to the simulator).

        Returns
        -------
        NGRCTick
        """
        from toolkit.hardware.hdl._ngrc_rtl import NGRCTick

        return NGRCTick(self)


def build_ngrc_design(ngrc: FixedPointNGRC, hardware: HardwareModel | None = None, *,
                      lanes: int = 1) -> NGRCDesign:
    """The logic of ``ngrc`` on ``hardware``'s converters (default :class:`HardwareModel`'s).

    Parameters
    ----------
    ngrc : FixedPointNGRC
        The quantised controller (:meth:`FixedPointNGRC.from_controller`).
    hardware : HardwareModel, optional
        Its ADC (with the sensor gains) and DAC behind the V-to-I stage.
    lanes : int, default 1
        Multiply-accumulate units (1..:data:`MAX_LANES`): the program issues up to this
        many steps per cycle.

    Returns
    -------
    NGRCDesign

    Raises
    ------
    ConfigError
        For a controller that is not a :class:`FixedPointNGRC`, words wider than the
        lanes' 32 x 32-bit multipliers, or a lane count outside 1..:data:`MAX_LANES`.
    """
    check(isinstance(ngrc, FixedPointNGRC),
          f"build_ngrc_design needs a FixedPointNGRC, got {type(ngrc).__name__}")
    check(isinstance(lanes, int) and not isinstance(lanes, bool) and 1 <= lanes <= MAX_LANES,
          f"lanes = {lanes!r}: the number of multiply-accumulate units must be an integer 1..{MAX_LANES}")
    check(ngrc.state_fmt.word_bits <= 32 and ngrc.weight_fmt.word_bits <= 32,
          f"build_ngrc_design: state_fmt {ngrc.state_fmt} and weight_fmt {ngrc.weight_fmt} must be "
          f"at most 32 bits (the lanes multiply 32 x 32 bits)")
    hw = HardwareModel(ngrc) if hardware is None else hardware
    gains = np.broadcast_to(np.asarray(hw.sensor_gain, float), (ngrc.n_outputs,))
    adc = tuple(AdcMap.from_board(hw.adc, float(g), ngrc.state_fmt) for g in gains)
    dac = DacMap.from_board(hw.dac, hw.v2i.gain, ngrc.out_fmt)
    return NGRCDesign(ngrc=ngrc, adc=adc, dac=dac, program=_program(ngrc, lanes), lanes=lanes,
                      clock=float(hw.clock))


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
    kinds = [s.kind for s in design.steps]
    write_json(folder / "design.json", {
        "module": name, "m": design.m, "l": design.l, "k": ng.k, "s": ng.s, "constant": ng.constant,
        "monomials": [list(e) for e in ng.exponents], "state_fmt": str(ng.state_fmt),
        "weight_fmt": str(ng.weight_fmt), "out_fmt": str(ng.out_fmt), "u_max": ng.u_max,
        "cycles_per_eval": design.cycles_per_eval, "multiplies": design.multiplies,
        "lanes": design.lanes, "bundles": len(design.program),
        "program": {k: kinds.count(k) for k in ("z", "taps", "mono", "law", "sum", "dac")},
        "adc_affine": [a.is_affine for a in design.adc],
        "dac_map": {"K": design.dac.K, "C": design.dac.C, "S": design.dac.S,
                    "corrections": [list(c) for c in design.dac.corrections]}})
    sf, of = ng.state_fmt, ng.out_fmt
    (folder / "README.md").write_text(f"""# {name}: the NG-RC evaluation (generated by toolkit.hardware.hdl)

{design.lanes} multiply-accumulate unit(s) run a static program of {len(kinds)} steps
({', '.join(f"{kinds.count(k)} {k}" for k in ("z", "taps", "mono", "law", "sum", "dac"))}) in
{len(design.program)} bundles: {design.multiplies} products per evaluation, {design.cycles_per_eval} clock
cycles from `start` to `done`.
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
    from toolkit.hardware.hdl._sim import AmaranthSimulator

    return AmaranthSimulator().run(design, loop, bench=_Bench)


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
