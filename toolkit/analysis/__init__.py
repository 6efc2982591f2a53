"""Analyses of closed loops: stability margins, step cost, damage events, the
partial-observation tasks."""

from ._cost import CompiledNGRCStep, CompiledReservoirStep, StepCost, StepTimer, replay_cost, step_cost
from ._damage import Damage, Recovery, recovery, run_with_damage, with_controller_state
from ._margins import (CHECK_FACTOR, LINEARISERS, Margin, agrees, check_horizon, closed_loop_margin,
                       perturbation_growth, rk4_map)
from ._tasks import (CIRCUIT_DESIGN, LORENZ_PARTIAL_DESIGN, circuit_state_reference, build_ekf_linear_mpc, build_ekf_nmpc, build_lqg,
                     build_oracle_lqr, build_oracle_nmpc, lorenz_partial, lorenz_partial_task,
                     oracle_plant)

__all__ = ["step_cost", "StepCost", "StepTimer", "replay_cost", "CompiledNGRCStep", "CompiledReservoirStep", "closed_loop_margin", "perturbation_growth", "check_horizon", "agrees", "CHECK_FACTOR", "Margin", "LINEARISERS", "rk4_map",
           "lorenz_partial", "lorenz_partial_task", "LORENZ_PARTIAL_DESIGN", "build_lqg", "build_ekf_nmpc",
           "build_ekf_linear_mpc", "build_oracle_lqr", "build_oracle_nmpc", "oracle_plant",
           "CIRCUIT_DESIGN", "circuit_state_reference",
           "Damage", "Recovery", "recovery", "run_with_damage", "with_controller_state"]
