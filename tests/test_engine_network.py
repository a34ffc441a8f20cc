"""IntegralNetwork: weight sharing between modes, state_dict, training through grad mode."""

import torch

from autoint_cli.engine import IntegralNetwork, PositionalEncoding, Sequential, mlp


def make_net():
    pe = PositionalEncoding(2, bands=3)
    return IntegralNetwork(Sequential(pe, mlp(pe.out_features, 1, width=16, layers=3)), 2)


def test_state_dict_holds_only_parameters_with_stable_names():
    net = make_net()
    sd = net.state_dict()
    assert set(sd) == {name for name, _ in net.named_parameters()}
    assert "body.blocks.1.blocks.0.weight" in sd
    assert list(make_net().state_dict()) == list(sd)  # same names on every construction


def test_state_dict_round_trip():
    a, b = make_net(), make_net()
    b.load_state_dict(a.state_dict())
    x = torch.rand(6, 2)
    torch.testing.assert_close(a(x), b(x), rtol=0, atol=0)
    torch.testing.assert_close(a.grad(x, (0,)), b.grad(x, (0,)), rtol=0, atol=0)


def test_modes_share_parameters_after_an_optimiser_step():
    net = make_net()
    x = torch.rand(32, 2)
    before_phi = net(x).detach()
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    loss = (net.grad(x, (0,)) - 1).pow(2).mean()
    loss.backward()
    opt.step()
    # Integral mode sees the updated weights: Φ changed, and grad mode is still its derivative.
    assert (net(x) - before_phi).abs().max() > 1e-4
    xr = x.clone().requires_grad_(True)
    (ref,) = torch.autograd.grad(net(xr).sum(), xr)
    torch.testing.assert_close(net.grad(x, (0,))[:, 0], ref[:, 0], rtol=1e-5, atol=1e-6)


def test_parameter_gradients_match_double_backward():
    net = make_net().double()
    x = torch.rand(16, 2, dtype=torch.float64)
    target = torch.rand(16, 1, dtype=torch.float64)
    (net.grad(x, (0, 1)) - target).pow(2).mean().backward()
    ours = [p.grad.clone() for p in net.parameters()]
    net.zero_grad()
    xr = x.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(net(xr).sum(), xr, create_graph=True)
    (gg,) = torch.autograd.grad(g[:, 0].sum(), xr, create_graph=True)
    (gg[:, 1:2] - target).pow(2).mean().backward()
    for a, p in zip(ours, net.parameters(), strict=True):
        ref = torch.zeros_like(p) if p.grad is None else p.grad  # None: Φ's last bias
        torch.testing.assert_close(a, ref, rtol=1e-9, atol=1e-12)


def test_bf16_autocast_grad_is_close_to_fp32():
    net = make_net()
    x = torch.rand(64, 2)
    ref = net.grad(x, (0,))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = net.grad(x, (0,))
        low.float().sum().backward()  # backward runs under autocast too
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())
    assert (low.float() - ref).abs().max() < 0.05 * ref.abs().max() + 1e-3
