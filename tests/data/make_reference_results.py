"""Regenerate ``reference_results.json``: the numbers of every preset, seeds 0-7.

Run only when a change is *meant* to change results (e.g. a new tanh in the kernel), and
say so in the commit: ``python tests/data/make_reference_results.py [NAME ...]`` (only the
named experiments' entries are rerun; the others are kept as stored). The test
``tests/test_presets.py::test_results_equal_the_stored_values`` compares every run with it.
"""

from __future__ import annotations

import json
from pathlib import Path

from toolkit.experiments import get_experiment, run

#: (experiment, overrides, seeds) whose numbers are stored; the circuit runs are the short
#: configurations of tests/test_circuit.py
RUNS = [("lorenz-uss", {}, range(8)), ("lorenz-deep", {}, range(8)), ("lorenz-ellipse", {}, range(8)),
        ("mg-uss", {}, range(8)),
        ("circuit-switch", {"realisations": 1, "repetitions": 2, "settle": 1024e-6}, range(2)),
        ("circuit-fpga", {"realisations": 1, "repetitions": 2, "settle": 1024e-6}, range(2))]
FIELDS = ("inversion_error", "control_error", "control_rms", "control_max", "control_rmse_mean")


def numbers(result) -> dict:
    """The stored numbers of one run."""
    d = result if isinstance(result, dict) else result.to_json()
    return {"status": d["status"], "uncontrolled_error": d["uncontrolled_error"],
            "layers": [{k: row.get(k) for k in FIELDS} for row in d["layers"]]}


def key(name: str, overrides: dict, seed: int) -> str:
    return f"{name} {json.dumps(overrides, sort_keys=True)} seed {seed}"


if __name__ == "__main__":
    import sys

    only = set(sys.argv[1:])
    known = {name for name, _, _ in RUNS}
    if only - known:
        raise SystemExit(f"unknown experiment(s) {sorted(only - known)}; stored: {sorted(known)}")
    path = Path(__file__).with_name("reference_results.json")
    out = json.loads(path.read_text()) if only else {}
    for name, overrides, seeds in RUNS:
        if only and name not in only:
            continue
        for s in seeds:
            out[key(name, overrides, s)] = numbers(run(get_experiment(name), seed=s, overrides=overrides,
                                                       figures=False))
            print(key(name, overrides, s), flush=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
