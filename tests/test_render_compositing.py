"""Piecewise compositing: closed forms, opaque sections, gradients."""

import torch

from autoint_cli.render.compositing import composite, safe_divide, weights_from_optical_depth


def test_weights_match_alpha_compositing():
    tau = torch.tensor([[0.1, 0.5, 2.0, 0.0]], dtype=torch.float64)
    w, t_end = weights_from_optical_depth(tau)
    alpha = 1 - torch.exp(-tau)
    trans = torch.cumprod(torch.cat([torch.ones(1, 1, dtype=tau.dtype), 1 - alpha], -1), -1)
    torch.testing.assert_close(w, trans[:, :-1] * alpha)
    torch.testing.assert_close(t_end, trans[:, -1])
    torch.testing.assert_close(w.sum(-1) + t_end, torch.ones(1, dtype=tau.dtype))


def test_opaque_sections_give_exact_zeros_and_finite_gradients():
    tau = torch.tensor([[1e4, 3.0, 1e4], [0.0, 1e4, 1e4]], requires_grad=True)
    w, t_end = weights_from_optical_depth(tau)
    assert torch.isfinite(w).all() and torch.isfinite(t_end).all()
    assert w[0].tolist() == [1.0, 0.0, 0.0] and w[1].tolist() == [0.0, 1.0, 0.0]
    assert t_end.tolist() == [0.0, 0.0]
    rgb = torch.rand(2, 3, 3)
    composite(w, rgb, t_end, 1.0)["rgb"].sum().backward()
    assert torch.isfinite(tau.grad).all()


def test_background_and_depth():
    w = torch.tensor([[0.25, 0.25]])
    out = composite(
        w,
        torch.zeros(1, 2, 3),
        torch.tensor([0.5]),
        torch.tensor([1.0, 0.0, 0.0]),
        torch.tensor([[2.0, 4.0]]),
    )
    torch.testing.assert_close(out["rgb"], torch.tensor([[0.5, 0.0, 0.0]]))
    torch.testing.assert_close(out["depth"], torch.tensor([3.0]))
    torch.testing.assert_close(out["acc"], torch.tensor([0.5]))


def test_safe_divide_zero_width():
    assert safe_divide(torch.tensor([0.0]), torch.tensor([0.0])).item() == 0.0
    assert torch.isfinite(safe_divide(torch.tensor([1.0]), torch.tensor([0.0]))).all()
