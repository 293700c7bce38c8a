"""The action codec: one mixed-radix numbering of (move, cluster) choices, numpy and torch."""

from __future__ import annotations

import numpy as np
import torch

from aoi_opt import actions as codec
from aoi_opt.envs import decode_action, encode_action


def test_codec_round_trips_every_joint_action():
    c, k = 3, 2
    n = codec.n_actions(c, k)
    assert n == (5 * c) ** k
    joint = np.arange(n)
    sub = codec.decode_joint(joint, c, k)
    assert sub.shape == (n, k) and sub.min() == 0 and sub.max() == 5 * c - 1
    np.testing.assert_array_equal(codec.encode_joint(sub, c), joint)
    move, cluster = codec.decode(sub, c)
    np.testing.assert_array_equal(codec.encode(move, cluster, c), sub)
    assert (move < 5).all() and (cluster < c).all()
    # UAV 0 is the most significant digit
    assert codec.encode_joint(np.array([1, 0]), c) == 5 * c


def test_codec_matches_the_env_and_works_on_tensors():
    c = 4
    a = torch.arange(codec.n_actions(c))
    move, cluster = codec.decode(a, c)
    assert isinstance(move, torch.Tensor)
    np.testing.assert_array_equal(np.stack(decode_action(a.numpy(), c)), np.stack([move, cluster]))
    assert encode_action(3, 2, c) == codec.encode(3, 2, c) == 14
    legal = np.array([[True, False, True, True, True]])
    mask = codec.action_mask(legal, c)
    assert mask.shape == (1, 5 * c)
    np.testing.assert_array_equal(mask[0], legal[0][codec.decode(np.arange(5 * c), c)[0]])
    np.testing.assert_array_equal(codec.action_mask(torch.from_numpy(legal), c).numpy(), mask)
