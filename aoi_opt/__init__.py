"""aoi-opt: Age-of-Information minimisation for a UAV swarm serving clustered IoT devices.

The model (:mod:`aoi_opt.scenario`, :mod:`aoi_opt.channel`, :mod:`aoi_opt.instance`), the
batched simulator (:mod:`aoi_opt.simulator`), plan scoring (:mod:`aoi_opt.plan`), the shared
policy interface (:mod:`aoi_opt.policy`) and the gymnasium / PettingZoo environments
(:mod:`aoi_opt.envs`).
"""

from . import envs  # noqa: F401  (importing it registers aoi_opt/UAVSwarm-v1 with gymnasium)
from .errors import AoiOptError, IllegalPlanError, InstanceFileError, ScenarioError
from .geometry import HOVER, MOVE_NAMES, Grid
from .instance import Instance, make_instance
from .plan import Plan, PlanScore, evaluate_plan
from .policy import BasePolicy, PlanPolicy, Policy, PolicyScore, check_policy, evaluate_policy
from .scenario import PRESETS, Scenario
from .simulator import StepResult, SwarmSimulator, SwarmState

__version__ = "0.1.0"

__all__ = [
    "AoiOptError",
    "IllegalPlanError",
    "InstanceFileError",
    "ScenarioError",
    "HOVER",
    "MOVE_NAMES",
    "Grid",
    "Instance",
    "make_instance",
    "Plan",
    "PlanScore",
    "evaluate_plan",
    "BasePolicy",
    "PlanPolicy",
    "Policy",
    "PolicyScore",
    "check_policy",
    "evaluate_policy",
    "PRESETS",
    "Scenario",
    "StepResult",
    "SwarmSimulator",
    "SwarmState",
]
