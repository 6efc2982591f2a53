"""``desn export``: the hardware room's command line.

``desn export PATH`` quantises a saved controller (``PATH.json`` + ``PATH.npz``, e.g. the
``controller`` that ``desn run circuit-fpga`` writes) into the FPGA's fixed-point design,
writes it as a C header and as ``.hex``/``.mem`` memory files, and prints the resource
estimate (multipliers, RAM bits for ``W_out``, LUT size). Every bad value ends as one
line on stderr and exit status 2 (the ``ConfigError`` convention of :mod:`toolkit.cli`).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from toolkit._errors import check
from toolkit._io import write_json

if TYPE_CHECKING:
    from toolkit.hardware._fpga_esn import FixedPointESN


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``export`` to the ``desn`` sub-commands (defaults: :data:`PAPER_BOARD`).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``parser.add_subparsers()`` returned.
    """
    from toolkit.hardware._board import PAPER_BOARD as B

    word, frac = B.state_bits
    exp = subparsers.add_parser(
        "export", help="export a trained controller's fixed-point weights (C header, .hex/.mem) "
                       "and print the FPGA resource estimate")
    exp.add_argument("controller", help="base path of a saved controller (PATH.json + PATH.npz)")
    exp.add_argument("--out", help="output directory (default results/export/EXPERIMENT/seedS for a "
                                     "controller desn run wrote, else results/export/STEM)")
    exp.add_argument("--word-bits", type=int, default=word, help=f"word length of every format ({word})")
    exp.add_argument("--frac-bits", type=int, default=frac,
                     help=f"fraction bits of the state format ({frac}: Q{word - frac - 1}.{frac})")
    exp.add_argument("--lut-bits", type=int, default=B.lut_bits, help=f"tanh table address bits ({B.lut_bits})")
    exp.add_argument("--lut-range", type=float, default=B.lut_range,
                     help=f"tanh table input half-width, a power of two ({B.lut_range:g})")
    exp.add_argument("--out-range", type=float, default=None,
                     help="range of the W_out/v format in the controller's output unit "
                          "(default: fitted so that v cannot saturate; 8e-3 gives the "
                          "circuit-fpga board's readout format, word for word)")
    exp.add_argument("--clock", type=float, default=B.clock, help=f"clock in Hz ({B.clock:g})")
    exp.add_argument("--prefix", default="desn", help="C symbol prefix (desn)")
    exp.add_argument("--json", action="store_true", help="print the estimate as JSON")
    exp.add_argument("--hdl", metavar="DIR", help="also write the tick as Verilog (Amaranth), its "
                                                  "memories and a README of ports and timing")
    exp.add_argument("--synth", action="store_true", help="also synthesise, place and route for an "
                     "ECP5 (yosys, nextpnr) and print the resource table; logs in OUT/synth")
    exp.add_argument("--schedule", default="shared-15x2", help="MAC schedule of --hdl/--synth: "
                     "parallel, per-neuron, shared-M, shared-MxR or shared-MxR-busB (B operand buses "
                     "per layer instead of the operand crossbar) (shared-15x2)")
    exp.add_argument("--part", default="45k", help="ECP5 device of --synth for nextpnr: 25k, 45k, "
                     "85k, um-45k, ... (45k: LFE5U-45F)")
    exp.add_argument("--package", default="CABGA381", help="ECP5 package of --synth (CABGA381)")
    exp.add_argument("--router", choices=("router2", "router1"), default="router2",
                     help="nextpnr's router for --synth (router2; the 2 x 30 bus design routed with router1)")
    exp.add_argument("--lanes", type=int, default=None, metavar="L",
                     help="an NG-RC's --hdl: multiply-accumulate lanes (1); a deep ESN's tick takes --schedule")
    exp.set_defaults(func=cmd_export)


def design_from_controller(path: str | os.PathLike[str], *, word_bits: int | None = None,
                           frac_bits: int | None = None, lut_bits: int | None = None,
                           lut_range: float | None = None, out_range: float | None = None,
                           clock: float | None = None) -> tuple[FixedPointESN, Any]:
    """The fixed-point design of a saved controller.

    Parameters
    ----------
    path : path-like
        Base name of ``PATH.json`` / ``PATH.npz`` (:func:`toolkit.rc.save_controller`).
    word_bits, frac_bits : int, optional
        State format ``QFormat(word_bits, frac_bits)``; the weight and readout formats
        take ``min(word_bits, 64 - word_bits)`` bits. Default: :data:`PAPER_BOARD`'s.
    lut_bits : int, optional
        Address bits of the tanh table (default: the board's).
    lut_range : float, optional
        Input half-width of the table (default: the board's).
    out_range : float, optional
        Range of the readout format (default fitted to the readout).
    clock : float, optional
        Clock in Hz (default: the board's).

    Returns
    -------
    (FixedPointESN, controller)
    """
    from toolkit.hardware import FixedPointESN, QFormat, TanhLUT
    from toolkit.hardware._board import PAPER_BOARD as B
    from toolkit.rc import load_controller

    if word_bits is None and frac_bits is None:
        word_bits, frac_bits = B.state_bits
    elif frac_bits is None:
        assert word_bits is not None
        frac_bits = word_bits - 8
    word_bits = B.word_bits if word_bits is None else word_bits
    lut_bits = B.lut_bits if lut_bits is None else lut_bits
    lut_range = B.lut_range if lut_range is None else lut_range
    clock = B.clock if clock is None else clock
    check(isinstance(clock, (int, float)) and clock > 0, f"--clock {clock!r}: must be a rate > 0 Hz")
    state_fmt = QFormat(word_bits, frac_bits)
    lut = TanhLUT(lut_bits, lut_range, fmt=state_fmt)
    out_fmt = None
    if out_range is not None:
        check(out_range > 0, f"--out-range {out_range!r}: must be > 0")
        out_fmt = QFormat.fitting(out_range, min(32, 64 - word_bits))
    ctrl: Any = load_controller(path)  # a reservoir controller with compiled_layers()
    check(hasattr(ctrl, "compiled_layers"),
          f"{path}: a {type(ctrl).__name__} has no reservoir layers; quantise an NG-RC with "
          f"FixedPointNGRC.from_controller (desn export handles both)")
    layers = ctrl.compiled_layers()
    esn = FixedPointESN.from_layers(list(layers), state_fmt=state_fmt, out_fmt=out_fmt, lut=lut,
                                    dt_clk=1.0 / clock)
    return esn, ctrl


def _print_estimate(esn: FixedPointESN, est: dict[str, Any]) -> None:
    print(f"design: {esn.n_layers} layer(s) of {', '.join(map(str, esn.sizes))} nodes, "
          f"m = {esn.n_outputs}, l = {esn.n_inputs}; state {esn.state_fmt}, weights "
          f"{esn.weight_fmt}, readout {esn.out_fmt}; tanh LUT {esn.lut.address_bits} bits")
    rows = [
        ("multipliers (fully parallel tick)", est["multipliers_parallel"]),
        ("  of which readout W_out u", esn.n_inputs * sum(esn.sizes)),
        ("18x18 DSP blocks (parallel)", est["dsp18_parallel"]),
        ("multipliers (one MAC per neuron)", est["multipliers_row_mac"]),
        ("  cycles per tick / fabric clock", f"{est['cycles_per_tick_row_mac']} / "
                                             f"{est['fabric_clock_hz_row_mac'] / 1e6:.1f} MHz"),
        ("RAM bits for W_out", est["W_out_ram_bits"]),
        ("LUT size (entries x bits = bits)", f"{esn.lut.size} x {esn.lut.fmt.word_bits} = "
                                             f"{est['lut_bits']}"),
        ("hard-coded weight bits", est["hardcoded_weight_bits"]),
        ("state register bits", est["state_register_bits"]),
        ("accumulator bits (reservoir / readout)", f"{est['accumulator_bits']} / "
                                                   f"{est['output_accumulator_bits']}"),
    ]
    for name, value in rows:
        print(f"  {name:42s} {value}")


def _export_name(base: Path) -> Path:
    """``results/run/EXP/seedS/controller`` -> ``EXP/seedS`` (as ``desn run`` lays it out); else the stem."""
    if base.name == "controller" and base.parent.name and base.parent.parent.name:
        return Path(base.parent.parent.name) / base.parent.name
    return Path(base.name)


def cmd_export(args: argparse.Namespace) -> int:
    import time

    from toolkit._io import check_out, write_metadata
    from toolkit.hardware import export_c_header, export_mem, resource_estimate

    from toolkit.rc import NGRCController, load_controller

    tic = time.perf_counter()
    base = Path(args.controller)
    out = check_out(args.out or Path("results") / "export" / _export_name(base))
    ctrl = load_controller(base)
    if isinstance(ctrl, NGRCController):
        _export_ngrc_cmd(ctrl, args, out)
        write_metadata(out, wall_seconds=time.perf_counter() - tic, controller=str(base))
        return 0
    check(args.lanes is None, f"--lanes {args.lanes}: lanes are an NG-RC's; a deep ESN's tick takes "
                              f"--schedule (e.g. shared-15x2)")
    if args.hdl or args.synth:  # the HDL options checked before any work
        from toolkit.hardware.hdl import Ecp5Part, MacSchedule

        MacSchedule.parse(args.schedule)
        Ecp5Part(args.part, args.package)
    esn, _ = design_from_controller(args.controller, word_bits=args.word_bits,
                                    frac_bits=args.frac_bits, lut_bits=args.lut_bits,
                                    lut_range=args.lut_range, out_range=args.out_range,
                                    clock=args.clock)
    header = export_c_header(esn, out / f"{args.prefix}.h", prefix=args.prefix)
    mem = export_mem(esn, out / "mem")
    est = resource_estimate(esn)
    write_json(out / "resources.json", est)
    if args.json:
        print(json.dumps(est, indent=2))
    else:
        _print_estimate(esn, est)
        print(f"wrote {header}, {len(mem) - 1} arrays as .hex/.mem in {out / 'mem'}, "
              f"{out / 'resources.json'}")
    if args.hdl or args.synth:
        from toolkit.hardware.hdl import cli_export

        cli_export(esn, args, out)
    write_metadata(out, wall_seconds=time.perf_counter() - tic, controller=str(base))
    return 0


def _export_ngrc_cmd(ctrl: Any, args: argparse.Namespace, out: Path) -> None:
    """``desn export`` of an NG-RC: C header and memories, the estimate, ``--hdl`` Verilog."""
    from toolkit.hardware import FixedPointNGRC, QFormat, export_ngrc, ngrc_resource_estimate
    from toolkit.hardware._board import PAPER_BOARD as B

    if args.lanes is not None:
        from toolkit.hardware.hdl import MAX_NGRC_LANES

        check(1 <= args.lanes <= MAX_NGRC_LANES, f"--lanes {args.lanes}: must be 1..{MAX_NGRC_LANES}")
    if args.hdl or args.synth:  # the HDL options checked before any work
        from toolkit.hardware.hdl import Ecp5Part

        part = Ecp5Part(args.part, args.package)
    frac = args.word_bits - 8 if args.frac_bits is None else args.frac_bits
    check(isinstance(args.clock, (int, float)) and args.clock > 0, f"--clock {args.clock!r}: must be a rate > 0 Hz")
    fx = FixedPointNGRC.from_controller(ctrl, state_fmt=QFormat(args.word_bits, frac))
    prefix = "ngrc" if args.prefix == "desn" else args.prefix
    files = export_ngrc(fx, out, prefix=prefix)
    est = ngrc_resource_estimate(fx)
    write_json(out / "resources.json", est)
    if args.json:
        print(json.dumps(est, indent=2))
    else:
        print(f"design: NG-RC, m = {fx.n_outputs}, l = {fx.n_inputs}, k = {fx.k} taps spaced {fx.s}, "
              f"{len(fx.exponents)} monomials; state {fx.state_fmt}, weights {fx.weight_fmt}, "
              f"output {fx.out_fmt}")
        for key, value in est.items():
            print(f"  {key:42s} {value}")
        print(f"wrote {files['header']}, {files['manifest']}, {out / 'resources.json'}")
    if args.hdl or args.synth:
        from toolkit.hardware.hdl import build_ngrc_design, synthesize, write_ngrc_hdl

        hw = B.replace(clock=args.clock, sample_rate=args.clock).hardware_model(fx)
        design = build_ngrc_design(fx, hw, lanes=1 if args.lanes is None else args.lanes)
        if args.hdl:
            folder = write_ngrc_hdl(design, args.hdl)
            print(f"wrote the NG-RC logic to {folder} ({design.cycles_per_eval} cycles per evaluation, "
                  f"{design.multiplies} products on {design.lanes} multiplier(s))")
        if args.synth:
            report = synthesize(design, part, out=out / "synth", router=args.router)
            write_json(out / "synthesis.json", report.as_dict())
            print(f"synthesis, place and route ({out / 'synth'}):")
            print(report.table())

