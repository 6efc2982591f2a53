"""Plants: equations written once in CasADi; steady states, linearisation, compiled code."""

from ._base import DelayLinearization, Plant, SteadyState
from ._codegen import compile_function, python_source
from .double_scroll import DoubleScroll, DoubleScrollParams
from .lorenz import Lorenz63, LorenzParams
from .mackey_glass import MackeyGlass, MackeyGlassParams

__all__ = [
    "Plant", "SteadyState", "DelayLinearization", "python_source", "compile_function",
    "Lorenz63", "LorenzParams", "MackeyGlass", "MackeyGlassParams", "DoubleScroll",
    "DoubleScrollParams",
]
