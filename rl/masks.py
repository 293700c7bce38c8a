"""Masks of the legal actions: which joint actions a learner may take, and Q-values with the
illegal ones removed (for greedy choices and TD targets alike).

An action of a learner controlling K UAVs is an index into ``(5C)^K`` joint choices (see
:mod:`aoi_opt.actions`); a move off the grid or into a no-fly cell is illegal, so every action
that contains it is too.
"""

from __future__ import annotations

import torch

from aoi_opt import actions as codec
from aoi_opt.geometry import N_MOVES

__all__ = ["legal_action_mask", "mask_illegal"]


def legal_action_mask(legal: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """Legal joint actions ``(..., (5C)^K)`` from the legal moves ``(..., K, 5)`` of K UAVs."""
    per_uav = codec.action_mask(legal, n_clusters)  # (..., K, 5C): action a -> move a // C
    k = per_uav.shape[-2]
    mask = per_uav[..., 0, :]
    for i in range(1, k):
        mask = (mask[..., :, None] & per_uav[..., i, None, :]).flatten(-2)
    return mask


def mask_illegal(q: torch.Tensor, legal: torch.Tensor, n_clusters: int) -> torch.Tensor:
    """``q`` ``(..., (5C)^K)`` with every illegal action set to -inf (a new tensor).

    K = 1: one masked fill. K > 1: the per-UAV penalties (0 or -inf) are added by
    broadcasting over the K action axes, never building the joint mask.
    """
    k = legal.shape[-2]
    if k == 1:  # action a = move * C + cluster: the move mask broadcasts over the C clusters
        lead = q.shape[:-1]
        illegal = ~legal[..., 0, :, None]  # (..., 5, 1)
        return q.view(*lead, N_MOVES, n_clusters).masked_fill(illegal, -torch.inf).view(q.shape)
    per_uav = codec.action_mask(legal, n_clusters)  # (..., K, 5C)
    a = codec.n_actions(n_clusters)
    penalty = torch.zeros(per_uav.shape, dtype=q.dtype, device=q.device)
    penalty.masked_fill_(~per_uav, -torch.inf)
    out = q.reshape(*q.shape[:-1], *([a] * k)).clone()
    lead = q.dim() - 1
    for i in range(k):
        shape = [1] * k
        shape[i] = a
        out += penalty[..., i, :].reshape(*penalty.shape[:lead], *shape)
    return out.reshape(q.shape)
