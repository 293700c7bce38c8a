"""The arithmetic of one DQN gradient step, as one pure function of tensors, eager or compiled.

From a sampled batch and the online and target stacks' weights, :class:`TDStep` computes the
TD targets, the loss's gradient at the outputs and every parameter's gradient (the backward
pass written by hand, :func:`rl.networks.mlp_gradients`): no autograd, no state, nothing but
tensor operations. That makes the whole step one graph for :func:`torch.compile`, which fuses
the elementwise work between the matrix products (encoding, masks, arg-max, targets, the loss
gradient, the ReLU masks, the bias sums) into a few loops and removes the per-operation
dispatch. The matrix products stay the same calls (compiled code calls the same BLAS
kernels), so the compiled step computes what the eager one does up to the rounding of fused
reductions (tested).

It is an option (``TrainConfig.compile``, ``aoi-opt train --compile``), off by default:
measured on this project's 2-core CPU (``benchmarks/bench_training.py --tables d``: the same
updates in interleaved blocks, the paper's networks at U = 10, batch 128), the compiled step
was only 4-17% faster than the eager one, since the matrix products dominate; compiling costs
5-20 s once per process and batch shape. Where compiling
fails (no C compiler, an unsupported platform) the step warns once and runs eagerly.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence

import torch

from .config import DQNConfig
from .masks import mask_illegal
from .networks import StackedMLP, forward_saving, mlp_gradients
from .replay import Batch

__all__ = ["TDStep"]


class TDStep:
    """Gradients of the TD loss of G stacked networks on one batch.

    Parameters
    ----------
    cfg : DQNConfig
        Loss, Double DQN and discount.
    n_clusters : int
        C (the action masks).
    encode : callable
        Raw observations ``(G, M, R)`` -> network inputs ``(G, M, in)``.
    compiled : bool
        Run the arithmetic through :func:`torch.compile`.

    Calling it with the online and target :class:`~rl.networks.StackedMLP`, a
    :class:`~rl.replay.Batch` of N transitions per network and the reward offsets ``(G,)`` (or
    None) returns ``(grads, q, y, diff)``: the parameters' gradients in the online stack's
    parameter order, and ``Q(s, a)``, the targets and their difference, each ``(G, N)``.
    """

    def __init__(
        self,
        cfg: DQNConfig,
        n_clusters: int,
        encode: Callable[[torch.Tensor], torch.Tensor],
        compiled: bool = False,
    ):
        self.encode = encode
        self.n_clusters = int(n_clusters)
        self.double = cfg.double
        self.gamma = cfg.gamma
        self.loss = cfg.loss
        self.huber_delta = cfg.huber_delta
        self.compiled = bool(compiled)
        self._compiled_fn = torch.compile(self.gradients, dynamic=False) if compiled else None
        self._proven = False  # a compiled call has succeeded

    @staticmethod
    def arguments(
        online: StackedMLP, target: StackedMLP, batch: Batch, offset: torch.Tensor | None
    ) -> tuple:
        """The tensors :meth:`gradients` takes, in its order."""
        return (
            online.weights,
            online.biases,
            target.weights,
            target.biases,
            batch.observations,
            batch.action,
            batch.reward,
            batch.next_legal,
            batch.done,
            batch.discount,
            offset,
        )

    def __call__(
        self, online: StackedMLP, target: StackedMLP, batch: Batch, offset: torch.Tensor | None
    ):
        args = self.arguments(online, target, batch, offset)
        if self._compiled_fn is None:
            return self.gradients(*args)
        if self._proven:
            return self._compiled_fn(*args)
        try:
            out = self._compiled_fn(*args)
        except Exception as exc:  # any compiler failure: run eagerly instead
            warnings.warn(
                f"torch.compile of the gradient step failed ({type(exc).__name__}: "
                f"{str(exc).splitlines()[0] if str(exc) else ''}); running it eagerly",
                RuntimeWarning,
                stacklevel=2,
            )
            self._compiled_fn = None
            return self.gradients(*args)
        self._proven = True
        return out

    def gradients(
        self,
        weights: Sequence[torch.Tensor],
        biases: Sequence[torch.Tensor],
        target_weights: Sequence[torch.Tensor],
        target_biases: Sequence[torch.Tensor],
        observations: torch.Tensor,
        action: torch.Tensor,
        reward: torch.Tensor,
        next_legal: torch.Tensor,
        done: torch.Tensor,
        discount: torch.Tensor | None,
        offset: torch.Tensor | None,
    ):
        """The step itself (see the class); shapes as in :class:`~rl.replay.Batch`.

        For ``l(q) = mean_n (q - y)^2`` the gradient at the outputs is ``2 (q - y) / N`` at
        the action taken and 0 elsewhere; for Huber ``clamp(q - y, -delta, delta) / N``.
        """
        n = action.shape[1]
        both = self.encode(observations)  # (G, 2N, in): states, then next states
        q_next = forward_saving(target_weights, target_biases, both[:, n:])[-1]
        if self.double:  # one online pass over states and next states
            acts = forward_saving(weights, biases, both)
            q_pick = mask_illegal(acts[-1][:, n:], next_legal, self.n_clusters)
            v_next = q_next.gather(-1, q_pick.argmax(-1, keepdim=True)).squeeze(-1)
            acts = [a[:, :n] for a in acts]
        else:
            v_next = mask_illegal(q_next, next_legal, self.n_clusters).amax(-1)
            acts = forward_saving(weights, biases, both[:, :n])
        y = self.targets(reward, done, discount, v_next, offset)
        index = action.unsqueeze(-1)
        q = acts[-1].gather(-1, index).squeeze(-1)
        diff = q - y
        if self.loss == "mse":
            d_q = diff * (2.0 / n)
        else:
            d_q = diff.clamp(-self.huber_delta, self.huber_delta) / n
        d_out = torch.zeros_like(acts[-1]).scatter_(-1, index, d_q.unsqueeze(-1))
        return mlp_gradients(weights, acts, d_out), q, y, diff

    def targets(self, reward, done, discount, v_next, offset):
        """TD targets ``(G, N)``: ``r - c + gamma (1 - done) v_next``; for a k-frame return the
        centring offset c is taken once per frame, ``c (1 - gamma^k) / (1 - gamma)``, and the
        bootstrap discount is ``gamma^k`` (``discount``)."""
        gamma = self.gamma
        if discount is None:
            if offset is not None:
                reward = reward - offset[:, None]
            return reward + gamma * (~done) * v_next
        if offset is not None:
            reward = reward - offset[:, None] * ((1.0 - discount) / (1.0 - gamma))
        return reward + discount * (~done) * v_next
