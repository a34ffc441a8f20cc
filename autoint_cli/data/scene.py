"""What every loader returns: images, camera-to-world poses, intrinsics, bounds and splits.

Conventions (all loaders, all formats):

- ``images``: float32 [n, H, W, C] in [0, 1]; C = 3 after compositing on the background, or 4
  (straight alpha) with background ``"none"``.
- ``poses``: float32 [n, 4, 4] camera-to-world in the OpenGL/NeRF convention: columns are the
  camera's x (right), y (up), z (back) axes and its centre in world coordinates; the camera looks
  along −z.
- ``intrinsics``: one :class:`Intrinsics` per view, for the *loaded* (downscaled) image size;
  the principal point ``(cx, cy)`` is in pixel units with (0, 0) the top-left *corner* of the
  top-left pixel, so a pixel (row, col) has its centre at (col + 0.5, row + 0.5).
- ``near``/``far``: ray-parameter bounds for the *unnormalised* directions of
  :func:`autoint_cli.rays.pixel_rays` (camera-frame z = −1, so t is depth along the optical axis;
  NeRF's convention). Floats for the whole scene, or float32 [n] per view. For NDC scenes they are
  0 and 1 in NDC (the NDC near plane in world units is ``ndc_near``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..catalog import DATA_FOLDERS, paper_scenes
from ..errors import UserError
from ..paths import data_root


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of one view, for an image of ``height`` × ``width`` pixels."""

    focal_x: float
    focal_y: float
    cx: float
    cy: float
    height: int
    width: int

    def scaled(self, factor: int) -> Intrinsics:
        """The same camera for the image downscaled by ``factor``."""
        return Intrinsics(
            self.focal_x / factor,
            self.focal_y / factor,
            self.cx / factor,
            self.cy / factor,
            self.height // factor,
            self.width // factor,
        )

    def matrix(self) -> np.ndarray:
        """3×3 K matrix (OpenCV layout) — float64."""
        return np.array([[self.focal_x, 0, self.cx], [0, self.focal_y, self.cy], [0, 0, 1.0]])


@dataclass
class SceneData:
    """A loaded scene. See the module docstring for the conventions of every field."""

    images: np.ndarray  # [n, H, W, C] float32
    poses: np.ndarray  # [n, 4, 4] float32, camera-to-world, OpenGL axes
    intrinsics: list[Intrinsics]  # n entries
    near: float | np.ndarray  # scalar or [n]
    far: float | np.ndarray  # scalar or [n]
    splits: dict[str, np.ndarray]  # 'train', 'val', 'test' → int64 view indices
    source: Path
    format: str  # 'blender', 'llff' or 'deepvoxels'
    background: str = "white"  # 'white', 'black' or 'none' (images keep alpha)
    ndc: bool = False  # rays should be mapped to NDC (LLFF forward-facing)
    ndc_near: float = 1.0  # world-space near plane of the NDC mapping (NeRF: 1)
    render_poses: np.ndarray | None = None  # [m, 4, 4] float32 (LLFF spiral, Blender orbit)
    bounds: np.ndarray | None = None  # [n, 2] per-view (near, far) depths (LLFF, rescaled)
    bounding_box: np.ndarray | None = None  # [2, 3] (min, max) corner, when known
    image_paths: list[Path] = field(default_factory=list)  # n source files (empty if none)
    extra: dict = field(default_factory=dict)  # format-specific details (scale factors ...)

    @property
    def height(self) -> int:
        return int(self.images.shape[1])

    @property
    def width(self) -> int:
        return int(self.images.shape[2])

    def __len__(self) -> int:
        return int(self.images.shape[0])

    def view_near_far(self, view: int) -> tuple[float, float]:
        """(near, far) of one view, whether the scene stores scalars or per-view arrays."""
        n = self.near if np.isscalar(self.near) else self.near[view]
        f = self.far if np.isscalar(self.far) else self.far[view]
        return float(n), float(f)


def require_finite(path: Path, array: np.ndarray, what: str) -> None:
    """``UserError`` naming ``path`` when ``array`` holds NaN or infinity."""

    bad = ~np.isfinite(np.asarray(array, dtype=np.float64))
    if bad.any():
        where = tuple(int(i) for i in np.argwhere(bad)[0])  # plain ints: "(0, 3)" in the message
        raise UserError(f"{path}: {what} is not finite (NaN or inf at index {where})")


def require_folder(root: Path) -> None:
    """``UserError`` unless ``root`` is a folder (naming a file as such)."""

    if root.is_file():
        raise UserError(f"{root}: is a file, not a dataset folder")
    if not root.is_dir():
        raise UserError(f"{root}: dataset folder not found{_download_hint(root)}")


def _download_hint(root: Path) -> str:
    """How to get a missing paper scene folder ``<data root>/nerf_synthetic/lego``: the
    ``autoint download`` command that unpacks it there (nothing for any other folder)."""

    for dataset, folder in DATA_FOLDERS.items():
        if root.parent.name == folder and root.name in paper_scenes(dataset):
            where = root.parent.parent
            flag = "" if where == data_root() else f" --data-root {where.as_posix()}"
            command = f"autoint download {dataset} --scenes {root.name}{flag}"
            return f": fetch it with `{command}`, or pass --data PATH"
    return ""
