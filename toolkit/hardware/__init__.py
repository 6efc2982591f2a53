"""The hardware room: fixed-point formats, tanh LUT, converters, latency, FPGA reservoir.

Everything here is a small immutable object, validated at construction, with explicit
state: the fixed-point deep ESN of the paper's circuit experiment (32-bit words, a 10-bit
tanh table, forward Euler at the 1 MHz clock), the ADC/DAC/V-to-I chain around it, and
exporters of the design to C and to ``$readmemh`` memory files.

The loop: :class:`HardwareModel` wraps any controller of the shared protocol (LQR, NMPC
with its solve time as latency, delayed feedback, ...) in the board's sampling,
quantisation and latency; around a :class:`FixedPointController` it runs a compiled
kernel of the whole loop (circuit RK4 from the plant's CasADi model, ADC, integer ESN
tick, DAC, latency ring, V-to-I). :class:`HardwareDeepESN` trains the layers with the
fixed-point reservoirs in that loop, as on the board.

>>> from toolkit.hardware import QFormat, TanhLUT, FixedPointESN, HardwareModel
"""

from toolkit.hardware._converters import ADC, DAC, DACState, VoltageToCurrent
from toolkit.hardware._board import PAPER_BOARD, Board
from toolkit.hardware._export import export_c_header, export_mem, read_hex, resource_estimate
from toolkit.hardware._fixed import OVERFLOW_MODES, ROUNDING_MODES, OverflowCounter, QFormat
from toolkit.hardware._fpga_esn import FixedPointESN, FixedPointState
from toolkit.hardware._latency import Latency, LatencyState
from toolkit.hardware._lut import TanhLUT
from toolkit.hardware._model import FixedPointController, HardwareModel, HardwareState, ticks_of
from toolkit.hardware._emulate import (EmulatorState, compiled_ngrc, initial_emulator_state,
                                       kernel_for as emulator_kernel, kernel_parameters)
from toolkit.hardware._layered import HardwareDeepESN, HardwareLoop, weight_format
from toolkit.hardware._cli import add_parser, design_from_controller
from toolkit.hardware._fixed_ngrc import FixedPointNGRC, FixedPointNGRCState
from toolkit.hardware._export_ngrc import export_ngrc, ngrc_resource_estimate

__all__ = [
    "ADC",
    "Board",
    "PAPER_BOARD",
    "DAC",
    "DACState",
    "EmulatorState",
    "compiled_ngrc",
    "emulator_kernel",
    "kernel_parameters",
    "FixedPointController",
    "FixedPointESN",
    "FixedPointNGRC",
    "FixedPointNGRCState",
    "FixedPointState",
    "HardwareDeepESN",
    "HardwareLoop",
    "HardwareModel",
    "HardwareState",
    "Latency",
    "LatencyState",
    "OVERFLOW_MODES",
    "OverflowCounter",
    "QFormat",
    "ROUNDING_MODES",
    "TanhLUT",
    "VoltageToCurrent",
    "export_c_header",
    "export_mem",
    "export_ngrc",
    "initial_emulator_state",
    "ngrc_resource_estimate",
    "read_hex",
    "resource_estimate",
    "ticks_of",
    "weight_format",
    "add_parser",
    "design_from_controller",
]
