"""TorchRL: the PettingZoo env through ``PettingZooWrapper``, trained by masked PPO, scored.

    python examples/torchrl_ppo.py                   # 150k frames on `small`

``PettingZooWrapper`` takes ``uav_swarm_v1`` as it is: it finds the action mask in the
observations (``("uav", "action_mask")``) and groups the agents ``uav_0, uav_1, ...`` as
``"uav"``. One policy network shared by the agents (the one-hot ``"agent"`` entry tells them
apart) samples from a ``MaskedCategorical``, so no illegal move is ever played; a
per-agent critic and TorchRL's ``ClipPPOLoss`` with GAE train it (independent PPO). The
greedy policy is scored on the joint swarm through :class:`aoi_opt.adapter.ObservationPolicy`.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs
from torchrl.modules import MaskedCategorical, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from aoi_opt.adapter import ObservationPolicy
from aoi_opt.envs import parallel_env

try:
    from scoring import base_parser, compare
except ImportError:  # imported as examples.torchrl_ppo
    from examples.scoring import base_parser, compare

GROUP = "uav"  # TorchRL's group of the agents uav_0, uav_1, ...


class Features(nn.Module):
    """One float vector per agent: its one-hot cell, its one-hot index, ages / A_max."""

    def __init__(self, a_max: float):
        super().__init__()
        self.a_max = a_max

    def forward(self, cell, agent, aoi):
        return torch.cat([cell.flatten(-2).float(), agent, aoi / self.a_max], dim=-1)


def build(env, hidden: int = 64):
    """Shared-parameter actor and per-agent critic for the wrapped env."""
    obs_spec = env.observation_spec[GROUP, "observation"]
    n_actions = env.full_action_spec[GROUP, "action"].space.n
    width = obs_spec["cell"].shape[-2:].numel() + obs_spec["agent"].shape[-1]
    width += obs_spec["aoi"].shape[-1]
    a_max = float(obs_spec["aoi"].space.high.max())
    keys = [(GROUP, "observation", k) for k in ("cell", "agent", "aoi")]
    features = TensorDictModule(Features(a_max), in_keys=keys, out_keys=[(GROUP, "features")])

    def mlp(out):
        return nn.Sequential(nn.Linear(width, hidden), nn.Tanh(), nn.Linear(hidden, out))

    logits = TensorDictModule(mlp(n_actions), [(GROUP, "features")], [(GROUP, "logits")])
    actor = ProbabilisticActor(
        TensorDictSequential(features, logits),
        in_keys={"logits": (GROUP, "logits"), "mask": (GROUP, "action_mask")},
        out_keys=[(GROUP, "action")],
        distribution_class=MaskedCategorical,
        return_log_prob=True,
        log_prob_key=(GROUP, "log_prob"),
    )
    value = TensorDictModule(mlp(1), [(GROUP, "features")], [(GROUP, "state_value")])
    critic = TensorDictSequential(features, value)
    return actor, critic


def greedy_act_fn(actor, width: int):
    """A callable on aoi_opt agent-view observations: the actor's most likely legal action."""
    features, logits_net = actor.module[0].module[0].module, actor.module[0].module[1].module

    def act(obs: dict) -> np.ndarray:
        with torch.no_grad():
            cell = nn.functional.one_hot(torch.as_tensor(obs["cell"]), width)
            x = features(cell, torch.as_tensor(obs["agent"]), torch.as_tensor(obs["aoi"]))
            logits = logits_net(x)
            logits[~torch.as_tensor(obs["action_mask"], dtype=torch.bool)] = -torch.inf
            return logits.argmax(dim=-1).numpy()

    return act


def main(argv: list[str] | None = None) -> dict:
    parser = base_parser(__doc__, steps=150_000)
    parser.add_argument("--frames-per-batch", type=int, default=1200)
    parser.add_argument("--epochs", type=int, default=4, help="PPO epochs per batch")
    parser.add_argument("--lr", type=float, default=3e-3)
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)

    pz = parallel_env(scenario=args.scenario, instance_seed=args.instance_seed)
    env = PettingZooWrapper(env=pz, use_mask=True, categorical_actions=True, seed=args.seed)
    check_env_specs(env)
    actor, critic = build(env)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)
    # The actor is a plain MLP: it needs no transform (InitTracker) appended to the env, and
    # saying so keeps torchrl >= 0.16 from appending one (0.15 only warns).
    collector = Collector(
        env,
        actor,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.steps,
        auto_register_policy_transforms=False,
    )
    for batch in collector:
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params)
        for _ in range(args.epochs):
            terms = loss(batch)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        collector.update_policy_weights_()
    collector.shutdown()

    width = env.observation_spec[GROUP, "observation", "cell"].shape[-1]
    policy = ObservationPolicy(
        greedy_act_fn(actor, width),
        view="agent",
        observation_space=pz.observation_space("uav_0"),
        name="torchrl-ppo",
    )
    return compare(policy, pz.instance, args.episodes, args.seed)


if __name__ == "__main__":
    main()
