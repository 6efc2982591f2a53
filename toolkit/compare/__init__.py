"""Side-by-side comparison of the dESN with model-based and classic chaos controllers.

>>> from toolkit.compare import compare, write_report
>>> result = compare("lorenz-uss", controllers=["lqr", "nmpc"], n_starts=3, studies=())  # doctest: +SKIP
>>> write_report(result, "results/compare/lorenz-uss")  # doctest: +SKIP

``desn compare EXPERIMENT`` (:mod:`toolkit.compare._cli`) runs the same from the shell; the
controllers are those of :data:`toolkit.experiments.CONTROLLERS`, the settings each
experiment's :class:`toolkit.experiments.CompareSettings`.
"""

from ._cli import add_parser
from ._report import write_report
from ._runner import (ONE_BY_ONE, STUDIES, Batching, CompareOptions, CompareResult, Run, Timed,
                      attractor_starts, compare, run_from, runs_from, summarise)

__all__ = [
    "compare", "CompareResult", "CompareOptions", "write_report", "Run", "run_from", "runs_from", "summarise",
    "attractor_starts", "Timed", "STUDIES", "add_parser", "Batching", "ONE_BY_ONE",
]
