"""The viewer without a browser: cameras, frames equal to `autoint render`'s, the ray inspector,
camera paths that `autoint render --camera-path` renders, bad input, and live training that
leaves the run exactly as training without it."""

from __future__ import annotations

import dataclasses
import socket
import sys
import time

import numpy as np
import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.rays.camera_path import read_camera_path
from autoint_cli.runs import open_run
from autoint_cli.viewer.cameras import (
    c2w_to_viser,
    fov_intrinsics,
    interpolate_path,
    preview_short_side,
    vertical_fov,
    viser_to_c2w,
)
from autoint_cli.viewer.frames import camera_rays, render_frame
from autoint_cli.viewer.inspector import plot_probe, probe_ray

from .test_training import TINY

viser = pytest.importorskip("viser", reason="the viewer extra is not installed")


def overrides(written, *more):
    items = [f"data.path={written['root'] / 'blender'}", *TINY, *more]
    return [x for i in items for x in ("--set", i)]


@pytest.fixture(scope="module")
def trained(written, tmp_path_factory):
    run = tmp_path_factory.mktemp("viewrun") / "run"
    assert main(["train", "--run-dir", str(run), *overrides(written, "train.steps=5")]) == 0
    return run


def test_viser_camera_round_trip_and_axes():
    rng = np.random.default_rng(0)
    q = rng.normal(size=4)
    pose = viser_to_c2w(q, [1.0, 2.0, 3.0])
    assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    wxyz, position = c2w_to_viser(pose)
    assert np.allclose(viser_to_c2w(wxyz, position), pose, atol=1e-12)
    # viser's identity camera looks along +z with y down: ours looks along −z with y up
    assert np.allclose(viser_to_c2w([1, 0, 0, 0], [0, 0, 0])[:3, :3], np.diag([1, -1, -1]))
    k = fov_intrinsics(0.8, 60, 90)
    assert (k.height, k.width, k.cx, k.cy) == (60, 90, 45.0, 30.0)
    assert vertical_fov(k) == pytest.approx(0.8)


def test_preview_size_holds_the_frame_budget():
    # 1 µs per ray and 0.07 s: 70 000 rays at aspect 1 → 264² (within 32 … 400)
    assert preview_short_side(1e-6, 1.0, 0.07, 32, 400) == 264
    assert preview_short_side(1e-3, 1.0, 0.07, 32, 400) == 32  # never below the floor
    assert preview_short_side(1e-9, 1.0, 0.07, 32, 100) == 100  # nor above full size
    assert preview_short_side(1e-6, 2.0, 0.07, 32, 400) == 187  # 187 × 374 ≈ 70 000


def test_path_interpolation_passes_through_the_keyframes():
    a, b = np.eye(4), viser_to_c2w([0.9, 0.1, 0.3, 0.0], [1.0, 0.0, 2.0])
    path = interpolate_path([a, b], 11)
    assert path.shape == (11, 4, 4)
    assert np.allclose(path[0], a) and np.allclose(path[-1], b, atol=1e-9)
    for pose in path:  # rotations stay rotations
        assert np.allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-9)


def test_a_frame_at_a_test_view_is_autoint_renders(trained):
    run = open_run(trained, "cpu")
    res = run.render("test", write=False)
    scene = run.source.scene
    i = int(scene.splits["test"][0])
    frame = render_frame(
        run.model, run.source, scene.poses[i], scene.intrinsics[i], run.options(), run.device
    )
    assert frame.rgb.shape == res.rgb[0].shape
    assert np.allclose(frame.rgb, np.clip(res.rgb[0], 0, 1), atol=1e-5)
    assert frame.evals_per_ray == res.stats["evals_per_ray"]
    assert frame.n_sections == 4
    # another N: more evaluations per ray
    more = render_frame(
        run.model, run.source, scene.poses[i], scene.intrinsics[i], run.options(16), run.device,
        evals_map=True,
    )  # fmt: skip
    assert more.evals_per_ray > frame.evals_per_ray
    assert more.evals.shape == frame.rgb.shape[:2]
    hit = more.evals > 0
    assert more.evals.sum() == pytest.approx(more.evals_per_ray_actual * hit.size, rel=1e-4)


def test_ray_inspector_shows_density_posts_and_weights(trained):
    run = open_run(trained, "cpu")
    scene = run.source.scene
    i = int(scene.splits["test"][0])
    k = scene.intrinsics[i]
    rays = camera_rays(run.source, scene.poses[i], k)
    middle = (k.height // 2) * k.width + k.width // 2
    centre = rays[middle : middle + 1]
    probe = probe_ray(run.model, centre, 8, True)
    assert probe is not None
    assert probe.posts.shape == (9,) and probe.uniform_posts.shape == (9,)
    assert probe.weights.shape == (8,) and probe.sigma.shape == probe.t.shape
    assert probe.posts[0] == pytest.approx(float(centre.near[0]), abs=1e-5)
    assert np.all(np.diff(probe.posts) >= 0) and 0 <= probe.weights.sum() <= 1 + 1e-5
    # the uniform posts' weights composite what the renderer composites at uniform posts
    with torch.no_grad():
        out = run.model.render(centre, None, run.options(8, False))
    assert float(out.acc[0]) == pytest.approx(float(probe.uniform_weights.sum()), abs=1e-4)
    chart = plot_probe(probe)
    assert chart.shape == (300, 480, 3) and chart.std() > 0


def start(trained):
    from autoint_cli.viewer.server import Target, Viewer

    return Viewer(Target.of_run(open_run(trained, "cpu")), "127.0.0.1", 0)


def test_posts_from_a_sampler_the_run_did_not_train(trained):
    """The posts dropdown offers every untrained sampler (hierarchical): its frame is the
    render with that sampler in place of the run's, and the inspector shows its posts."""
    from autoint_cli.render.samplers import untrained_sampler
    from autoint_cli.viewer.server import Settings, posts_choices

    viewer = start(trained)
    try:
        assert posts_choices(viewer.target) == ("as trained", "uniform posts", "hierarchical posts")
        run = open_run(trained, "cpu")
        scene = run.source.scene
        i = int(scene.splits["test"][0])
        options = viewer._options(Settings(4, "hierarchical posts"))
        frame = render_frame(
            run.model, run.source, scene.poses[i], scene.intrinsics[i], options, run.device
        )
        swap = untrained_sampler("hierarchical", 4)
        want = dataclasses.replace(run.options(4), sampler=swap)
        rays = camera_rays(run.source, scene.poses[i], scene.intrinsics[i])
        with torch.no_grad():
            res = run.model.render(rays, run.source.background, want)
        posts = 5 * len(run.model.nets)
        assert frame.evals_per_ray == res.evals_per_ray == posts + 17  # + the coarse pass
        assert np.allclose(frame.rgb.reshape(-1, 3), res.rgb.clamp(0, 1).numpy(), atol=1e-6)
        trained_frame = render_frame(
            run.model, run.source, scene.poses[i], scene.intrinsics[i], run.options(),
            run.device,
        )  # fmt: skip
        assert not np.allclose(frame.rgb, trained_frame.rgb, atol=1e-4)
        ray = rays[40:41]
        probe = probe_ray(run.model, ray, 4, True, sampler=swap)
        assert np.allclose(probe.posts, run.model.posts(ray, 4, True, swap)[0].numpy())
        assert probe.sampler  # hierarchical posts differ from uniform ones
    finally:
        viewer.stop()


def test_saved_camera_path_renders_with_autoint_render(trained, capsys):
    viewer = start(trained)
    try:
        scene = viewer.target.source.scene
        ids = scene.splits["train"][:3]
        panel = viewer.path
        panel.keyframes = [np.asarray(scene.poses[int(i)], np.float64) for i in ids]
        panel.path_fov, panel.path_aspect = vertical_fov(scene.intrinsics[0]), 1.0
        panel.seconds_num.value, panel.fps_num.value = 1.0, 6
        path = panel.save_path("orbit")
    finally:
        viewer.stop()
    assert path == trained / "camera_paths" / "orbit.json"
    read = read_camera_path(path)
    assert len(read) == 6 and read.fps == 6
    assert np.allclose(read.poses[0], scene.poses[int(ids[0])], atol=1e-6)
    assert np.allclose(read.poses[-1], scene.poses[int(ids[-1])], atol=1e-5)
    assert (read.height, read.width) == (scene.height, scene.width)
    assert main(["render", str(trained), "--camera-path", str(path)]) == 0
    frames = sorted((trained / "renders" / "camera-path-orbit").glob("rgb_*.png"))
    assert len(frames) == 6


def test_bad_input_is_one_line_exit_2(trained, tmp_path, capsys):
    def fails(*argv) -> str:
        assert main(["view", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("autoint: error: "), err
        return err

    assert "not a run folder" in fails(str(tmp_path / "missing"), "--port", "0")
    (tmp_path / "unfinished").mkdir()
    (tmp_path / "unfinished" / "config.yaml").write_text((trained / "config.yaml").read_text())
    assert "no checkpoint yet" in fails(str(tmp_path / "unfinished"), "--port", "0")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert f"--port {port}: already in use" in fails(str(trained), "--port", str(port))
    assert "--host 192.0.2.1: cannot listen" in fails(str(trained), "--host", "192.0.2.1")
    assert "--port 70000" in fails(str(trained), "--port", "70000")
    assert "--size 0" in fails(str(trained), "--size", "0")


def test_missing_viser_names_the_extra(trained, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "viser", None)
    assert main(["view", str(trained)]) == 2
    assert "pip install 'autoint[viewer]'" in capsys.readouterr().err


def train_tiny(folder, written, live=None):
    run = open_run(folder)
    items = overrides(written, "train.steps=6", "train.val_every=3", "train.ckpt_every=3")
    args = [x for x in items if x != "--set"]
    return run.train(None, args, on_start=None if live is None else live.attach)


def test_live_viewer_leaves_training_exact_and_off_the_clock(written, tmp_path, monkeypatch):
    from autoint_cli.viewer import live as live_module
    from autoint_cli.viewer.live import LiveViewer

    plain = train_tiny(tmp_path / "plain", written)
    monkeypatch.setattr(live_module, "FRAME_EVERY", 0.0)
    live = LiveViewer("127.0.0.1", 0)
    frames, spent = [], 0.3

    def render_for_a_browser(trainer):
        # what a watching browser costs: a real frame from the current weights, and CPU time
        def render() -> bool:
            scene = trainer.source.scene
            frame = render_frame(
                trainer.model, trainer.source, scene.poses[0], scene.intrinsics[0],
                live.viewer.target.options(8, True), trainer.device,
            )  # fmt: skip
            frames.append(frame.rgb.mean())
            end = time.process_time() + spent
            while time.process_time() < end:
                pass
            return True

        from autoint_cli.viewer.server import ClientView

        live.viewer.clients = {0: ClientView(client=None)}
        live.viewer.render_pending = render

    attach = live.attach

    def attached(trainer, resuming=False):
        attach(trainer, resuming)
        render_for_a_browser(trainer)

    live.attach = attached
    try:
        watched = train_tiny(tmp_path / "watched", written, live)
    finally:
        live.viewer.clients = {}
        live.stop()
    assert len(frames) >= 6  # a frame after every step (and after validation)
    for a, b in zip(plain.model.state_dict().values(), watched.model.state_dict().values()):
        assert torch.equal(a, b)
    assert [h for h in plain.history if "val_psnr" in h] == [
        h for h in watched.history if "val_psnr" in h
    ]
    # the frames' CPU time (≥ 6 × 0.3 s) is not on the training clocks
    assert watched.cpu_seconds < plain.cpu_seconds + len(frames) * spent / 2
    assert watched.train_seconds < plain.train_seconds + len(frames) * spent / 2


def test_train_with_viewer_from_the_cli(written, tmp_path, capsys):
    argv = ["train", "--run-dir", str(tmp_path / "run"), *overrides(written, "train.steps=3")]
    assert main([*argv, "--viewer", "--viewer-port", "0"]) == 0
    err = capsys.readouterr().err
    assert "viewer at http://127.0.0.1:" in err and "trained" in err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main([*argv, "--viewer", "--viewer-port", str(port)]) == 2
    assert f"--viewer-port {port}: already in use" in capsys.readouterr().err
