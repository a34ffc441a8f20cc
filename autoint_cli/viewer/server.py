"""The viewer's page on viser: the camera, the controls, the render worker, camera paths.

Every connected browser has its own camera; one worker renders for all of them, always the
latest camera of each: while a camera moves, at a preview size chosen to hold the frame rate
(`PREVIEW_SECONDS` per frame), and once it has been still for `SETTLE_SECONDS`, once more at
full size. A browser that goes away mid-frame only loses that frame.

`Viewer` renders a `Target`: a trained run (``autoint view``) or, while training
(``autoint train --viewer``), the trainer's current weights; then the training thread calls
`Viewer.render_pending` between steps instead of a worker thread.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..data.scene import Intrinsics
from ..rays import Rays, SceneRaySource
from ..render.model import RenderOptions
from ..render.samplers import untrained_kinds, untrained_sampler
from . import require_viser
from .cameras import (
    c2w_to_viser,
    fov_intrinsics,
    frame_size,
    preview_short_side,
    scene_up,
    vertical_fov,
    viser_to_c2w,
)
from .frames import OUTPUTS, Frame, colorize, error_map, render_frame, to_uint8
from .inspector import plot_probe, probe_ray, probes
from .paths import CameraPathPanel

PREVIEW_SECONDS = 0.07  # a moving camera's frame budget: ≥ 10 frames per second with overhead
SETTLE_SECONDS = 0.15  # a camera still for this long gets its full-size frame
PREVIEW_MIN = 64  # pixels on the short side of the smallest preview (or full size, if smaller)
MAX_SECTIONS = 64  # the N slider's range is 1 … this


@dataclass
class Target:
    """What the viewer renders: a model, the scene's rays and the render options per setting."""

    model: torch.nn.Module
    source: SceneRaySource
    device: torch.device
    chunk: int
    options: Callable[[int | None, bool], RenderOptions]  # (N or None, sampler) → options
    sections: int | None  # the trained N (None: the model has no sections)
    has_sampler: bool
    step: Callable[[], int]
    title: str
    folder: Path | None  # where camera paths are saved (None: nowhere)
    lock: threading.Lock = field(default_factory=threading.Lock)  # one render at a time

    @classmethod
    def of_run(cls, run) -> Target:
        """The `Target` of a trained `runs.Run`."""
        return cls(
            run.model, run.source, run.device, run.cfg.render.chunk, run.options, run.sections,
            run.spec.has_sampler(run.cfg), lambda: run.step,
            f"{run.folder.name}: {run.method} (step {run.step})", run.folder,
        )  # fmt: skip


AS_TRAINED, UNIFORM = "as trained", "uniform posts"  # the posts dropdown's fixed choices


def posts_choices(target: Target) -> tuple[str, ...]:
    """The posts dropdown: as trained (a run with a sampler), uniform posts, and the posts of
    every sampler that works untrained (e.g. ``hierarchical posts``) where the model takes one
    at render time (AutoInt: ``FieldRenderOptions.sampler``)."""
    first = (AS_TRAINED,) if target.has_sampler else ()
    takes = hasattr(target.options(None, True), "sampler")
    return (*first, UNIFORM, *(f"{k} posts" for k in untrained_kinds() if takes))


@dataclass
class Settings:
    """The controls every browser shares."""

    sections: int | None
    posts: str  # a `posts_choices` entry
    output: str = "rgb"
    inspect: bool = False


@dataclass
class ClientView:
    """One browser: its camera and what was rendered for it."""

    client: object  # viser.ClientHandle
    version: int = 0  # camera (or settings) changes so far
    rendered: int = -1  # the version of the last frame sent
    full: bool = False  # whether that frame was full size
    moved_at: float = 0.0
    view: tuple[str, int] | None = None  # the scene view the camera was put at, while there
    playing: bool = False  # a camera-path preview moves the camera


@dataclass
class FrameStats:
    """What the stats panel shows of the last frame."""

    count: int = 0
    seconds: float = 0.0
    size: tuple[int, int] = (0, 0)
    evals: tuple[int, float] = (0, 0.0)
    n_sections: int | None = None
    posts: str = ""  # what placed the sections (a `posts_choices` entry)
    psnr: float | None = None
    view: str = ""


class Viewer:
    """A viser server showing ``target``; `start` serves, `render_pending` renders.

    Example::

        viewer = Viewer(Target.of_run(open_run("runs/lego")), "127.0.0.1", 7007)
        viewer.start()          # a worker thread renders; viewer.url to open
        viewer.wait()           # until Ctrl-C
    """

    def __init__(self, target: Target, host: str, port: int, size: int | None = None):
        viser = require_viser()
        self.target = target
        scene = target.source.scene
        self.k0 = scene.intrinsics[0]
        self.full_short = size or min(self.k0.height, self.k0.width)
        self.settings = Settings(target.sections, posts_choices(target)[0])
        self._untrained: dict[str, object] = {}  # kind → its sampler, built once
        self.clients: dict[int, ClientView] = {}
        self.stats = FrameStats()
        self.seconds_per_ray = 0.0  # measured on earlier frames
        self.wake = threading.Event()
        self.stopping = threading.Event()
        self._worker: threading.Thread | None = None
        self.live: dict[str, str] = {}  # training's latest numbers (live viewer)
        self.click = None  # a ray-inspector click waiting for the renderer
        self.server = viser.ViserServer(host=host, port=port, label=target.title, verbose=False)
        self.server.scene.set_up_direction(tuple(scene_up(scene.poses)))
        self._build_gui()
        self._add_frusta()
        self.server.on_client_connect(self._connected)
        self.server.on_client_disconnect(self._disconnected)

    @property
    def url(self) -> str:
        host = self.server.get_host()
        shown = "localhost" if host in ("0.0.0.0", "::") else host
        return f"http://{shown}:{self.server.get_port()}"

    # -- serving --------------------------------------------------------------------------------
    def start(self) -> None:
        """Render in a worker thread (``autoint view``)."""
        self._worker = threading.Thread(target=self._work, name="autoint-viewer", daemon=True)
        self._worker.start()

    def wait(self) -> None:
        """Block until `stop` (or Ctrl-C, which raises ``KeyboardInterrupt`` here)."""
        while not self.stopping.wait(0.5):
            pass

    def stop(self) -> None:
        self.stopping.set()
        self.wake.set()
        if self._worker is not None:
            self._worker.join(timeout=5)
        self.server.stop()

    def _work(self) -> None:
        while not self.stopping.is_set():
            try:
                busy = self.render_pending()
            except Exception as e:  # shown on the page; the viewer keeps serving
                self.stats_md.content = f"render failed: {type(e).__name__}: {e}"
                busy = False
            if not busy:
                self.wake.wait(SETTLE_SECONDS / 3)
                self.wake.clear()

    def render_pending(self) -> bool:
        """Answer a waiting ray-inspector click, then render one frame for each browser that
        needs one; False where there was nothing to do."""
        click, self.click = self.click, None
        did = click is not None
        if click is not None:
            self._inspect(click)
        for view in list(self.clients.values()):
            if self.stopping.is_set():
                break
            did |= self._render_for(view)
        return did

    def changed(self) -> None:
        """Every browser needs a new frame (the settings or the weights changed)."""
        for view in list(self.clients.values()):
            view.version += 1
        self.wake.set()

    # -- browsers -------------------------------------------------------------------------------
    def _connected(self, client) -> None:
        view = ClientView(client)
        self.clients[client.client_id] = view
        # start at the first test view (else the first view), with its field of view
        split = "test" if self.target.source.num_views("test") else "train"
        self._jump(view, split, 0)

        @client.camera.on_update
        def _(_camera) -> None:
            view.version += 1
            view.moved_at = time.perf_counter()
            self.wake.set()

    def _disconnected(self, client) -> None:
        self.clients.pop(client.client_id, None)

    def _jump(self, view: ClientView, split: str, index: int) -> None:
        """Put the browser's camera at view ``index`` of ``split``."""
        source = self.target.source
        i = int(source.scene.splits[split][index])
        wxyz, position = c2w_to_viser(source.scene.poses[i])
        camera = view.client.camera
        with view.client.atomic():
            camera.fov = vertical_fov(source.scene.intrinsics[i])
            camera.position = position
            camera.look_at = position + np.asarray(source.scene.poses[i])[:3, :3] @ [0, 0, -1.0]
            camera.up_direction = scene_up(source.scene.poses)
            camera.wxyz = wxyz
            camera.position = position
        view.view = (split, index)
        view.version += 1
        view.moved_at = 0.0  # a jump is no motion: refine at once
        self.wake.set()

    def _at_view(self, view: ClientView, c2w: np.ndarray) -> tuple[str, int] | None:
        """The scene view the camera still sits at (None once it moved away)."""
        if view.view is None:
            return None
        split, index = view.view
        i = int(self.target.source.scene.splits[split][index])
        if np.allclose(c2w, self.target.source.scene.poses[i], atol=1e-3):
            return view.view
        view.view = None
        return None

    # -- one frame ------------------------------------------------------------------------------
    def _render_for(self, view: ClientView) -> bool:
        moving = time.perf_counter() - view.moved_at < SETTLE_SECONDS
        if view.rendered == view.version and (view.full or moving):
            return False
        if view.rendered == view.version and not view.full and view.playing:
            return False
        version = view.version
        try:
            camera = view.client.camera
            c2w = viser_to_c2w(camera.wxyz, camera.position)
            fov, aspect = float(camera.fov), float(camera.aspect)
        except (AssertionError, AttributeError):  # no camera message yet
            return False
        at = self._at_view(view, c2w)
        full = not (moving or view.playing)
        k = self._intrinsics(at, fov, aspect, full)
        settings = dataclasses.replace(self.settings)
        output = settings.output
        with self.target.lock:
            frame = render_frame(
                self.target.model, self.target.source, c2w, k,
                self._options(settings), self.target.device,
                self.target.chunk, evals_map=output == "evaluations per ray",
            )  # fmt: skip
        rays = frame.height * frame.width
        spr = frame.seconds / rays
        self.seconds_per_ray = (
            spr if not self.seconds_per_ray else 0.7 * self.seconds_per_ray + 0.3 * spr
        )
        image, psnr = self._image(frame, at, output)
        try:
            view.client.scene.set_background_image(image, format="jpeg", jpeg_quality=90)
        except Exception:  # the browser went away mid-frame: nothing to send it
            self.clients.pop(getattr(view.client, "client_id", None), None)
            return True
        view.rendered, view.full = version, full
        self.stats = FrameStats(
            self.stats.count + 1, frame.seconds, (frame.width, frame.height),
            (frame.evals_per_ray, frame.evals_per_ray_actual), frame.n_sections,
            settings.posts if frame.sampler else UNIFORM, psnr,
            "" if at is None else f"{at[0]} view {at[1]}",
        )  # fmt: skip
        self._show_stats()
        return True

    def _placement(self, settings: Settings) -> tuple[bool, object]:
        """(whether a sampler places the posts, the untrained sampler that does or None)."""
        kind = settings.posts.removesuffix(" posts")
        if kind in untrained_kinds():
            if kind not in self._untrained:
                built = untrained_sampler(kind, self.target.sections or 1)
                self._untrained[kind] = built.to(self.target.device)
            return True, self._untrained[kind]
        return settings.posts != UNIFORM, None

    def _options(self, settings: Settings) -> RenderOptions:
        """The render options of the panel's settings."""
        use, sampler = self._placement(settings)
        options = self.target.options(settings.sections, use)
        return options if sampler is None else dataclasses.replace(options, sampler=sampler)

    def _intrinsics(self, at, fov: float, aspect: float, full: bool) -> Intrinsics:
        """A scene view's own intrinsics at full size (so its ground truth compares), else the
        browser's field of view and aspect at full or preview size."""
        if at is not None and full and self.full_short == min(self.k0.height, self.k0.width):
            i = int(self.target.source.scene.splits[at[0]][at[1]])
            return self.target.source.scene.intrinsics[i]
        short = self.full_short
        if not full:
            short = preview_short_side(
                self.seconds_per_ray, aspect, PREVIEW_SECONDS, min(PREVIEW_MIN, short), short
            )
        return fov_intrinsics(fov, *frame_size(short, aspect))

    def _image(self, frame: Frame, at, output: str) -> tuple[np.ndarray, float | None]:
        """The frame as the image to show [H, W, 3] uint8, and its PSNR at a scene view."""
        psnr = None
        truth = None
        if at is not None:
            i = int(self.target.source.scene.splits[at[0]][at[1]])
            gt = self.target.source.scene.images[i][..., :3]
            if gt.shape[:2] == frame.rgb.shape[:2]:
                truth = np.asarray(gt, np.float32)
                err, psnr = error_map(frame.rgb, truth)
        if output == "depth":
            near, far = self.target.source.scene.view_near_far(0)
            hit = frame.acc > 0.5
            low, high = np.percentile(frame.depth[hit], [2, 98]) if hit.any() else (near, far)
            return colorize(np.where(hit, frame.depth, high), float(low), float(high)), psnr
        if output == "evaluations per ray" and frame.evals is not None:
            return colorize(frame.evals, 0.0, float(frame.evals_per_ray)), psnr
        if output == "error" and truth is not None:
            return colorize(err, 0.0, 0.25, "inferno"), psnr
        return to_uint8(frame.rgb), psnr

    # -- the panel ------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large")
        self.stats_md = gui.add_markdown("waiting for the first frame …")
        target = self.target
        with gui.add_folder("Render"):
            if target.sections is not None:
                self.n_slider = gui.add_slider(
                    "N sections", 1, MAX_SECTIONS, 1, min(target.sections, MAX_SECTIONS)
                )
                self.n_slider.on_update(lambda _: self._set(sections=int(self.n_slider.value)))
                choices = posts_choices(target)
                self.posts_dd = gui.add_dropdown("posts", choices, initial_value=choices[0])
                self.posts_dd.on_update(lambda _: self._set(posts=self.posts_dd.value))
            self.output_dd = gui.add_dropdown("output", OUTPUTS, initial_value="rgb")
            self.output_dd.on_update(lambda _: self._set(output=self.output_dd.value))
        with gui.add_folder("Views"):
            tests = self.target.source.num_views("test")
            names = [f"test {i}" for i in range(tests)]
            self.view_dd = gui.add_dropdown("go to", ("—", *names), initial_value="—")
            self.view_dd.on_update(self._pick_view)
            gui.add_markdown("Click a training camera's frustum to jump to it.")
        with gui.add_folder("Ray inspector", expand_by_default=False):
            self.inspect_cb = gui.add_checkbox("click a pixel to inspect its ray", False)
            self.inspect_md = gui.add_markdown(
                "" if probes(target.model) else "this model has no sections to inspect"
            )
            self.inspect_img = gui.add_image(np.full((8, 8, 3), 255, np.uint8), visible=False)
        self.server.scene.on_click()(self._clicked)
        self.path = CameraPathPanel(
            gui, self.server.scene, self.target.folder, self.full_short, self._play
        )
        self.train_md = gui.add_markdown("")

    def _set(self, **changes) -> None:
        self.settings = dataclasses.replace(self.settings, **changes)
        self.changed()

    def _pick_view(self, event) -> None:
        if self.view_dd.value == "—" or event.client is None:
            return
        index = int(self.view_dd.value.split()[1])
        view = self.clients.get(event.client.client_id)
        if view is not None:
            self._jump(view, "test", index)

    def _show_stats(self) -> None:
        s = self.stats
        posts = "" if s.n_sections is None else f" · N = {s.n_sections}"
        posts += f" ({s.posts})" if s.n_sections else ""
        lines = [
            f"**frame {s.count}** · {s.seconds * 1e3:.1f} ms · {s.size[0]}×{s.size[1]}{posts}",
            f"evaluations per ray: {s.evals[0]} nominal, {s.evals[1]:.1f} actual",
            f"step {self.target.step()}",
        ]
        if s.psnr is not None:
            lines.append(f"at {s.view}: PSNR {s.psnr:.2f} dB against its ground truth")
        if self.live:
            lines.append(" · ".join(f"{k} {v}" for k, v in self.live.items()))
        self.stats_md.content = "  \n".join(lines)

    def _add_frusta(self) -> None:
        scene = self.target.source.scene
        train = scene.splits.get("train", ())
        poses = np.asarray(scene.poses)
        centres = poses[np.asarray(train, int), :3, 3] if len(train) else poses[:, :3, 3]
        scale = 0.05 * float(np.linalg.norm(centres - centres.mean(0), axis=-1).mean() or 1.0)
        self.path.frustum_scale = scale
        for index, i in enumerate(train):
            k = scene.intrinsics[int(i)]
            wxyz, position = c2w_to_viser(poses[int(i)])
            frustum = self.server.scene.add_camera_frustum(
                f"/train/{index}", vertical_fov(k), k.width / k.height, scale=scale,
                color=(90, 120, 220), wxyz=wxyz, position=position, thickness=0.1 * scale,
            )  # fmt: skip

            @frustum.on_click
            def _(event, index=index) -> None:
                view = self.clients.get(event.client.client_id)
                if view is not None:
                    self._jump(view, "train", index)

    # -- ray inspector --------------------------------------------------------------------------
    def _clicked(self, event) -> None:
        """A click in the scene: the renderer answers it (`render_pending`), between frames."""
        if self.inspect_cb.value and probes(self.target.model):
            self.click = event
            self.wake.set()

    def _inspect(self, event) -> None:
        o = torch.tensor([event.ray_origin], dtype=torch.float32)
        d = torch.tensor([event.ray_direction], dtype=torch.float32)
        camera = event.client.camera
        up = torch.as_tensor(viser_to_c2w(camera.wxyz, camera.position)[:3, 1], dtype=torch.float32)
        source = self.target.source
        near, far = source.scene.view_near_far(0)
        ray = Rays.from_world(o, d, up, near, far, source.ndc, source.box)
        n = self.settings.sections or self.target.sections or 1
        use, sampler = self._placement(self.settings)
        with self.target.lock:
            probe = probe_ray(self.target.model, ray, n, use, sampler=sampler)
        if probe is None:
            self.inspect_md.content = "that ray misses the scene (it renders the background)"
            self.inspect_img.visible = False
            return
        self.inspect_img.image = plot_probe(probe)
        self.inspect_img.visible = True
        peak = float(probe.t[int(np.argmax(probe.sigma))])
        self.inspect_md.content = (
            f"screen ({event.screen_pos[0]:.2f}, {event.screen_pos[1]:.2f}): σ peaks at "
            f"t = {peak:.2f}; posts {', '.join(f'{p:.2f}' for p in probe.posts)}"
        )

    def _play(self, client, poses: np.ndarray, fps: float) -> None:
        """Move ``client``'s camera through ``poses`` at ``fps`` (frames at preview size)."""
        view = None if client is None else self.clients.get(client.client_id)
        if view is None:
            return
        view.playing = True
        try:
            for pose in poses:
                wxyz, position = c2w_to_viser(pose)
                with client.atomic():
                    client.camera.wxyz = wxyz
                    client.camera.position = position
                time.sleep(1.0 / fps)
        finally:
            view.playing = False
            view.version += 1
            self.wake.set()
