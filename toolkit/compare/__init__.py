"""Side-by-side comparison of the dESN with model-based and classic chaos controllers.

>>> from toolkit.compare import compare, write_report
>>> result = compare("lorenz-uss", controllers=["lqr", "nmpc"], n_starts=3, studies=())  # doctest: +SKIP
>>> write_report(result, "results/compare/lorenz-uss")  # doctest: +SKIP

``desn compare TASK`` (:mod:`toolkit.compare._cli`) runs the same from the shell.
"""

from ._registry import (CONTROLLERS, BuildContext, ControllerSpec, Skip, get_controller,
                        register_controller)
from ._report import write_report
from ._runner import (STUDIES, CompareOptions, CompareResult, Run, Timed, attractor_starts, compare,
                      run_from, summarise)
from ._tasks import TASKS, CompareTask, get_task, perturbed, register_task

__all__ = [
    "compare", "CompareResult", "CompareOptions", "write_report", "Run", "run_from", "summarise",
    "attractor_starts", "Timed", "STUDIES",
    "CompareTask", "TASKS", "get_task", "register_task", "perturbed",
    "ControllerSpec", "BuildContext", "CONTROLLERS", "get_controller", "register_controller", "Skip",
]
