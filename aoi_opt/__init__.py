"""aoi-opt: Age-of-Information minimisation for a UAV swarm serving clustered IoT devices.

The model (:mod:`aoi_opt.scenario`, :mod:`aoi_opt.channel`, :mod:`aoi_opt.instance`), the
batched simulator (:mod:`aoi_opt.simulator`), plan scoring (:mod:`aoi_opt.plan`), the shared
policy interface (:mod:`aoi_opt.policy`) and the gymnasium / PettingZoo environments
(:mod:`aoi_opt.envs`).
"""

from .errors import AoiOptError, IllegalPlanError, InstanceFileError, ScenarioError
from .geometry import HOVER, MOVE_NAMES, Grid
from .gym_registration import register_when_imported
from .instance import Instance, make_instance
from .plan import Plan, PlanScore, evaluate_plan
from .policy import BasePolicy, PlanPolicy, Policy, PolicyScore, check_policy, evaluate_policy
from .scenario import PRESETS, Scenario
from .simulator import StepResult, SwarmSimulator, SwarmState

__version__ = "0.1.0"

# aoi_opt/UAVSwarm-v1 joins gymnasium's registry once gymnasium is imported; the environments
# themselves (and PettingZoo) load on first use, so ``import aoi_opt`` stays light.
register_when_imported()


def __getattr__(name: str):
    """``aoi_opt.envs`` on first access (it imports gymnasium and PettingZoo)."""
    if name == "envs":
        import importlib

        return importlib.import_module(".envs", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
