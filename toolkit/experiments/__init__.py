"""Experiments as typed objects: the paper's, and a user's own, through every command.

- :class:`Experiment` (frozen): plant factory, reference, dESN design, :class:`Protocol`,
  paper numbers, its own ``--set`` parameters, engagement rule, :class:`CompareSettings`.
- :data:`EXPERIMENTS`: the ONE table of the paper's experiments; :func:`get_experiment`
  also loads ``"my_plant.py:experiment"`` (:func:`load_experiment`).
- :data:`CONTROLLERS`: the ONE table of controllers a comparison can run.
- :func:`run` -> :class:`RunResult` (``result.json``) with :class:`LayerResult` rows;
  :class:`CompareRow` is a comparison's row.
"""

from ._circuit import (CIRCUIT_DEFAULTS, CIRCUIT_FPGA, CIRCUIT_PARAMETERS,
                       RMSE_DEFINITION, board_of, circuit_reference, circuit_cost, circuit_plant, circuit_settings,
                       measure_noise_floor, noise_sigma, period_scores, positive_uss, rmse,
                       run_realisation, switching_reference)
from ._circuit_tasks import (CIRCUIT_SWITCH, CIRCUIT_TRACK, CIRCUIT_USS, TASK_CONTROLLERS, DelayAwareNGRC,
                             Oracle, circuit_state_path, on_board, oracle_of, run_circuit_task,
                             state_path_of, task_reference, tracking_reference)
from ._comparison import CompareSettings, perturbed
from ._controllers import CONTROLLERS, EXPLORATION_RETRIES, BuildContext, ControllerSpec, Skip, build_timed, get_controller
from ._experiment import (CONTROLLED_FRACTION, DESN_PARAMETERS, Cost, Experiment, Limits, Protocol,
                          available_memory, memory_limit_from)
from ._load import load_experiment
from ._ngrc import LORENZ_USS_NGRC, MG_USS_NGRC, NGRC_PARAMETERS, run_ngrc_experiment
from ._paper import (DEEP, LORENZ_DEEP, LORENZ_ELLIPSE, LORENZ_ENGAGEMENT, LORENZ_USS, MG_USS, TABLE1,
                     TABLE2, lorenz_ellipse, lorenz_uss, mg_target)
from ._results import SCHEMA_VERSION, CompareRow, LayerResult, RunResult, metric_names
from .._io import check_out
from ._run import (check_seed, controlled_verdict, fit_controller, prepare, run, seed_repr,
                   uncontrolled_error)
from ._table import EXPERIMENTS, get_experiment

__all__ = [
    "Experiment", "Protocol", "CompareSettings", "Limits", "Cost", "EXPERIMENTS", "get_experiment",
    "load_experiment", "CONTROLLERS", "EXPLORATION_RETRIES", "ControllerSpec", "BuildContext", "Skip", "build_timed",
    "get_controller", "RunResult", "LayerResult", "CompareRow", "SCHEMA_VERSION", "metric_names",
    "run", "prepare", "fit_controller", "uncontrolled_error", "controlled_verdict", "check_out",
    "check_seed", "seed_repr", "perturbed", "DESN_PARAMETERS", "CONTROLLED_FRACTION",
    "available_memory", "memory_limit_from", "TABLE1", "TABLE2", "DEEP", "LORENZ_ENGAGEMENT",
    "LORENZ_USS", "LORENZ_DEEP", "LORENZ_ELLIPSE", "MG_USS", "CIRCUIT_SWITCH", "CIRCUIT_FPGA",
    "CIRCUIT_PARAMETERS", "CIRCUIT_DEFAULTS", "RMSE_DEFINITION", "lorenz_uss", "lorenz_ellipse",
    "mg_target", "circuit_plant", "positive_uss", "switching_reference", "circuit_settings",
    "period_scores", "rmse", "board_of", "circuit_cost", "measure_noise_floor", "noise_sigma",
    "run_realisation", "CIRCUIT_USS", "CIRCUIT_TRACK", "TASK_CONTROLLERS", "DelayAwareNGRC", "on_board",
    "run_circuit_task", "Oracle", "oracle_of", "state_path_of", "circuit_state_path", "task_reference", "tracking_reference", "circuit_reference", "LORENZ_USS_NGRC", "MG_USS_NGRC", "NGRC_PARAMETERS", "run_ngrc_experiment",
]
