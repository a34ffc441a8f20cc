"""Camera rays, NDC and the 6-D ray orientation against hand computations."""

from __future__ import annotations

import math

import numpy as np
import torch

from autoint_cli.data.scene import Intrinsics
from autoint_cli.rays import RayBatcher, ndc_rays, pixel_rays, ray_orientation, rays_at
from autoint_cli.rays.container import NdcCamera

K = Intrinsics(focal_x=100.0, focal_y=80.0, cx=32.0, cy=24.0, height=48, width=64)


def rot_y(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def c2w_example() -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rot_y(90.0)  # camera x → world −z, camera z (back) → world +x
    m[:3, 3] = [1.0, 2.0, 3.0]
    return m


def test_known_pixel_ray_matches_hand_computation():
    o, d = pixel_rays(48, 64, K, torch.tensor(c2w_example(), dtype=torch.float64))
    assert o.shape == d.shape == (48, 64, 3)
    # pixel (row 10, col 5), centre (5.5, 10.5): camera dir ((5.5−32)/100, −(10.5−24)/80, −1)
    cam = np.array([-0.265, 0.16875, -1.0])
    # rot_y(90) maps (x, y, z) → (z, y, −x)
    expected = np.array([-1.0, 0.16875, 0.265])
    np.testing.assert_allclose(rot_y(90) @ cam, expected, atol=1e-12)
    np.testing.assert_allclose(d[10, 5].numpy(), expected, atol=1e-12)
    np.testing.assert_allclose(o[10, 5].numpy(), [1.0, 2.0, 3.0])


def test_corner_convention_and_normalised_directions():
    _, d = pixel_rays(48, 64, K, torch.eye(4, dtype=torch.float64), pixel_center=False)
    np.testing.assert_allclose(d[10, 5].numpy(), [(5 - 32) / 100, -(10 - 24) / 80, -1.0])
    _, dn = pixel_rays(48, 64, K, torch.eye(4, dtype=torch.float64), normalize=True)
    np.testing.assert_allclose(dn.norm(dim=-1).numpy(), 1.0, atol=1e-12)
    # the centre pixel ray of an even-sized image is off-axis by half a pixel with +0.5 offset
    _, d = pixel_rays(48, 64, K, torch.eye(4, dtype=torch.float64))
    np.testing.assert_allclose(d[24, 32].numpy(), [0.5 / 100, -0.5 / 80, -1.0])


def test_rays_at_matches_full_image():
    c2w = torch.tensor(c2w_example(), dtype=torch.float32)
    o, d = pixel_rays(48, 64, K, c2w)
    rows, cols = torch.tensor([0, 47, 13]), torch.tensor([63, 0, 40])
    k = torch.tensor([K.focal_x, K.focal_y, K.cx, K.cy])
    o2, d2 = rays_at(rows, cols, k.expand(3, 4), c2w.expand(3, 4, 4))
    torch.testing.assert_close(d2, d[rows, cols])
    torch.testing.assert_close(o2, o[rows, cols])


def nerf_ndc_reference(H, W, focal, near, rays_o, rays_d):
    """NeRF's ndc_rays (run_nerf_helpers.py), written out in numpy:
    t = −(near + o_z)/d_z;  o ← o + t d
    o' = (−f/(W/2)·o_x/o_z, −f/(H/2)·o_y/o_z, 1 + 2 near/o_z)
    d' = (−f/(W/2)·(d_x/d_z − o_x/o_z), −f/(H/2)·(d_y/d_z − o_y/o_z), −2 near/o_z)"""
    t = -(near + rays_o[..., 2]) / rays_d[..., 2]
    o = rays_o + t[..., None] * rays_d
    o0 = -1.0 / (W / (2.0 * focal)) * o[..., 0] / o[..., 2]
    o1 = -1.0 / (H / (2.0 * focal)) * o[..., 1] / o[..., 2]
    o2 = 1.0 + 2.0 * near / o[..., 2]
    d0 = -1.0 / (W / (2.0 * focal)) * (rays_d[..., 0] / rays_d[..., 2] - o[..., 0] / o[..., 2])
    d1 = -1.0 / (H / (2.0 * focal)) * (rays_d[..., 1] / rays_d[..., 2] - o[..., 1] / o[..., 2])
    d2 = -2.0 * near / o[..., 2]
    return np.stack([o0, o1, o2], -1), np.stack([d0, d1, d2], -1)


def test_ndc_matches_nerf_formula_with_w_for_x():
    H, W, f = 378, 504, 407.565
    k = Intrinsics(f, f, W / 2, H / 2, H, W)
    c2w = np.eye(4)
    c2w[:3, :3] = rot_y(5.0)
    c2w[:3, 3] = [0.1, -0.2, 0.3]
    o, d = pixel_rays(H, W, k, torch.tensor(c2w))
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    on, dn = ndc_rays(H, W, f, 1.0, o, d)
    ro, rd = nerf_ndc_reference(H, W, f, 1.0, o.numpy(), d.numpy())
    np.testing.assert_allclose(on.numpy(), ro, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(dn.numpy(), rd, rtol=1e-10, atol=1e-12)
    # a forward camera at the origin: the image corners map to NDC x, y ≈ ±1 (W for x, H for y)
    _, d0 = pixel_rays(H, W, k, torch.eye(4, dtype=torch.float64), pixel_center=False)
    on, _ = ndc_rays(H, W, f, 1.0, torch.zeros_like(d0), d0)
    np.testing.assert_allclose(on[0, 0, :2].numpy(), [-1.0, 1.0], atol=1e-12)
    # NDC t' = 1 is depth infinity; a point at depth z maps to t' = 1 − near/z on the ray
    p = o[7] + 4.0 * d[7] / (-(torch.tensor(c2w[:3, :3]).T @ d[7])[2])  # camera depth 4
    on, dn = ndc_rays(H, W, f, 1.0, o[7:8], d[7:8])
    proj = torch.stack([-2 * f / W * p[0] / p[2], -2 * f / H * p[1] / p[2], 1 + 2 / p[2]])
    t_ndc = (proj[2] - on[0, 2]) / dn[0, 2]
    torch.testing.assert_close(on[0] + t_ndc * dn[0], proj)


def official_dirup(dir_vec, up_vec):
    """The official rot_utils.dirup_to_rotmat, then transpose, flatten, first 6."""
    up = up_vec / up_vec.norm(dim=-1, keepdim=True)
    d = dir_vec / dir_vec.norm(dim=-1, keepdim=True)
    side = torch.cross(up, d, dim=-1)
    up = torch.cross(d, side, dim=-1)
    rot = torch.cat((up, d, side), dim=-1).reshape(-1, 3, 3)
    return rot.transpose(1, 2).reshape(-1, 9)[:, :6]


def test_ray_orientation_hand_value_and_official_code():
    code = ray_orientation(torch.tensor([[0.0, 0, -2]]), torch.tensor([[0.0, 3, 0]]))
    # d = (0,0,−1), u = (0,1,0): side = u×d = (−1,0,0), up′ = d×side = (0,1,0)
    # rows [up′; d; side]; Rᵀ's first two rows = (up′ₓ, dₓ, sideₓ, up′ᵧ, dᵧ, sideᵧ)
    torch.testing.assert_close(code, torch.tensor([[0.0, 0, -1, 1, 0, 0]]))
    g = torch.Generator().manual_seed(0)
    d, u = torch.randn(50, 3, generator=g), torch.randn(50, 3, generator=g)
    torch.testing.assert_close(ray_orientation(d, u), official_dirup(d, u))
    r = ray_orientation(d, u, orthonormal=True).reshape(-1, 2, 3).transpose(1, 2)  # columns
    gram = r.transpose(1, 2) @ r  # [n, 2, 2] — the 2 stored columns of an orthogonal matrix
    torch.testing.assert_close(gram, torch.eye(2).expand(50, 2, 2), atol=1e-5, rtol=0)


def make_batcher(**kw):
    """3 views of 6×8 whose pixels encode (view, row, col) in their colour."""
    n, H, W = 3, 6, 8
    view, row, col = torch.meshgrid(
        torch.arange(n), torch.arange(H), torch.arange(W), indexing="ij"
    )
    images = torch.stack([view, row, col], -1).float()
    poses = torch.eye(4).repeat(n, 1, 1)
    poses[:, :3, 3] = torch.tensor([[0.0, 0, 4], [1, 0, 4], [0, 1, 4]])
    poses[2, :3, :3] = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # rolled camera
    intr = [Intrinsics(10.0, 10.0, W / 2, H / 2, H, W)] * n
    return RayBatcher(images, poses, intr, 2.0, torch.tensor([6.0, 5, 4]), **kw), images, poses


def test_ray_batcher_rays_and_targets():
    b, images, poses = make_batcher()
    rays, rgb = b.sample(64, torch.Generator().manual_seed(5))
    view, row, col = rgb.long().unbind(-1)
    assert rays.origins.shape == rays.directions.shape == (64, 3) and rgb.shape == (64, 3)
    assert len(view.unique()) == 3  # every view drawn
    k = Intrinsics(10.0, 10.0, 4.0, 3.0, 6, 8)
    for i in range(64):
        o, d = pixel_rays(6, 8, k, poses[view[i]])
        d = d[row[i], col[i]]
        torch.testing.assert_close(rays.directions[i], d / d.norm())  # unit: t is metric
        torch.testing.assert_close(rays.viewdirs[i], d / d.norm())
        torch.testing.assert_close(rays.origins[i], o[row[i], col[i]])
        up = poses[view[i], :3, 1]
        torch.testing.assert_close(rays.orientation[i], ray_orientation(d[None], up[None])[0])
    torch.testing.assert_close(rays.near, torch.full((64,), 2.0))
    torch.testing.assert_close(rays.far, torch.tensor([6.0, 5, 4])[view])
    # the caller's generator decides: the same seed reproduces the batch, another does not
    again = b.sample(64, torch.Generator().manual_seed(5))[1]
    other = b.sample(64, torch.Generator().manual_seed(6))[1]
    assert torch.equal(again, rgb) and not torch.equal(other, rgb)


def test_ray_batcher_ndc_box_and_memory():
    ndc = NdcCamera(6, 8, 10.0, 1.0)
    b, images, _ = make_batcher(ndc=ndc)
    rays, rgb = b.sample(64, torch.Generator().manual_seed(0))
    world, rgb_w = make_batcher()[0].sample(64, torch.Generator().manual_seed(0))
    assert torch.equal(rgb, rgb_w)  # the same pixels
    view, row, col = rgb.long().unbind(-1)
    o, d = rays_at(row, col, b.intrinsics[view], b.poses[view])
    o, d = ndc_rays(6, 8, 10.0, 1.0, o, d)
    torch.testing.assert_close(rays.origins, o)
    torch.testing.assert_close(rays.directions, d)
    torch.testing.assert_close(rays.viewdirs, world.viewdirs)  # orientation stays world-space
    torch.testing.assert_close(rays.orientation, world.orientation)
    # a box [-0.5, 0.5]³ around the origin: rays through it get [near, far] inside it
    box = torch.tensor([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    clipped, _ = make_batcher(box=box)[0].sample(64, torch.Generator().manual_seed(0))
    hit = clipped.far > clipped.near
    assert 0 < int(hit.sum()) < 64
    inside = clipped.origins + clipped.near[:, None] * clipped.directions
    assert (inside[hit].abs() <= 0.5 + 1e-5).all()
    torch.testing.assert_close(clipped.near[~hit], world.near[~hit])  # misses: near = far
    # nothing per-ray is stored: the batcher holds the images and per-view tensors only
    held = sum(t.numel() for t in vars(b).values() if isinstance(t, torch.Tensor))
    assert held <= images.numel() + 3 * (16 + 4 + 2)


def test_the_procedural_scenes_camera_rays_are_pixel_rays():
    """The built-in scene renders its views with its own copy of the camera model (datasets sit
    below the rays layer): it must be `pixel_rays`, bit for bit."""
    from autoint_cli.data.procedural import camera_rays

    c2w = torch.eye(4)
    c2w[:3, :3] = torch.linalg.qr(torch.randn(3, 3, generator=torch.Generator().manual_seed(2)))[0]
    c2w[:3, 3] = torch.tensor([0.5, -1.0, 4.0])
    for k in (K, Intrinsics(37.3, 41.9, 11.2, 7.7, 15, 21)):
        o, d = camera_rays(k, c2w)
        o_ref, d_ref = pixel_rays(k.height, k.width, k, c2w)
        assert torch.equal(o, o_ref) and torch.equal(d, d_ref)
