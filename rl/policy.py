"""A trained learner as a :class:`aoi_opt.policy.Policy`: greedy, masked, scored like any baseline.

:class:`LearnedPolicy` acts greedily (epsilon = 0) over the legal actions of the networks it is
given, seeing exactly what its scheme lets it see; a D-MARL policy keeps its own AoI estimates,
fed only by the clusters it chose itself. Greedy, it takes no randomness, so the same state
always gives the same actions. With ``epsilon`` > 0 it takes, per UAV group and episode, a
uniform random legal action with that probability, drawn from the generator the scorer hands to
``reset`` (so the same seed gives the same scores): how a policy holds up under the exploration
it was trained with.

Entry points for the policy registry (group ``aoi_opt.policies``); option ``checkpoint=PATH``
gives the trained networks, none gives freshly initialised ones (for the conformance tests)::

    co-marl = "rl.policy:co_marl"
    pco-marl = "rl.policy:pco_marl"
    d-marl = "rl.policy:d_marl"
    c-rl = "rl.policy:c_rl"        # refuses (5C)^U above 2^18, e.g. the paper's U = 10
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aoi_opt.instance import Instance
from aoi_opt.policy import BasePolicy
from aoi_opt.simulator import SwarmSimulator

from .dqn import DQNLearner
from .errors import CheckpointError, RLConfigError
from .schemes import Scheme

__all__ = ["LearnedPolicy", "make_learned_policy", "co_marl", "pco_marl", "d_marl", "c_rl"]


class LearnedPolicy(BasePolicy):
    """Greedy policy of a DQN learner set under its scheme.

    Parameters
    ----------
    learner : DQNLearner
        Trained networks (only the online network is used).
    scheme : Scheme
        Fresh scheme object of the learner's scheme and instance (holds D-MARL's estimates).
    name : str, optional
        Name in score tables; default the scheme's name, with ``(eps E)`` when ``epsilon`` > 0.
    epsilon : float
        Probability in [0, 1] of a uniform random legal action (0: greedy, the default).
    """

    def __init__(
        self,
        learner: DQNLearner,
        scheme: Scheme,
        name: str | None = None,
        epsilon: float = 0.0,
    ):
        epsilon = float(epsilon)
        if not 0.0 <= epsilon <= 1.0:  # also refuses nan
            raise RLConfigError("epsilon", f"must be in [0, 1], got {epsilon!r}")
        self.learner = learner
        self.scheme = scheme
        self.epsilon = epsilon
        self.name = name or (scheme.name + (f" (eps {epsilon:g})" if epsilon else ""))
        self._clusters: np.ndarray | None = None

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, name: str | None = None, epsilon: float = 0.0
    ) -> LearnedPolicy:
        """The policy stored in a training checkpoint (see :mod:`rl.checkpoint`), greedy unless
        ``epsilon`` > 0."""
        from .checkpoint import load_checkpoint, restore_learner

        ckpt = load_checkpoint(path, with_replay=False)
        learner, scheme, _instance = restore_learner(ckpt)
        return cls(learner, scheme, name=name, epsilon=epsilon)

    @property
    def instance(self) -> Instance:
        return self.scheme.instance

    def fit(self, instance: Instance) -> None:
        """Refuse ``instance`` unless it is the one trained on: networks do not transfer."""
        if instance.digest != self.scheme.instance.digest:
            raise CheckpointError(
                f"policy {self.name!r} was trained on instance {self.scheme.instance.digest}, "
                f"not on {instance.digest}"
            )

    def reset(self, sim: SwarmSimulator, batch: int, rng: np.random.Generator) -> None:
        super().reset(sim, batch, rng)
        self.scheme.reset(batch)
        self._clusters = None

    def act(self, state):
        legal = self.sim.legal_moves(state)
        rng = self.rng if self.epsilon else None
        if self.epsilon and rng is None:
            raise ValueError("an epsilon-greedy policy needs the generator given to reset()")
        _raw, actions = self.scheme.act(self.learner, state, legal, self.epsilon, rng)
        moves, clusters = self.scheme.decode(actions)
        self._clusters = clusters
        return moves.cpu().numpy(), clusters.cpu().numpy()

    def observe(self, result):
        if self._clusters is None:
            raise RuntimeError("observe() called before act()")
        self.scheme.feedback(result, self._clusters)


def make_learned_policy(
    instance: Instance, scheme: str, checkpoint: str | None = None, seed: int = 0
) -> LearnedPolicy:
    """Registry factory: the greedy policy of ``scheme`` on ``instance``.

    With ``checkpoint`` (a ``checkpoint.pt`` or ``policy.pt`` of that scheme, trained on this
    very instance) the trained networks; without, freshly initialised networks drawn from
    ``seed`` (what the conformance tests run). The policy is named after the scheme.
    """
    import torch

    from .config import untrained_config
    from .schemes import make_scheme

    if checkpoint is None:
        s = make_scheme(scheme, instance)
        learner = DQNLearner(
            s.groups,
            s.in_dim,
            s.n_clusters,
            s.controlled,
            untrained_config(),
            torch.Generator().manual_seed(seed),
        )
        return LearnedPolicy(learner, make_scheme(scheme, instance))
    policy = LearnedPolicy.from_checkpoint(checkpoint)
    if policy.scheme.name != scheme:
        raise CheckpointError(
            f"checkpoint {checkpoint} holds scheme {policy.scheme.name!r}, not {scheme!r}"
        )
    if policy.instance.digest != instance.digest:
        raise CheckpointError(
            f"checkpoint {checkpoint} was trained on instance {policy.instance.digest}, not {instance.digest}"
        )
    return policy


def co_marl(instance: Instance, checkpoint: str | None = None, seed: int = 0) -> LearnedPolicy:
    """Registry factory of the Co-MARL greedy policy (see :func:`make_learned_policy`)."""
    return make_learned_policy(instance, "co-marl", checkpoint, seed)


def pco_marl(instance: Instance, checkpoint: str | None = None, seed: int = 0) -> LearnedPolicy:
    """Registry factory of the PCo-MARL greedy policy (see :func:`make_learned_policy`)."""
    return make_learned_policy(instance, "pco-marl", checkpoint, seed)


def d_marl(instance: Instance, checkpoint: str | None = None, seed: int = 0) -> LearnedPolicy:
    """Registry factory of the D-MARL greedy policy (see :func:`make_learned_policy`)."""
    return make_learned_policy(instance, "d-marl", checkpoint, seed)


def c_rl(instance: Instance, checkpoint: str | None = None, seed: int = 0) -> LearnedPolicy:
    """Registry factory of the C-RL greedy policy; raises :class:`~rl.errors.ActionSpaceTooLarge`
    where ``(5C)^U`` is too large (at the paper's U = 10)."""
    return make_learned_policy(instance, "c-rl", checkpoint, seed)
