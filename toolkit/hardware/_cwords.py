"""Words as C and memory files write them, shared by the exporters of the dESN and the NG-RC."""

from __future__ import annotations

import math
import re

import numpy as np

#: a valid C identifier (a name prefix)
C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def c_type(word_bits: int) -> tuple[str, int]:
    """The narrowest C integer type holding ``word_bits``: ``(name, bits)``."""
    for bits in (8, 16, 32, 64):
        if word_bits <= bits:
            return f"int{bits}_t", bits
    raise AssertionError(word_bits)  # QFormat caps word_bits at 63


def c_literal(value: int, type_bits: int) -> str:
    """A C literal of ``value`` in a ``type_bits``-bit integer type."""
    value = int(value)
    if value == -(1 << (type_bits - 1)):  # the most negative value has no literal
        body = f"({value + 1} - 1)"
        return f"(INT64_C{body})" if type_bits == 64 else body
    return f"INT64_C({value})" if type_bits == 64 else str(value)


def c_initialiser(arr: np.ndarray, type_bits: int, indent: str = "") -> str:
    """A brace initialiser, one row per line, wrapped at about 100 columns."""
    inner = indent + "    "
    if arr.ndim > 1:
        rows = [inner + c_initialiser(row, type_bits, inner) for row in arr]
        return "{\n" + ",\n".join(rows) + "\n" + indent + "}"
    items = [c_literal(v, type_bits) for v in arr]
    if len(inner) + sum(len(item) + 2 for item in items) <= 100:
        return "{" + ", ".join(items) + "}"
    lines: list[str] = []
    line: list[str] = []
    for item in items:
        if line and len(inner) + len(", ".join(line + [item])) > 96:
            lines.append(inner + ", ".join(line))
            line = []
        line.append(item)
    lines.append(inner + ", ".join(line))
    return "{\n" + ",\n".join(lines) + "\n" + indent + "}"


def hex_words(arr: np.ndarray, word_bits: int) -> list[str]:
    """Two's-complement hex words of ``arr`` (C order), one per element."""
    digits = math.ceil(word_bits / 4)
    mask = (1 << word_bits) - 1
    return [f"{int(v) & mask:0{digits}X}" for v in np.asarray(arr).ravel(order="C")]


def dsp18(a_bits: int, b_bits: int) -> int:
    """18 x 18 multiplier blocks for an ``a_bits`` x ``b_bits`` product."""
    return math.ceil(a_bits / 18) * math.ceil(b_bits / 18)
