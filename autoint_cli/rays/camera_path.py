"""Camera paths: nerfstudio's camera-path JSON → camera-to-world poses and intrinsics.

The file is what nerfstudio's viewer exports (Render → Generate command) and ``ns-render
camera-path`` reads::

    {"render_height": 480, "render_width": 640, "fps": 24, "seconds": 4,
     "camera_type": "perspective",
     "camera_path": [{"camera_to_world": [16 numbers, row-major 4×4], "fov": 50, "aspect": 1.33},
                     ...]}

Vocabulary. A *frame* is one entry of ``camera_path``: a pose ``camera_to_world`` (16 numbers
row-major, or a 4×4 list; bottom row 0 0 0 1) and ``fov``, the **vertical** field of view in
degrees. Poses are in the run's scene coordinates and, like nerfstudio's, in the OpenGL
convention of this package (`autoint_cli.rays.camera`: x right, y up, the camera looks down
−z), so they are used as they are. Intrinsics follow nerfstudio: square pixels, focal length
``(H / 2) / tan(fov / 2)`` pixels, principal point at the image centre. ``keyframes`` (the
viewer's control points) are not a path: a file with keyframes and no ``camera_path`` is refused.

Every problem is one `UserError` line naming the file and the field, e.g.
``path.json: camera_path[3].fov: must be in (0, 180) degrees, got 0``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..data.scene import Intrinsics
from ..errors import UserError
from ..fileio import read_user_text

RIGID_TOLERANCE = 1e-3  # |RᵀR − I| allowed: float rounding in an exported file, not a scale
MAX_FPS = 240  # as render.fps: frame rates video encoders (libx264 in MP4) accept
MIN_FPS = 0.01


@dataclass(frozen=True)
class CameraPath:
    """The frames of a camera-path file and its render settings (None: not in the file)."""

    source: Path
    poses: np.ndarray  # [m, 4, 4] float32 camera-to-world, OpenGL axes
    fov: float  # vertical field of view in degrees, the same for every frame
    height: int | None  # render_height
    width: int | None  # render_width
    aspect: float | None  # width / height of frame 0 (used where render_width is absent)
    fps: float | None  # fps, else frames / seconds

    def __len__(self) -> int:
        return len(self.poses)

    def size(
        self, default: tuple[int, int], resolution: str | None = None, factor: float | None = None
    ) -> tuple[int, int]:
        """(height, width) to render: ``resolution`` ("WxH"), else the file's render size,
        else the file's aspect at ``default``'s height, else ``default`` (the scene's);
        divided by ``factor`` (rounded down, as nerfstudio's downscale factor)."""
        if resolution is not None:
            width, height = parse_resolution(resolution)
        else:
            height = self.height or default[0]
            width = self.width or (round(height * self.aspect) if self.aspect else default[1])
        if factor is not None:
            if not factor > 0 or not math.isfinite(factor):
                raise UserError(f"--factor {factor:g}: must be > 0")
            height, width = int(height / factor), int(width / factor)
            if min(height, width) < 1:
                raise UserError(f"--factor {factor:g}: leaves no pixels ({width}x{height})")
        return height, width

    def intrinsics(self, height: int, width: int) -> Intrinsics:
        """The frames' pinhole intrinsics at ``height`` × ``width`` (nerfstudio's)."""
        focal = (height / 2.0) / math.tan(math.radians(self.fov) / 2.0)
        return Intrinsics(focal, focal, width / 2.0, height / 2.0, height, width)


def check_fps(key: str, fps: float, where: str = "") -> None:
    """A `UserError` naming ``key`` unless ``fps`` is a frame rate the MP4 encoder takes."""
    if not MIN_FPS <= fps <= MAX_FPS:  # NaN too
        bound = f"must be in {MIN_FPS:g}..{MAX_FPS} frames/s"
        if key.startswith("--"):
            raise UserError(f"{key} {fps:g}: {bound}")
        raise UserError(f"{where}{key}: {bound}, got {fps:g}")


def parse_resolution(text: str) -> tuple[int, int]:
    """``"640x480"`` → (640, 480); a `UserError` naming ``--resolution`` otherwise."""
    w, sep, h = text.lower().replace("×", "x").partition("x")
    if sep and w.strip().isdigit() and h.strip().isdigit() and int(w) > 0 and int(h) > 0:
        return int(w), int(h)
    raise UserError(f"--resolution {text!r}: expected WIDTHxHEIGHT, e.g. 800x600")


def camera_path_json(poses: np.ndarray, fov: float, height: int, width: int, fps: float) -> dict:
    """A camera-path mapping of ``poses`` [m, 4, 4] (what `read_camera_path` reads back)."""
    return {
        "camera_type": "perspective",
        "render_height": height,
        "render_width": width,
        "fps": fps,
        "seconds": len(poses) / fps,
        "camera_path": [
            {
                "camera_to_world": [float(x) for x in np.asarray(p, np.float64).reshape(-1)],
                "fov": fov,
                "aspect": width / height,
            }
            for p in poses
        ],
    }


def read_camera_path(path: str | Path) -> CameraPath:
    """The `CameraPath` of the nerfstudio camera-path JSON at ``path``; raises `UserError`."""
    path = Path(path)
    text = read_user_text(path, "camera-path file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except RecursionError:
        raise UserError(f"{path}: not a camera-path JSON (nested too deeply)") from None

    def fail(key: str, problem: str):
        raise UserError(f"{path}: {key}: {problem}")

    if not isinstance(data, dict):
        raise UserError(f"{path}: expected an object with a camera_path list, got {_kind(data)}")
    camera_type = data.get("camera_type", "perspective")
    if camera_type != "perspective":
        fail("camera_type", f"{camera_type!r}: only perspective camera paths render here")
    if "camera_path" not in data:
        if "keyframes" in data:
            fail(
                "camera_path",
                "missing: this file holds only keyframes; export the camera path from the "
                "nerfstudio viewer (Render → Generate command) and render that file",
            )
        fail("camera_path", "missing (not a nerfstudio camera-path file)")
    frames = data["camera_path"]
    if not isinstance(frames, list) or not frames:
        fail("camera_path", f"expected a non-empty list of frames, got {_kind(frames)}")
    poses, fovs, aspects = [], [], []
    for i, frame in enumerate(frames):
        key = f"camera_path[{i}]"
        if not isinstance(frame, dict):
            fail(key, f"expected an object with camera_to_world and fov, got {_kind(frame)}")
        if "camera_to_world" not in frame:
            fail(f"{key}.camera_to_world", "missing")
        poses.append(_pose(frame["camera_to_world"], f"{key}.camera_to_world", fail))
        if "fov" not in frame:
            fail(f"{key}.fov", "missing (vertical field of view in degrees)")
        fov = _number(frame["fov"], f"{key}.fov", fail)
        if not 0 < fov < 180:
            fail(f"{key}.fov", f"must be in (0, 180) degrees, got {fov:g}")
        fovs.append(fov)
        if frame.get("aspect") is not None:
            aspect = _number(frame["aspect"], f"{key}.aspect", fail)
            if aspect <= 0:
                fail(f"{key}.aspect", f"must be > 0, got {aspect:g}")
            aspects.append(aspect)
    for i, fov in enumerate(fovs):
        if fov != fovs[0]:  # one set of intrinsics per render (the path split's)
            fail(
                f"camera_path[{i}].fov",
                f"{fov:g} differs from camera_path[0].fov ({fovs[0]:g}): paths that zoom are "
                "not supported; give every frame one fov",
            )
    size = {}
    for key in ("render_height", "render_width"):
        if data.get(key) is not None:
            value = data[key]
            if isinstance(value, bool) or not isinstance(value, int | float):
                fail(key, f"expected a whole number of pixels, got {_kind(value)}")
            if not math.isfinite(value) or value != int(value):
                fail(key, f"expected a whole number of pixels, got {_kind(value)}")
            if value < 1:
                fail(key, f"must be ≥ 1, got {value}")
            size[key] = int(value)
    fps = None
    for key in ("fps", "seconds"):
        if data.get(key) is not None:
            value = _number(data[key], key, fail)
            if value <= 0:
                fail(key, f"must be > 0, got {value:g}")
            if fps is None:
                fps = value if key == "fps" else len(frames) / value
                check_fps(key, fps, f"{path}: ")
    return CameraPath(
        source=path,
        poses=np.stack(poses).astype(np.float32),
        fov=fovs[0],
        height=size.get("render_height"),
        width=size.get("render_width"),
        aspect=aspects[0] if aspects else None,
        fps=fps,
    )


def _pose(value, key: str, fail) -> np.ndarray:
    """A 4×4 float64 camera-to-world from 16 numbers (row-major) or a 4×4 nested list."""
    if isinstance(value, list) and len(value) == 4 and all(isinstance(r, list) for r in value):
        if any(len(r) != 4 for r in value):
            fail(key, "expected a 4×4 list (4 rows of 4 numbers)")
        value = [x for row in value for x in row]
    if not isinstance(value, list):
        fail(key, f"expected 16 numbers (row-major 4×4), got {_kind(value)}")
    if len(value) != 16:
        fail(key, f"expected 16 numbers (row-major 4×4), got {len(value)}")
    numbers = [_number(x, key, fail) for x in value]
    pose = np.array(numbers, dtype=np.float64).reshape(4, 4)
    if not np.allclose(pose[3], [0, 0, 0, 1], atol=1e-6):
        row = ", ".join(f"{x:g}" for x in pose[3])
        fail(key, f"bottom row is [{row}], not [0, 0, 0, 1] (expected row-major, as nerfstudio)")
    rotation = pose[:3, :3]
    if abs(np.linalg.det(rotation)) < 1e-9:
        fail(key, "rotation part is singular (not a camera pose)")
    off = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    if off > RIGID_TOLERANCE:  # a scale or shear would stretch the rays: not a rigid pose
        fail(key, f"rotation part is not a rotation (|RᵀR − I| up to {off:.3g}; a rigid pose)")
    if np.linalg.det(rotation) < 0:
        fail(key, "rotation part is a reflection (determinant < 0), not a rotation")
    return pose


def _number(value, key: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        fail(key, f"expected a finite number, got {_kind(value)}")
    return float(value)


def _kind(value) -> str:
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
