"""G independent multilayer perceptrons evaluated and trained as one stack of weight tensors.

Layer ``l`` of all G networks is a weight tensor ``(G, in_l, out_l)`` and a bias ``(G, 1, out_l)``;
a forward pass is one :func:`torch.baddbmm` per layer over inputs ``(G, N, in)``. Network g sees
only its own slice, so the stack computes exactly what G separate ``nn.Linear`` stacks compute
(tested) and, since the loss is a sum over groups, each network receives exactly its own
gradient. G is U (one Q-network per UAV) for the MARL schemes and 1 for C-RL.

Cost of one forward pass: ``G N sum_l in_l out_l`` multiply-adds (biases and ReLUs aside).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["StackedMLP", "forward_saving", "mlp_gradients"]


def forward_saving(
    weights: Sequence[torch.Tensor], biases: Sequence[torch.Tensor], x: torch.Tensor
) -> list[torch.Tensor]:
    """Every layer's activation of the stack ``weights`` ``(G, in_l, out_l)``, ``biases``
    ``(G, 1, out_l)`` for inputs ``x`` ``(G, N, in)``, for :func:`mlp_gradients`.

    Returns ``[x, h_1, ..., h_L]``: ``h_l`` ``(G, N, out_l)`` is layer l's output after its
    ReLU (the last has none). A pure function of tensors, so it can be compiled.
    """
    acts = [x]
    last = len(weights) - 1
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        x = torch.baddbmm(b, x, w)
        if i < last:
            x = torch.relu_(x)  # x is this call's own new tensor
        acts.append(x)
    return acts


def mlp_gradients(
    weights: Sequence[torch.Tensor], acts: Sequence[torch.Tensor], d_out: torch.Tensor
) -> list[torch.Tensor]:
    """Gradients of a loss with respect to the weights and biases, by hand.

    ``acts`` comes from :func:`forward_saving`; ``d_out`` ``(G, N, out)`` is the loss's
    gradient with respect to the outputs. Returns ``[dW_1, db_1, ..., dW_L, db_L]``, the
    order and shapes of :class:`StackedMLP`'s parameters. The arithmetic is the one autograd runs for the forward
    pass (tested): for ``h_l = relu(h_{l-1} W_l + b_l)``, ``dW_l = h_{l-1}^T d_l``,
    ``db_l = sum_n d_l``, ``d_{l-1} = (d_l W_l^T) [h_{l-1} > 0]``; the input's own gradient is
    never formed. Writing the few matrix products directly avoids autograd's graph and engine,
    most of a small network's step on a CPU.
    """
    grads: list[torch.Tensor] = [d_out] * (2 * len(weights))
    d = d_out
    for i in range(len(weights) - 1, -1, -1):
        grads[2 * i] = torch.bmm(acts[i].transpose(1, 2), d)
        grads[2 * i + 1] = d.sum(dim=1, keepdim=True)
        if i > 0:
            d = torch.bmm(d, weights[i].transpose(1, 2))
            d = torch.ops.aten.threshold_backward(d, acts[i], 0)
    return grads


class StackedMLP(nn.Module):
    """``G`` MLPs ``in_dim -> hidden... -> out_dim`` with ReLU between layers.

    Parameters
    ----------
    groups : int
        Number G of independent networks.
    in_dim, out_dim : int
        Input and output widths.
    hidden : sequence of int
        Hidden widths (the paper's ``(64, 128, 64)``).
    generator : torch.Generator, optional
        Source of the initial weights, drawn as ``nn.Linear`` does:
        ``U(-1/sqrt(in), 1/sqrt(in))`` for weights and biases.

    Examples
    --------
    >>> net = StackedMLP(3, 14, (64, 128, 64), 60, generator=torch.Generator().manual_seed(0))
    >>> net(torch.zeros(3, 5, 14)).shape
    torch.Size([3, 5, 60])
    """

    def __init__(
        self,
        groups: int,
        in_dim: int,
        hidden: Sequence[int],
        out_dim: int,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        if groups < 1 or in_dim < 1 or out_dim < 1 or any(h < 1 for h in hidden):
            raise ValueError(
                f"groups, widths must be >= 1: groups={groups}, in={in_dim}, hidden={tuple(hidden)}, out={out_dim}"
            )
        self.groups = int(groups)
        self.widths = (int(in_dim), *(int(h) for h in hidden), int(out_dim))
        weights, biases = [], []
        for i, (fan_in, fan_out) in enumerate(zip(self.widths[:-1], self.widths[1:], strict=True)):
            bound = 1.0 / math.sqrt(fan_in)
            w = torch.empty(groups, fan_in, fan_out).uniform_(-bound, bound, generator=generator)
            b = torch.empty(groups, 1, fan_out).uniform_(-bound, bound, generator=generator)
            weights.append(nn.Parameter(w))
            biases.append(nn.Parameter(b))
            self.register_parameter(f"weight{i}", weights[-1])
            self.register_parameter(f"bias{i}", biases[-1])
        # Plain tuples for the hot path (nn.ParameterList indexing is slow); the parameters
        # themselves are registered above as weight0, bias0, weight1, ...
        self.weights = tuple(weights)
        self.biases = tuple(biases)

    @property
    def in_dim(self) -> int:
        return self.widths[0]

    @property
    def out_dim(self) -> int:
        return self.widths[-1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs ``(G, N, out_dim)`` of inputs ``x`` of shape ``(G, N, in_dim)``."""
        return self.forward_groups(slice(None), x)

    def forward_groups(self, groups: slice, x: torch.Tensor) -> torch.Tensor:
        """Outputs ``(K, N, out_dim)`` of the K networks ``groups`` (a slice, e.g. ``u::U``)
        for inputs ``x`` of shape ``(K, N, in_dim)``; strided views, no weight copies."""
        weights = [w[groups] for w in self.weights]
        return forward_saving(weights, [b[groups] for b in self.biases], x)[-1]

    @classmethod
    def stack(cls, nets: Sequence[StackedMLP]) -> StackedMLP:
        """One stack holding the groups of ``nets`` in order (all of the same widths)."""
        first = nets[0]
        if any(n.widths != first.widths for n in nets):
            raise ValueError("only networks of the same widths stack")
        out = cls(sum(n.groups for n in nets), first.in_dim, first.widths[1:-1], first.out_dim)
        with torch.no_grad():
            for i in range(len(out.weights)):
                out.weights[i].copy_(torch.cat([n.weights[i] for n in nets]))
                out.biases[i].copy_(torch.cat([n.biases[i] for n in nets]))
        return out

    def block(self, groups: slice) -> StackedMLP:
        """The networks ``groups`` (a contiguous slice) as a stack of their own that shares this
        one's storage: it sees every later change of these weights, and its ``state_dict`` is
        the state of a stack of just those groups. Not trainable by itself."""
        view = StackedMLP.__new__(StackedMLP)
        nn.Module.__init__(view)
        view.widths = self.widths
        weights = [nn.Parameter(w.detach()[groups], requires_grad=False) for w in self.weights]
        biases = [nn.Parameter(b.detach()[groups], requires_grad=False) for b in self.biases]
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            view.register_parameter(f"weight{i}", w)
            view.register_parameter(f"bias{i}", b)
        view.weights, view.biases = tuple(weights), tuple(biases)
        view.groups = weights[0].shape[0]
        return view

    @torch.no_grad()
    def forward_saving(self, x: torch.Tensor) -> list[torch.Tensor]:
        """Every layer's activation for inputs ``x`` ``(G, N, in_dim)`` (:func:`forward_saving`);
        no autograd graph is built."""
        return forward_saving(self.weights, self.biases, x)

    @torch.no_grad()
    def backward_into_grads(self, acts: list[torch.Tensor], d_out: torch.Tensor) -> None:
        """Set every parameter's ``.grad`` to the gradient of a loss whose gradient at the
        outputs is ``d_out`` ``(G, N, out_dim)`` (:func:`mlp_gradients`; ``acts`` from
        :meth:`forward_saving`)."""
        for p, g in zip(self.parameters(), mlp_gradients(self.weights, acts, d_out), strict=True):
            p.grad = g

    def macs_per_sample(self) -> int:
        """Multiply-adds of one network for one input vector: ``sum_l in_l out_l``."""
        return sum(a * b for a, b in zip(self.widths[:-1], self.widths[1:], strict=True))

    @torch.no_grad()
    def load_linear_stacks(self, stacks: Sequence[nn.Sequential]) -> None:
        """Copy the weights of G ``nn.Sequential`` stacks of ``nn.Linear`` (and ReLU) into the stack."""
        if len(stacks) != self.groups:
            raise ValueError(f"need {self.groups} stacks, got {len(stacks)}")
        for g, seq in enumerate(stacks):
            linears = [m for m in seq if isinstance(m, nn.Linear)]
            if len(linears) != len(self.weights):
                raise ValueError(
                    f"stack {g} has {len(linears)} linear layers, need {len(self.weights)}"
                )
            for layer, w, b in zip(linears, self.weights, self.biases, strict=True):
                w[g].copy_(layer.weight.T)
                b[g, 0].copy_(layer.bias)

    @torch.no_grad()
    def to_linear_stacks(self) -> list[nn.Sequential]:
        """G separate ``nn.Sequential`` stacks of ``nn.Linear`` and ReLU holding copies of the weights."""
        stacks = []
        for g in range(self.groups):
            layers: list[nn.Module] = []
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                lin = nn.Linear(w.shape[1], w.shape[2])
                lin.weight.copy_(w[g].T)
                lin.bias.copy_(b[g, 0])
                layers.append(lin)
                if i < len(self.weights) - 1:
                    layers.append(nn.ReLU())
            stacks.append(nn.Sequential(*layers))
        return stacks
