"""The stacked network computes exactly what G separate nn.Linear stacks compute."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rl.networks import StackedMLP


def _separate(groups, widths, seed):
    gen = torch.Generator().manual_seed(seed)
    stacks = []
    for _ in range(groups):
        layers = []
        for i, (a, b) in enumerate(zip(widths[:-1], widths[1:], strict=True)):
            lin = nn.Linear(a, b)
            with torch.no_grad():
                lin.weight.normal_(generator=gen)
                lin.bias.normal_(generator=gen)
            layers.append(lin)
            if i < len(widths) - 2:
                layers.append(nn.ReLU())
        stacks.append(nn.Sequential(*layers))
    return stacks


@pytest.mark.parametrize("groups", [1, 3])
def test_forward_and_gradients_equal_separate_linear_stacks(groups):
    widths = (7, 64, 128, 64, 20)
    stacks = _separate(groups, widths, seed=1)
    net = StackedMLP(groups, widths[0], widths[1:-1], widths[-1])
    net.load_linear_stacks(stacks)
    x = torch.randn(groups, 11, widths[0], generator=torch.Generator().manual_seed(2))
    out = net(x)
    for g in range(groups):
        ref = stacks[g](x[g])
        torch.testing.assert_close(out[g], ref, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(
            net.forward_groups(slice(g, g + 1), x[g : g + 1])[0], ref, rtol=1e-5, atol=1e-5
        )
    # The loss is a sum over groups, so each network gets exactly its own gradient.
    out.square().mean(dim=(1, 2)).sum().backward()
    for g in range(groups):
        stacks[g](x[g]).square().mean().backward()
        linears = [m for m in stacks[g] if isinstance(m, nn.Linear)]
        for lin, w, b in zip(linears, net.weights, net.biases, strict=True):
            torch.testing.assert_close(w.grad[g], lin.weight.grad.T, rtol=1e-4, atol=1e-6)
            torch.testing.assert_close(b.grad[g, 0], lin.bias.grad, rtol=1e-4, atol=1e-6)


def test_round_trip_to_linear_stacks_and_parameter_names():
    net = StackedMLP(2, 5, (8,), 3, generator=torch.Generator().manual_seed(0))
    x = torch.randn(2, 4, 5)
    back = net.to_linear_stacks()
    for g in range(2):
        torch.testing.assert_close(back[g](x[g]), net(x)[g])
    assert [n for n, _ in net.named_parameters()] == ["weight0", "bias0", "weight1", "bias1"]
    assert net.macs_per_sample() == 5 * 8 + 8 * 3


def test_initialisation_is_seeded_and_bounded():
    a = StackedMLP(2, 16, (4,), 3, generator=torch.Generator().manual_seed(5))
    b = StackedMLP(2, 16, (4,), 3, generator=torch.Generator().manual_seed(5))
    c = StackedMLP(2, 16, (4,), 3, generator=torch.Generator().manual_seed(6))
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))
    assert not torch.equal(a.weight0, c.weight0)
    assert a.weight0.abs().max() <= 1 / 4  # U(-1/sqrt(in), 1/sqrt(in)), like nn.Linear
    assert not torch.equal(a.weight0[0], a.weight0[1])  # the groups are independent draws


def test_bad_widths_are_refused():
    with pytest.raises(ValueError):
        StackedMLP(0, 3, (4,), 2)
    with pytest.raises(ValueError):
        StackedMLP(1, 3, (0,), 2)


@pytest.mark.parametrize("groups", [1, 4])
def test_hand_written_backward_equals_autograd(groups):
    gen = torch.Generator().manual_seed(3)
    net = StackedMLP(groups, 9, (16, 32, 8), 6, generator=gen)
    x = torch.randn(groups, 13, 9, generator=gen)
    d_out = torch.randn(groups, 13, 6, generator=gen)
    (net(x) * d_out).sum().backward()  # autograd: gradient d_out at the outputs
    expected = [p.grad.clone() for p in net.parameters()]
    net.zero_grad(set_to_none=True)
    acts = net.forward_saving(x)
    torch.testing.assert_close(acts[-1], net(x).detach(), rtol=0, atol=0)
    net.backward_into_grads(acts, d_out)
    for p, e in zip(net.parameters(), expected, strict=True):
        torch.testing.assert_close(p.grad, e, rtol=1e-6, atol=1e-7)


def test_stack_and_block_share_and_split_groups():
    a = StackedMLP(2, 5, (8,), 3, generator=torch.Generator().manual_seed(0))
    b = StackedMLP(3, 5, (8,), 3, generator=torch.Generator().manual_seed(1))
    both = StackedMLP.stack([a, b])
    x = torch.randn(5, 4, 5)
    torch.testing.assert_close(both(x), torch.cat([a(x[:2]), b(x[2:])]), rtol=0, atol=0)
    view = both.block(slice(2, 5))
    assert view.groups == 3 and torch.equal(view(x[2:]), b(x[2:]))
    with torch.no_grad():
        both.weight0.add_(1.0)  # the view follows the stack's weights
    assert torch.equal(view.weight0, both.weight0[2:])
    torch.testing.assert_close(both.forward_groups(slice(1, None, 2), x[1::2]), both(x)[1::2])
