"""Reservoirs, exploration input, ridge regression, single-layer and deep ESN controllers."""

from ._auto import (SIGMA_FACTOR, SIGMA_STEPS, FreeRunStats, auto_designs, auto_hyperparameters, free_run_stats, hyperparameters_from_stats,
                    layers_from_hyperparameters, lqr_from_stats, lqr_period, ngrc_from_hyperparameters,
                    own_step, plant_free_run, refine_sigma)
from ._base import BaseEstimator, clone
from ._esn import AUTO_RADIUS_FACTOR, DeepESNController, ESNController, ExplorationTap, FittedLayer
from ._exploration import ExplorationInput, exploration_signal
from ._hyper import DESN_PARAMETERS, MAX_LAYERS
from ._io import load_controller, save_controller
from ._layered import FloatLoop, LayeredFit, LoopSession, layer_row, layered_fit
from ._ngrc import (CIRCUIT_NGRC, LORENZ_NGRC, MG_NGRC, NGRCController, NGRCFeatures, NGRCRun,
                    fit_ngrc, monomial_exponents, run_ngrc)
from ._online import CompiledReservoirStep, OnlineESN, OnlineState, RecursiveRidge
from ._reservoir import Reservoir, ReservoirSpec
from ._ridge import RidgeAccumulator
from ..sim import Engagement

__all__ = ["ReservoirSpec", "Reservoir", "exploration_signal", "ExplorationInput", "RidgeAccumulator",
           "ESNController", "DeepESNController", "ExplorationTap", "FittedLayer", "layer_row",
           "save_controller", "load_controller", "BaseEstimator", "clone", "layered_fit",
           "LayeredFit", "LoopSession", "FloatLoop", "AUTO_RADIUS_FACTOR", "Engagement",
           "NGRCController", "NGRCFeatures", "NGRCRun", "fit_ngrc", "run_ngrc", "monomial_exponents",
           "LORENZ_NGRC", "MG_NGRC", "CIRCUIT_NGRC",
           "CompiledReservoirStep", "RecursiveRidge", "OnlineESN", "OnlineState",
           "auto_hyperparameters", "auto_designs", "ngrc_from_hyperparameters", "lqr_from_stats",
           "lqr_period", "FreeRunStats", "free_run_stats", "plant_free_run",
           "hyperparameters_from_stats", "layers_from_hyperparameters", "refine_sigma", "own_step", "SIGMA_FACTOR", "SIGMA_STEPS", "DESN_PARAMETERS",
           "MAX_LAYERS"]
