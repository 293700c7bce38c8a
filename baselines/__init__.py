"""Non-learning policies: the paper's random walk, round robin, and the graph and greedy planners.

Each is a :class:`aoi_opt.policy.Policy` registered in the ``aoi_opt.policies`` entry-point
group, so the CLI and the conformance tests find it by name.
"""

from .graph_planner import GraphPlanner
from .greedy import GreedyPlanner
from .random_walk import RandomWalk
from .round_robin import RoundRobin

__all__ = ["GraphPlanner", "GreedyPlanner", "RandomWalk", "RoundRobin"]
