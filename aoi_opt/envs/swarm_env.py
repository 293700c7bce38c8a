"""UAVSwarm-v1: the centralised (C-RL) view of the swarm as one gymnasium environment.

Description
-----------
U UAVs fly over a ``grid_x`` x ``grid_y`` grid of cells and, every frame, each one moves one
cell (or hovers) and collects the packets of one cluster of IoT devices; the base station
(BS) wants the weighted Age of Information (AoI) of all devices low at a small transmit-power
cost (problem P1 of the paper, made exact by SPEC). This environment is the view of the
paper's centralised learner at the BS: it sees every UAV's cell and the true AoI and picks
the joint action of all UAVs. The dynamics are :class:`aoi_opt.simulator.SwarmSimulator`
with batch 1, never re-implemented here, so every number agrees with
:func:`aoi_opt.plan.evaluate_plan` and :func:`aoi_opt.policy.evaluate_policy`. Every space
is one-dimensional, so Stable-Baselines3 (``"MultiInputPolicy"``), sb3-contrib's
MaskablePPO and TorchRL take the environment as it is. ``gymnasium.make_vec`` gives the
native vector environment over the batched simulator (:mod:`aoi_opt.envs.vector`).

Action space
------------
``MultiDiscrete([5, C] * U)``, shape ``(2U,)``: entry ``2u`` is UAV u's move, entry
``2u + 1`` its cluster. Moves 0..4 are N (+j), S (-j), E (+i), W (-i), H (hover)
(:data:`aoi_opt.geometry.MOVE_NAMES`); clusters are ``0..C-1``. A move off the grid or into
a no-fly cell is *illegal*: it is taken as hover and reported in ``info["illegal"]``, never
raised. An action outside the space (wrong shape, move >= 5, cluster >= C) raises
:class:`EnvArgumentError`.

Observation space
-----------------
``Dict`` of

- ``"cells"``: ``MultiDiscrete([grid_x, grid_y] * U)``, shape ``(2U,)``: ``(i_0, j_0, i_1,
  j_1, ...)``, the cell of each UAV;
- ``"aoi"``: ``Box(1, A_max, float32)``, the true AoI in frames, shape ``(C,)`` (one age per
  cluster, ``aoi_resolution="cluster"``) or ``(D,)`` (per device, each device carrying the
  age of its cluster, ``aoi_resolution="device"``);
- ``"action_mask"``: ``MultiBinary(U * (5 + C))``, the mask over the whole action in the
  layout of MaskablePPO: per UAV its 5 moves (1 where the move is legal from the UAV's cell,
  ``instance.grid.legal[cell]``; hover is always legal) then its C clusters (always 1).
  :meth:`UAVSwarmEnv.action_masks` returns the same mask as bool.

Starting state
--------------
Every UAV at its start cell of the instance (by default all in the BS cell) and every age
``A_0 = a_init``. The start does not depend on the reset seed: the dynamics are deterministic
given the instance. ``reset(seed=s)`` still seeds ``np_random`` (gymnasium's convention) and,
for convenience, the action and observation spaces, so that ``action_space.sample()`` after a
seeded reset is reproducible.

Reward
------
``-(P1 stage cost) = -(AoI term + power term)`` of the frame, with AoI term
``sum_d theta_d A_d(t)`` and power term ``(zeta / D) * sum`` of the powers of all services
(objective unit, mW by default). So the return of an episode is ``-T`` times the P1 objective
of the moves played. The per-UAV rewards of eq. (Reward) are in ``info["rewards"]``.

Episode end
-----------
After ``T = horizon`` frames: ``truncated=True``, ``terminated=False``. The observation
holds no clock, so the frame-T state is not terminal in the Markov chain the learner sees:
the same (cells, ages) occurs mid-episode and has a non-zero value there. Ending with
``terminated=True`` would teach a bootstrapping learner that such states are worth zero;
``truncated`` tells it the cut is a time limit and to bootstrap through it. Stepping after
the end (or before the first reset) raises ``gymnasium.error.ResetNeeded``.

Info
----
``step`` and ``reset`` return ``info`` with the same keys: ``aoi_term``, ``power_term``,
``cost`` (floats), ``rewards`` (per-UAV reward, shape (U,)), ``illegal`` (bool, (U,)),
``uav_power`` (power of each UAV's service, objective unit, (U,)), ``bs_gain`` (UAV-BS gain,
linear, (U,)), ``served`` (bool, (C,)) and ``frame`` (frames played). After ``reset`` no frame
has been played: costs, rewards and powers are 0, nothing is illegal or served, and
``bs_gain`` is the gain from the start cells.

Arguments
---------
``gymnasium.make("aoi_opt/UAVSwarm-v1", **kwargs)`` or ``UAVSwarmEnv(**kwargs)``:

- ``scenario``: preset name (``"paper"``, ``"small"``, ``"tiny"``), path to a TOML file, or a
  :class:`~aoi_opt.scenario.Scenario`; default ``"paper"``;
- ``instance``: an :class:`~aoi_opt.instance.Instance`; overrides ``scenario`` and
  ``instance_seed`` (field overrides are then an error);
- ``instance_seed``: seed of :func:`~aoi_opt.instance.make_instance`, default 0;
- ``aoi_resolution``: ``"cluster"`` (default) or ``"device"``;
- ``render_mode``: ``None`` or ``"ansi"`` (a text grid: UAVs, no-fly cells, ages);
- any :class:`~aoi_opt.scenario.Scenario` field (``uavs=3``, ``rate=25e6``, ...) as an
  override of the scenario.

References
----------
The paper, ``age-minimization-uav-swarm.tex`` (Sections II and III-B), as fixed by SPEC.md.

Version history
---------------
- v1: the same dynamics, rewards and episode end as v0; one-dimensional spaces so that RL
  libraries take the environment unwrapped: the action is the (U, 2) action of v0
  flattened row by row, ``"cells"`` is the (U, 2) cells of v0 flattened the same way, and
  ``"action_mask"`` covers the whole action, shape ``U * (5 + C)`` instead of the (U, 5) move
  mask of v0; an ``action_masks()`` method; ``reset`` infos hold the keys of ``step`` infos.
  v0 is no longer registered (``gymnasium.make`` of it names v1).
- v0: first version (SPEC model: serve from the new cell, illegal move = hover, ages capped
  at A_max, per-cluster ages).

Examples
--------
>>> import gymnasium, aoi_opt
>>> env = gymnasium.make("aoi_opt/UAVSwarm-v1", scenario="small", instance_seed=0, uavs=3)
>>> obs, info = env.reset(seed=0)
>>> obs["cells"].shape, obs["aoi"].shape, obs["action_mask"].shape, env.action_space.shape
((6,), (4,), (27,), (6,))
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..instance import Instance, make_instance
from ..scenario import Scenario
from ..simulator import StepResult, SwarmSimulator, SwarmState
from .views import (
    EnvArgumentError,
    joint_action_space,
    joint_info,
    joint_mask,
    joint_observation,
    joint_observation_space,
    null_result,
    split_joint_action,
)

__all__ = [
    "UAVSwarmEnv",
    "EnvArgumentError",
    "build_instance",
    "render_ansi",
    "AOI_RESOLUTIONS",
    "RENDER_MODES",
]

AOI_RESOLUTIONS = ("cluster", "device")
RENDER_MODES = ("ansi",)


# ---------------------------------------------------------------------- shared helpers
def build_instance(
    scenario: str | Path | Scenario = "paper",
    instance: Instance | None = None,
    instance_seed: int = 0,
    **overrides: Any,
) -> Instance:
    """The instance an environment runs, from the environment's keyword arguments.

    Parameters
    ----------
    scenario : str, Path or Scenario
        Preset name, TOML path, or scenario object.
    instance : Instance, optional
        Used as is; then ``overrides`` must be empty.
    instance_seed : int
        Seed of :func:`~aoi_opt.instance.make_instance`.
    **overrides
        Scenario fields to change.

    Raises
    ------
    ScenarioError
        An unknown or out-of-range scenario field.
    EnvArgumentError
        ``instance`` is not an Instance, comes with overrides, or ``instance_seed`` is not an int.
    """
    if instance is not None:
        if not isinstance(instance, Instance):
            raise EnvArgumentError(
                "instance", f"got {type(instance).__name__}; need an aoi_opt Instance or None"
            )
        if overrides:
            raise EnvArgumentError(
                "instance",
                f"comes with scenario overrides {sorted(overrides)}; change the instance's"
                " scenario instead",
            )
        return instance
    if isinstance(instance_seed, bool) or not isinstance(instance_seed, (int, np.integer)):
        raise EnvArgumentError("instance_seed", f"got {instance_seed!r}; need an integer >= 0")
    if isinstance(scenario, Scenario):
        scen = scenario.replace(**overrides) if overrides else scenario
    elif isinstance(scenario, (str, Path)):
        scen = Scenario.resolve(str(scenario), **overrides)
    else:
        raise EnvArgumentError(
            "scenario",
            f"got {type(scenario).__name__}; need a preset name, a TOML path or a Scenario",
        )
    return make_instance(scen, seed=int(instance_seed))


def check_aoi_resolution(value: str) -> str:
    """Return ``value`` if it is one of :data:`AOI_RESOLUTIONS`, else raise."""
    if value not in AOI_RESOLUTIONS:
        raise EnvArgumentError("aoi_resolution", f"got {value!r}; allowed: 'cluster', 'device'")
    return value


def check_render_mode(value: str | None) -> str | None:
    """Return ``value`` if it is None or one of :data:`RENDER_MODES`, else raise."""
    if value is not None and value not in RENDER_MODES:
        raise EnvArgumentError("render_mode", f"got {value!r}; allowed: None, 'ansi'")
    return value


def setup_core(env, scenario, instance, instance_seed, aoi_resolution, render_mode, overrides):
    """Set the attributes both environments share; return the scenario.

    ``instance``, ``aoi_resolution``, ``render_mode``, ``sim`` (batch-1 simulator), ``n_uavs``,
    ``n_clusters``, ``horizon`` and ``_coords`` (cell (i, j) by flat index, shape (n_cells, 2)).
    """
    env.instance = build_instance(scenario, instance, instance_seed, **overrides)
    env.aoi_resolution = check_aoi_resolution(aoi_resolution)
    env.render_mode = check_render_mode(render_mode)
    env.sim = SwarmSimulator(env.instance)
    s = env.instance.scenario
    env.n_uavs, env.n_clusters, env.horizon = s.uavs, s.n_clusters, s.horizon
    env._coords = env.instance.grid.coords
    return s


def render_ansi(instance: Instance, cells: np.ndarray, ages: np.ndarray, frame: int) -> str:
    """A text picture of one state.

    North (+j) is up and east (+i) to the right. A cell shows ``#`` if no-fly, the index of
    the UAV in it, ``*k`` if k UAVs share it, ``B`` for the empty BS cell and ``.`` otherwise.
    Below the grid: the frame and the age of each cluster.

    Parameters
    ----------
    instance : Instance
    cells : array of int, shape (U,)
        Flat cell of each UAV.
    ages : array of int, shape (C,)
        Age of each cluster, frames.
    frame : int
        Frames played.
    """
    s, grid = instance.scenario, instance.grid
    cells = np.asarray(cells).ravel()
    occupants: dict[int, list[int]] = {}
    for u, c in enumerate(cells.tolist()):
        occupants.setdefault(c, []).append(u)
    bs = grid.flat(grid.bs_cell())
    labels = {}
    for c in range(grid.n_cells):
        if c in occupants:
            us = occupants[c]
            labels[c] = str(us[0]) if len(us) == 1 else f"*{len(us)}"
        elif not grid.allowed[c]:
            labels[c] = "#"
        elif c == bs:
            labels[c] = "B"
        else:
            labels[c] = "."
    width = max(len(v) for v in labels.values()) + 1
    lines = []
    for j in range(s.grid_y - 1, -1, -1):
        row = "".join(labels[grid.flat((i, j))].rjust(width) for i in range(s.grid_x))
        lines.append(f"{j:>3} |{row}")
    lines.append("    +" + "-" * (width * s.grid_x))
    lines.append("     " + "".join(str(i).rjust(width) for i in range(s.grid_x)))
    lines.append(f"frame {int(frame)}/{s.horizon}")
    lines.append("ages " + " ".join(str(int(a)) for a in np.asarray(ages).ravel()))
    return "\n".join(lines) + "\n"


class SwarmCore:
    """The constructor and ``render`` of the two one-instance environments.

    Takes the arguments of :class:`UAVSwarmEnv` (set by :func:`setup_core`), then calls the
    subclass's ``_build()`` for its spaces; ``render`` draws the state ``_current()`` returns
    (batch 1; None before the first reset).
    """

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper",
        instance: Instance | None = None,
        instance_seed: int = 0,
        aoi_resolution: str = "cluster",
        render_mode: str | None = None,
        **overrides: Any,
    ):
        setup_core(self, scenario, instance, instance_seed, aoi_resolution, render_mode, overrides)
        self._build()

    def _build(self) -> None:
        raise NotImplementedError

    def _current(self) -> SwarmState | None:
        raise NotImplementedError

    def render(self) -> str | None:
        """The ``"ansi"`` text picture of the current state (None if ``render_mode`` is None)."""
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='ansi'")
            return None
        state = self._current()
        state = state if state is not None else self.sim.reset(1)
        return render_ansi(self.instance, state.cells[0], state.ages[0], int(state.frame[0]))


# ---------------------------------------------------------------------- the environment
class UAVSwarmEnv(SwarmCore, gym.Env):
    """Centralised UAV-swarm environment (see the module docstring, the environment card).

    Parameters
    ----------
    scenario : str, Path or Scenario, default "paper"
    instance : Instance, optional
    instance_seed : int, default 0
    aoi_resolution : {"cluster", "device"}, default "cluster"
    render_mode : {None, "ansi"}, default None
    **overrides
        Scenario fields.

    Attributes
    ----------
    instance : Instance
    sim : SwarmSimulator
    state : SwarmState or None
        Current state (batch 1); None before the first reset.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def _build(self) -> None:
        self.action_space = joint_action_space(self.instance)
        self.observation_space = joint_observation_space(self.instance, self.aoi_resolution)
        self.state: SwarmState | None = None
        self._done = True

    # ------------------------------------------------------------------ API
    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode; ``options`` is accepted and unused."""
        super().reset(seed=seed)
        if seed is not None:
            self.action_space.seed(seed)
            self.observation_space.seed(seed)
        self.state = self.sim.reset(1)
        self._done = False
        return self._observation(), joint_info(null_result(self.sim, self.state))

    def step(self, action):
        """Play one frame with ``action`` of shape (2U,): ``[move_0, cluster_0, move_1, ...]``."""
        if self.state is None or self._done:
            raise gym.error.ResetNeeded(
                "call reset() before step(): the episode has not started or has ended"
            )
        moves, clusters = split_joint_action(np.asarray(action)[None], self.n_uavs, self.n_clusters)
        out: StepResult = self.sim.step(self.state, moves, clusters)
        self.state = out.state
        truncated = bool(out.done[0])
        self._done = truncated
        return self._observation(), -float(out.cost[0]), False, truncated, joint_info(out)

    def _current(self) -> SwarmState | None:
        return self.state

    # ------------------------------------------------------------------ helpers
    def action_masks(self) -> np.ndarray:
        """Mask over the whole action, bool, shape (U * (5 + C),) (sb3-contrib's MaskablePPO
        calls this; the layout is that of ``obs["action_mask"]``)."""
        if self.state is None:
            raise gym.error.ResetNeeded("call reset() first")
        return joint_mask(self.sim.legal_moves(self.state), self.n_clusters)[0]

    def _observation(self) -> dict[str, np.ndarray]:
        obs = joint_observation(self.sim, self.state, self.aoi_resolution)
        return {k: v[0] for k, v in obs.items()}
