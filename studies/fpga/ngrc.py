"""The circuit's NG-RC on an ECP5: synthesis, place and route, the evaluation rate per lane count.

Run: ``python studies/fpga/ngrc.py --lanes 1 2 3 [--device 85k --package CABGA756]``
(needs ``pip install ".[fpga]"``; Yosys about a minute, nextpnr one to seven minutes per
design on this machine). For each lane count it trains ``CIRCUIT_NGRC`` on the noisy circuit
holding its positive USS (4096 us of exploration, seed 0), quantises it to the paper's
board (``FixedPointNGRC.from_controller``, Q7.24), writes the logic with
``toolkit.hardware.hdl.write_ngrc_hdl`` (the same files as ``desn export NGRC --hdl DIR
--lanes L``), runs ``yosys -p "synth_ecp5"`` and ``nextpnr-ecp5`` (router2, target 65 MHz)
and writes ``results/ngrc/L{lanes}-{device}-{package}.json``: cells, routed Fmax, cycles
per evaluation and the evaluation rate. The README's NG-RC section holds the table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

HERE = Path(__file__).resolve().parent


def _tool(name: str) -> list:
    exe = shutil.which(f"yowasp-{name}")
    if exe is None:
        raise SystemExit(f'ngrc.py: yowasp-{name} not found: pip install ".[fpga]"')
    return [exe]


def controller():
    """The quantised circuit NG-RC of the study."""
    import toolkit.experiments as circuit
    from toolkit.hardware import FixedPointNGRC
    from toolkit.rc import CIRCUIT_NGRC, fit_ngrc
    from toolkit.references import Constant

    plant = circuit.circuit_plant()
    uss = circuit.positive_uss(plant)
    noisy = plant.replace(measurement_noise=circuit.noise_sigma(13.1e-3))
    ctrl = fit_ngrc(noisy, Constant(uss.y), {**CIRCUIT_NGRC, "T_train": 4096e-6}, seed=0)
    return FixedPointNGRC.from_controller(ctrl)


def run(lanes: int, device: str, package: str, seed: int, out: Path) -> dict:
    from toolkit.hardware import PAPER_BOARD
    from toolkit.hardware.hdl import build_ngrc_design, write_ngrc_hdl

    fx = controller()
    design = build_ngrc_design(fx, PAPER_BOARD.hardware_model(fx), lanes=lanes)
    folder = write_ngrc_hdl(design, out)
    tic = time.perf_counter()
    r = subprocess.run(_tool("yosys") + ["-p", "read_verilog ngrc_eval.v; synth_ecp5 -top ngrc_eval "
                                                "-json ngrc_eval.json; stat"],
                       cwd=folder, capture_output=True, text=True)
    (folder / "yosys.log").write_text(r.stdout + r.stderr)
    if r.returncode:
        raise SystemExit(f"yosys failed: see {folder / 'yosys.log'}")
    t_yosys = time.perf_counter() - tic
    tic = time.perf_counter()
    r = subprocess.run(_tool("nextpnr-ecp5") + [f"--{device}", "--package", package, "--speed", "6", "--json",
                                                "ngrc_eval.json", "--freq", "65", "--seed", str(seed), "--router",
                                                "router2", "--report", "report.json",
                                                "--lpf-allow-unconstrained", "--timing-allow-fail"],
                       cwd=folder, capture_output=True, text=True)
    (folder / "nextpnr.log").write_text(r.stdout + r.stderr)
    t_pnr = time.perf_counter() - tic
    if r.returncode:
        return {"lanes": lanes, "device": device, "package": package, "seed": seed, "routed": False,
                "error": (r.stdout + r.stderr).strip().splitlines()[-2:], "load": os.getloadavg()}
    rep = json.loads((folder / "report.json").read_text())
    fmax = min(v["achieved"] for v in rep["fmax"].values())
    used = {k: v["used"] for k, v in rep["utilization"].items() if v["used"]}
    return {"lanes": lanes, "device": device, "package": package, "seed": seed, "routed": True,
            "cycles_per_eval": design.cycles_per_eval, "multiplies": design.multiplies,
            "fmax_mhz": fmax, "evaluation_rate_mhz": fmax / design.cycles_per_eval, "cells": used,
            "yosys_seconds": t_yosys, "nextpnr_seconds": t_pnr, "load": os.getloadavg()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--device", default="85k")
    ap.add_argument("--package", default="CABGA756")
    ap.add_argument("--seed", type=int, default=1, help="nextpnr's placer seed")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "ngrc")
    args = ap.parse_args(argv)
    if any(n < 1 for n in args.lanes):
        print(f"ngrc.py: --lanes {args.lanes}: every lane count must be a positive integer")
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    for lanes in args.lanes:
        res = run(lanes, args.device, args.package, args.seed, args.out / f"L{lanes}-{args.device}")
        (args.out / f"L{lanes}-{args.device}-{args.package}.json").write_text(json.dumps(res, indent=1))
        if res["routed"]:
            print(f"lanes {lanes}: {res['cycles_per_eval']} cycles, Fmax {res['fmax_mhz']:.1f} MHz, "
                  f"{res['evaluation_rate_mhz']:.2f} MHz evaluations; {res['cells'].get('MULT18X18D', 0)} "
                  f"MULT18X18D, {res['cells'].get('TRELLIS_COMB', 0)} COMB, {res['cells'].get('TRELLIS_FF', 0)} FF")
        else:
            print(f"lanes {lanes}: not routed: {' / '.join(res['error'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
