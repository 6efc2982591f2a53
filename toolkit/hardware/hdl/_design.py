"""The generated design as data: :func:`build_design` -> :class:`Design`.

A :class:`Design` holds everything the logic is generated from -- the words of a
:class:`~toolkit.hardware.FixedPointESN`, the board's converter maps and latency, the
static MAC schedule -- and nothing of Amaranth, so it can be inspected, reported and
tested without the optional toolchain. :meth:`Design.elaboratable` builds the Amaranth
module (:mod:`toolkit.hardware.hdl._rtl`).

Timing of one control tick (``start`` pulse at cycle 0, the next one at
``cycles_per_tick`` or later)::

    cycle 0   latch adc_code / ref_word, commit u <- u(k) (written by the last tick),
              shift the DAC line: dac_code <- code(v(k - latency))
    1 ..      lanes: W u + W_in z + (b << fs) -> round/fit -> tanh ROM -> Euler -> u(k+1)
              readout (in parallel, from u(k)): v(k) = fit(round(W_out u(k) >> fs)) -> code

so the port ``dac_code`` during tick ``k`` is the emulator's DAC code of tick ``k``
(``v(k - latency)``, one tick of it being the computation itself), which is why the
board's ``latency`` must be at least one tick.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from toolkit._errors import check
from toolkit.hardware import ADC, DAC, FixedPointController, FixedPointESN, HardwareModel, QFormat
from toolkit.hardware.hdl._maps import AdcMap, DacMap
from toolkit.hardware.hdl._schedule import (BusProgram, MacSchedule, bus_programs, cycles_per_tick,
                                            lane_programs, layer_rows, readout_chunks,
                                            ring_taps)

if TYPE_CHECKING:
    from toolkit.hardware.hdl._rtl import DesnTick


@dataclass(frozen=True, eq=False)
class Design:
    """A fixed-point dESN tick ready to be generated as logic.

    Attributes
    ----------
    esn : FixedPointESN
        The words (formats, rounding, saturation, tanh table).
    schedule : MacSchedule
        As requested.
    lanes, width, readout : int
        The resolved schedule (:meth:`MacSchedule.resolve`).
    rows : list of list of int
        Neurons of each lane.
    programs : list of list of Slot
        Each lane's microcode.
    chunks : list of range
        Readout columns of each readout MAC (per output).
    adc : tuple of AdcMap
        One per measured channel.
    dac : DacMap
        Output word to DAC code (all outputs share the DAC).
    latency : int
        Board latency in ticks (``>= 1``; the tick itself is one).
    cycles_per_tick : int
        Clock cycles from one ``start`` to the earliest next.
    clock : float
        The board's control-tick rate in Hz (the paper's 1 MHz).
    bus : BusProgram or None
        The operand rings, their buses' words and the readout's steps (a bus schedule
        only; ``None``: the lanes and the readout mux their operands from the state
        registers).
    """

    esn: FixedPointESN
    schedule: MacSchedule
    lanes: int
    width: int
    readout: int
    rows: list
    programs: list
    chunks: list
    adc: tuple
    dac: DacMap
    latency: int
    cycles_per_tick: int
    clock: float
    bus: BusProgram | None = None

    # ------------------------------------------------------------------ derived sizes
    @property
    def n_total(self) -> int:
        """``sum(N)``."""
        return sum(self.esn.sizes)

    @property
    def m(self) -> int:
        """Measured channels (length of ``y`` and ``r``)."""
        return self.esn.n_outputs

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol
        """Outputs ``v``."""
        return self.esn.n_inputs

    @property
    def multipliers(self) -> int:
        """Multipliers of the datapath: ``lanes * width`` plus ``l * readout`` plus the DAC map's."""
        return self.lanes * self.width + self.l * len(self.chunks) + self.l

    def rows_terms(self) -> list:
        """Per neuron, its nonzero ``(operand, weight word)`` products (operands
        ``[u (sum N), y (m), r (m)]``)."""
        return _rows_terms(self.esn)

    def elaboratable(self, *, trace: bool = False) -> DesnTick:
        """The Amaranth module of this design.

        Parameters
        ----------
        trace : bool, default False
            Add per-neuron registers of the last tanh-ROM address (for the bit-exact
            simulation; left out of synthesis).

        Returns
        -------
        amaranth.hdl.Elaboratable
            ``DesnTick``; its ``ports()`` lists the top-level ports.

        Raises
        ------
        ConfigError
            When Amaranth is not installed (one line naming ``pip install ".[fpga]"``).
        """
        from toolkit.hardware.hdl._rtl import DesnTick

        return DesnTick(self, trace=trace)

    def summary(self) -> dict:
        """Sizes and timing as plain numbers (for reports and JSON)."""
        return {"sizes": list(self.esn.sizes), "m": self.m, "l": self.l,
                "schedule": self.schedule.label, "lanes": self.lanes, "width": self.width,
                "operand_buses": self.schedule.buses,
                "readout_macs_per_output": len(self.chunks), "multipliers": self.multipliers,
                "cycles_per_tick": self.cycles_per_tick, "latency_ticks": self.latency,
                "state_format": str(self.esn.state_fmt), "weight_format": str(self.esn.weight_fmt),
                "out_format": str(self.esn.out_fmt), "word_bits": self.esn.state_fmt.word_bits,
                "rounding": self.esn.state_fmt.rounding, "overflow": self.esn.state_fmt.overflow,
                "lut_address_bits": self.esn.lut.address_bits,
                "adc_affine": all(a.is_affine for a in self.adc),
                "dac_corrections": len(self.dac.corrections)}


def _rows_terms(esn: FixedPointESN) -> list:
    n_total = sum(esn.sizes)
    out, start = [], 0
    for W, W_in in zip(esn.W, esn.W_in):
        n = W.shape[0]
        for i in range(n):
            terms = [(start + int(c), int(W[i, c])) for c in np.flatnonzero(W[i])]
            terms += [(n_total + int(c), int(W_in[i, c])) for c in np.flatnonzero(W_in[i])]
            out.append(terms)
        start += n
    return out


@functools.lru_cache(maxsize=64)
def _dac_map(dac: DAC, gain: float, out_fmt: QFormat) -> DacMap:
    return DacMap.from_board(dac, gain, out_fmt)


@functools.lru_cache(maxsize=64)
def _adc_map(adc: ADC, gain: float, state_fmt: QFormat) -> AdcMap:
    return AdcMap.from_board(adc, gain, state_fmt)


def build_design(controller: FixedPointESN | FixedPointController, hardware: HardwareModel,
                 schedule: MacSchedule | None = None) -> Design:
    """The logic design of a fixed-point dESN on a board.

    Parameters
    ----------
    controller : FixedPointESN or FixedPointController
        The words to put in logic (e.g. read back from exported ``.mem`` files,
        :func:`toolkit.hardware.hdl.design_from_mem`).
    hardware : HardwareModel
        The board: ADC (codes in), DAC and V-to-I stage (codes out), sensor gains,
        latency (``>= 1`` tick) and clock; its own controller is ignored.
    schedule : MacSchedule, optional
        How the products share multipliers (default :meth:`MacSchedule.per_neuron`).

    Returns
    -------
    Design

    Raises
    ------
    ConfigError
        For a latency of zero ticks, a clock that differs from the design's, or a
        non-positive V-to-I gain; one line naming the value.
    """
    esn = controller.esn if isinstance(controller, FixedPointController) else controller
    check(isinstance(esn, FixedPointESN),
          f"build_design needs a FixedPointESN or FixedPointController, got {type(controller).__name__}")
    check(isinstance(hardware, HardwareModel),
          f"build_design hardware = {type(hardware).__name__} must be a HardwareModel")
    schedule = MacSchedule.per_neuron() if schedule is None else schedule
    check(isinstance(schedule, MacSchedule), f"build_design schedule = {schedule!r} must be a MacSchedule")
    check(hardware.latency.ticks >= 1,
          f"latency = {hardware.latency.ticks} ticks: the generated tick computes v during one tick, "
          f"so the board latency must be >= 1")
    check(abs(esn.dt_clk * hardware.clock - 1.0) <= 1e-9,
          f"the design's dt_clk = {esn.dt_clk:g} s differs from the board clock {hardware.clock:g} Hz")
    terms = _rows_terms(esn)
    max_row = max((len(t) for t in terms), default=1)
    lanes, width, readout = schedule.resolve(sum(esn.sizes), max_row)
    chunks = readout_chunks(sum(esn.sizes), readout)
    bus = None
    if schedule.buses is None:
        rows, programs = lane_programs(terms, lanes, width)
    else:
        n_total = sum(esn.sizes)
        io = list(range(n_total, n_total + 2 * esn.n_outputs))  # y, r
        starts = np.cumsum([0] + list(esn.sizes))
        rings = [list(range(int(a), int(b))) for a, b in zip(starts[:-1], starts[1:])] + [io]
        B = schedule.buses
        taps = ring_taps(rings, [B] * len(esn.sizes) + [-(-B // 2)])
        bus = bus_programs(terms, layer_rows(esn.sizes, lanes), chunks, rings, taps)
        rows, programs = bus.rows, bus.programs
    gains = np.broadcast_to(np.asarray(hardware.sensor_gain, float), (esn.n_outputs,))
    adc = tuple(_adc_map(hardware.adc, float(g), esn.state_fmt) for g in gains)
    dac = _dac_map(hardware.dac, float(hardware.v2i.gain), esn.out_fmt)
    return Design(esn=esn, schedule=schedule, lanes=lanes, width=width, readout=readout, rows=rows,
                  programs=programs, chunks=chunks, adc=adc, dac=dac, latency=hardware.latency.ticks,
                  cycles_per_tick=cycles_per_tick(programs, chunks, None if bus is None else bus.readout_length),
                  clock=hardware.clock, bus=bus)
