"""Posts and samples: monotone, spanning exactly [near, far], minimum width, differentiable."""

import torch

from autoint_cli.render.samplers.network import PaperConfig, SamplingNetwork
from autoint_cli.render.sampling import posts_from_fractions, stratified_samples, uniform_posts


def test_posts_span_exactly_and_respect_min_width():
    frac = torch.softmax(torch.randn(50, 16) * 5, -1)
    near, far = torch.rand(50) * 2, 2 + torch.rand(50) * 4
    posts = posts_from_fractions(frac, near, far, min_width=0.2)
    assert torch.equal(posts[:, 0], near) and torch.equal(posts[:, -1], far)
    widths = posts.diff(dim=-1)
    assert (widths >= 0.2 * (far - near)[:, None] / 16 * (1 - 1e-5)).all()


def test_n64_on_rays_of_length_4():
    near, far = torch.full((10,), 2.0), torch.full((10,), 6.0)
    posts = uniform_posts(near, far, 64)
    assert posts.shape == (10, 65)
    torch.testing.assert_close(posts.diff(dim=-1), torch.full((10, 64), 4 / 64))


def test_near_not_below_far_gives_zero_sections():
    posts = uniform_posts(torch.tensor([3.0, 5.0]), torch.tensor([3.0, 4.0]), 8)
    assert (posts.diff(dim=-1) == 0).all()
    assert torch.equal(posts[:, 0], torch.tensor([3.0, 5.0]))


def test_stratified_samples_stay_inside_their_sections():
    posts = uniform_posts(torch.zeros(20), torch.ones(20), 8)
    t = stratified_samples(posts, 4, torch.Generator().manual_seed(0))
    assert t.shape == (20, 8, 4)
    assert (t >= posts[:, :-1, None]).all() and (t <= posts[:, 1:, None]).all()
    mid = stratified_samples(posts, 2, jitter=False)
    torch.testing.assert_close(mid[0, 0], torch.tensor([1 / 32, 3 / 32]))


def test_sampling_network_starts_uniform_and_learns():
    net = SamplingNetwork(PaperConfig(width=32, layers=3), 8)
    o, d = torch.randn(5, 3), torch.randn(5, 3)
    near, far = torch.full((5,), 2.0), torch.full((5,), 6.0)
    posts = net(o, d, near, far)
    torch.testing.assert_close(posts, uniform_posts(near, far, 8))
    posts[:, 3].sum().backward()  # gradients reach the sampler's parameters
    assert net.mlp[-1].weight.grad.abs().sum() > 0
