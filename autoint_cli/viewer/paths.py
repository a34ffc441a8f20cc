"""The viewer's camera-path panel: keyframes from the current view, a preview, a saved path.

A path is the keyframes (camera-to-world [4, 4], OpenGL axes) interpolated at the panel's
seconds × fps (`cameras.interpolate_path`), saved as nerfstudio camera-path JSON that
``autoint render --camera-path`` renders, with the keyframes kept beside the frames.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import UserError
from ..fileio import write_json
from ..rays.camera_path import camera_path_json
from .cameras import c2w_to_viser, frame_size, interpolate_path, viser_to_c2w

#: (browser, poses [m, 4, 4], fps): move that browser's camera along the poses
Play = Callable[[object, np.ndarray, float], None]


class CameraPathPanel:
    """The "Camera path" folder of the viewer's panel and the keyframes it collects.

    Example::

        panel = CameraPathPanel(server.gui, server.scene, run.folder, 400, viewer_play)
        panel.keyframes = [pose_a, pose_b]          # or the panel's "add keyframe" button
        panel.path_fov, panel.path_aspect = 0.7, 1.0
        panel.save_path("orbit")                    # RUN/camera_paths/orbit.json
    """

    def __init__(self, gui, scene, folder: Path | None, full_short: int, play: Play):
        self.scene, self.folder, self.full_short, self.play = scene, folder, full_short, play
        self.keyframes: list[np.ndarray] = []  # camera-to-world [4, 4] of the camera path
        self.markers: list = []  # their frusta in the scene
        self.frustum_scale = 0.1
        self.path_fov, self.path_aspect = 0.7, 1.0  # the first keyframe's (radians, w/h)
        with gui.add_folder("Camera path", expand_by_default=False):
            add = gui.add_button("add keyframe (current view)")
            add.on_click(lambda event: self.add_keyframe(event.client))
            clear = gui.add_button("clear keyframes")
            clear.on_click(lambda _: self.clear())
            self.seconds_num = gui.add_number("seconds", 4.0, min=0.5, max=600.0, step=0.5)
            self.fps_num = gui.add_number("fps", 24, min=1, max=120, step=1)
            preview = gui.add_button("preview path")
            preview.on_click(lambda event: self.preview(event.client))
            self.path_name = gui.add_text("file name", "camera_path")
            save = gui.add_button("save camera path")
            save.on_click(lambda _: self._save())
            self.path_md = gui.add_markdown("no keyframes")

    def add_keyframe(self, client) -> None:
        """The browser's current view as the next keyframe (its frustum drawn)."""
        if client is None:
            return
        pose = viser_to_c2w(client.camera.wxyz, client.camera.position)
        fov = float(client.camera.fov)
        if not self.keyframes:
            self.path_fov, self.path_aspect = fov, float(client.camera.aspect)
        self.keyframes.append(pose)
        marker = self.scene.add_camera_frustum(
            f"/keyframes/{len(self.keyframes)}", fov, self.path_aspect, scale=self.frustum_scale,
            color=(230, 120, 40), wxyz=c2w_to_viser(pose)[0], position=pose[:3, 3],
        )  # fmt: skip
        self.markers.append(marker)
        self.path_md.content = f"{len(self.keyframes)} keyframe(s)"

    def clear(self) -> None:
        self.keyframes.clear()
        for marker in self.markers:
            marker.remove()
        self.markers.clear()
        self.path_md.content = "no keyframes"

    def path_poses(self) -> np.ndarray:
        """The camera path's frames [m, 4, 4]: the keyframes interpolated at the panel's
        seconds × fps."""
        frames = max(1, round(float(self.seconds_num.value) * float(self.fps_num.value)))
        return interpolate_path(self.keyframes, frames)

    def preview(self, client) -> None:
        if self.keyframes:
            self.play(client, self.path_poses(), float(self.fps_num.value))

    def save_path(self, name: str) -> Path:
        """Write the camera path as nerfstudio camera-path JSON to
        ``RUN/camera_paths/<name>.json`` (what ``autoint render --camera-path`` renders)."""
        if self.folder is None:
            raise UserError("camera path: no run folder to save it in")
        if not self.keyframes:
            raise UserError("camera path: add a keyframe first")
        stem = "".join(c for c in name.strip() if c.isalnum() or c in "-_.") or "camera_path"
        height, width = frame_size(self.full_short, self.path_aspect)
        data = camera_path_json(
            self.path_poses(), math.degrees(self.path_fov), height, width,
            float(self.fps_num.value),
        )  # fmt: skip
        data["keyframe_poses"] = [k.reshape(-1).tolist() for k in self.keyframes]
        path = self.folder / "camera_paths" / f"{stem.removesuffix('.json')}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, data, indent=1)
        return path

    def _save(self) -> None:
        try:
            path = self.save_path(str(self.path_name.value))
        except UserError as e:
            self.path_md.content = str(e)
            return
        except OSError as e:
            self.path_md.content = f"not saved: {e.strerror}"
            return
        self.path_md.content = (
            f"saved {path} ({len(self.path_poses())} frames); render it with "
            f"`autoint render {self.folder} --camera-path {path}`"
        )
