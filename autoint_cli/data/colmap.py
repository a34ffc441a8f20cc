"""Structure from motion for your own photos, through COLMAP's Python bindings (``pycolmap``).

Vocabulary:

- a *reconstruction* is a COLMAP sparse model: cameras, registered images (world-to-camera
  poses) and 3D points with their tracks (which images see them);
- a :class:`Capture` is what the writers need from one: the registered image names, OpenCV
  camera-to-world poses (x right, y down, z forward), pinhole intrinsics, per-view depth bounds
  from the sparse points and the points themselves.

Nothing here parses arguments or prints: progress goes to a ``progress(phase, done, total)``
callable and remarks (images left out, models dropped) to ``note(text)``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import UserError
from .scene import Intrinsics

ReportPhase = Callable[[str, int, int], None]  # progress(phase, done, total)
Note = Callable[[str], None]

#: camera models offered by ``process-data --camera-model`` (COLMAP's names).
CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
#: distortion parameter names per COLMAP model, in COLMAP's parameter order after f/c.
DISTORTION = {
    "SIMPLE_PINHOLE": (),
    "PINHOLE": (),
    "SIMPLE_RADIAL": ("k1",),
    "RADIAL": ("k1", "k2"),
    "OPENCV": ("k1", "k2", "p1", "p2"),
}
MODEL_FILES = ("cameras", "images", "points3D")


def _quiet(*_args) -> None:
    pass


_log_level = [3]  # glog's: 0 everything, 3 fatal errors only


def show_colmap_log(show: bool) -> None:
    """Let COLMAP's own log through (``process-data --verbose``) or not (the default)."""
    _log_level[0] = 0 if show else 3


def require_pycolmap():
    """The ``pycolmap`` module, or a one-line ``UserError`` saying how to install it."""
    try:
        import pycolmap
    except ImportError:
        raise UserError(
            'pycolmap: not installed; process-data needs it: pip install "autoint[capture]" '
            "(or pip install pycolmap)"
        ) from None
    # COLMAP logs every step (and its failures as "E… sfm.cc:310] …") through glog on stderr;
    # the caller reports progress and errors itself (process-data --verbose shows the log).
    pycolmap.logging.minloglevel = _log_level[0]
    return pycolmap


@dataclass
class Capture:
    """A registered capture, images sorted by name. Shapes: ``c2w`` [n, 4, 4] float64 OpenCV
    camera-to-world; ``bounds`` [n, 2] (near, far) depths along each optical axis; ``points``
    [m, 3] world points. ``image_dir`` holds the files named by ``names`` (undistorted when the
    model had distortion, so ``intrinsics`` are pinhole)."""

    names: list[str]
    image_dir: Path
    c2w: np.ndarray
    intrinsics: list[Intrinsics]
    bounds: np.ndarray
    points: np.ndarray


def read_model(folder: Path):
    """A COLMAP sparse model (``cameras/images/points3D`` as ``.bin`` or ``.txt``)."""
    pycolmap = require_pycolmap()
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder}: COLMAP model folder not found")
    for ext in (".bin", ".txt"):
        if all((folder / f"{n}{ext}").is_file() for n in MODEL_FILES):
            break
    else:
        raise UserError(
            f"{folder}: not a COLMAP sparse model (needs cameras, images and points3D, "
            ".bin or .txt)"
        )
    if ext == ".bin":
        check_binary_model(folder)
    try:
        return pycolmap.Reconstruction(str(folder))
    except Exception as e:  # the bindings raise plain RuntimeError/ValueError with C++ text
        text = _first_line(e)
        # name the file the C++ check is about ("camera.VerifyParams()", "image_id" ...)
        kind = next((k for k in (*MODEL_FILES, "frames", "rigs") if k[:5] in text.lower()), None)
        where = folder / f"{kind}{ext}" if kind else folder
        raise UserError(f"{where}: cannot read the COLMAP model ({text})") from None


def _first_line(e: Exception) -> str:
    text = str(e).strip().splitlines()
    return text[-1] if text else type(e).__name__


def largest_model(models: dict, source: Path, note: Note = _quiet):
    """The model with most registered images; the others are named in a note."""
    if not models:
        raise UserError(
            f"{source}: COLMAP registered no images (too little overlap or texture between the "
            "views: more images, closer together, sharper)"
        )
    ranked = sorted(models.values(), key=lambda r: r.num_reg_images(), reverse=True)
    best = ranked[0]
    if len(ranked) > 1:
        sizes = ", ".join(str(r.num_reg_images()) for r in ranked)
        note(
            f"COLMAP built {len(ranked)} separate models ({sizes} images); keeping the largest "
            f"({best.num_reg_images()} images)"
        )
    return best


def has_distortion(camera) -> bool:
    return any(abs(v) > 0 for v in distortion_params(camera).values())


def distortion_params(camera) -> dict[str, float]:
    """COLMAP camera → its distortion coefficients by name (``k1 k2 p1 p2``)."""
    name = camera.model.name
    if name not in DISTORTION:
        raise UserError(
            f"camera {camera.camera_id}: COLMAP model {name} is not supported "
            f"({', '.join(CAMERA_MODELS)})"
        )
    keys = DISTORTION[name]
    return dict(zip(keys, [float(v) for v in camera.params[-len(keys) :]])) if keys else {}


def undistort(rec, image_dir: Path, work: Path, progress: ReportPhase = _quiet):
    """Undistorted images (COLMAP's pinhole model, same focal) in ``work/undistorted/images``;
    returns (reconstruction, image folder)."""
    pycolmap = require_pycolmap()
    model = work / "distorted_model"
    model.mkdir(parents=True, exist_ok=True)
    rec.write(str(model))
    out = work / "undistorted"
    n = rec.num_reg_images()
    progress("undistortion", 0, n)
    pycolmap.undistort_images(str(out), str(model), str(image_dir))
    progress("undistortion", n, n)
    return pycolmap.Reconstruction(str(out / "sparse")), out / "images"


def camera_dict(camera) -> dict:
    """A COLMAP camera as JSON: ``{"id", "model", "width", "height", "params"}``."""
    return {
        "id": int(camera.camera_id),
        "model": camera.model.name,
        "width": int(camera.width),
        "height": int(camera.height),
        "params": [float(v) for v in camera.params],
    }


def crop_model(rec, box: tuple[int, int, int, int]) -> None:
    """Make ``rec`` describe its images cropped to ``box`` (left, top, width, height), in
    place: every camera's size and principal point, every keypoint shifted by (-left, -top)."""
    left, top, w, h = box
    for cam in rec.cameras.values():
        cam.width, cam.height = w, h
        cam.principal_point_x -= left
        cam.principal_point_y -= top
    if left or top:
        shift = np.array([left, top], np.float64)
        for im in rec.images.values():
            for p in im.points2D:
                p.xy = p.xy - shift


def to_capture(rec, image_dir: Path, source: Path, note: Note = _quiet) -> Capture:
    """The registered images of ``rec`` (which must be distortion-free) as a :class:`Capture`,
    with per-view bounds as LLFF's ``imgs2poses`` computes them: the 0.1 and 99.9 percentiles
    of the depths of the sparse points each image sees."""
    images = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    if len(images) < 3:
        raise UserError(f"{source}: only {len(images)} image(s) registered, at least 3 needed")
    missing = [im.name for im in images if not (image_dir / im.name).is_file()]
    if missing:
        raise UserError(f"{image_dir / missing[0]}: image of the COLMAP model not found")
    points = rec.points3D
    xyz = np.array([p.xyz for p in points.values()], np.float64).reshape(-1, 3)
    c2w, intr, bounds, no_points = [], [], [], []
    for im in images:
        cam = rec.cameras[im.camera_id]
        if has_distortion(cam):
            raise UserError(f"{source}: camera {cam.camera_id} still has distortion")
        w2c = np.eye(4)
        w2c[:3] = im.cam_from_world().matrix()
        c2w.append(np.linalg.inv(w2c))
        fx, fy = cam.focal_length_x, cam.focal_length_y
        intr.append(
            Intrinsics(fx, fy, cam.principal_point_x, cam.principal_point_y, cam.height, cam.width)
        )
        seen = [p.point3D_id for p in im.get_observation_points2D()]
        pts = np.array([points[i].xyz for i in seen], np.float64).reshape(-1, 3)
        depth = (pts - c2w[-1][:3, 3]) @ c2w[-1][:3, 2]  # along the forward (+z) axis
        depth = depth[depth > 0]
        if len(depth) == 0:
            no_points.append(im.name)
            bounds.append((np.nan, np.nan))
        else:
            bounds.append((np.percentile(depth, 0.1), np.percentile(depth, 99.9)))
    bounds = np.array(bounds, np.float64)
    if no_points:
        if len(no_points) == len(images):
            raise UserError(f"{source}: no registered image sees any 3D point (no depth bounds)")
        note(f"{len(no_points)} image(s) see no 3D point; using the scene's bounds for them")
        bounds[np.isnan(bounds[:, 0])] = (np.nanmin(bounds[:, 0]), np.nanmax(bounds[:, 1]))
    return Capture([im.name for im in images], image_dir, np.stack(c2w), intr, bounds, xyz)


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) minimising Σ |dst − (s R src + t)|² (Umeyama 1991); [n, 3] each.
    For comparing poses of one capture in two world frames (SfM fixes them up to similarity)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    u, d, vt = np.linalg.svd(xd.T @ xs / len(src))
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:  # a reflection is no camera motion
        sign[2, 2] = -1
    rot = u @ sign @ vt
    scale = np.trace(np.diag(d) @ sign) / xs.var(0).sum()
    return float(scale), rot, mu_d - scale * rot @ mu_s


# ------------------------------------------------------------------------------- model checks
# A model given with --colmap-model is user input like an archive: its binary files are checked
# for their exact length (pycolmap reads past a truncated file's end as zeros), its image names
# must be plain file names of INPUT, and its cameras and poses must describe those images.

#: parameters per COLMAP camera model id (COLMAP's models.h order)
NUM_PARAMS = {0: 3, 1: 4, 2: 4, 3: 5, 4: 8, 5: 8, 6: 12, 7: 5, 8: 4, 9: 5, 10: 12, 11: 16}


class _Reader:
    """Sequential reads from one binary model file; a short read is a ``UserError``."""

    def __init__(self, path: Path):
        self.path, self.data, self.pos = path, path.read_bytes(), 0

    def take(self, fmt: str) -> tuple:
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.data):
            raise UserError(f"{self.path}: truncated COLMAP file ({len(self.data)} bytes)")
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return out

    def skip(self, n: int, item: int) -> None:
        if n < 0 or self.pos + n * item > len(self.data):
            raise UserError(f"{self.path}: truncated COLMAP file ({len(self.data)} bytes)")
        self.pos += n * item

    def name(self) -> None:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise UserError(f"{self.path}: truncated COLMAP file (unterminated image name)")
        self.pos = end + 1

    def end(self) -> None:
        if self.pos != len(self.data):
            extra = len(self.data) - self.pos
            raise UserError(f"{self.path}: {extra} bytes after the last record (not a COLMAP file)")


def check_binary_model(folder: Path) -> None:
    """Walk ``cameras.bin``, ``images.bin`` and ``points3D.bin`` record by record (COLMAP's
    layout): each must end exactly at its last record. ``UserError`` naming the file if not."""
    r = _Reader(folder / "cameras.bin")
    for _ in range(r.take("<Q")[0]):
        _, model, _, _ = r.take("<iiQQ")
        if model not in NUM_PARAMS:
            raise UserError(f"{r.path}: unknown camera model id {model}")
        r.skip(NUM_PARAMS[model], 8)
    r.end()
    r = _Reader(folder / "images.bin")
    for _ in range(r.take("<Q")[0]):
        r.take("<i7di")
        r.name()
        r.skip(r.take("<Q")[0], 24)
    r.end()
    r = _Reader(folder / "points3D.bin")
    for _ in range(r.take("<Q")[0]):
        r.take("<Q3d3Bd")
        r.skip(r.take("<Q")[0], 8)
    r.end()


def model_file(folder: Path, kind: str) -> Path:
    """``folder/kind.bin`` or ``.txt``: the file of ``kind`` that :func:`read_model` read."""
    binary = folder / f"{kind}.bin"
    return binary if (folder / "cameras.bin").is_file() else folder / f"{kind}.txt"


def image_path(name: str, image_dir: Path, where: Path) -> Path:
    """``image_dir / name`` for a name read from a model (``where``): a plain file name of an
    image in ``image_dir`` whose real path (links followed) stays inside it; else ``UserError``.
    A crafted model must not make process-data read or write anything else."""
    if not name or "/" in name or "\\" in name or "\0" in name or name in (".", ".."):
        raise UserError(
            f"{where}: image name {name!r} is not a plain file name of {image_dir} (no folders, "
            "no '..', no absolute paths)"
        )
    path = image_dir / name
    if not path.is_file():
        raise UserError(f"{path}: image of {where} not found")
    if not path.resolve().is_relative_to(image_dir.resolve()):
        raise UserError(f"{path}: a link leading outside {image_dir} (image of {where})")
    return path


def check_model(rec, folder: Path, image_dir: Path, size: tuple[int, int]) -> None:
    """A model read from ``folder`` against the images it describes (``size``: their (width,
    height)): confined names (:func:`image_path`), supported cameras of that size with a
    positive finite focal length and the principal point inside the image, unit quaternions,
    finite translations and points. ``UserError`` naming the file and the record."""
    cams, ims = model_file(folder, "cameras"), model_file(folder, "images")
    used = set()
    for im in rec.images.values():
        if not im.has_pose:
            continue
        image_path(im.name, image_dir, ims)
        pose = im.cam_from_world()
        q, t = np.asarray(pose.rotation.quat, np.float64), np.asarray(pose.translation)
        if not (np.isfinite(q).all() and abs(np.linalg.norm(q) - 1) < 1e-3):
            raise UserError(
                f"{ims}: image {im.name}: rotation quaternion {q.round(6).tolist()} is not of "
                "unit length"
            )
        if not np.isfinite(t).all():
            raise UserError(f"{ims}: image {im.name}: translation is not finite")
        used.add(im.camera_id)
    for cid in sorted(used):
        if cid not in rec.cameras:
            raise UserError(f"{ims}: an image uses camera {cid}, which {cams.name} lacks")
        cam = rec.cameras[cid]
        distortion_params(cam)  # a supported model
        params = np.asarray(cam.params, np.float64)
        fx, fy = cam.focal_length_x, cam.focal_length_y
        cx, cy = cam.principal_point_x, cam.principal_point_y
        if (cam.width, cam.height) != tuple(size):
            raise UserError(
                f"{cams}: camera {cid} is {cam.width}x{cam.height} but the images are "
                f"{size[0]}x{size[1]}"
            )
        if not np.isfinite(params).all() or not (
            0 < fx < 1e3 * max(size) and 0 < fy < 1e3 * max(size)
        ):
            raise UserError(
                f"{cams}: camera {cid}: focal length {fx:g} x {fy:g} px is not a focal "
                "length (positive, finite, under 1000 times the image size)"
            )
        if not (0 <= cx <= cam.width and 0 <= cy <= cam.height):
            raise UserError(
                f"{cams}: camera {cid}: principal point ({cx:g}, {cy:g}) lies outside the "
                f"{cam.width}x{cam.height} image"
            )
    xyz = np.array([p.xyz for p in rec.points3D.values()], np.float64)
    if len(xyz) and not np.isfinite(xyz).all():
        raise UserError(f"{model_file(folder, 'points3D')}: a 3D point is not finite")
