"""The N-agnostic sampler: quantile posts of a learned density span exactly [near, far], are
monotone for any N, keep the minimum section width, and pass gradients to the density."""

import pytest
import torch

from autoint_cli.render.field import FieldConfig, FieldRenderOptions, RadianceField, Rays
from autoint_cli.render.samplers.network import (
    PaperConfig,
    QuantileConfig,
    QuantileNetwork,
    SamplingNetwork,
    quantile_posts,
)
from autoint_cli.render.sampling import uniform_posts


def random_density(n_rays, bins, seed, sharpness=5.0):
    g = torch.Generator().manual_seed(seed)
    return torch.softmax(torch.randn(n_rays, bins, generator=g) * sharpness, -1)


@pytest.mark.parametrize("n", [1, 2, 3, 8, 17, 64, 200])
@pytest.mark.parametrize("sharpness", [0.0, 5.0, 40.0])
def test_posts_span_exactly_monotone_min_width(n, sharpness):
    density = random_density(30, 64, n, sharpness)
    near, far = torch.rand(30) * 2, 2 + torch.rand(30) * 4
    posts = quantile_posts(density, near, far, n, min_width=0.1)
    assert posts.shape == (30, n + 1)
    assert torch.equal(posts[:, 0], near) and torch.equal(posts[:, -1], far)
    widths = posts.diff(dim=-1)
    assert (widths >= 0.1 * (far - near)[:, None] / n * (1 - 1e-5)).all()


def test_uniform_density_gives_uniform_posts():
    near, far = torch.full((5,), 2.0), torch.full((5,), 6.0)
    density = torch.full((5, 16), 1 / 16)
    for n in (3, 16, 40):
        torch.testing.assert_close(
            quantile_posts(density, near, far, n, 0.0), uniform_posts(near, far, n)
        )


def test_quantiles_of_a_known_density():
    """All mass in bin 2 of 4 on [0, 4]: the interior quantiles i/N lie evenly in [2, 3]."""
    density = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
    posts = quantile_posts(density, torch.zeros(1), torch.full((1,), 4.0), 4, 0.0)
    torch.testing.assert_close(posts, torch.tensor([[0.0, 2.25, 2.5, 2.75, 4.0]]))
    # zero-density bins skipped: the quantile ½ of mass ½ in bins 0 and 3 is the end of bin 0
    density = torch.tensor([[0.5, 0.0, 0.0, 0.5]])
    posts = quantile_posts(density, torch.zeros(1), torch.full((1,), 4.0), 2, 0.0)
    torch.testing.assert_close(posts, torch.tensor([[0.0, 1.0, 4.0]]))


def test_near_at_or_beyond_far():
    density = random_density(3, 8, 0)
    near, far = torch.tensor([3.0, 5.0, 1.0]), torch.tensor([3.0, 4.0, 2.0])
    posts = quantile_posts(density, near, far, 6, 0.05)
    assert (posts[:2].diff(dim=-1) == 0).all()
    assert torch.equal(posts[:2, 0], near[:2])
    assert posts[2, 0] == 1.0 and posts[2, -1] == 2.0


def test_gradients_reach_the_density():
    logits = torch.randn(10, 32, requires_grad=True)
    posts = quantile_posts(torch.softmax(logits, -1), torch.zeros(10), torch.ones(10), 8, 0.05)
    (posts * torch.randn_like(posts)).sum().backward()
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0


def test_quantile_gradient_against_finite_differences():
    logits = torch.randn(2, 6, dtype=torch.float64, requires_grad=True)
    near, far = torch.zeros(2, dtype=torch.float64), torch.full((2,), 3.0, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda x: quantile_posts(torch.softmax(x, -1), near, far, 5, 0.1), (logits,)
    )


def test_network_serves_any_n_and_starts_uniform():
    net = QuantileNetwork(QuantileConfig(width=16, layers=2, bins=32), 16)
    o, d = torch.randn(4, 3), torch.randn(4, 3)
    near, far = torch.full((4,), 2.0), torch.full((4,), 6.0)
    assert net.serves(5) and net.serves(None)
    for n in (4, 16, 64):
        torch.testing.assert_close(net(o, d, near, far, n), uniform_posts(near, far, n))
    assert net(o, d, near, far).shape == (4, 17)
    assert not SamplingNetwork(PaperConfig(width=16, layers=2), 16).serves(8)


def test_field_renders_any_n_with_the_quantile_sampler():
    cfg = dict(width=16, layers=2, position_bands=2, orientation_bands=0)
    torch.manual_seed(0)
    sampler = QuantileConfig(width=16, bins=16)
    f = RadianceField(FieldConfig(n_sections=8, sampler=sampler, **cfg))
    with torch.no_grad():  # a non-uniform density, so the sampler's posts are not uniform
        f.sampler.mlp[-1].bias.copy_(torch.linspace(-2, 2, 16))
    rays = Rays(
        torch.randn(5, 3),
        torch.randn(5, 3),
        torch.full((5,), 1.0),
        torch.full((5,), 3.0),
        torch.zeros(5, 6),
    )
    for n in (4, 32):
        out = f.render_integral(rays, 1.0, FieldRenderOptions(n_sections=n))
        assert out["posts"].shape == (5, n + 1) and f._uses_sampler(n)
        assert not torch.allclose(out["posts"], uniform_posts(rays.near, rays.far, n))
        assert out["evals_per_ray"].item() == (n + 1) * 2 + 1


def test_sections_drawn_per_training_step():
    cfg = FieldConfig(
        n_sections=8,
        width=16,
        layers=2,
        position_bands=2,
        sampler=QuantileConfig(width=16),
        train_sections_min=2,
        train_sections_max=5,
    )
    f = RadianceField(cfg)
    rays = Rays(
        torch.randn(3, 3),
        torch.randn(3, 3),
        torch.ones(3),
        torch.full((3,), 2.0),
        torch.zeros(3, 6),
    )
    g = torch.Generator().manual_seed(0)
    shapes = {f.render_train(rays, 1.0, g).extras["posts"].shape[1] - 1 for _ in range(30)}
    assert shapes == {2, 3, 4, 5}


def test_drawn_sections_need_the_quantile_sampler():
    from autoint_cli.config import ConfigValueError

    with pytest.raises(ConfigValueError):
        FieldConfig(train_sections_min=2, train_sections_max=4).validate()
    with pytest.raises(ConfigValueError):
        FieldConfig(sampler=QuantileConfig(), train_sections_min=5, train_sections_max=4).validate()
    from autoint_cli.config import load_config
    from autoint_cli.errors import UserError
    from autoint_cli.training.config import RunConfig

    # the sampler's kinds are the registered ones, checked by the loader
    with pytest.raises(UserError, match="key 'field.sampler.kind': must be one of uniform, paper"):
        load_config(RunConfig, None, ["field.sampler.kind=cdf"])


def test_checkpoint_saved_before_the_sampler_keys_still_fits():
    """A key added since a checkpoint was saved means its default; another value does not fit."""
    from autoint_cli.config import to_dict
    from autoint_cli.errors import UserError
    from autoint_cli.training.checkpoint import check_fits
    from autoint_cli.training.config import RunConfig

    old = to_dict(RunConfig())
    for key in ("negative_penalty", "integral_loss"):
        del old["field"][key]
    del old["field"]["sampler"]["lr_scale"]
    check_fits("old.pt", {"config": old}, to_dict(RunConfig()))
    new = RunConfig()
    new.field.sampler = QuantileConfig()
    with pytest.raises(UserError, match="field.sampler"):
        check_fits("old.pt", {"config": old}, to_dict(new))
