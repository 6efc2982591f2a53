"""The circuit's NG-RC on an ECP5: synthesis, place and route, the evaluation rate per lane count.

Run: ``python studies/fpga/ngrc.py --lanes 1 2 3 [--device 85k --package CABGA756]``
(needs ``pip install ".[fpga]"``; Yosys about a minute, nextpnr one to seven minutes per
design on this machine). For each lane count it trains ``CIRCUIT_NGRC`` on the noisy circuit
holding its positive USS (4096 us of exploration, seed 0), quantises it to the paper's
board (``FixedPointNGRC.from_controller``, Q7.24), and runs it through
``toolkit.hardware.hdl.synthesize`` (as ``desn export NGRC --synth --lanes L``: Yosys
``synth_ecp5``, nextpnr-ecp5 with router2, target 65 MHz), writing
``results/ngrc/L{lanes}-{device}-{package}.json``: the routed report, cycles per evaluation
and the evaluation rate. The README's NG-RC section holds the table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

HERE = Path(__file__).resolve().parent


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
    """One design through :func:`toolkit.hardware.hdl.synthesize` (as ``desn export --synth``)."""
    from toolkit import ConfigError
    from toolkit.hardware import PAPER_BOARD
    from toolkit.hardware.hdl import Ecp5Part, build_ngrc_design, synthesize

    fx = controller()
    design = build_ngrc_design(fx, PAPER_BOARD.hardware_model(fx), lanes=lanes)
    try:
        rep = synthesize(design, Ecp5Part(device, package), out=out, seed=seed)
    except ConfigError as exc:  # a tool failed: keep the line, not the run
        return {"lanes": lanes, "device": device, "package": package, "seed": seed, "routed": False,
                "error": str(exc), "load": os.getloadavg()}
    return {"lanes": lanes, "device": device, "package": package, "seed": seed, "routed": True,
            "cycles_per_eval": design.cycles_per_eval, "multiplies": design.multiplies,
            "fmax_mhz": rep.fmax_mhz, "evaluation_rate_mhz": rep.control_rate_hz / 1e6,
            "report": rep.as_dict(), "load": os.getloadavg()}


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
            r = res["report"]
            print(f"lanes {lanes}: {res['cycles_per_eval']} cycles, Fmax {res['fmax_mhz']:.1f} MHz, "
                  f"{res['evaluation_rate_mhz']:.2f} MHz evaluations; {r['mult18']} MULT18X18D, "
                  f"{r['lut4']} LUT4, {r['ff']} FF")
        else:
            print(f"lanes {lanes}: not routed: {res['error']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
