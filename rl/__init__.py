"""DQN and the paper's four learning schemes (C-RL, Co-MARL, PCo-MARL, D-MARL).

Modules, one job each:

* :mod:`rl.config` -- :class:`DQNConfig` and :class:`TrainConfig`, every default documented;
* :mod:`rl.networks` -- G independent MLPs as one stack of weight tensors;
* :mod:`rl.replay` -- preallocated replay memory, learner first;
* :mod:`rl.dqn` -- the learner: masked epsilon-greedy, TD targets, loss, target network;
* :mod:`rl.schemes` -- what each scheme's learners see, their rewards and actions;
* :mod:`rl.trainer` -- the batched training loop (one seed or several in one stack),
  metrics, checkpoints, resume;
* :mod:`rl.checkpoint` -- the checkpoint file;
* :mod:`rl.policy` -- a trained learner as an :class:`aoi_opt.policy.Policy`;
* :mod:`rl.complexity` -- Table II: multiply-adds, time per episode, signalling;
* :mod:`rl.cli` -- ``aoi-opt train`` and ``aoi-opt evaluate``.

Torch is imported by every module here except :mod:`rl.config` and :mod:`rl.errors`.
"""

from .config import SCHEMES, DQNConfig, TrainConfig
from .errors import ActionSpaceTooLarge, CheckpointError, RLConfigError

__all__ = [
    "SCHEMES",
    "DQNConfig",
    "TrainConfig",
    "ActionSpaceTooLarge",
    "CheckpointError",
    "RLConfigError",
]
