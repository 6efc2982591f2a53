"""Tests of toolkit.hardware: fixed point, tanh LUT, converters, latency, the FPGA ESN.

The centre is a bit-exactness test: an independent reference of the fixed-point tick in
plain Python integers (lists, ``//`` and ``%``, no NumPy in the arithmetic) must produce
the same words, tick by tick, as the vectorised int64 implementation.
"""

from __future__ import annotations

import inspect
import json
import math
import re
import shutil
import subprocess
import zlib
from fractions import Fraction

import numpy as np
import pytest

import toolkit.hardware as hw
from toolkit._errors import ConfigError
from toolkit.hardware import (
    ADC,
    DAC,
    FixedPointESN,
    FixedPointState,
    Latency,
    OverflowCounter,
    QFormat,
    TanhLUT,
    VoltageToCurrent,
    export_c_header,
    export_mem,
    read_hex,
    resource_estimate,
)


def raises_naming(fn, *fragments):
    """``fn()`` raises a one-line ConfigError whose message contains every fragment."""
    with pytest.raises(ConfigError) as info:
        fn()
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


# ================================================================ plain-integer reference
def ref_shift(x: int, s: int, mode: str) -> int:
    """x / 2**s rounded by mode, with Python's exact floor division."""
    if s <= 0:
        return x * 2 ** (-s)
    d = 2**s
    if mode == "nearest":
        return (x + d // 2) // d
    if mode == "floor":
        return x // d
    return -((-x) // d) if x < 0 else x // d  # "zero"


def ref_fit(x: int, w: int, overflow: str) -> tuple[int, int]:
    lo, hi = -(2 ** (w - 1)), 2 ** (w - 1) - 1
    if lo <= x <= hi:
        return x, 0
    if overflow == "saturate":
        return (hi if x > hi else lo), 1
    return (x + 2 ** (w - 1)) % 2**w - 2 ** (w - 1), 1


def ref_quantise(x: float, fmt: QFormat) -> tuple[int, int]:
    v = Fraction(x) * 2**fmt.frac_bits
    if fmt.rounding == "nearest":
        q = math.floor(v + Fraction(1, 2))
    elif fmt.rounding == "floor":
        q = math.floor(v)
    else:
        q = math.trunc(v)
    return ref_fit(q, fmt.word_bits, fmt.overflow)


class ReferenceESN:
    """The tick of FixedPointESN re-derived from its definition, on Python ints only."""

    def __init__(self, esn: FixedPointESN):
        self.W = [w.tolist() for w in esn.W]
        self.W_in = [w.tolist() for w in esn.W_in]
        self.b = [w.tolist() for w in esn.b]
        self.W_out = [w.tolist() for w in esn.W_out]
        self.a = [int(a) for a in esn.a]
        self.table = esn.lut.table.tolist()
        sf, wf, of = esn.state_fmt, esn.weight_fmt, esn.out_fmt
        self.ws, self.fs, self.rs, self.os = sf.word_bits, sf.frac_bits, sf.rounding, sf.overflow
        self.fw = wf.frac_bits
        self.wo, self.ro, self.oo = of.word_bits, of.rounding, of.overflow
        self.A = esn.lut.address_bits
        # grid step = 2 * input_range / 2**A = 2**e; the address is round(pre * 2**-fs / 2**e)
        e = round(math.log2(2 * esn.lut.input_range)) - self.A
        self.lut_shift = self.fs + e

    def address(self, pre: int) -> int:
        half = 2 ** (self.A - 1)
        index = ref_shift(pre, self.lut_shift, "nearest")
        return min(max(index, -half), half - 1) + half

    def tick(self, u: list, y: list, r: list) -> tuple[list, list, int]:
        over = 0
        z = []
        for q in list(y) + list(r):
            q, o = ref_fit(int(q), self.ws, self.os)
            z.append(q)
            over += o
        new_u = []
        for W, W_in, b, a, ul in zip(self.W, self.W_in, self.b, self.a, u):
            layer = []
            for i in range(len(ul)):
                acc = b[i] * 2**self.fs
                for j in range(len(ul)):
                    acc += W[i][j] * ul[j]
                for k in range(len(z)):
                    acc += W_in[i][k] * z[k]
                pre, o = ref_fit(ref_shift(acc, self.fw, self.rs), self.ws, self.os)
                over += o
                t = self.table[self.address(pre)]
                inc = ref_shift(a * (t - ul[i]), self.fw, self.rs)
                ui, o = ref_fit(ul[i] + inc, self.ws, self.os)
                over += o
                layer.append(ui)
            new_u.append(layer)
        v = []
        for k in range(len(self.W_out[0])):
            acc = 0
            for W_out, ul in zip(self.W_out, u):  # the registers the tick started from
                for j in range(len(ul)):
                    acc += W_out[k][j] * ul[j]
            vk, o = ref_fit(ref_shift(acc, self.fs, self.ro), self.wo, self.oo)
            over += o
            v.append(vk)
        return v, new_u, over


# ====================================================================== random designs
def random_layers(rng, sizes, m, l, *, rho=0.9, k=3, sigma=0.95, b_max=0.5, c=24e-6, w_out=3e-3):
    """Float dESN layers in the paper's style (sparse W scaled to spectral radius rho)."""
    layers = []
    for n in sizes:
        W = rng.uniform(-1, 1, (n, n)) * (rng.random((n, n)) < min(1.0, k / n))
        radius = np.max(np.abs(np.linalg.eigvals(W)))
        if radius > 0:
            W *= rho / radius
        layers.append(dict(W=W, W_in=sigma * rng.uniform(-1, 1, (n, 2 * m)),
                           b=rng.uniform(-b_max, b_max, n), c=c,
                           W_out=rng.uniform(-w_out, w_out, (l, n))))
    return layers


def random_words(rng, shape, fmt, scale=1.0):
    lo, hi = int(fmt.min_word * scale), int(fmt.max_word * scale)
    return rng.integers(lo, hi, size=shape, endpoint=True, dtype=np.int64)


def word_design(rng, sizes, m, l, state_fmt, weight_fmt, out_fmt, lut, scale=1.0, dt_clk=1e-6):
    """A design with words drawn straight from the formats (exercises the extremes)."""
    return FixedPointESN(
        W=tuple(random_words(rng, (n, n), weight_fmt, scale) for n in sizes),
        W_in=tuple(random_words(rng, (n, 2 * m), weight_fmt, scale) for n in sizes),
        b=tuple(random_words(rng, (n,), weight_fmt, scale) for n in sizes),
        a=tuple(int(rng.integers(1, 2**weight_fmt.frac_bits, endpoint=True)) for _ in sizes),
        W_out=tuple(random_words(rng, (l, n), out_fmt) for n in sizes),
        state_fmt=state_fmt, weight_fmt=weight_fmt, out_fmt=out_fmt, lut=lut, dt_clk=dt_clk,
    )


def input_words(rng, ticks, m, fmt, wild=0.1):
    """Smooth inputs of about +-1 with a fraction of full-range words mixed in."""
    t = np.arange(ticks)[:, None]
    smooth = 0.8 * np.sin(2 * np.pi * t / (37.0 + 11 * np.arange(m))) + 0.05 * rng.standard_normal((ticks, m))
    words = fmt.to_words(np.clip(smooth, fmt.min_value, fmt.max_value))
    mask = rng.random((ticks, m)) < wild
    return np.where(mask, random_words(rng, (ticks, m), fmt), words)


def _float_design(rng, state_fmt, weight_fmt=None, out_fmt=None):
    layers = random_layers(rng, (30, 20), 2, 2)
    return FixedPointESN.from_layers(layers, state_fmt=state_fmt, weight_fmt=weight_fmt,
                                     out_fmt=out_fmt, lut=TanhLUT(10, 4.0, fmt=state_fmt))


def _stress_limb(rng):  # wide two-limb pre-activation sums: acc far beyond int64
    sf = QFormat(32, 20, "nearest", "wrap")
    return word_design(rng, (40, 7), 2, 2, sf, QFormat(32, 4), QFormat(32, 8),
                       TanhLUT(10, 4.0, fmt=sf))


def _stress_output_limb(rng):  # readout through the two-limb path (few state fraction bits)
    sf = QFormat(32, 3, "floor", "saturate")
    return word_design(rng, (9, 6), 1, 3, sf, QFormat(32, 12, "floor"), QFormat(32, 0, "zero", "wrap"),
                       TanhLUT(6, 2.0, fmt=sf), scale=0.01)


BIT_EXACT_CASES = {
    # the paper's design: 32-bit words, 10-bit LUT, formats fitted to the weights
    "paper-32bit": lambda rng: _float_design(rng, QFormat(32, 24)),
    "floor-wrap": lambda rng: _float_design(rng, QFormat(24, 14, "floor", "wrap"),
                                            QFormat(32, 20, "floor", "wrap"),
                                            QFormat(20, 16, "floor", "wrap")),
    # fs = 6 is coarser than the LUT grid (2**-7): the address is a left shift
    "zero-saturate-narrow": lambda rng: _float_design(rng, QFormat(16, 6, "zero"),
                                                      QFormat(16, 10, "zero"), QFormat(16, 12, "zero")),
    "wide-40bit-state": lambda rng: _float_design(rng, QFormat(40, 30), QFormat(24, 20),
                                                  QFormat(24, 20, "floor", "wrap")),
    "limb-accumulator": _stress_limb,
    "limb-readout": _stress_output_limb,
}


@pytest.mark.parametrize("case", sorted(BIT_EXACT_CASES))
def test_tick_is_bit_exact_against_python_integer_reference(case):
    rng = np.random.default_rng(zlib.crc32(case.encode()))
    esn = BIT_EXACT_CASES[case](rng)
    if case == "limb-accumulator":
        assert esn._fast == (False, True)  # the two-limb accumulator is what is tested here
    if case == "limb-readout":
        assert esn._fast[1] is False
    ref = ReferenceESN(esn)
    ticks = 300
    y = input_words(rng, ticks, esn.n_outputs, esn.state_fmt)
    r = input_words(rng, ticks, esn.n_outputs, esn.state_fmt)
    state, u_ref, over_ref = esn.reset(), [[0] * n for n in esn.sizes], 0
    for k in range(ticks):
        v, state = esn.step_words(state, y[k], r[k])
        v_ref, u_ref, o = ref.tick(u_ref, y[k].tolist(), r[k].tolist())
        over_ref += o
        assert v.tolist() == v_ref, f"output differs at tick {k}"
        assert [u.tolist() for u in state.u] == u_ref, f"state differs at tick {k}"
        assert state.overflows == over_ref, f"overflow count differs at tick {k}"
    # the run must be informative: states moved, and the stress cases overflowed
    assert any(any(row) for row in u_ref)
    if case in ("limb-accumulator", "floor-wrap", "zero-saturate-narrow"):
        assert state.overflows > 0


@pytest.mark.parametrize("shift", [0, 1, 7, 31, 32, 33, 45, 63])
@pytest.mark.parametrize("rounding", ["nearest", "floor", "zero"])
def test_wide_accumulator_is_exact(shift, rounding):
    """White-box: the two-limb sum behind the tick, on sums far beyond int64."""
    from toolkit.hardware._fixed import _split_rescale, _wide_rescale, _wide_sum

    rng = np.random.default_rng(shift)
    products = rng.integers(-(2**62), 2**62, size=(64, 40), dtype=np.int64)
    products[:8] //= 2**40  # some sums small enough to land inside the format
    products[8:12] = products[8:12] * 0 + 2**62 - 1  # near the int64 edge, all one sign
    for overflow in ("saturate", "wrap"):
        fmt = QFormat(63, 20, rounding, overflow)
        counter = OverflowCounter()
        got = _wide_rescale(*_wide_sum(products, axis=1), shift, fmt, counter)
        expected = [ref_fit(ref_shift(sum(row), shift, rounding), 63, overflow)
                    for row in products.tolist()]
        assert got.tolist() == [e for e, _ in expected]
        assert counter.count == sum(o for _, o in expected)
    small = products[:8] >> 30  # the one-pass split sum, where the caller's bound holds
    fmt = QFormat(40, 10, rounding, "wrap")
    expected = [ref_fit(ref_shift(sum(row), shift, rounding), 40, "wrap")[0] for row in small.tolist()]
    if shift <= 50:
        assert _split_rescale(small, shift, fmt, None).tolist() == expected


def test_float_inputs_are_quantised_like_to_words():
    rng = np.random.default_rng(3)
    esn = _float_design(rng, QFormat(32, 24))
    y, r = rng.uniform(-1, 1, (50, 2)), rng.uniform(-1, 1, (50, 2))
    s_float, s_words = esn.reset(), esn.reset()
    for k in range(50):
        v, s_float = esn.step(s_float, y[k], r[k])
        w, s_words = esn.step_words(s_words, esn.state_fmt.to_words(y[k]), esn.state_fmt.to_words(r[k]))
        assert np.array_equal(v, esn.out_fmt.to_float(w))
        assert all(np.array_equal(a, b) for a, b in zip(s_float.u, s_words.u))


def test_run_equals_repeated_steps_and_step_is_pure():
    rng = np.random.default_rng(4)
    esn = _float_design(rng, QFormat(32, 24))
    y, r = rng.uniform(-1, 1, (40, 2)), rng.uniform(-1, 1, (40, 2))
    words, final = esn.run(esn.reset(), y, r)
    state = esn.reset()
    for k in range(40):
        before = [u.copy() for u in state.u]
        v1, s1 = esn.step_words(state, y[k], r[k])
        v2, s2 = esn.step_words(state, y[k], r[k])  # same state twice: same answer
        assert np.array_equal(v1, v2) and all(np.array_equal(a, b) for a, b in zip(s1.u, s2.u))
        assert all(np.array_equal(a, b) for a, b in zip(state.u, before))  # not mutated
        assert np.array_equal(v1, words[k])
        state = s1
    assert all(np.array_equal(a, b) for a, b in zip(state.u, final.u))


def test_states_stay_within_the_lut_bound_for_any_inputs():
    rng = np.random.default_rng(5)
    sf = QFormat(24, 16)
    esn = word_design(rng, (10,), 2, 1, sf, QFormat(24, 12), QFormat(24, 12), TanhLUT(8, 4.0, fmt=sf))
    state = esn.reset()
    y, r = random_words(rng, (200, 2), sf), random_words(rng, (200, 2), sf)
    for k in range(200):
        _, state = esn.step_words(state, y[k], r[k])
        assert np.max(np.abs(state.u[0])) <= esn.state_bound
    assert esn.state_bound <= 1 << sf.frac_bits


# ================================================================ accuracy vs float twin
def float_twin(layers, dt, y, r):
    """Forward Euler of c du/dt = -u + tanh(W u + W_in [y; r] + b) in float64."""
    us = [np.zeros(L["W"].shape[0]) for L in layers]
    states, outputs = [], []
    for yk, rk in zip(y, r):
        z = np.concatenate([yk, rk])
        outputs.append(sum(L["W_out"] @ u for u, L in zip(us, layers)))  # v(t) = W_out u(t)
        us = [u + dt / L["c"] * (np.tanh(L["W"] @ u + L["W_in"] @ z + L["b"]) - u)
              for u, L in zip(us, layers)]
        states.append(np.concatenate(us))
    return np.array(states), np.array(outputs)


def fixed_run(esn, y, r):
    state, states, outputs = esn.reset(), [], []
    for yk, rk in zip(y, r):
        v, state = esn.step(state, yk, rk)
        states.append(np.concatenate(esn.state_values(state)))
        outputs.append(v)
    return np.array(states), np.array(outputs), state


def circuit_like_inputs(ticks, delta=8):
    t = np.arange(ticks + delta) * 1e-6
    y = np.stack([0.59 * np.sin(2 * np.pi * t / 23.5e-6) + 0.2 * np.sin(2 * np.pi * t / 61e-6),
                  0.09 + 0.3 * np.cos(2 * np.pi * t / 23.5e-6)], axis=1)
    return y[:ticks], y[delta:]  # r(t + delta)


def test_32bit_design_tracks_float64_twin_within_lut_steps():
    rng = np.random.default_rng(6)
    layers = random_layers(rng, (30, 30), 2, 1)  # the paper's N = 30, c = 24 us, mA readout
    esn = FixedPointESN.from_layers(layers, state_fmt=QFormat(32, 24))
    assert str(esn.weight_fmt) == "Q1.30" and esn.out_fmt.word_bits == 32
    y, r = circuit_like_inputs(1500)
    u_float, v_float = float_twin(layers, esn.dt_clk, y, r)
    u_fixed, v_fixed, state = fixed_run(esn, y, r)
    assert state.overflows == 0
    step = esn.lut.step  # 2**-7 for a 10-bit table over [-4, 4)
    assert np.max(np.abs(u_fixed - u_float)) <= 2 * step
    # the readout amplifies the state error by at most the row sums of |W_out|
    gain = sum(np.abs(L["W_out"]).sum(axis=1) for L in layers).max()
    assert np.max(np.abs(v_fixed - v_float)) <= 2 * step * gain
    assert np.std(u_float) > 20 * step  # the reservoir really moved


def test_error_grows_as_fraction_bits_fall():
    rng = np.random.default_rng(7)
    layers = random_layers(rng, (20,), 2, 1, c=8e-6)
    y, r = circuit_like_inputs(600)
    u_float, _ = float_twin(layers, 1e-6, y, r)
    fracs = np.array([6, 8, 10, 12, 14])
    errors = []
    for f in fracs:
        sf = QFormat(32, int(f))
        # a 20-bit table makes the LUT error (2**-18) negligible: only word rounding remains
        esn = FixedPointESN.from_layers(layers, state_fmt=sf, lut=TanhLUT(20, 4.0, fmt=sf))
        u_fixed, _, _ = fixed_run(esn, y, r)
        errors.append(np.sqrt(np.mean((u_fixed - u_float) ** 2)))
    errors = np.array(errors)
    assert np.all(np.diff(errors) < 0), errors
    slope = np.polyfit(fracs, np.log2(errors), 1)[0]  # error ~ 2**-frac_bits
    assert -1.4 < slope < -0.7, (slope, errors)
    # with the paper's 10-bit table, the LUT step bounds the accuracy from f ~ 10 bits up
    coarse = [np.max(np.abs(fixed_run(FixedPointESN.from_layers(
        layers, state_fmt=QFormat(32, f)), y, r)[0] - u_float)) for f in (6, 24)]
    assert coarse[0] > coarse[1] and coarse[1] <= TanhLUT().step


# ====================================================================== QFormat
def test_qformat_properties_and_name():
    fmt = QFormat(32, 16)
    assert str(fmt) == "Q15.16" and fmt.int_bits == 15
    assert (fmt.min_word, fmt.max_word) == (-(2**31), 2**31 - 1)
    assert fmt.resolution == 2.0**-16
    assert fmt.max_value == (2**31 - 1) / 2**16 and fmt.min_value == -(2**15)
    assert str(QFormat(32, 32)) == "Q-1.32"
    assert QFormat(np.int64(16), np.int64(8)) == QFormat(16, 8)  # normalised to int


@pytest.mark.parametrize("mode, expected", [
    ("nearest", [2, -1, 3, -2, 0, 0]),
    ("floor", [1, -2, 2, -3, 0, -1]),
    ("zero", [1, -1, 2, -2, 0, 0]),
])
def test_to_words_rounding_modes_on_ties(mode, expected):
    fmt = QFormat(8, 2, rounding=mode)
    # in LSBs: 1.5, -1.5, 2.5, -2.5, 0.4, -0.4
    assert fmt.to_words([0.375, -0.375, 0.625, -0.625, 0.1, -0.1]).tolist() == expected


@pytest.mark.parametrize("word_bits", [8, 32, 53, 63])
@pytest.mark.parametrize("rounding", ["nearest", "floor", "zero"])
@pytest.mark.parametrize("overflow", ["saturate", "wrap"])
def test_to_words_matches_exact_rational_reference(word_bits, rounding, overflow):
    rng = np.random.default_rng(word_bits)
    fmt = QFormat(word_bits, word_bits // 2, rounding, overflow)
    scale = 2.0 ** fmt.int_bits
    x = np.concatenate([rng.uniform(-1.2, 1.2, 300) * scale,
                        rng.standard_normal(50) * 2.0**70,  # far out: wraps exactly
                        [0.49999999999999994 * fmt.resolution, fmt.max_value, fmt.min_value]])
    counter = OverflowCounter()
    words = fmt.to_words(x, counter)
    expected = [ref_quantise(float(v), fmt) for v in x]
    assert words.tolist() == [q for q, _ in expected]
    assert counter.count == sum(o for _, o in expected) > 0
    assert np.array_equal(fmt.to_float(words[:300]), words[:300] * fmt.resolution)


@pytest.mark.parametrize("word_bits", [8, 16, 32, 40, 63])
@pytest.mark.parametrize("rounding", ["nearest", "floor", "zero"])
@pytest.mark.parametrize("overflow", ["saturate", "wrap"])
def test_mul_add_rescale_match_python_integers(word_bits, rounding, overflow):
    rng = np.random.default_rng(100 + word_bits)
    fmt = QFormat(word_bits, word_bits // 2 + 1, rounding, overflow)
    a = random_words(rng, 400, fmt)
    b = np.concatenate([random_words(rng, 200, fmt), random_words(rng, 200, fmt, 2.0**-(word_bits // 2))])
    counter = OverflowCounter()
    product = fmt.mul(a, b, counter)
    expected = [ref_fit(ref_shift(int(p) * int(q), fmt.frac_bits, rounding), word_bits, overflow)
                for p, q in zip(a, b)]
    assert product.tolist() == [e for e, _ in expected]
    assert counter.count == sum(o for _, o in expected) > 0
    counter = OverflowCounter()
    total = fmt.add(a, b, counter)
    expected = [ref_fit(int(p) + int(q), word_bits, overflow) for p, q in zip(a, b)]
    assert total.tolist() == [e for e, _ in expected]
    assert counter.count == sum(o for _, o in expected)
    for shift in (-3, 0, 5):
        got = fmt.rescale(a, shift)
        assert got.tolist() == [ref_fit(ref_shift(int(p), shift, rounding), word_bits, overflow)[0]
                                for p in a]


def test_mul_of_simple_values_and_overflow_count():
    fmt = QFormat(16, 8)
    counter = OverflowCounter()
    got = fmt.mul(fmt.to_words([1.5, -2.0, 100.0]), fmt.to_words([2.0, 0.25, 100.0]), counter)
    assert fmt.to_float(got).tolist() == [3.0, -0.5, fmt.max_value]
    assert counter.count == 1
    wrap = QFormat(8, 0, overflow="wrap")
    assert wrap.add([127], [1]).tolist() == [-128]
    assert wrap.fit([256 + 5, -129]).tolist() == [5, 127]


def test_fitting_picks_most_fraction_bits():
    assert QFormat.fitting(3e-3, 32) == QFormat(32, 32)  # capped at word_bits
    assert str(QFormat.fitting(1.2, 32)) == "Q1.30"
    assert str(QFormat.fitting(1.0, 16)) == "Q1.14"  # 1.0 needs an integer bit
    assert QFormat.fitting(0.0, 12).frac_bits == 12
    fmt = QFormat.fitting(37.5, 20, rounding="floor", overflow="wrap")
    assert fmt.to_words(37.5) <= fmt.max_word and fmt.rounding == "floor"
    counter = OverflowCounter()
    QFormat(fmt.word_bits, fmt.frac_bits + 1).to_words(37.5, counter)  # one bit more overflows
    assert counter.count == 1
    assert QFormat.fitting(3e-3, 32, max_frac_bits=20).frac_bits == 20


def test_qformat_rejects_bad_configuration():
    raises_naming(lambda: QFormat(32, 33), "frac_bits = 33", "0..word_bits (= 32)")
    raises_naming(lambda: QFormat(16, -1), "frac_bits = -1")
    raises_naming(lambda: QFormat(1, 0), "word_bits = 1", "2..63")
    raises_naming(lambda: QFormat(64, 16), "word_bits = 64", "2..63")
    raises_naming(lambda: QFormat(16.0, 8), "word_bits = 16.0")
    raises_naming(lambda: QFormat(True, 0), "word_bits = True")
    raises_naming(lambda: QFormat(16, 8, rounding="up"), "rounding = 'up'", "'nearest', 'floor', 'zero'")
    raises_naming(lambda: QFormat(16, 8, overflow="clip"), "overflow = 'clip'", "'saturate', 'wrap'")
    raises_naming(lambda: QFormat().to_words([1.0, np.nan]), "nan", "Q15.16")
    raises_naming(lambda: QFormat().to_words([np.inf]), "inf")
    raises_naming(lambda: QFormat().mul([1.5], [2]), "float64")
    raises_naming(lambda: QFormat().rescale([1], 1.5), "shift = 1.5")
    raises_naming(lambda: QFormat.fitting(-1.0), "max_abs = -1.0")
    raises_naming(lambda: QFormat.fitting(float("nan")), "max_abs = nan")
    raises_naming(lambda: QFormat.fitting(2.0**40, 32), "max_abs = 1099511627776.0", "32-bit")
    raises_naming(lambda: QFormat.fitting(1.0, 70), "word_bits = 70")
    raises_naming(lambda: QFormat.fitting(1.0, 16, max_frac_bits=17), "max_frac_bits = 17")


# ======================================================================== TanhLUT
def test_lut_table_and_grid():
    lut = TanhLUT(10, 4.0, fmt=QFormat(32, 16))
    assert lut.size == 1024 and lut.step == 2.0**-7 and lut.step_exponent == -7
    assert lut.grid[0] == -4.0 and lut.grid[-1] == 4.0 - lut.step and lut.grid[512] == 0.0
    assert lut.table[512] == 0 and lut.table.dtype == np.int64
    assert not lut.table.flags.writeable
    expected = [math.floor(math.tanh(x) * 2**16 + 0.5) for x in lut.grid.tolist()]
    assert np.max(np.abs(lut.table - np.array(expected))) <= 1  # libm vs numpy: 1 LSB at most
    k = np.arange(1, 512)
    assert np.array_equal(lut.table[512 + k], -lut.table[512 - k])  # odd about x = 0


def test_lut_address_mapping_and_saturation():
    fmt = QFormat(32, 16)
    lut = TanhLUT(10, 4.0, fmt=fmt)
    step_words = 2**16 // 2**7  # one grid step = 512 words
    q = np.array([-4 * 2**16, 0, (4 * 2**16) - step_words, 4 * 2**16, 2**30, -(2**31),
                  -4 * 2**16 + step_words // 2 - 1, -4 * 2**16 + step_words // 2, -1, 1])
    assert lut.address(q).tolist() == [0, 512, 1023, 1023, 1023, 0, 0, 1, 512, 512]
    # same values given with other fraction bits
    assert lut.address(q >> 4, frac_bits=12).tolist()[:6] == [0, 512, 1023, 1023, 1023, 0]
    # inputs coarser than the grid (frac_bits 4 < 7): a left shift, every 8th entry
    coarse = lut.address(np.arange(-3, 4), frac_bits=4)
    assert coarse.tolist() == [512 - 24, 512 - 16, 512 - 8, 512, 520, 528, 536]
    assert lut.address([10**6], frac_bits=0).tolist() == [1023]
    assert lut.address([-(10**6)], frac_bits=0).tolist() == [0]


def test_lut_error_is_half_a_step():
    lut = TanhLUT(10, 4.0, fmt=QFormat(32, 24))
    x = np.linspace(-6, 6, 20001)
    err = np.abs(lut.evaluate(x) - np.tanh(x))
    assert err.max() <= lut.step / 2 + lut.fmt.resolution
    assert err.max() > lut.step / 4  # and the bound is nearly reached


def test_lut_rejects_bad_configuration():
    raises_naming(lambda: TanhLUT(0), "address_bits = 0", "1..24")
    raises_naming(lambda: TanhLUT(25), "address_bits = 25", "1..24")
    raises_naming(lambda: TanhLUT(10.0), "address_bits = 10.0")
    raises_naming(lambda: TanhLUT(10, 3.0), "input_range = 3.0", "power of two")
    raises_naming(lambda: TanhLUT(10, -4.0), "input_range = -4.0")
    raises_naming(lambda: TanhLUT(10, float("inf")), "input_range = inf")
    raises_naming(lambda: TanhLUT(10, 4.0, fmt=(32, 16)), "fmt = (32, 16)", "QFormat")
    raises_naming(lambda: TanhLUT().address([1], frac_bits=70), "frac_bits = 70")
    raises_naming(lambda: TanhLUT().lookup([0.5]), "float64")


# ===================================================================== converters
def test_adc_codes_clipping_and_volts():
    adc = ADC(bits=12, v_range=(-1.0, 1.0))
    assert adc.lsb == 2.0 / 4096 and adc.max_code == 4095
    counter = OverflowCounter()
    codes = adc.sample([-2.0, -1.0, 0.0, adc.lsb * 0.5, 0.999, 3.0], counter=counter)
    assert codes.tolist() == [0, 0, 2048, 2049, 4094, 4095]
    assert codes.dtype == np.int64 and counter.count == 2
    assert adc.to_volts([0, 2048, 4095]).tolist() == [-1.0, 0.0, 1.0 - adc.lsb]
    raises_naming(lambda: adc.to_volts([4096]), "code 4096", "0..4095")


def test_adc_noise_comes_from_the_passed_generator():
    adc = ADC(bits=16, v_range=(-1.0, 1.0), noise_rms=0.01)
    v = np.zeros(2000)
    a = adc.sample(v, np.random.default_rng(1))
    b = adc.sample(v, np.random.default_rng(1))
    c = adc.sample(v, np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert abs(np.std(adc.to_volts(a)) - 0.01) < 0.001
    raises_naming(lambda: adc.sample(v), "noise_rms = 0.01", "numpy.random.Generator", "None")
    raises_naming(lambda: adc.sample(v, rng=1), "got 1")
    assert np.array_equal(ADC().sample(v), ADC().sample(v))  # no noise needs no generator


def test_adc_clock_validation():
    assert ADC(sample_rate=1e6).decimation(1e6) == 1
    assert ADC(sample_rate=2.5e5, clock_rate=1e6).decimation(1e6) == 4
    raises_naming(lambda: ADC(sample_rate=2e6, clock_rate=1e6), "sample_rate = 2000000.0",
                  "above the clock rate 1000000.0")
    raises_naming(lambda: ADC(sample_rate=2e6).decimation(1e6), "sample_rate = 2000000.0")
    raises_naming(lambda: ADC(sample_rate=3e5, clock_rate=1e6), "does not divide")
    raises_naming(lambda: ADC().decimation(0.0), "clock_rate = 0.0")


def test_converters_reject_bad_configuration():
    raises_naming(lambda: ADC(bits=0), "ADC bits = 0", "1..32")
    raises_naming(lambda: ADC(bits=33), "ADC bits = 33")
    raises_naming(lambda: ADC(v_range=(1.0, -1.0)), "v_range = (1.0, -1.0)", "lo < hi")
    raises_naming(lambda: ADC(v_range=(0.0, np.inf)), "v_range = (0.0, inf)")
    raises_naming(lambda: ADC(v_range=3.3), "v_range = 3.3")
    raises_naming(lambda: ADC(sample_rate=0.0), "sample_rate = 0.0")
    raises_naming(lambda: ADC(noise_rms=-1e-3), "noise_rms = -0.001")
    raises_naming(lambda: ADC().sample([np.nan]), "nan")
    raises_naming(lambda: DAC(bits=40), "DAC bits = 40")
    raises_naming(lambda: DAC(v_range=(0.0, 0.0)), "v_range = (0.0, 0.0)")
    raises_naming(lambda: DAC().reset(0), "channels = 0")
    raises_naming(lambda: DAC().step(DAC().reset(2), [0.1]), "shape (1,)", "(2,)")
    raises_naming(lambda: VoltageToCurrent(0.0), "gain = 0.0")
    raises_naming(lambda: VoltageToCurrent(float("nan")), "gain = nan")
    raises_naming(lambda: VoltageToCurrent("1e-3"), "gain = '1e-3'")


def test_dac_zero_order_hold():
    dac = DAC(bits=16, v_range=(-2.0, 2.0))
    state = dac.reset(2)
    assert state.code.tolist() == [32768, 32768]  # 0 V
    v, state = dac.step(state, [0.5, -3.0])
    assert v.tolist() == [0.5, -2.0]
    for _ in range(3):  # no new code: the output holds
        held, state = dac.step(state, None)
        assert held.tolist() == v.tolist()
    counter = OverflowCounter()
    v, state = dac.step(state, [2.5, 1.0 + dac.lsb / 3], counter)
    assert v.tolist() == [2.0 - dac.lsb, 1.0] and counter.count == 1
    assert dac.to_volts(dac.to_code([0.1234])) == pytest.approx(0.1234, abs=dac.lsb / 2)


def test_voltage_to_current():
    v2i = VoltageToCurrent(1e-4)
    assert np.allclose(v2i([0.225, -1.0]), [2.25e-5, -1e-4])
    assert np.allclose(v2i.voltage(v2i([0.3])), [0.3])


def test_latency_delays_by_whole_ticks():
    delay = Latency(3)
    state = delay.reset(np.zeros(2))
    outs = []
    for k in range(6):
        out, state = delay.step(state, np.array([k, -k], dtype=float))
        outs.append(out[0])
    assert outs == [0, 0, 0, 0, 1, 2]
    x = np.array([1.0])
    out, state0 = Latency(0).step(Latency(0).reset(x), x)
    assert out.tolist() == [1.0]
    raises_naming(lambda: Latency(-1), "ticks = -1", ">= 0")
    raises_naming(lambda: Latency(1.5), "ticks = 1.5")
    raises_naming(lambda: Latency(2).step(Latency(1).reset(x), x), "holding 1 values", "expected 2")
    raises_naming(lambda: Latency(1).step(None, x), "state = None")


# ============================================================ FixedPointESN validation
def _layer(n=4, m=1, l=1, **over):
    rng = np.random.default_rng(0)
    layer = dict(W=0.2 * rng.standard_normal((n, n)), W_in=rng.uniform(-1, 1, (n, 2 * m)),
                 b=rng.uniform(-0.5, 0.5, n), c=24e-6, W_out=rng.uniform(-1e-3, 1e-3, (l, n)))
    layer.update(over)
    return layer


class _Layer:  # attribute access works as well as keys
    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_from_layers_accepts_objects_and_defaults_to_paper_design():
    esn = FixedPointESN.from_layers([_Layer(**_layer()), _layer(n=6)])
    assert esn.sizes == (4, 6) and esn.n_outputs == 1 and esn.n_inputs == 1 and esn.n_layers == 2
    assert esn.lut.address_bits == 10 and esn.dt_clk == 1e-6
    assert esn.state_fmt == QFormat(32, 24) and esn.weight_fmt.word_bits == 32
    assert esn.a == (round(2**esn.weight_fmt.frac_bits / 24),) * 2
    state = esn.reset()
    assert isinstance(state, FixedPointState) and state.overflows == 0
    assert [u.tolist() for u in state.u] == [[0] * 4, [0] * 6]


def test_out_fmt_is_fitted_so_the_output_cannot_saturate():
    layer = _layer(n=8, b=np.full(8, 3.0), W_out=np.full((1, 8), 0.1))  # states run to ~ +1
    esn = FixedPointESN.from_layers([layer, layer])
    bound = 2 * 8 * 0.1  # |v| <= sum |W_out| for |u| <= 1
    assert esn.out_fmt.max_value >= bound > esn.out_fmt.max_value / 2
    by_weight = FixedPointESN.from_layers([layer, layer], out_fmt=QFormat.fitting(0.1, 32))
    assert by_weight.out_fmt.frac_bits == 32  # finer, but |v| may pass its +-0.5
    y = np.ones((300, 1))
    v, state = esn.run(esn.reset(), y, y)
    assert state.overflows == 0 and esn.out_fmt.to_float(v[-1])[0] > 1.5
    _, state = by_weight.run(by_weight.reset(), y, y)
    assert state.overflows > 0


def test_with_readout_rewrites_only_w_out():
    esn = FixedPointESN.from_layers([_layer()], out_fmt=QFormat(32, 30))
    new = esn.with_readout([np.full((1, 4), 0.5)])
    assert new.W_out[0].tolist() == [[2**29] * 4] and np.array_equal(new.W[0], esn.W[0])
    assert esn.W_out[0].tolist() != new.W_out[0].tolist()
    raises_naming(lambda: esn.with_readout([np.full((1, 4), 5.0)]), "layer 0 W_out", "|5|", "Q1.30")
    raises_naming(lambda: esn.with_readout([]), "needs 1 matrices")
    raises_naming(lambda: esn.with_readout([np.zeros((1, 3))]), "W_out has shape (1, 3)", "(l, 4)")


def test_from_layers_rejects_bad_layers():
    F = FixedPointESN.from_layers
    bad = dict(_layer())
    del bad["c"]
    raises_naming(lambda: F([bad]), "layer 0 has no 'c'")
    raises_naming(lambda: F([_Layer(W=np.eye(2))]), "has no attribute 'W_in'")
    raises_naming(lambda: F([]), "non-empty sequence")
    raises_naming(lambda: F(_layer()), "non-empty sequence")
    raises_naming(lambda: F([_layer(W=np.zeros((4, 3)))]), "W has shape (4, 3)", "square")
    raises_naming(lambda: F([_layer(W_in=np.zeros((4, 3)))]), "W_in has shape (4, 3)", "(4, 2m)")
    raises_naming(lambda: F([_layer(b=np.zeros(5))]), "b has shape (5,)", "(4,)")
    raises_naming(lambda: F([_layer(W_out=np.zeros((1, 5)))]), "W_out has shape (1, 5)")
    raises_naming(lambda: F([_layer(), _layer(m=2)]), "layer 1 W_in has 4 columns", "layer 0 has 2")
    raises_naming(lambda: F([_layer(), _layer(l=2)]), "layer 1 W_out has 2 rows")
    raises_naming(lambda: F([_layer(W=np.full((4, 4), np.nan))]), "layer 0 W", "non-finite")
    raises_naming(lambda: F([_layer(W="x")]), "layer 0 W = 'x'")
    raises_naming(lambda: F([_layer(c=0.0)]), "c = 0.0", "> 0")
    raises_naming(lambda: F([_layer(c=-24e-6)]), "c = -2.4e-05")
    raises_naming(lambda: F([_layer(c="24us")]), "c = '24us'")
    raises_naming(lambda: F([_layer(c=5e-7)]), "c = 5e-07 s", "dt_clk = 1e-06", "dt_clk <= c")
    raises_naming(lambda: F([_layer()], dt_clk=0.0), "dt_clk = 0.0")
    raises_naming(lambda: F([_layer()], state_fmt="Q7.24"), "state_fmt = 'Q7.24'")
    raises_naming(lambda: F([_layer()], weight_fmt=16), "weight_fmt = 16")


def test_from_layers_rejects_formats_that_cannot_hold_the_design():
    F = FixedPointESN.from_layers
    raises_naming(lambda: F([_layer(W=np.full((4, 4), 100.0))], weight_fmt=QFormat(16, 12)),
                  "layer 0 W reaches |100|", "Q3.12", "QFormat.fitting(100, 16)")
    raises_naming(lambda: F([_layer(W_out=np.full((1, 4), 9.0))], out_fmt=QFormat(16, 14)),
                  "layer 0 W_out reaches |9|")
    raises_naming(lambda: F([_layer()], weight_fmt=QFormat(16, 2)), "dt_clk/c = 0.0416667",
                  "rounds to zero")
    raises_naming(lambda: F([_layer()], state_fmt=QFormat(40, 30), weight_fmt=QFormat(32, 20)),
                  "weight_fmt word_bits = 32", "state_fmt word_bits = 40", "<= 64")
    raises_naming(lambda: F([_layer()], state_fmt=QFormat(40, 30), out_fmt=QFormat(32, 20),
                            weight_fmt=QFormat(24, 20)), "out_fmt word_bits = 32")
    raises_naming(lambda: F([_layer(W=0.01 * np.eye(4), W_in=np.zeros((4, 2)), b=np.zeros(4))],
                            weight_fmt=QFormat(32, 31)),
                  "weight_fmt frac_bits = 31", "<= 62")
    raises_naming(lambda: F([_layer()], lut=TanhLUT(10, 4.0, fmt=QFormat(32, 16))),
                  "lut fmt = Q15.16", "24 fraction bits")
    raises_naming(lambda: F([_layer()], lut="tanh"), "lut = 'tanh'", "TanhLUT")


def test_direct_construction_validates_words():
    esn = FixedPointESN.from_layers([_layer()])
    fields = dict(W=esn.W, W_in=esn.W_in, b=esn.b, a=esn.a, W_out=esn.W_out, state_fmt=esn.state_fmt,
                  weight_fmt=esn.weight_fmt, out_fmt=esn.out_fmt, lut=esn.lut)
    rebuilt = FixedPointESN(**fields)
    assert rebuilt.accumulator_bits == esn.accumulator_bits
    raises_naming(lambda: FixedPointESN(**{**fields, "a": (0,)}), "layer 0 a = 0", "1..2**30")
    raises_naming(lambda: FixedPointESN(**{**fields, "W": (esn.W[0].astype(float),)}),
                  "layer 0 W must hold integer words", "float64")
    raises_naming(lambda: FixedPointESN(**{**fields, "W_out": (esn.W_out[0] * 0 + 2**40,)}),
                  "layer 0 W_out holds the word 1099511627776")
    raises_naming(lambda: FixedPointESN(**{**fields, "b": ()}), "b = tuple must be a non-empty")
    raises_naming(lambda: FixedPointESN(**{**fields, "b": esn.b * 2}), "b has 2 layers, W has 1")
    raises_naming(lambda: FixedPointESN(**{**fields, "dt_clk": -1.0}), "dt_clk = -1.0")
    raises_naming(lambda: FixedPointESN(**{**fields, "out_fmt": None}), "out_fmt = None")


def test_step_rejects_bad_inputs_and_states():
    esn = FixedPointESN.from_layers([_layer()])
    state = esn.reset()
    raises_naming(lambda: esn.step(state, [0.1, 0.2], [0.1]), "y of shape (2,)", "expected (1,)")
    raises_naming(lambda: esn.step(state, [0.1], np.array(["a"])), "r of dtype <U1")
    raises_naming(lambda: esn.step((np.zeros(4, dtype=np.int64),), [0.1], [0.1]), "state = tuple")
    raises_naming(lambda: esn.step(FixedPointState((np.zeros(3, dtype=np.int64),)), [0.1], [0.1]),
                  "state layer 0 has shape (3,)")
    raises_naming(lambda: esn.step(FixedPointState((np.full(4, 2**40),)), [0.1], [0.1]),
                  "outside Q7.24")
    raises_naming(lambda: esn.step(state, [np.inf], [0.0]), "inf")
    raises_naming(lambda: esn.run(state, np.zeros((5, 1)), np.zeros((4, 1))), "y of shape (5, 1)")


# ============================================================================ export
def _export_design(seed=9):
    rng = np.random.default_rng(seed)
    layers = random_layers(rng, (6, 4), 2, 2)
    return FixedPointESN.from_layers(layers, state_fmt=QFormat(32, 24),
                                     out_fmt=QFormat(16, 14), lut=TanhLUT(6, 4.0, fmt=QFormat(32, 24)))


def test_mem_files_round_trip(tmp_path):
    esn = _export_design()
    written = export_mem(esn, tmp_path / "mem")
    manifest = json.loads(written["manifest"].read_text())
    assert manifest["order"] == "row-major"
    arrays = {f"layer{i}_{n}": getattr(esn, n)[i] for i in range(2) for n in ("W", "W_in", "b", "W_out")}
    arrays.update({f"layer{i}_a": np.array([esn.a[i]]) for i in range(2)}, lut=esn.lut.table)
    assert set(arrays) == set(manifest["arrays"]) == set(written) - {"manifest"}
    for name, arr in arrays.items():
        info = manifest["arrays"][name]
        digits = math.ceil(info["word_bits"] / 4)
        hex_lines = written[name]["hex"].read_text().splitlines()
        assert all(re.fullmatch(f"[0-9A-F]{{{digits}}}", line) for line in hex_lines)
        assert written[name]["mem"].read_text().splitlines()[1] == "@00000000"
        for kind in ("hex", "mem"):
            back = read_hex(written[name][kind], info["word_bits"]).reshape(info["shape"])
            assert np.array_equal(back, arr), (name, kind)
    # two's complement at the word width: the first negative W_out word
    w = esn.W_out[0].ravel()
    k = int(np.flatnonzero(w < 0)[0])
    assert written["layer0_W_out"]["hex"].read_text().splitlines()[k] == f"{int(w[k]) & 0xFFFF:04X}"
    # the design rebuilt from its memory files is the same machine
    load = lambda n: read_hex(written[n]["hex"], manifest["arrays"][n]["word_bits"]).reshape(
        manifest["arrays"][n]["shape"])
    per_layer = {n: tuple(load(f"layer{i}_{n}") for i in range(2)) for n in ("W", "W_in", "b", "W_out")}
    rebuilt = FixedPointESN(**per_layer, a=tuple(int(load(f"layer{i}_a")[0]) for i in range(2)),
                            state_fmt=esn.state_fmt, weight_fmt=esn.weight_fmt, out_fmt=esn.out_fmt,
                            lut=esn.lut)
    y = np.random.default_rng(0).uniform(-1, 1, (30, 2))
    assert np.array_equal(rebuilt.run(rebuilt.reset(), y, y)[0], esn.run(esn.reset(), y, y)[0])


def test_read_hex_rejects_malformed_files(tmp_path):
    path = tmp_path / "x.hex"
    path.write_text("0FF\nXYZ\n")
    raises_naming(lambda: read_hex(path, 12), "x.hex:2", "'XYZ'")
    path.write_text("1FFF\n")
    raises_naming(lambda: read_hex(path, 12), "'1FFF'", "12-bit")
    path.write_text("@0\n001\n@5\n002\n")
    raises_naming(lambda: read_hex(path, 12), "'@5'", "next word 1")
    path.write_text("// c\n@0\nFFF 7FF\n")
    assert read_hex(path, 12).tolist() == [-1, 2047]
    raises_naming(lambda: read_hex(path, 1), "word_bits = 1")


needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")


@needs_gcc
def test_c_header_compiles(tmp_path):
    esn = _export_design()
    header = export_c_header(esn, tmp_path / "desn.h")
    main = tmp_path / "main.c"
    main.write_text('#include "desn.h"\nint main(void) { return (int)desn_lut[0] + DESN_LAYER0_A * 0; }\n')
    for source in (main, header):
        result = subprocess.run(
            ["gcc", "-fsyntax-only", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror",
             *(["-x", "c"] if source == header else []), str(source)],
            capture_output=True, text=True, cwd=tmp_path)
        assert result.returncode == 0, result.stderr
    raises_naming(lambda: export_c_header(esn, tmp_path / "x.h", prefix="2bad"), "prefix = '2bad'")


C_TICK = r"""
#include <stdio.h>
#include "desn.h"
typedef __int128 i128;
static i128 rnd(i128 x, int s) { return s <= 0 ? x * ((i128)1 << -s) : (x + ((i128)1 << (s - 1))) >> s; }
static i128 sat(i128 x, int w) {
    i128 hi = ((i128)1 << (w - 1)) - 1, lo = -((i128)1 << (w - 1));
    return x > hi ? hi : (x < lo ? lo : x);
}
static int addr(i128 pre) {
    i128 i = rnd(pre, DESN_LUT_SHIFT);
    if (i < -DESN_LUT_HALF) i = -DESN_LUT_HALF;
    if (i > DESN_LUT_HALF - 1) i = DESN_LUT_HALF - 1;
    return (int)(i + DESN_LUT_HALF);
}
#define M2 (2 * DESN_N_OUTPUTS)
#define LAYER(I) do { \
    for (int k = 0; k < DESN_N_INPUTS; k++) \
        for (int j = 0; j < DESN_LAYER##I##_N; j++) v[k] += (i128)desn_layer##I##_W_out[k][j] * u##I[j]; \
    for (int i = 0; i < DESN_LAYER##I##_N; i++) { \
        i128 acc = (i128)desn_layer##I##_b[i] << DESN_STATE_FRAC_BITS; \
        for (int j = 0; j < DESN_LAYER##I##_N; j++) acc += (i128)desn_layer##I##_W[i][j] * u##I[j]; \
        for (int k = 0; k < M2; k++) acc += (i128)desn_layer##I##_W_in[i][k] * z[k]; \
        i128 pre = sat(rnd(acc, DESN_WEIGHT_FRAC_BITS), DESN_STATE_WORD_BITS); \
        i128 t = desn_lut[addr(pre)]; \
        i128 inc = rnd((i128)DESN_LAYER##I##_A * (t - u##I[i]), DESN_WEIGHT_FRAC_BITS); \
        n##I[i] = (long long)sat(u##I[i] + inc, DESN_STATE_WORD_BITS); \
    } \
    for (int i = 0; i < DESN_LAYER##I##_N; i++) u##I[i] = n##I[i]; \
} while (0)
int main(void) {
    long long u0[DESN_LAYER0_N] = {0}, u1[DESN_LAYER1_N] = {0}, n0[DESN_LAYER0_N], n1[DESN_LAYER1_N];
    long long z[M2];
    int ticks;
    if (scanf("%d", &ticks) != 1) return 1;
    for (int tick = 0; tick < ticks; tick++) {
        for (int k = 0; k < M2; k++) if (scanf("%lld", &z[k]) != 1) return 1;
        i128 v[DESN_N_INPUTS] = {0};
        LAYER(0);
        LAYER(1);
        for (int k = 0; k < DESN_N_INPUTS; k++)
            printf("%lld ", (long long)sat(rnd(v[k], DESN_STATE_FRAC_BITS), DESN_OUT_WORD_BITS));
        printf("\n");
    }
    return 0;
}
"""


@needs_gcc
def test_c_header_drives_a_c_tick_that_matches_bit_for_bit(tmp_path):
    """A C implementation of the tick over the exported tables gives the same words."""
    esn = _export_design()
    assert esn.state_fmt.rounding == esn.out_fmt.rounding == "nearest"
    export_c_header(esn, tmp_path / "desn.h")
    (tmp_path / "tick.c").write_text(C_TICK)
    build = subprocess.run(["gcc", "-std=gnu99", "-O1", "-o", "tick", "tick.c"],
                           capture_output=True, text=True, cwd=tmp_path)
    assert build.returncode == 0, build.stderr
    rng = np.random.default_rng(10)
    y = input_words(rng, 200, 2, esn.state_fmt, wild=0.02)
    r = input_words(rng, 200, 2, esn.state_fmt, wild=0.02)
    stdin = f"{len(y)}\n" + "\n".join(" ".join(map(str, row)) for row in np.hstack([y, r]).tolist())
    run = subprocess.run([str(tmp_path / "tick")], input=stdin, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    c_words = [list(map(int, line.split())) for line in run.stdout.splitlines()]
    py_words, _ = esn.run(esn.reset(), y, r)
    assert c_words == py_words.tolist()


def test_resource_estimate_counts_by_hand():
    W = np.array([[0, 1, 0], [0, 0, 2], [3, 0, 0]]) * 2**20  # 3 nonzero recurrent weights
    W_in = np.array([[1, 0], [0, 0], [1, 1]]) * 2**20  # 3 nonzero input weights
    sf, wf, of = QFormat(32, 24), QFormat(32, 20), QFormat(16, 14)
    esn = FixedPointESN(W=(W,), W_in=(W_in,), b=(np.zeros(3, dtype=np.int64),), a=(2**15,),
                        W_out=(np.ones((2, 3), dtype=np.int64),), state_fmt=sf, weight_fmt=wf,
                        out_fmt=of, lut=TanhLUT(10, 4.0, fmt=sf))
    est = resource_estimate(esn)
    assert est["products_per_tick"] == 3 + 3 + 3 + 2 * 3 == est["multipliers_parallel"]
    assert est["multipliers_parallel_dense"] == 9 + 6 + 3 + 6
    assert est["dsp18_parallel"] == (3 + 3 + 3) * 4 + 6 * 2
    assert est["multipliers_one_mac"] == 1 and est["cycles_per_tick_one_mac"] == 15
    assert est["fabric_clock_hz_one_mac"] == pytest.approx(15e6)
    assert est["multipliers_row_mac"] == 3 + 2 and est["cycles_per_tick_row_mac"] == max(3 + 1, 3)  # longest row: 1 + 2 nonzeros
    assert est["W_out_ram_bits"] == 2 * 3 * 16
    assert est["lut_bits"] == 1024 * 32
    assert est["hardcoded_weight_bits"] == (9 + 6 + 3 + 1) * 32
    assert est["total_weight_bits"] == (9 + 6 + 3 + 1) * 32 + 96
    assert est["state_register_bits"] == 3 * 32
    # acc bound: row 3 = (3 + 1 + 1) * 2**20 * 2**31 -> 55 bits + sign
    assert est["accumulator_bits"] == (5 * 2**51).bit_length() + 1
    assert est["output_accumulator_bits"] == (3 * esn.state_bound).bit_length() + 1
    raises_naming(lambda: resource_estimate("esn"), "FixedPointESN", "str")


# ======================================================================= conventions
def _documented_parameters(obj):
    """Names listed as ``name : type`` (or ``a, b : type``) lines in a numpydoc docstring."""
    doc = inspect.getdoc(obj) or ""
    return {name for group in re.findall(r"^(\w+(?:, \w+)*) :", doc, flags=re.M)
            for name in group.split(", ")}


def test_every_public_argument_is_documented():
    missing = []
    for name in hw.__all__:
        obj = getattr(hw, name)
        if not callable(obj):
            continue
        targets = [(name, obj)]
        if inspect.isclass(obj):
            targets += [(f"{name}.{m}", f) for m, f in vars(obj).items()
                        if not m.startswith("_") and callable(getattr(f, "__func__", f))]
        for label, target in targets:
            fn = getattr(target, "__func__", target)
            params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
            if inspect.isclass(target):
                params = [p for p in params if not p.startswith("_")]
            documented = _documented_parameters(target)
            missing += [f"{label}({p})" for p in params if p not in documented]
    assert not missing, missing


def test_public_names_are_reexported_from_private_modules():
    for name in hw.__all__:
        obj = getattr(hw, name)
        module = getattr(obj, "__module__", "toolkit.hardware._")
        assert module.startswith("toolkit.hardware._"), (name, module)
