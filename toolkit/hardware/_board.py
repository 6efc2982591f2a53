"""The board a controller runs on: converters, formats, clock, latency, V-to-I (one default per fact).

:data:`PAPER_BOARD` is the paper's (Sec. VIII): 12-bit ADCs at 1 MHz on +-2 V, 32-bit
fixed point (Q7.24 states), a 10-bit tanh table on +-4, a 16-bit DAC on +-1 V, a
1 mA/V V-to-I stage and one extra tick of loop latency; the emulator integrates the
analogue plant with two RK4 steps per tick.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from toolkit._errors import check
from toolkit.hardware._converters import ADC, DAC, VoltageToCurrent
from toolkit.hardware._fixed import QFormat
from toolkit.hardware._latency import Latency
from toolkit.hardware._lut import TanhLUT

if TYPE_CHECKING:
    from toolkit.hardware._model import HardwareModel


@dataclass(frozen=True)
class Board:
    """Hardware around a controller (every field has the paper's value as its default).

    Parameters
    ----------
    word_bits : int, default 32
        Word length of states, weights and readout (2..32: the board multiplies 32 x 32).
    frac_bits : int, optional
        Fraction bits of the state format; default ``word_bits - 8`` (Q7.24 at 32).
    lut_bits : int, default 10
        Address bits of the tanh table.
    lut_range : float, default 4
        Half-width of the tanh table input (a power of two).
    adc_bits : int, default 12
    adc_range : float, default 2
        ADC input range ``+-adc_range`` V.
    dac_bits : int, default 16
    dac_range : float, default 1
        DAC output range ``+-dac_range`` V.
    v2i_gain : float, default 1e-3
        V-to-I transconductance in A/V.
    sample_rate : float, default 1e6
        ADC sample rate in Hz (must divide the clock).
    clock : float, default 1e6
        Global clock in Hz (one reservoir tick per clock).
    latency : int, default 1
        Extra loop latency in clock ticks.
    out_range : float, default 8e-3
        Range the readout format must hold (A).
    plant_substeps : int or None, default 2
        RK4 steps of the analogue plant per clock tick in the emulated loop (the DAC's
        current held over the tick); ``None``: the plant's own step ``h``. The board's
        noise enters at the ADC, so this step is purely numerical. Two steps of 0.5 us
        at the 1 MHz clock: on the double-scroll circuit under the paper's control, the
        largest one-tick error against 500 steps is 1.1e-5 mV (1e-5 of an ADC LSB), the
        fastest eigenvalue of a free run times the step is 0.62 (RK4's limit: 2.785),
        and 40 realisations of ``circuit-fpga`` hold the same RMSE as at 0.1 us
        (``studies/hardware/board_step.py``).
    """

    word_bits: int = 32
    frac_bits: int | None = None
    lut_bits: int = 10
    lut_range: float = 4.0
    adc_bits: int = 12
    adc_range: float = 2.0
    dac_bits: int = 16
    dac_range: float = 1.0
    v2i_gain: float = 1e-3
    sample_rate: float = 1e6
    clock: float = 1e6
    latency: int = 1
    out_range: float = 8e-3
    plant_substeps: int | None = 2

    def replace(self, **changes: Any) -> "Board":
        """A copy with fields changed (names as the ``--set`` names).

        Parameters
        ----------
        changes : dict
            New field values, as keyword arguments.
        """
        names = [f.name for f in dataclasses.fields(self)]
        for k in changes:
            check(k in names, f"Board has no field {k!r}; fields: {', '.join(names)}")
        return dataclasses.replace(self, **changes)

    @property
    def state_bits(self) -> tuple[int, int]:
        """``(word_bits, frac_bits)`` of the state format, the default applied."""
        frac = self.word_bits - 8 if self.frac_bits is None else self.frac_bits
        return int(self.word_bits), int(frac)

    def state_format(self) -> QFormat:
        """The state format ``QFormat(word_bits, frac_bits)``."""
        check(self.word_bits <= 32, f"word_bits = {self.word_bits!r}: the board multiplies 32 x 32 "
                                    f"bits at most; use 2..32")
        return QFormat(*self.state_bits)

    def lut(self) -> TanhLUT:
        """The tanh table on the state format."""
        return TanhLUT(self.lut_bits, self.lut_range, fmt=self.state_format())

    def out_format(self) -> QFormat:
        """The readout format: holds ``out_range`` in ``word_bits``."""
        return QFormat.fitting(self.out_range, self.state_format().word_bits)

    def adc(self, noise_rms: float = 0.0) -> ADC:
        """The ADC, with input-referred white noise.

        Parameters
        ----------
        noise_rms : float, default 0
            Noise standard deviation (V).
        """
        check(self.clock > 0 and math.isfinite(self.clock), f"clock = {self.clock!r}: must be a rate > 0 Hz")
        return ADC(self.adc_bits, (-self.adc_range, self.adc_range), self.sample_rate,
                   noise_rms=noise_rms, clock_rate=self.clock)

    def dac(self) -> DAC:
        """The DAC."""
        return DAC(self.dac_bits, (-self.dac_range, self.dac_range))

    def hardware_model(self, controller: Any = None, *, noise_rms: float = 0.0) -> HardwareModel:
        """The board around ``controller`` (any controller of the protocol, or ``None``).

        Parameters
        ----------
        controller : optional
        noise_rms : float, default 0
            ADC input noise (V).

        Returns
        -------
        HardwareModel
        """
        from toolkit.hardware._model import HardwareModel

        return HardwareModel(controller, adc=self.adc(noise_rms), dac=self.dac(),
                             latency=Latency(self.latency), clock=self.clock,
                             v2i=VoltageToCurrent(self.v2i_gain), plant_substeps=self.plant_substeps)

    def build(self, *, noise_rms: float = 0.0) -> tuple[HardwareModel, QFormat, TanhLUT, QFormat]:
        """``(HardwareModel template, state_fmt, lut, out_fmt)``, every field validated.

        Parameters
        ----------
        noise_rms : float, default 0
            ADC input noise (V).
        """
        state_fmt = self.state_format()
        lut = self.lut()
        out_fmt = self.out_format()
        return self.hardware_model(noise_rms=noise_rms), state_fmt, lut, out_fmt


#: the paper's board (Sec. VIII): every default of :class:`Board`
PAPER_BOARD = Board()
