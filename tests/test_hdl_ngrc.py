"""The NG-RC evaluation as logic (toolkit.hardware.hdl): bit-exact against FixedPointNGRC.

Open loop (Amaranth's simulator): the output words, DAC codes and overflow counts of
every evaluation equal :meth:`FixedPointNGRC.step_words` for the paper's 32-bit format
and for narrow formats of every rounding and overflow mode, where features overflow.
Closed loop: the board emulator integrates the circuit and supplies the ADC codes, the
logic returns the DAC codes, for 1,000 ticks of the circuit's NG-RC holding its USS on
the paper's board (one tick of solve time, one of latency); every code and the overflow
count equal the emulator's own fixed-point loop.
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit import ConfigError
from toolkit.experiments import circuit_plant, noise_sigma
from toolkit.hardware import PAPER_BOARD, FixedPointESN, FixedPointNGRC, QFormat
from toolkit.hardware.hdl import build_ngrc_design, cosimulate_ngrc, simulate_ngrc_rtl
from toolkit.rc import CIRCUIT_NGRC, fit_ngrc
from toolkit.references import Constant

amaranth = pytest.importorskip("amaranth", reason='the HDL tools are not installed: pip install ".[fpga]"')


@pytest.fixture(scope="module")
def circuit():
    plant = circuit_plant()
    uss = [s for s in plant.steady_states() if s.x[0] > 0][0]
    ref = Constant(uss.y)
    noisy = plant.replace(measurement_noise=noise_sigma(13.1e-3))
    ctrl = fit_ngrc(noisy, ref, {**CIRCUIT_NGRC, "T_train": 4096e-6}, seed=0)
    return plant, uss, ref, ctrl


def _python_words(fx, hw, codes, refs):
    sf = fx.state_fmt
    state, us, overs = fx.reset(), [], []
    lo, lsb = hw.adc.v_range[0], hw.adc.lsb
    for c, r in zip(codes, refs):
        u, state = fx.step_words(state, lo + c * lsb, sf.to_float(r[:2]), sf.to_float(r[2:]))
        us.append(u)
        overs.append(state.overflows)
    return np.array(us), np.array(overs)


@pytest.mark.parametrize("fmt, codes_range, refs_range, lanes", [
    (QFormat(32, 24), (1500, 2600), 0.7, 1),                            # the paper's words
    (QFormat(32, 24), (1500, 2600), 0.7, 2),
    (QFormat(8, 5), (0, 4095), 3.0, 3),                                 # saturating features
    (QFormat(8, 5, rounding="floor", overflow="wrap"), (0, 4095), 3.0, 2),
    (QFormat(12, 6, rounding="zero"), (0, 4095), 3.0, 1),
])
def test_ngrc_logic_equals_the_fixed_point_evaluation(circuit, fmt, codes_range, refs_range, lanes):
    _, _, _, ctrl = circuit
    fx = FixedPointNGRC.from_controller(ctrl, state_fmt=fmt)
    hw = PAPER_BOARD.hardware_model(fx).replace(solve_time=1e-6)
    design = build_ngrc_design(fx, hw, lanes=lanes)
    rng = np.random.default_rng(0)
    T = 30
    codes = rng.integers(*codes_range, (T, 2))
    refs = fmt.to_words(rng.uniform(-refs_range, refs_range, (T, 4)))
    trace = simulate_ngrc_rtl(design, codes, refs)
    u, overs = _python_words(fx, hw, codes, refs)
    np.testing.assert_array_equal(trace.u_words, u)
    np.testing.assert_array_equal(trace.dac_codes, design.dac.code(u))
    np.testing.assert_array_equal(trace.overflows, overs)
    assert np.ptp(u) > 0
    if fmt.word_bits == 8:
        assert overs[-1] > 0  # the narrow formats do overflow, and count alike
    # 3m scale products, one per monomial, one per law column, the DAC map, over the lanes
    assert design.multiplies == 3 * 2 + len(fx.exponents) + fx.G.size + fx.n_inputs
    assert trace.cycles_per_eval == len(design.program) + 2  # three stages
    assert all(len(b) <= lanes and len({s.lane for s in b}) == len(b) for b in design.program)
    if lanes > 1:  # more lanes, fewer cycles
        assert design.cycles_per_eval < build_ngrc_design(fx, hw).cycles_per_eval


def test_ngrc_logic_in_closed_loop_with_the_circuit_equals_the_emulator(circuit):
    plant, uss, ref, ctrl = circuit
    fx = FixedPointNGRC.from_controller(ctrl)
    noise = noise_sigma(13.1e-3, PAPER_BOARD.adc())
    hw = PAPER_BOARD.hardware_model(fx, noise_rms=noise).replace(solve_time=1e-6)
    res = cosimulate_ngrc(build_ngrc_design(fx, hw, lanes=2), hw, plant, ref, ticks=1000, x0=uss.x, seed=0)
    assert res.identical and res.evaluations == 1000
    assert np.ptp(res.dac_rtl) > 10  # the logic acts: its codes move with the noise
    # and it holds the USS through the ADCs (the task's RMSE sits near the noise floor)
    volts = PAPER_BOARD.adc().v_range[0] + res.adc_rtl * PAPER_BOARD.adc().lsb
    assert np.sqrt(np.mean(np.sum((volts - uss.y) ** 2, axis=1))) < 0.03


def test_ngrc_design_refuses_what_it_cannot_build(circuit):
    _, _, ref, ctrl = circuit
    fx = FixedPointNGRC.from_controller(ctrl)
    with pytest.raises(ConfigError, match="needs a FixedPointNGRC"):
        build_ngrc_design(FixedPointESN)  # type: ignore[arg-type]
    wide = FixedPointNGRC.from_controller(ctrl, state_fmt=QFormat(40, 30))
    with pytest.raises(ConfigError, match="at most 32 bits"):
        build_ngrc_design(wide)
    with pytest.raises(ConfigError, match="lanes = 0"):
        build_ngrc_design(fx, lanes=0)
    design = build_ngrc_design(fx)
    with pytest.raises(ConfigError, match=r"shape \(T, 2\)"):
        simulate_ngrc_rtl(design, np.zeros((3, 3), int), np.zeros((3, 4), int))
    with pytest.raises(ConfigError, match="adc_codes must lie in 0..4095"):
        simulate_ngrc_rtl(design, np.full((2, 2), 5000), np.zeros((2, 4), int))
    hw = PAPER_BOARD.hardware_model(fx).replace(latency=0)
    with pytest.raises(ConfigError, match="no solve time and no latency"):
        cosimulate_ngrc(build_ngrc_design(fx, hw), hw, circuit_plant(), ref, ticks=10)


def test_desn_export_writes_an_ngrc_controllers_logic(circuit, tmp_path, capsys):
    from toolkit.cli import main
    from toolkit.hardware import design_from_controller
    from toolkit.rc import save_controller

    _, _, _, ctrl = circuit
    base = tmp_path / "ngrc"
    save_controller(ctrl, base)
    out, hdl = tmp_path / "exp", tmp_path / "hdl"
    assert main(["export", str(base), "--out", str(out), "--hdl", str(hdl), "--lanes", "2"]) == 0
    text = capsys.readouterr().out
    assert "NG-RC" in text and "cycles per evaluation" in text
    assert (out / "ngrc.h").exists() and (out / "resources.json").exists()
    verilog = (hdl / "ngrc_eval.v").read_text()
    assert "module ngrc_eval" in verilog and "dac_code0" in verilog
    assert "cycles from `start` to `done`" in (hdl / "README.md").read_text()
    # a bad part for --synth, and asking for a reservoir design from an NG-RC file, are one line
    assert main(["export", str(base), "--out", str(tmp_path / "exp2"), "--synth", "--part", "99k"]) == 2
    assert "Ecp5Part device = '99k'" in capsys.readouterr().err
    assert not (tmp_path / "exp2" / "ngrc.h").exists()  # refused before any work
    assert main(["export", str(base), "--out", str(tmp_path / "exp3"), "--hdl", str(hdl), "--lanes", "0"]) == 2
    assert "--lanes 0: must be 1..16" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="has no reservoir layers"):
        design_from_controller(base)
