"""Copy this file into your project's tests to check your policy against proven optima.

It runs under plain ``pytest`` once aoi-opt is installed (``pip install aoi-opt``): the suite
``core-v1`` (32 instances with optima proven by aoi-opt's MILP) ships inside the package, and
the fixture ``near_optimal`` comes with it (pytest plugin ``aoi_opt.testing``).

Replace ``make_policy`` by your own: any ``factory(instance, **options) -> Policy`` (see
``aoi_opt.policy.Policy``), a registered policy name such as ``"greedy"``, or
``"your_package.module:factory"``. Pick the bounds you want to hold: ``mean`` is the largest
mean relative gap ``(P1 - optimum) / optimum`` over the suite, ``worst`` the largest on any
one instance.
"""

from aoi_opt.policy import BasePolicy
from aoi_opt.testing import assert_near_optimal


class HoverAndCycle(BasePolicy):
    """An example policy: hover, and serve the clusters in turn (replace it by yours)."""

    name = "hover-and-cycle"

    def act(self, state):
        import numpy as np

        u = np.arange(self.sim.n_uavs)
        clusters = (state.frame[:, None] * self.sim.n_uavs + u) % self.sim.n_clusters
        moves = np.full(state.cells.shape, 4, dtype=np.int64)  # 4 = hover
        return moves, clusters.astype(np.int64)


def make_policy(instance, **options):
    return HoverAndCycle()


def test_my_policy_is_near_optimal():
    # Hovering at the start cells pays whatever power they give: far from optimal on the
    # power-heavy instances, so this bound is loose; tighten it for your policy.
    assert_near_optimal(make_policy, mean=2.0, worst=10.0, episodes=1)


def test_with_the_fixture(near_optimal):
    near_optimal("greedy", mean=0.5, episodes=1)
