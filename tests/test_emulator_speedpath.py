"""The NG-RC in the compiled board emulator: bit for bit the Python path.

``HardwareModel.run`` of a :class:`FixedPointNGRC` now runs inside the emulator's kernel
(ADC, the integer NG-RC evaluation, solve time, DAC, latency ring, RK4 circuit). The
reference is the Python path it replaced: ``HardwareModel.step`` calling
``FixedPointNGRC.step`` through ``toolkit.sim.simulate`` (reached here by hiding the
controller's type). Both must give the same ADC codes, DAC codes (currents), overflow
count and tap registers, tick by tick; the plant states agree to rounding (the two
paths integrate the circuit with different compiled code, ~1e-16 per step, and the
loop here is stable, so the difference stays far below an ADC step).
"""

from __future__ import annotations

import numpy as np
import pytest

from toolkit import Piecewise
from toolkit.experiments import circuit_plant, positive_uss
from toolkit.hardware import (ADC, DAC, EmulatorState, FixedPointNGRC, HardwareModel, QFormat,
                              VoltageToCurrent)
from toolkit.rc import CIRCUIT_NGRC, fit_ngrc


class Shim:
    """Hides the FixedPointNGRC type so that HardwareModel takes the Python path."""

    def __init__(self, ctrl):
        self.c, self.n_inputs, self.n_outputs = ctrl, ctrl.n_inputs, ctrl.n_outputs
        self.dt, self.needs = ctrl.dt, ctrl.needs

    def reset(self, seed=None):
        return self.c.reset(seed)

    def step(self, state, t, y, reference):
        return self.c.step(state, t, y, reference)


@pytest.fixture(scope="module")
def plant():
    return circuit_plant()


@pytest.fixture(scope="module")
def reference(plant):
    uss = positive_uss(plant)
    return Piecewise([uss.y, -uss.y], dwell=400e-6, transition=100e-6)


@pytest.fixture(scope="module")
def fitted(plant):
    return fit_ngrc(plant, None, dict(CIRCUIT_NGRC, T_train=1024e-6), seed=0)


def _python_taps(inner):
    return np.asarray(inner.taps)  # oldest first


def _compiled_taps(state: EmulatorState):
    newest = int(state.regs[0])
    return np.roll(state.taps, -(newest + 1), axis=0)  # oldest first


def _same(a, b, hw):
    assert a.status == b.status == "ok"
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.y, b.y)          # the same ADC codes every tick
    np.testing.assert_array_equal(a.v, b.v)          # the same DAC codes every tick
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-9)
    inner = b.final_state.controller_state[1].inner  # FixedPointNGRCState of the reference
    assert a.final_state.overflows == inner.overflows
    np.testing.assert_array_equal(_compiled_taps(a.final_state), _python_taps(inner))


def test_board_ngrc_is_the_python_path_for_1000_ticks(plant, reference, fitted):
    fx = FixedPointNGRC.from_controller(fitted)
    hw = HardwareModel(fx, latency=1, solve_time=1e-6)  # the board's tick of computation
    x0 = positive_uss(plant).x
    a = hw.run(plant, reference, duration=1000e-6, x0=x0, seed=0)
    b = hw.with_controller(Shim(fx)).run(plant, reference, duration=1000e-6, x0=x0, seed=0)
    assert isinstance(a.final_state, EmulatorState)  # the compiled loop ran
    _same(a, b, hw)
    assert np.ptp(a.v) > 0  # it acted
    # it controls: the second half follows the switching reference (measured 21.7 mV mean
    # |y - r| with the transitions; the free circuit is ~0.5 V from it)
    err = np.abs(a.y - a.r)[500:].mean()
    assert err < 0.05, err
    # a continued run equals one run
    c1 = hw.run(plant, reference, duration=400e-6, x0=x0, seed=0)
    c2 = hw.run(plant, reference, duration=600e-6, state=c1.final_state)
    np.testing.assert_array_equal(np.concatenate([c1.v, c2.v]), a.v)


@pytest.mark.parametrize("state_fmt, out_fmt, latency, solve_time, dt, sample_rate", [
    (QFormat(32, 24), None, 0, None, 1e-6, 1e6),                              # no solve delay
    (QFormat(32, 24, rounding="floor"), QFormat(24, 20), 2, 1e-6, 1e-6, 1e6),  # shift 34 >= 32
    (QFormat(32, 24, rounding="zero"), None, 1, 3e-6, 2e-6, 5e5),             # busy: solves skip
    (QFormat(20, 12, overflow="wrap"), QFormat(24, 22), 1, 1e-6, 1e-6, 1e6),
    (QFormat(16, 8, rounding="zero"), QFormat(20, 19), 0, 2e-6, 1e-6, 2.5e5),
])
def test_formats_timing_and_overflow_match_the_python_path(plant, reference, fitted, state_fmt,
                                                           out_fmt, latency, solve_time, dt,
                                                           sample_rate):
    ctrl = fitted
    if dt != ctrl.dt:
        ctrl = fit_ngrc(plant, None, dict(CIRCUIT_NGRC, T_train=512e-6, dt=dt), seed=1)
    kw = {} if out_fmt is None else {"out_fmt": out_fmt}
    fx = FixedPointNGRC.from_controller(ctrl, state_fmt=state_fmt, **kw)
    hw = HardwareModel(fx, adc=ADC(10, (-2.0, 2.0), sample_rate), dac=DAC(12, (-1.0, 1.0)),
                       latency=latency, v2i=VoltageToCurrent(1e-3), solve_time=solve_time)
    x0 = np.array([0.3, 0.05, 1e-4])  # off the target: the law acts from the first tick
    a = hw.run(plant, reference, duration=200e-6, x0=x0, seed=0)
    b = hw.with_controller(Shim(fx)).run(plant, reference, duration=200e-6, x0=x0, seed=0)
    assert isinstance(a.final_state, EmulatorState)
    _same(a, b, hw)
    assert np.count_nonzero(a.v) > 50  # the output words are not all rounded away


@pytest.mark.parametrize("overflow", ["saturate", "wrap"])
def test_narrow_words_overflow_and_are_counted_alike(plant, fitted, overflow):
    # Q2.5 words (+-4): a reference of 5 V saturates or wraps, and with it the law; both
    # paths must count the same events and clip alike
    from toolkit.references import Constant

    fx = FixedPointNGRC.from_controller(fitted, state_fmt=QFormat(8, 5, overflow=overflow))
    hw = HardwareModel(fx, solve_time=1e-6)
    ref = Constant([5.0, -5.0])
    x0 = positive_uss(plant).x
    a = hw.run(plant, ref, duration=150e-6, x0=x0, seed=0)
    b = hw.with_controller(Shim(fx)).run(plant, ref, duration=150e-6, x0=x0, seed=0)
    _same(a, b, hw)
    assert a.final_state.overflows > 0


def test_measured_solve_time_and_wide_words_keep_the_python_path(plant, fitted):
    fx = FixedPointNGRC.from_controller(fitted)
    hw = HardwareModel(fx, solve_time="measured")
    tr = hw.run(plant, positive_uss(plant).y, duration=5e-6, seed=0)
    assert not isinstance(tr.final_state, EmulatorState)
    wide = FixedPointNGRC.from_controller(fitted, state_fmt=QFormat(40, 30), weight_fmt=QFormat(24, 20))
    tr = HardwareModel(wide, solve_time=1e-6).run(plant, positive_uss(plant).y, duration=5e-6, seed=0)
    assert not isinstance(tr.final_state, EmulatorState)
