"""desn-toolkit: model-free control of dynamical systems with deep reservoir computing.

Rooms, each depending only on those before it:

- :mod:`toolkit.plants` -- the world: equations once, in CasADi;
- :mod:`toolkit.sim` -- the closed loop and its compiled kernel;
- :mod:`toolkit.rc` -- reservoirs, exploration, ridge, ESN and deep ESN controllers;
- :mod:`toolkit.baselines` -- LQR, NMPC, linear MPC, delayed feedback;
- :mod:`toolkit.hardware` -- fixed point, tanh LUT, ADC/DAC, latency;
- :mod:`toolkit.presets`, :mod:`toolkit.sweep`, :mod:`toolkit.compare` -- the paper's
  experiments, sweeps and comparison reports behind the ``desn`` command.
"""

from ._errors import ConfigError, DivergenceError, ExplorationDivergedError
from .metrics import control_effort, control_error, control_rmse, settling_time
from .protocol import Controller
from .references import Constant, Ellipse, FunctionReference, Piecewise, Reference
from .sim import LoopState, Trajectory, simulate

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "DivergenceError", "ExplorationDivergedError", "Controller", "Reference", "Constant", "Ellipse",
    "Piecewise", "FunctionReference", "simulate", "Trajectory", "LoopState", "control_error",
    "control_rmse", "control_effort", "settling_time", "__version__",
]
