"""The layered training protocol of the deep ESN with the fixed-point reservoirs in the loop.

As on the paper's board: the FPGA evaluates the reservoirs (forward Euler, 32-bit words,
tanh table) at the clock and drives the DAC with ``v_train`` (plus the output of the
layers already in control); a host collects the training layer's states and solves the
ridge regression for its ``W_out``, which it writes into the readout RAM
(:meth:`FixedPointESN.with_readout`). Layer ``i`` is trained while layers ``1..i-1``
control the plant towards the reference.

Pairing (the tick pipeline of :class:`~toolkit.hardware.FixedPointController`): the
state words before tick ``k`` were driven by ``y`` up to tick ``k - 1``; they are
regressed on the *commanded* exploration of tick ``k - d`` (``d = delta / T``), which
is the same timing as control, where the words before tick ``k`` (driven by ``y`` and
``r(t + delta)`` up to tick ``k - 1``) command tick ``k``. Latency and zero-order hold of
the loop are therefore part of what the readout learns.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit._errors import check
from toolkit.hardware._fixed import QFormat
from toolkit.hardware._fpga_esn import FixedPointESN
from toolkit.hardware._lut import TanhLUT
from toolkit.hardware._model import FixedPointController, HardwareModel, ticks_of

DEFAULT_OUT_RANGE = 8e-3  # amperes: W_out entries reach 1-3 mA (they cancel each other)


def weight_format(layers, word_bits: int, state_fmt: QFormat, dt_clk: float) -> QFormat:
    """The ``word_bits`` format with the most fraction bits for ``W``, ``W_in``, ``b``, ``dt/c``.

    Parameters
    ----------
    layers : sequence
        Objects or mappings with ``W``, ``W_in``, ``b`` and ``c``.
    word_bits : int
        Width of the hard-coded weights (at most ``64 - state_fmt.word_bits``).
    state_fmt : QFormat
        Its rounding and overflow modes are used; fraction bits are capped at
        ``62 - state_fmt.word_bits`` (the Euler product).
    dt_clk : float
        Clock period (``a = dt_clk / c`` is stored too).

    Returns
    -------
    QFormat
    """
    get = (lambda lay, k: lay[k]) if layers and isinstance(layers[0], dict) else getattr
    top = 0.0
    for lay in layers:
        for k in ("W", "W_in", "b"):
            arr = np.asarray(get(lay, k), float)
            top = max(top, float(np.max(np.abs(arr))) if arr.size else 0.0)
        top = max(top, dt_clk / float(get(lay, "c")))
    check(isinstance(word_bits, (int, np.integer)) and 2 <= word_bits <= 64 - state_fmt.word_bits,
          f"weight word_bits = {word_bits!r}: must be in 2..{64 - state_fmt.word_bits} "
          f"(64 - the state word of {state_fmt.word_bits} bits)")
    frac = max(0, min(int(word_bits), 62 - state_fmt.word_bits))
    return QFormat.fitting(top, int(word_bits), max_frac_bits=frac, rounding=state_fmt.rounding,
                           overflow=state_fmt.overflow)


class _HardwareTap:
    """Accumulates the ridge sums of the training layer from its state words."""

    def __init__(self, acc, explore, *, T: float, d: int, k0: int, k1: int, state_fmt: QFormat):
        self.acc, self.explore, self.T, self.d = acc, explore, T, d
        self.k0, self.k1, self.fmt = k0, k1, state_fmt

    def consume(self, k0: int, words: np.ndarray) -> None:
        ks = k0 + np.arange(words.shape[0])
        sel = (ks >= self.k0) & (ks < self.k1)
        if not np.any(sel):
            return
        U = self.fmt.to_float(words[sel])
        V = np.asarray(self.explore((ks[sel] - self.d) * self.T), float)
        self.acc.add(U, V)


class HardwareDeepESN:
    """A deep ESN trained layer by layer in the emulated hardware loop.

    Hyperparameters are stored as given; :meth:`fit` does the work.

    Parameters
    ----------
    layers : sequence of toolkit.rc.ESNController
        Unfitted layer specifications (reservoir, ``delta``, ``lam``, ``p``,
        ``T_init``, ``T_train``, ``beta``, ``seed``). With the same seeds the reservoirs
        and exploration signals are those :class:`toolkit.rc.DeepESNController` draws,
        so a float and a fixed-point training see the same network.
    hardware : HardwareModel
        The converters, latency and clock (its controller is ignored; ``None`` is fine).
    train_hardware : HardwareModel, optional
        The hardware during the exploration phases, if it differs (e.g. another ADC noise
        to test training under noise); same clock and latency required.
    state_fmt : QFormat, default QFormat(32, 24)
        Format of states, inputs and tanh values.
    weight_fmt : QFormat, optional
        Format of ``W``, ``W_in``, ``b`` and ``dt / c``; default fitted to all layers
        with ``weight_bits`` (:func:`weight_format`).
    weight_bits : int, optional
        Width of the fitted weight format; default ``min(32, 64 - state word bits)``.
    out_fmt : QFormat, optional
        Format of ``W_out`` and ``v``; default ``QFormat.fitting(8e-3, word_bits)``: the
        readout is not known when the format must be chosen, and trained entries reach a
        few mA per unit of state.
    lut : TanhLUT, optional
        Default ``TanhLUT(10, 4.0, state_fmt)``.
    free_time, control_time, window : float
        The protocol in seconds: free run, then per layer ``T_train`` of exploration and
        ``control_time`` of control; each layer's errors over the last ``window``.

    Attributes
    ----------
    controller_ : FixedPointController
        All trained layers (switch layers off with ``modes`` in :meth:`HardwareModel.run`).
    report_ : list of dict
        Per layer: ``layer, nodes, inversion_error, control_error, control_rms,
        control_max, train_seconds``.
    history_ : toolkit.sim.Trajectory
        The whole protocol; ``phases`` labels ``free``, ``train i``, ``control i``.
    control_phases_ : list of Trajectory
        Each layer's control phase.
    status_ : {"ok", "diverged"}
    """

    def __init__(self, layers, *, hardware: HardwareModel,
                 train_hardware: HardwareModel | None = None, state_fmt: QFormat = QFormat(32, 24),
                 weight_fmt: QFormat | None = None, weight_bits: int | None = None,
                 out_fmt: QFormat | None = None, lut: TanhLUT | None = None, free_time: float = 1e-3, control_time: float = 2e-3,
                 window: float = 1e-3):
        from toolkit.rc import ESNController

        self.layers = tuple(layers)
        check(len(self.layers) >= 1, "layers: give at least one ESNController")
        for lay in self.layers:
            check(isinstance(lay, ESNController), f"layers: {lay!r} is not an ESNController")
        check(len({lay.delta for lay in self.layers}) == 1, "delta: all layers must share one delta")
        check(isinstance(hardware, HardwareModel), f"hardware = {hardware!r} must be a HardwareModel")
        check(isinstance(state_fmt, QFormat), f"state_fmt = {state_fmt!r} must be a QFormat")
        check(0 < window <= control_time,
              f"window = {window!r}: must satisfy 0 < window <= control_time = {control_time}")
        check(free_time >= 0, f"free_time = {free_time!r}: must be >= 0")
        train_hardware = hardware if train_hardware is None else train_hardware
        check(isinstance(train_hardware, HardwareModel),
              f"train_hardware = {train_hardware!r} must be a HardwareModel")
        check(train_hardware.clock == hardware.clock and
              train_hardware.latency.ticks == hardware.latency.ticks,
              "train_hardware must have the clock and latency of hardware")
        self.hardware, self.train_hardware = hardware, train_hardware
        self.state_fmt, self.weight_fmt, self.weight_bits = state_fmt, weight_fmt, weight_bits
        self.out_fmt, self.lut = out_fmt, lut
        self.free_time, self.control_time, self.window = free_time, control_time, window

    @property
    def delta(self) -> float:
        return self.layers[0].delta

    def design(self, plant, reservoirs) -> FixedPointESN:
        """The fixed-point design of the given reservoirs with zero readouts.

        Parameters
        ----------
        plant : Plant
            Gives the number of inputs ``l`` of the readouts.
        reservoirs : sequence of toolkit.rc.Reservoir

        Returns
        -------
        FixedPointESN
        """
        ws = self.state_fmt.word_bits
        out_fmt = self.out_fmt or QFormat.fitting(DEFAULT_OUT_RANGE, min(32, 64 - ws),
                                                  rounding=self.state_fmt.rounding,
                                                  overflow=self.state_fmt.overflow)
        lut = self.lut or TanhLUT(10, 4.0, fmt=self.state_fmt)
        layers = [dict(W=r.W, W_in=r.W_in, b=r.b, c=r.c, W_out=np.zeros((plant.n_inputs, r.N)))
                  for r in reservoirs]
        wf = self.weight_fmt
        if wf is None:
            wf = weight_format(layers, self.weight_bits or min(32, 64 - ws), self.state_fmt,
                               self.hardware.period)
        return FixedPointESN.from_layers(layers, state_fmt=self.state_fmt, weight_fmt=wf,
                                         out_fmt=out_fmt, lut=lut, dt_clk=self.hardware.period)

    def fit(self, plant, reference, *, x0=None, seed=None, record_every: int = 1,
            on_layer=None, control_time=None) -> "HardwareDeepESN":
        """Run the protocol: free run, then per layer exploration and control.

        Parameters
        ----------
        plant : Plant
        reference : Reference
            Tracked by the layers in control (also while a later layer explores).
        x0 : array_like, optional
            Initial plant state.
        seed : int or numpy.random.SeedSequence, optional
            The loop's noise stream.
        record_every : int, default 1
            Ticks between records.
        on_layer : callable, optional
            ``on_layer(i, row)`` after each layer's control phase.
        control_time : sequence of float, optional
            Per-layer control phase lengths (default ``self.control_time`` each).

        Returns
        -------
        self
        """
        from toolkit.metrics import control_effort, control_error
        from toolkit.rc import ExplorationInput, Reservoir, RidgeAccumulator
        from toolkit.sim import Trajectory

        hw = self.hardware
        T = hw.period
        L = len(self.layers)
        ctimes = list(control_time) if control_time is not None else [self.control_time] * L
        check(len(ctimes) == L, f"control_time: give one length per layer ({L})")
        d = ticks_of(self.delta, T, "delta")
        streams, reservoirs = [], []
        for spec in self.layers:
            spec.validate()
            ss = spec.seed
            if not isinstance(ss, np.random.SeedSequence):
                ss = np.random.SeedSequence(ss)
            s_res, s_exp, _ = ss.spawn(3)
            reservoirs.append(Reservoir.generate(spec.reservoir, plant.n_outputs, s_res))
            streams.append(s_exp)
        esn = self.design(plant, reservoirs)
        ctrl = FixedPointController(esn, self.delta)
        hw = hw.with_controller(ctrl)
        hw_train = self.train_hardware.with_controller(ctrl)
        parts, self.report_, self.control_phases_ = [], [], []
        self.status_, self.t_diverged_ = "ok", None
        state = None
        readouts = [np.zeros((plant.n_inputs, r.N)) for r in reservoirs]
        if self.free_time > 0:
            tr = hw.run(plant, reference, duration=self.free_time, x0=x0, seed=seed,
                        record_every=record_every, modes=[2] * L, label="free")
            parts.append(tr)
            state = tr.final_state
        for i, spec in enumerate(self.layers):
            tic = time.perf_counter()
            n_train = ticks_of(spec.T_train, T, "T_train")
            k0 = ticks_of(spec.T_init, T, "T_init")
            explore = ExplorationInput(spec.T_train, spec.lam, spec.p, plant.n_inputs,
                                       np.random.default_rng(streams[i]))
            acc = RidgeAccumulator(reservoirs[i].N, plant.n_inputs)
            tap = _HardwareTap(acc, explore, T=T, d=d, k0=k0, k1=n_train, state_fmt=self.state_fmt)
            modes = [0] * i + [1] + [2] * (L - i - 1)
            if state is not None:
                state = state.copy()
                u = list(state.u)
                u[i] = np.zeros_like(u[i])  # the new layer starts at rest
                state.u = tuple(u)
            tr = hw_train.run(plant, reference, duration=spec.T_train, state=state, x0=x0, seed=seed,
                        record_every=record_every, modes=modes, tap=tap, explore=explore,
                        label=f"train {i + 1}")
            parts.append(tr)
            state = tr.final_state
            if tr.diverged:
                self._diverged(tr)
                break
            readouts[i] = acc.solve(float(spec.beta))
            esn = esn.with_readout(readouts)
            hw = hw.with_controller(FixedPointController(esn, self.delta))
            hw_train = hw_train.with_controller(hw.controller)
            train_seconds = time.perf_counter() - tic
            inversion = acc.nrmse(readouts[i])
            modes = [0] * (i + 1) + [2] * (L - i - 1)
            tr = hw.run(plant, reference, duration=ctimes[i], state=state, record_every=record_every,
                        modes=modes, label=f"control {i + 1}")
            parts.append(tr)
            self.control_phases_.append(tr)
            state = tr.final_state
            win = tr.window(tr.final_state.t - self.window)
            rms, peak = control_effort(win)
            row = {"layer": i + 1, "nodes": reservoirs[i].N, "inversion_error": float(inversion),
                   "control_error": control_error(win), "control_rms": rms, "control_max": peak,
                   "train_seconds": float(train_seconds)}
            if tr.diverged:
                self._diverged(tr)
                row.update(control_error=None, control_rms=None, control_max=None)
                self.report_.append(row)
                break
            self.report_.append(row)
            if on_layer is not None:
                on_layer(i, row)
        self.controller_ = FixedPointController(esn, self.delta)
        self.hardware_ = hw
        self.history_ = Trajectory.concatenate(parts)
        self.final_state_ = state
        return self

    def _diverged(self, traj):
        self.status_, self.t_diverged_ = "diverged", traj.t_diverged
