"""Corner cases of the model that both simulators' agreement tests play."""

from __future__ import annotations

from aoi_opt import Scenario

#: Scenario name -> scenario, one corner of the frame rules each.
EDGE_SCENARIOS = {
    # A_max cap reached: small a_max, long horizon, A_0 > 1.
    "a-max-cap": Scenario.preset("tiny", a_max=3, a_init=2, horizon=40),
    # 4 UAVs on 2 clusters: two UAVs on one cluster in nearly every frame.
    "duplicate-clusters": Scenario.preset("tiny", uavs=4, horizon=15),
}
