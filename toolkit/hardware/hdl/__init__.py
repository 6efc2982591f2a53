"""Synthesizable logic of the fixed-point deep ESN and NG-RC (Amaranth), RTL simulation, synthesis.

The fixed-point tick of :class:`~toolkit.hardware.FixedPointESN` (formats, rounding and
saturation modes, tanh table as a ROM, forward Euler at the clock, readout, board
latency) becomes logic with ADC codes in and DAC codes out; the products share
multipliers as a :class:`MacSchedule` says. The logic is simulated cycle by cycle with
Amaranth's simulator against the Python fixed point and inside the emulated board's
closed loop, and synthesised, placed and routed for a Lattice ECP5 with Yosys and
nextpnr. The NG-RC's evaluation (:class:`~toolkit.hardware.FixedPointNGRC`) becomes one
multiply-accumulate unit running a static program (:func:`build_ngrc_design`), simulated
the same ways. Amaranth and the tools are the optional extra ``pip install ".[fpga]"``; the
pure-Python parts (designs, schedules, converter maps) work without them.

>>> from toolkit.hardware.hdl import MacSchedule, build_design
"""

from toolkit.hardware.hdl._design import Design, build_design
from toolkit.hardware.hdl._export import (DEFAULT_SCHEDULE, HdlExport, cli_export, design_from_mem,
                                          export_hdl, export_synth)
from toolkit.hardware.hdl._maps import AdcMap, DacMap
from toolkit.hardware.hdl._ngrc import MAX_LANES as MAX_NGRC_LANES
from toolkit.hardware.hdl._ngrc import (NGRCCosimResult, NGRCDesign, NGRCStep, NGRCTrace,
                                       build_ngrc_design, cosimulate_ngrc, simulate_ngrc_rtl,
                                       write_ngrc_hdl)
from toolkit.hardware.hdl._schedule import MacSchedule
from toolkit.hardware.hdl._sim import (AmaranthSimulator, CosimResult, CxxrtlSimulator, RtlTrace,
                                       cosimulate, simulate_rtl)
from toolkit.hardware.hdl._synth import (DEFAULT_PART, Ecp5Part, SynthesisReport, routed_report,
                                         synthesize, verilog_text, write_verilog)

__all__ = [
    "AdcMap",
    "AmaranthSimulator",
    "CosimResult",
    "CxxrtlSimulator",
    "DEFAULT_PART",
    "DEFAULT_SCHEDULE",
    "DacMap",
    "Design",
    "Ecp5Part",
    "HdlExport",
    "MacSchedule",
    "MAX_NGRC_LANES",
    "NGRCCosimResult",
    "NGRCDesign",
    "NGRCStep",
    "NGRCTrace",
    "RtlTrace",
    "SynthesisReport",
    "build_design",
    "build_ngrc_design",
    "cli_export",
    "cosimulate",
    "cosimulate_ngrc",
    "design_from_mem",
    "export_hdl",
    "export_synth",
    "routed_report",
    "simulate_ngrc_rtl",
    "simulate_rtl",
    "synthesize",
    "verilog_text",
    "write_ngrc_hdl",
    "write_verilog",
]
