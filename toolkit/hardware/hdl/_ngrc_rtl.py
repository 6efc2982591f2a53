# mypy: disable-error-code="import-untyped, import-not-found"
# (amaranth, the optional fpga extra, ships no type information)
"""The Amaranth logic of one :class:`~toolkit.hardware.hdl.NGRCDesign` (imported only on use).

The design's lanes run its static program (see
:mod:`toolkit.hardware.hdl._ngrc`)::

    stage 1 (cycle t)     per lane: opA, opB <- the operands of its step of bundle t
    stage 2 (cycle t + 1) per lane: prod <- opA * opB (exact, registered)
    stage 3 (cycle t + 2) each step's destination <- f(its lane's prod):
        z      z[j]    <- fit(round(prod >> fw))           (+ the ADC code's overflow flag)
        mono   mono[j] <- fit(round(prod >> fs))
        law    acc     <- (first ? 0 : acc) + prod          (the lane's accumulator)
        sum    u[i]    <- clip(fit(round((acc_0 + ... + acc_{L-1}) >> shift)))
        taps   the tap ring shifts (or fills, on the first evaluation) with z[0 .. m)
        dac    code[i] <- clip(floor((prod + C) >> S)) + corrections    (prod = u[i] K)

Rounding and saturation are those of the formats (the same helpers as the dESN's
logic, :mod:`toolkit.hardware.hdl._rtl`); overflow events are counted.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from toolkit.hardware.hdl._rtl import INSTALL_HINT, _bits_signed, _fit, _round_shift
from toolkit._errors import ConfigError

if TYPE_CHECKING:
    from toolkit.hardware.hdl._ngrc import NGRCDesign

try:
    from amaranth.hdl import Const, Elaboratable, Module, Mux, Signal, signed, unsigned
    from amaranth.lib.memory import Memory
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ConfigError(INSTALL_HINT) from exc


class NGRCTick(Elaboratable):
    """The generated NG-RC evaluation (ports in :mod:`toolkit.hardware.hdl._ngrc`).

    Parameters
    ----------
    design : NGRCDesign
        What to generate.
    """

    def __init__(self, design: NGRCDesign) -> None:
        self.design = design
        ng = design.ngrc
        m, l = design.m, design.l
        self.sf, self.wf, self.of = ng.state_fmt, ng.weight_fmt, ng.out_fmt
        self.adc_code = [Signal(unsigned(design.adc[j].bits), name=f"adc_code{j}") for j in range(m)]
        self.ref_word = [Signal(signed(self.sf.word_bits), name=f"ref_word{j}") for j in range(2 * m)]
        self.start = Signal()
        self.done = Signal()
        self.filled = Signal()
        self.u_word = [Signal(signed(self.of.word_bits), name=f"u_word{i}") for i in range(l)]
        self.dac_code = [Signal(unsigned(design.dac.bits), name=f"dac_code{i}", init=design.dac.zero_code)
                         for i in range(l)]
        self.overflows = Signal(32)

    def ports(self) -> list[Any]:
        """Every port, for the Verilog back end."""
        return [*self.adc_code, *self.ref_word, self.start, self.done, self.filled, *self.u_word,
                *self.dac_code, self.overflows]

    def elaborate(self, platform: Any) -> Module:
        d, ng = self.design, self.design.ngrc
        m = d.m
        sf, wf, of = self.sf, self.wf, self.of
        fs, fw = sf.frac_bits, wf.frac_bits
        mod = Module()
        W = sf.word_bits

        # ADC code -> state word (affine, or a ROM of the words and their overflow flags)
        adc_w, adc_o = [], []
        for j, amap in enumerate(d.adc):
            if amap.is_affine:
                adc_w.append(amap.offset + amap.slope * self.adc_code[j])
                adc_o.append(Const(0, 1))
            else:
                rom = Memory(shape=signed(W), depth=1 << amap.bits, init=[int(v) for v in amap.words])
                orom = Memory(shape=1, depth=1 << amap.bits, init=[int(v) for v in amap.overflow])
                mod.submodules[f"adc_rom{j}"], mod.submodules[f"adc_orom{j}"] = rom, orom
                rp, op = rom.read_port(domain="comb"), orom.read_port(domain="comb")
                mod.d.comb += [rp.addr.eq(self.adc_code[j]), op.addr.eq(self.adc_code[j])]
                adc_w.append(rp.data)
                adc_o.append(op.data)
        in_word = adc_w + list(self.ref_word)
        in_over = adc_o + [Const(0, 1)] * (2 * m)

        z = [Signal(signed(W), name=f"z{j}") for j in range(3 * m)]
        H = ng.history
        taps = [[Signal(signed(W), name=f"tap{r}_{j}") for j in range(m)] for r in range(H + 1)]
        lin = [taps[H - jk * ng.s][jj] for jk in range(ng.k) for jj in range(m)]
        mono = [Signal(signed(W), name=f"mono{j}") for j in range(len(ng.exponents))]
        feats = (([Const(1 << fs, signed(W + 1))] if ng.constant else []) + lin + mono + z[m:])
        u = self.u_word

        a_bits = max(W, of.word_bits) + 1
        b_bits = max(wf.word_bits, d.dac.K.bit_length()) + 1
        L = d.lanes
        opA = [Signal(signed(a_bits), name=f"opA{k}") for k in range(L)]
        opB = [Signal(signed(b_bits), name=f"opB{k}") for k in range(L)]
        prod = [Signal(signed(a_bits + b_bits), name=f"prod{k}") for k in range(L)]
        lo_acc, hi_acc = _law_range(ng)
        acc = [Signal(signed(_bits_signed(lo_acc, hi_acc) + 1), name=f"acc{k}") for k in range(L)]

        prog = d.program
        pc = Signal(range(len(prog) + 1))
        busy = Signal()
        s2_valid, s3_valid = Signal(), Signal()
        s2_pc, s3_pc = Signal(range(len(prog))), Signal(range(len(prog)))
        flags: list[Any] = []  # this cycle's overflow events, summed into the counter
        mod.d.sync += [self.done.eq(0), s2_valid.eq(0), s3_valid.eq(s2_valid), s3_pc.eq(s2_pc)]
        mod.d.sync += [prod[k].eq(opA[k] * opB[k]) for k in range(L)]  # stage 2: the products

        with mod.If(self.start & ~busy):
            mod.d.sync += [pc.eq(0), busy.eq(1)]
        with mod.Elif(busy):
            with mod.If(pc == len(prog)):
                mod.d.sync += busy.eq(0)
            with mod.Else():
                mod.d.sync += [s2_valid.eq(1), s2_pc.eq(pc), pc.eq(pc + 1)]
                with mod.Switch(pc):  # stage 1: the operands of the cycle's steps
                    for t, bundle in enumerate(prog):
                        with mod.Case(t):
                            for st in bundle:
                                a, b = _operands(st, ng, in_word, lin, mono, feats, u, d.dac.K)
                                if a is not None:
                                    mod.d.sync += [opA[st.lane].eq(a), opB[st.lane].eq(b)]

        shift_o = wf.frac_bits + sf.frac_bits - of.frac_bits
        with mod.If(s3_valid):
            with mod.Switch(s3_pc):  # stage 3: the destinations
                for t, bundle in enumerate(prog):
                    with mod.Case(t):
                        events = []
                        for st in bundle:
                            P, tag = prod[st.lane], f"{t}_{st.lane}"
                            if st.kind == "z":
                                w, o = _fit(mod, _round_shift(P, fw, sf.rounding), sf, f"z{tag}")
                                mod.d.sync += z[st.index].eq(w)
                                events += [o, in_over[st.index]]
                            elif st.kind == "taps":
                                with mod.If(self.filled):
                                    for r in range(H):
                                        mod.d.sync += [taps[r][j].eq(taps[r + 1][j]) for j in range(m)]
                                    mod.d.sync += [taps[H][j].eq(z[j]) for j in range(m)]
                                with mod.Else():
                                    mod.d.sync += [taps[r][j].eq(z[j]) for r in range(H + 1) for j in range(m)]
                                    mod.d.sync += self.filled.eq(1)
                            elif st.kind == "mono":
                                w, o = _fit(mod, _round_shift(P, fs, sf.rounding), sf, f"mono{tag}")
                                mod.d.sync += mono[st.index].eq(w)
                                events.append(o)
                            elif st.kind == "law":
                                mod.d.sync += acc[st.lane].eq(P if st.first else acc[st.lane] + P)
                            elif st.kind == "sum":
                                used = min(L, ng.n_features + 2 * m)
                                total = Signal(signed(len(acc[0]) + used.bit_length()), name=f"sum{tag}")
                                mod.d.comb += total.eq(sum(acc[k] for k in range(used)))
                                w, o = _fit(mod, _round_shift(total, shift_o, of.rounding), of, f"u{tag}")
                                if ng.u_max is not None:
                                    w = Mux(w > ng.u_max, ng.u_max, Mux(w < -ng.u_max, -ng.u_max, w))
                                mod.d.sync += u[st.index].eq(w)
                                events.append(o)
                            elif st.kind == "dac":
                                mod.d.sync += self.dac_code[st.index].eq(_dac_code(mod, d.dac, P, u[st.index], tag))
                        if events:
                            flags.append((t, events))
                        if t == len(prog) - 1:
                            mod.d.sync += self.done.eq(1)
        count = Signal(8)
        mod.d.comb += count.eq(0)
        with mod.If(s3_valid):
            with mod.Switch(s3_pc):
                for t, events in flags:
                    with mod.Case(t):
                        mod.d.comb += count.eq(sum(events))
        mod.d.sync += self.overflows.eq(self.overflows + count)
        return mod


def _operands(st: Any, ng: Any, in_word: list, lin: list, mono: list, feats: list, u: list,
              dac_k: int) -> tuple[Any, Any]:
    """The two multiplier operands of a step (``(None, None)``: the step multiplies nothing)."""
    if st.kind == "z":
        return in_word[st.index], Const(ng.scale, signed(ng.weight_fmt.word_bits + 1))
    if st.kind == "mono":
        pre, last = ng.prefixes[st.index]
        return (lin[-1 - pre] if pre < 0 else mono[pre]), lin[last]
    if st.kind == "law":
        return feats[st.index], Const(int(ng.G[st.row, st.index]), signed(ng.weight_fmt.word_bits + 1))
    if st.kind == "dac":
        return u[st.index], Const(dac_k, signed(dac_k.bit_length() + 1))
    return None, None


def _law_range(ng: Any) -> tuple[int, int]:
    """Bounds of the law's exact accumulator over features in the state range."""
    x_max = 1 << (ng.state_fmt.word_bits - 1)
    bound = max(sum(abs(int(g)) for g in row) for row in ng.G) * x_max
    return -bound, bound


def _dac_code(mod: Module, dmap: Any, vk: Any, v: Any, t: Any) -> Any:
    """The DAC map of :class:`~toolkit.hardware.hdl.DacMap` of the output word ``v``, given
    the product ``vk = v K``."""
    raw = Signal(signed(len(vk) + 2 + max(dmap.C.bit_length(), 1)), name=f"dac_raw{t}")
    mod.d.comb += raw.eq((vk + dmap.C) >> dmap.S)
    code = Signal(signed(dmap.bits + 2), name=f"dac_clip{t}")
    mod.d.comb += code.eq(Mux(raw < 0, 0, Mux(raw > dmap.top, dmap.top, raw)))
    out = code
    for lo, hi, delta in dmap.corrections:
        out = out + Mux((v >= lo) & (v < hi), delta, 0)
    return out
