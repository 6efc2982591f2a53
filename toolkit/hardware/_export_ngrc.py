"""Export a :class:`FixedPointNGRC` for an FPGA build: C header, memory files, a budget.

The memory-file layout is that of :mod:`toolkit.hardware._export` (row-major words,
two's-complement upper-case hex, ``.hex`` for ``$readmemh`` and ``.mem`` for Vivado).
Arrays: ``G`` (the folded law, ``l x (n_features + 2m)``), ``scale`` (1 word),
``u_max`` (1 word, absent when unbounded) and ``monomials`` (per nonlinear monomial:
the index of its prefix -- ``>= 0`` a monomial, ``-1 - i`` the linear word ``i`` -- and
the linear word it is multiplied by, 16-bit words); ``manifest.json`` lists them.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from toolkit._errors import check
from toolkit.hardware._cwords import C_IDENTIFIER, c_initialiser, c_type, dsp18, hex_words
from toolkit.hardware._fixed import QFormat
from toolkit.hardware._fixed_ngrc import FixedPointNGRC

_INDEX_FMT = QFormat(16, 0)


def _arrays(fx: FixedPointNGRC) -> list[tuple[str, np.ndarray, QFormat]]:
    out = [("G", fx.G, fx.weight_fmt), ("scale", np.array([fx.scale], dtype=np.int64), fx.weight_fmt)]
    if fx.u_max is not None:
        out.append(("u_max", np.array([fx.u_max], dtype=np.int64), fx.out_fmt))
    if fx.exponents:
        out.append(("monomials", np.array(fx._prefix, dtype=np.int64).reshape(-1, 2), _INDEX_FMT))
    return out


def export_ngrc(fx: FixedPointNGRC, directory: str | os.PathLike[str], *, prefix: str = "ngrc") -> dict[str, Any]:
    """Write the design as a C99 header and ``.hex``/``.mem`` files with a manifest.

    Parameters
    ----------
    fx : FixedPointNGRC
        The design.
    directory : str or os.PathLike
        Folder to write into (created if missing).
    prefix : str, default "ngrc"
        Prefix of every C symbol (a C identifier); macros use it upper-cased.

    Returns
    -------
    dict
        ``{"header": Path, "manifest": Path, name: {"hex": Path, "mem": Path}}``.
    """
    check(isinstance(fx, FixedPointNGRC), f"expected a FixedPointNGRC, got {type(fx).__name__}")
    check(isinstance(prefix, str) and C_IDENTIFIER.match(prefix) is not None,
          f"prefix = {prefix!r} is not a C identifier")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    P = prefix.upper()
    lines = [f"/* NG-RC controller in fixed point: u = clip(G [O, sigma r_next, sigma r_now]) */",
             f"#ifndef {P}_H", f"#define {P}_H", "", "#include <stdint.h>", ""]
    for tag, fmt in (("STATE", fx.state_fmt), ("WEIGHT", fx.weight_fmt), ("OUT", fx.out_fmt)):
        lines += [f"#define {P}_{tag}_WORD_BITS {fmt.word_bits}", f"#define {P}_{tag}_FRAC_BITS {fmt.frac_bits}"]
    lines += [f"#define {P}_N_OUTPUTS {fx.n_outputs}", f"#define {P}_N_INPUTS {fx.n_inputs}",
              f"#define {P}_TAPS {fx.k}", f"#define {P}_TAP_SPACING {fx.s}",
              f"#define {P}_CONSTANT {int(fx.constant)}", f"#define {P}_N_MONOMIALS {len(fx.exponents)}",
              f"#define {P}_N_FEATURES {fx.n_features}",
              f"#define {P}_DT_NS {int(round(fx.dt * 1e9))}", ""]
    written: dict[str, Any] = {}
    manifest: dict[str, Any] = {"order": "row-major", "arrays": {}}
    for name, arr, fmt in _arrays(fx):
        ctype, bits = c_type(fmt.word_bits)
        dims = "".join(f"[{n}]" for n in arr.shape)
        lines.append(f"static const {ctype} {prefix}_{name}{dims} = {c_initialiser(arr, bits)};")
        words = hex_words(arr, fmt.word_bits)
        hex_path, mem_path = directory / f"{name}.hex", directory / f"{name}.mem"
        hex_path.write_text("\n".join(words) + "\n")
        mem_path.write_text("\n".join([f"// {name}: shape {tuple(arr.shape)}, {fmt}, row-major",
                                       "@00000000", *words]) + "\n")
        written[name] = {"hex": hex_path, "mem": mem_path}
        manifest["arrays"][name] = {"shape": list(arr.shape), "word_bits": fmt.word_bits,
                                    "frac_bits": fmt.frac_bits, "format": str(fmt),
                                    "hex": hex_path.name, "mem": mem_path.name}
    lines += ["", f"#endif /* {P}_H */", ""]
    header = directory / f"{prefix}.h"
    header.write_text("\n".join(lines))
    manifest_path = directory / "manifest.json"
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    written.update(header=header, manifest=manifest_path)
    return written


def ngrc_resource_estimate(fx: FixedPointNGRC) -> dict:
    """Multiplications, memory bits and accumulator width of one evaluation.

    Parameters
    ----------
    fx : FixedPointNGRC

    Returns
    -------
    dict
        ``products_per_evaluation`` (``3m`` scalings, one per monomial, the dense law
        ``l x (n_features + 2m)``; ``mac_per_evaluation`` counts the law's
        multiply-accumulates alone), ``dsp18_parallel`` (18x18 blocks of a fully parallel
        design, as :func:`resource_estimate`), ``cycles_one_mac`` (one shared multiplier),
        ``weight_bits`` (``G``, ``scale``, ``u_max``), ``tap_register_bits``
        (``(history + 1) m`` state words), ``feature_register_bits``,
        ``accumulator_bits`` and ``evaluations_per_second``.
    """
    check(isinstance(fx, FixedPointNGRC), f"expected a FixedPointNGRC, got {type(fx).__name__}")
    pr = fx.products()
    products = pr["scale"] + pr["monomials"] + pr["law"]
    ws, ww = fx.state_fmt.word_bits, fx.weight_fmt.word_bits
    weight_bits = (fx.G.size + 1) * ww + (fx.out_fmt.word_bits if fx.u_max is not None else 0)
    return {
        "products_per_evaluation": products,
        "mac_per_evaluation": pr["law"],
        "dsp18_parallel": (pr["scale"] + pr["law"]) * dsp18(ww, ws) + pr["monomials"] * dsp18(ws, ws),
        "cycles_one_mac": products,
        "weight_bits": int(weight_bits),
        "tap_register_bits": (fx.history + 1) * fx.n_outputs * ws,
        "feature_register_bits": (fx.n_features + 2 * fx.n_outputs) * ws,
        "accumulator_bits": fx.accumulator_bits(),
        "evaluations_per_second": 1.0 / fx.dt,
        "monomial_depth": max((len(e) for e in fx.exponents), default=1) - 1 if fx.exponents else 0,
    }

