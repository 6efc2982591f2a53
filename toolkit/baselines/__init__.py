"""Model-based and classic chaos-control baselines, all of the one controller protocol."""

from ._common import (DiscreteModel, check_bounds, discretize, feedforward_function,
                      model_feedforward, weight_matrix)
from ._lqr import LQRController, LQRState, lqr_controller

__all__ = ["lqr_controller", "LQRController", "LQRState", "DiscreteModel", "discretize",
           "model_feedforward", "feedforward_function", "check_bounds", "weight_matrix"]
from ._nmpc import NMPCController, NMPCState

__all__ += ["NMPCController", "NMPCState"]
