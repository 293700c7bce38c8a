"""The one action codec: a UAV's (move, cluster) as one index, and K UAVs' choices as one.

A UAV's action is ``a = move * C + cluster`` in ``[0, 5 C)``: moves in the order of
:data:`~aoi_opt.geometry.MOVE_NAMES` (N, S, E, W, H), clusters in ``[0, C)``. A joint action
of K UAVs is the mixed-radix number of their actions, UAV 0 most significant:
``joint = sum_k a_k (5 C)^(K - 1 - k)`` in ``[0, (5 C)^K)``. The PettingZoo environment, the
DQN learners, their masks and the exact DP all count actions this way.

The arithmetic uses only ``*``, ``+``, ``//`` and ``%``, so every function takes numpy arrays,
torch tensors or plain ints alike and returns the same kind. Range checks belong to the
callers that take outside input (:func:`aoi_opt.envs.parallel.encode_action`).
"""

from __future__ import annotations

import numpy as np

from .geometry import N_MOVES

__all__ = [
    "N_MOVES",
    "n_actions",
    "encode",
    "decode",
    "encode_joint",
    "decode_joint",
    "action_mask",
]


def n_actions(n_clusters: int, uavs: int = 1) -> int:
    """Number of joint actions of ``uavs`` UAVs, ``(5 C)^uavs``."""
    return (N_MOVES * int(n_clusters)) ** int(uavs)


def encode(move, cluster, n_clusters: int):
    """``move * C + cluster`` (elementwise)."""
    return move * n_clusters + cluster


def decode(action, n_clusters: int):
    """``(move, cluster)`` of ``action``, the inverse of :func:`encode` (elementwise)."""
    return action // n_clusters, action % n_clusters


def encode_joint(actions, n_clusters: int):
    """Joint index of per-UAV actions ``(..., K)``, shape ``(...)``."""
    base = N_MOVES * n_clusters
    joint = actions[..., 0]
    for k in range(1, actions.shape[-1]):
        joint = joint * base + actions[..., k]
    return joint


def decode_joint(joint, n_clusters: int, uavs: int):
    """Per-UAV actions ``(..., K)`` of joint indices ``joint``, the inverse of
    :func:`encode_joint`: int64, a torch tensor for a tensor, else a numpy array."""
    base = N_MOVES * n_clusters
    is_tensor = hasattr(joint, "unsqueeze")
    joint = joint.long() if is_tensor else np.asarray(joint, dtype=np.int64)
    digits = []  # UAV K-1 (least significant) first
    for _ in range(uavs):
        digits.append(joint % base)
        joint = joint // base
    if is_tensor:
        import torch  # reached only with a tensor in hand: torch is imported already

        return torch.stack(digits[::-1], dim=-1)
    return np.stack(digits[::-1], axis=-1)


def action_mask(legal_moves, n_clusters: int):
    """Legal actions ``(..., 5 C)`` of each UAV from its legal moves ``(..., 5)``.

    Action ``a`` is legal when its move ``a // C`` is: every cluster may be served. Takes and
    returns a numpy array or a torch tensor.
    """
    if hasattr(legal_moves, "repeat_interleave"):  # a torch tensor
        return legal_moves.repeat_interleave(n_clusters, dim=-1)
    return np.repeat(legal_moves, n_clusters, axis=-1)
