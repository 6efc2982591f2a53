"""The hardware room: fixed-point formats, tanh LUT, converters, latency, FPGA reservoir.

Everything here is a small immutable object, validated at construction, with explicit
state: the fixed-point deep ESN of the paper's circuit experiment (32-bit words, a 10-bit
tanh table, forward Euler at the 1 MHz clock), the ADC/DAC/V-to-I chain around it, and
exporters of the design to C and to ``$readmemh`` memory files.

>>> from toolkit.hardware import QFormat, TanhLUT, FixedPointESN
"""

from toolkit.hardware._converters import ADC, DAC, DACState, VoltageToCurrent
from toolkit.hardware._export import export_c_header, export_mem, read_hex, resource_estimate
from toolkit.hardware._fixed import OVERFLOW_MODES, ROUNDING_MODES, OverflowCounter, QFormat
from toolkit.hardware._fpga_esn import FixedPointESN, FixedPointState
from toolkit.hardware._latency import Latency, LatencyState
from toolkit.hardware._lut import TanhLUT

__all__ = [
    "ADC",
    "DAC",
    "DACState",
    "FixedPointESN",
    "FixedPointState",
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
    "read_hex",
    "resource_estimate",
]
