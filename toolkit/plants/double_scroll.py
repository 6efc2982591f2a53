"""The chaotic double-scroll circuit of the paper's FPGA experiment (Chang et al. 1998)."""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from .._errors import check
from ._base import Plant, SteadyState

_INPUTS = ("v1", "v2", "v3")
_OUTPUTS = ("V1", "V2", "I")


@dataclass(frozen=True)
class DoubleScrollParams:
    """Component values in SI units (paper Fig. 8).

    Parameters
    ----------
    R_n, R_m, R_d : float
        Negative resistor, inductor series resistance ``R_L + R_s``, diode-pair
        resistance (ohms).
    C1, C2 : float
        Capacitances (farads).
    L : float
        Inductance (henries).
    I_r, alpha, V_d : float
        Diode saturation current (amperes), ideality factor and thermal-like voltage
        (volts) of ``g(V) = V / R_d + 2 I_r sinh(alpha V / V_d)``.
    """

    R_n: float = 3.0e3
    R_m: float = 455.0
    R_d: float = 7.86e3
    C1: float = 10e-9
    C2: float = 10e-9
    L: float = 55e-3
    I_r: float = 5.63e-9
    alpha: float = 11.6
    V_d: float = 0.58

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            value = getattr(self, f)
            check(isinstance(value, (int, float)) and np.isfinite(value) and value > 0,
                  f"double-scroll {f} = {value!r}: must be a positive number")


def _make_equations(actuated: tuple[str, ...], observed: tuple[str, ...]) -> Callable[..., tuple[ca.SX, ca.SX]]:
    def equations(x: ca.SX, v: ca.SX, p: "DoubleScrollParams", xd: ca.SX) -> tuple[ca.SX, ca.SX]:
        V1, V2, I = x[0], x[1], x[2]
        full: list[Any] = [0, 0, 0]
        for j, name in enumerate(actuated):
            full[_INPUTS.index(name)] = v[j]

        def g(V: ca.SX) -> ca.SX:
            return V / p.R_d + 2 * p.I_r * ca.sinh(p.alpha * V / p.V_d)

        f = ca.vertcat(
            (V1 / p.R_n - g(V1 - V2) + full[0]) / p.C1,
            (g(V1 - V2) - I + full[1]) / p.C2,
            (V2 - p.R_m * I + full[2]) / p.L,
        )
        y = ca.vertcat(*[x[_OUTPUTS.index(name)] for name in observed])
        return f, y

    return equations


class DoubleScroll(Plant):
    """The double-scroll circuit, state ``(V1, V2, I)``, time in seconds.

    Parameters
    ----------
    params : DoubleScrollParams, optional
    actuated : sequence of {"v1", "v2", "v3"}, default ("v1",)
        Inputs present: currents into the V1 and V2 nodes, voltage across the inductor.
    observed : sequence of {"V1", "V2", "I"}, default ("V1", "V2")
    x0 : array_like, shape (3,)
        Initial ``(V1, V2, I)``.
    process_noise, measurement_noise : float or array_like
        See :class:`~toolkit.plants.Plant` (measurement noise per observed output, volts).
    h : float, default 1e-7
        Integration step of the analogue world (0.1 µs: ten RK4 steps per 1 MHz clock
        tick, about 240 per orbit of ~24 µs; the measurement noise is drawn per step).
        The emulated board integrates the circuit with its own step instead
        (:attr:`toolkit.hardware.Board.plant_substeps`, the noise at its ADCs).
    """

    time_unit = "s"
    units = MappingProxyType({"V1": "V", "V2": "V", "I": "A", "v1": "A", "v2": "A", "v3": "V"})

    def __init__(self, params: DoubleScrollParams | None = None, *, actuated: Sequence[str] = ("v1",),
                 observed: Sequence[str] = ("V1", "V2"), h: float = 1e-7, x0: ArrayLike = (0.1, 0.0, 0.0),
                 process_noise: ArrayLike = 0.0, measurement_noise: ArrayLike = 0.0) -> None:
        actuated, observed = tuple(actuated), tuple(observed)
        check(len(actuated) > 0 and set(actuated) <= set(_INPUTS) and
              len(set(actuated)) == len(actuated),
              f"actuated = {actuated!r}: choose a non-empty subset of {_INPUTS}")
        check(len(observed) > 0 and set(observed) <= set(_OUTPUTS) and
              len(set(observed)) == len(observed),
              f"observed = {observed!r}: choose a non-empty subset of {_OUTPUTS}")
        params = params or DoubleScrollParams()
        # Steady states lie on V1/R_n = I, V2 = R_m I, I = g(V1 - V2): one guess each sign.
        super().__init__(
            "double_scroll_" + "".join(actuated) + "_" + "".join(observed),
            _make_equations(actuated, observed), params, states=_OUTPUTS, inputs=actuated,
            outputs=observed, h=h, x0=x0, bound=1e3, process_noise=process_noise,
            measurement_noise=measurement_noise,
            steady_state_guesses=((0.0, 0.0, 0.0), (0.59, 0.09, 2.0e-4), (-0.59, -0.09, -2.0e-4)),
        )
        self.actuated, self.observed = actuated, observed
        self._init_kwargs = dict(params=params, actuated=actuated, observed=observed, h=h, x0=x0,
                                 process_noise=process_noise, measurement_noise=measurement_noise)

    def steady_states(self, v: ArrayLike | None = None) -> list[SteadyState]:
        """The origin and the two symmetric USSs ``(+/-0.59 V, +/-0.09 V, +/-0.20 mA)``."""
        return super().steady_states(v)


def circuit_plant(measurement_noise: float = 0.0, **params: float) -> DoubleScroll:
    """The paper's circuit: ``v1`` actuated, ``V1`` and ``V2`` observed, ``h = 0.1 us``.

    Parameters
    ----------
    measurement_noise : float, default 0
        White noise on each observed voltage (per integration step).
    **params
        Component values to change (e.g. ``R_n=5e3``).

    Returns
    -------
    DoubleScroll
    """
    plant = DoubleScroll(actuated=("v1",), observed=("V1", "V2"), h=1e-7,
                         measurement_noise=measurement_noise)
    if params:
        changed = plant.with_params(**params)
        assert isinstance(changed, DoubleScroll)
        return changed
    return plant
