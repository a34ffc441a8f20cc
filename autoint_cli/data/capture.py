"""Your own capture → a scene folder: input images or video frames, COLMAP (see
:mod:`autoint_cli.data.colmap`), then an LLFF folder and/or a ``transforms.json``.

Output layout (``OUT``)::

    images/            the registered images (undistorted where the camera model has distortion)
    images_<f>/        each ``downscales`` factor, area-downscaled; all images are cropped
                       (centred) to a multiple of every factor (of 8 without any), so the
                       filter is exact
    poses_bounds.npy   LLFF rows: [down, right, back, centre, (H, W, focal)] + (near, far)
    transforms.json    OpenGL camera-to-world, pinhole intrinsics, near/far, in a normalised
                       frame: sparse points' median at the origin, up = +z, 99% of points
                       within radius 1
    colmap/sparse/     the COLMAP model the poses come from (re-usable with --colmap-model)

Everything is written into a hidden folder beside ``OUT`` and renamed at the end, so a failed or
interrupted run leaves no ``OUT``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import importlib
import math
import os
import secrets
import shlex
import shutil
import signal
import threading
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import UserError
from ..fileio import to_uint8, write_json, write_npy
from . import colmap, sfm
from . import images as imgs
from .colmap import Capture, Note, ReportPhase, _quiet
from .scene import Intrinsics

VIDEO_EXTENSIONS = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm")
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])  # flips the camera's y and z axes


def check_images(files: Sequence[Path], source: Path, progress: ReportPhase = _quiet) -> tuple:
    """Decode every file once (a truncated JPEG fails here, not inside COLMAP); returns the
    shared (width, height). ``UserError`` for fewer than 3 images, an unreadable file, mixed
    sizes or (``source`` a folder) a link leading out of ``source``."""
    from PIL import Image

    if len(files) < 3:
        raise UserError(f"{source}: {len(files)} image(s); structure from motion needs at least 3")
    size = None
    root = source.resolve() if source.is_dir() else None
    for i, path in enumerate(files):
        progress("checking images", i, len(files))
        if root is not None and not path.resolve().is_relative_to(root):
            raise UserError(f"{path}: a link leading outside {source} (images must be in it)")
        try:
            with Image.open(path) as im:
                im.load()
                this = im.size
        except Exception as e:  # PIL raises OSError, SyntaxError, ValueError ... on bad files
            raise UserError(f"{path}: cannot read image ({colmap._first_line(e)})") from None
        if size is None:
            size, first = this, path
        elif this != size:
            raise UserError(
                f"{path}: image size {this[0]}x{this[1]} differs from {size[0]}x{size[1]} of "
                f"{first.name} (all images must come from one camera setting)"
            )
    progress("checking images", len(files), len(files))
    return size


def sharpness(img: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image [H, W, 3] uint8: low = blurry."""
    from scipy.ndimage import laplace

    return float(laplace(img[..., :3].astype(np.float32).mean(-1)).var())


def video_frames(
    video: Path, out: Path, n: int, sharpest: bool = False, progress: ReportPhase = _quiet
) -> list[Path]:
    """Write ``n`` evenly spaced frames of ``video`` as PNGs in ``out``: frame k is the centre
    of the k-th of ``n`` equal windows, or with ``sharpest`` the window's frame with the largest
    variance of the Laplacian (dropping motion-blurred frames)."""
    import imageio.v2 as iio2
    import imageio.v3 as iio

    try:
        total = iio2.get_reader(video, "ffmpeg").count_frames()
    except Exception as e:
        raise UserError(f"{video}: cannot decode video ({colmap._first_line(e)})") from None
    if total < 3:
        raise UserError(f"{video}: {total} decodable frame(s); at least 3 needed")
    n = min(n, total)
    edges = np.linspace(0, total, n + 1)
    window = np.minimum(np.searchsorted(edges, np.arange(total), side="right") - 1, n - 1)
    centre = {int(w): int(round(0.5 * (edges[w] + edges[w + 1] - 1))) for w in range(n)}
    best: dict[int, tuple[float, np.ndarray]] = {}
    out.mkdir(parents=True, exist_ok=True)
    files = []
    try:
        for i, frame in enumerate(iio.imiter(video, plugin="FFMPEG")):
            if i >= total:
                break
            w = int(window[i])
            score = sharpness(frame) if sharpest else (1.0 if i == centre[w] else -1.0)
            if w not in best or score > best[w][0]:
                best[w] = (score, frame)
            last_of_window = i + 1 == total or window[i + 1] != w
            if last_of_window:
                path = out / f"frame_{w:05d}.png"
                iio.imwrite(path, best.pop(w)[1][..., :3])
                files.append(path)
                progress("frames", len(files), n)
    except UserError:
        raise
    except Exception as e:
        raise UserError(f"{video}: cannot decode video ({colmap._first_line(e)})") from None
    if len(files) < 3:
        raise UserError(f"{video}: only {len(files)} frame(s) decoded; at least 3 needed")
    return files


def crop_box(cap: Capture, multiple: int) -> tuple[int, int, int, int]:
    """(left, top, width, height) of the centred crop whose size is a multiple of ``multiple``
    (undistortion leaves sizes like 498×373, which no downscale factor divides)."""
    k = cap.intrinsics[0]
    w, h = k.width // multiple * multiple, k.height // multiple * multiple
    if w == 0 or h == 0:
        raise UserError(f"images of {k.width}x{k.height} are smaller than the downscale {multiple}")
    return (k.width - w) // 2, (k.height - h) // 2, w, h


def _save(path: Path, img: np.ndarray) -> None:
    import imageio.v3 as iio

    extra = {"quality": 95} if path.suffix.lower() in (".jpg", ".jpeg") else {}
    iio.imwrite(path, to_uint8(img), **extra)


def write_images(
    cap: Capture, out: Path, downscales: Sequence[int], progress: ReportPhase = _quiet
) -> Capture:
    """``images/`` and ``images_<f>/`` (area-downscaled, same file names), all cropped to a
    multiple of every factor (of 8 when there is none: the LLFF loader's default). Returns
    the capture with the cropped intrinsics (the crop is centred: the principal point moves
    by whole pixels, the focal length stays) and the crop box (left, top, width, height)."""
    multiple = math.lcm(*downscales) if downscales else 8
    sizes = {(k.width, k.height) for k in cap.intrinsics}
    if len(sizes) > 1:
        raise UserError(f"registered images have {len(sizes)} different sizes after undistortion")
    left, top, w, h = crop_box(cap, multiple)
    keep = (w, h) == (cap.intrinsics[0].width, cap.intrinsics[0].height)
    (out / "images").mkdir(parents=True)
    for f in downscales:
        (out / f"images_{f}").mkdir()
    for i, name in enumerate(cap.names):
        progress("writing images", i, len(cap.names))
        src = cap.image_dir / name
        if keep:
            shutil.copyfile(src, out / "images" / name)
        if keep and not downscales:
            continue
        img = imgs.read_image(src)[top : top + h, left : left + w, :3]
        if not keep:
            _save(out / "images" / name, img)
        for f in downscales:
            _save(out / f"images_{f}" / name, imgs.downscale(np.ascontiguousarray(img), f))
    progress("writing images", len(cap.names), len(cap.names))
    intr = [Intrinsics(k.focal_x, k.focal_y, k.cx - left, k.cy - top, h, w) for k in cap.intrinsics]
    return dataclasses.replace(cap, intrinsics=intr, image_dir=out / "images"), (left, top, w, h)


def llff_rows(cap: Capture, note: Note = _quiet) -> np.ndarray:
    """``poses_bounds.npy`` rows [n, 17] as LLFF's ``imgs2poses`` writes them (COLMAP's world
    frame; the loader rescales and recentres)."""
    k0 = cap.intrinsics[0]
    if any((k.width, k.height) != (k0.width, k0.height) for k in cap.intrinsics):
        raise UserError("the LLFF format needs one image size (use --format transforms)")
    focal = [0.5 * (k.focal_x + k.focal_y) for k in cap.intrinsics]
    if max(focal) > 1.001 * min(focal) or abs(k0.focal_x - k0.focal_y) > 0.005 * k0.focal_x:
        raise UserError(
            "the LLFF format needs one focal length, equal in x and y (use --format transforms)"
        )
    if abs(k0.cx - 0.5 * k0.width) > 0.01 * k0.width or abs(k0.cy - 0.5 * k0.height) > 0.01 * (
        k0.height
    ):
        note("the principal point is off-centre by over 1%; LLFF assumes the image centre")
    r = cap.c2w[:, :3, :3]  # OpenCV columns: right, down, forward
    cols = np.stack([r[:, :, 1], r[:, :, 0], -r[:, :, 2], cap.c2w[:, :3, 3]], -1)
    hwf = np.array([k0.height, k0.width, float(np.mean(focal))])
    m = np.concatenate([cols, np.broadcast_to(hwf[:, None], (len(r), 3, 1))], -1)
    return np.concatenate([m.reshape(len(r), 15), cap.bounds], -1)


def normalising_transform(cap: Capture) -> tuple[np.ndarray, float]:
    """World → normalised frame: (4×4 similarity, its scale). Origin at the median sparse point,
    +z along the cameras' mean up, 99% of the points within radius 1."""
    pts = cap.points if len(cap.points) else cap.c2w[:, :3, 3]
    centre = np.median(pts, 0)
    up = -cap.c2w[:, :3, 1].mean(0)  # OpenCV y is down
    up /= np.linalg.norm(up)
    fwd = cap.c2w[:, :3, 2].mean(0)
    fwd -= fwd @ up * up
    if np.linalg.norm(fwd) < 1e-6:  # cameras all around: any horizontal axis will do
        fwd = np.cross(up, [1.0, 0, 0] if abs(up[0]) < 0.9 else [0, 1.0, 0])
    y = fwd / np.linalg.norm(fwd)
    rot = np.stack([np.cross(y, up), y, up])  # rows: new x, y, z in old coordinates
    radius = np.percentile(np.linalg.norm(pts - centre, axis=1), 99) if len(pts) > 1 else 1.0
    scale = 1.0 / max(float(radius), 1e-9)
    m = np.eye(4)
    m[:3, :3] = scale * rot
    m[:3, 3] = -scale * rot @ centre
    return m, scale


def transforms_json(cap: Capture) -> dict:
    """The nerfstudio / instant-ngp layout: global pinhole intrinsics when shared (per frame
    otherwise), ``transform_matrix`` OpenGL camera-to-world, ``near``/``far`` in its units."""
    m, scale = normalising_transform(cap)
    c2w = m @ cap.c2w
    c2w[:, :3, :3] /= scale  # keep rotations orthonormal: only the centres are scaled
    c2w = c2w @ OPENCV_TO_OPENGL
    ks = [(k.focal_x, k.focal_y, k.cx, k.cy, k.width, k.height) for k in cap.intrinsics]
    keys = ("fl_x", "fl_y", "cx", "cy", "w", "h")
    shared = len(set(ks)) == 1
    frames = []
    for name, pose, k in zip(cap.names, c2w, ks, strict=True):
        frame = {"file_path": f"images/{name}", "transform_matrix": pose.tolist()}
        if not shared:
            frame |= dict(zip(keys, k))
        frames.append(frame)
    js = {"camera_model": "PINHOLE"}
    if shared:
        js |= dict(zip(keys, ks[0]))
    extent = np.abs((cap.points - np.median(cap.points, 0)) * scale) if len(cap.points) else [1]
    js |= {
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        # instant-ngp's box side (a power of two) holding 99.9% of the sparse points
        "aabb_scale": int(2 ** math.ceil(math.log2(max(1.0, np.percentile(extent, 99.9))))),
        "near": float(0.9 * cap.bounds[:, 0].min() * scale),
        "far": float(cap.bounds[:, 1].max() * scale),
        "frames": frames,
        "generator": f"autoint {__version__} process-data",
    }
    return js


def process_report(
    source: Path,
    out: Path,
    cap: Capture,
    left_out: list[str],
    box: tuple[int, int, int, int],
    cameras: dict,
    formats: Sequence[str],
) -> dict:
    """``process_data.json``: what was registered and left out, the crop (left, top, width,
    height), the cameras at each stage, and the command that trains the scene."""
    return {
        "generator": f"autoint {__version__} process-data",
        "input": str(source),
        "registered": cap.names,
        "left_out": left_out,
        "crop": dict(zip(("left", "top", "width", "height"), box, strict=True)),
        "cameras": cameras,
        "train": train_command(out, cap, formats),
    }


def _check_out(out: Path) -> list[Path]:
    """Refuse an ``out`` that cannot become the scene folder, before any work: not a folder,
    not empty, a dangling link, under a file or a dangling link, under a folder we cannot
    write. Returns the missing parents of ``out`` (deepest first), created later and removed
    again when the command fails."""
    if out.is_symlink() and not out.exists():
        raise UserError(f"{out}: a link to nothing ({os.readlink(out)}); choose a new folder")
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        raise UserError(f"{out}: folder is not empty (choose a new output folder)")
    missing, parent = [], out.absolute().parent
    while not parent.exists():
        if parent.is_symlink():
            raise UserError(f"{parent}: a link to nothing ({os.readlink(parent)}), above {out}")
        missing.append(parent)
        parent = parent.parent
    if not parent.is_dir():
        raise UserError(f"{parent}: a file, not a folder; {out} cannot be created under it")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UserError(f"{parent}: folder is not writable; {out} cannot be created there")
    return missing


#: write failures that are the disk's state (full, over a quota or ``ulimit -f``)
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
#: ``--threads`` bound: COLMAP makes one thread per count, so 10**12 would not start
MAX_THREADS = 1024


def _given_model(folder: Path, image_dir: Path, size: tuple[int, int]):
    """The ``--colmap-model`` reconstruction, checked against the images (names confined to
    ``image_dir``, cameras of their ``size``)."""
    rec = colmap.read_model(folder)
    colmap.check_model(rec, Path(folder), image_dir, size)
    return rec


class Stopped(KeyboardInterrupt):
    """A SIGTERM (``timeout``, Slurm, ``kill``) during :func:`process`: raised in the main
    thread like Ctrl-C's ``KeyboardInterrupt``, so the partial folder is removed on the way
    out. ``signum`` gives the exit status, 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _stops_on_sigterm(fn):
    """Run ``fn`` with SIGTERM raising :class:`Stopped` (the main thread only: signals are
    delivered there); the previous handler comes back after it."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if threading.current_thread() is not threading.main_thread():
            return fn(*args, **kwargs)
        # pycolmap's import installs glog's signal handlers (a C++ stack dump on SIGTERM):
        # import it before ours replaces them. PIL first: pycolmap's bundled zlib, loaded
        # first, would serve PIL's PNG encoder and crash it.
        for name in ("PIL.Image", "pycolmap"):  # in this order
            with contextlib.suppress(ImportError):
                importlib.import_module(name)

        def stop(signum, _frame):
            signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second copy must not cut cleanup
            raise Stopped(signum)

        previous = signal.signal(signal.SIGTERM, stop)
        try:
            return fn(*args, **kwargs)
        finally:
            if signal.getsignal(signal.SIGTERM) is stop:
                signal.signal(signal.SIGTERM, previous)

    return wrapper


def suggested_factor(width: int, height: int, target: int = 168) -> int:
    """The downscale for ``autoint train llff/cpu`` (sized for 168×126: fern at 1/24): the
    factor dividing both sides that brings the width nearest ``target``; 1 for small photos.

    Example: ``suggested_factor(4032, 3024) == 24``; ``suggested_factor(496, 368) == 4``."""
    divisors = [f for f in range(1, math.gcd(width, height) + 1) if width % f == height % f == 0]
    return min(divisors, key=lambda f: (abs(math.log(width / f / target)), f))


def train_command(out: Path, cap: Capture, formats: Sequence[str]) -> str:
    """The command that trains the written scene on a CPU in minutes: the CPU preset at the
    factor of :func:`suggested_factor`."""
    k = cap.intrinsics[0]
    factor = suggested_factor(k.width, k.height)
    cmd = f"autoint train llff/cpu --data {shlex.quote(str(out))} --set data.factor={factor}"
    return cmd if "llff" in formats else cmd + " --set data.format=transforms"


@_stops_on_sigterm
def process(
    source: Path,
    out: Path,
    formats: Sequence[str] = ("llff", "transforms"),
    camera_model: str = "SIMPLE_RADIAL",
    matcher: str = "auto",
    downscales: Sequence[int] = (),
    frames: int = 100,
    sharpest: bool = False,
    colmap_model: Path | None = None,
    threads: int = -1,
    settings: sfm.Settings | None = None,
    retry: bool = True,
    verbose: bool = False,
    progress: ReportPhase = _quiet,
    note: Note = _quiet,
) -> Capture:
    """The whole of ``autoint process-data``: ``source`` (a folder of images or a video) →
    scene folder ``out``. Returns the capture written (names, OpenCV poses, intrinsics).
    ``settings`` is the first structure-from-motion attempt, relaxed by
    :func:`autoint_cli.data.sfm.schedule` with ``retry``; ``verbose`` lets COLMAP's log
    through. A SIGTERM raises :class:`Stopped` (a ``KeyboardInterrupt``, like Ctrl-C) once the
    partial folder is gone."""
    source, out = Path(source), Path(out)
    if threads != -1 and not 1 <= threads <= MAX_THREADS:
        raise UserError(f"--threads {threads}: must be -1 (all cores) or 1 to {MAX_THREADS}")
    missing = _check_out(out)
    if not source.exists():
        raise UserError(f"{source}: not found (a folder of images or a video file)")
    is_video = source.is_file()
    if is_video and source.suffix.lower() not in VIDEO_EXTENSIONS:
        raise UserError(
            f"{source}: not a video ({', '.join(VIDEO_EXTENSIONS)}) nor a folder of images"
        )
    if colmap_model is None:
        colmap.require_pycolmap()  # before decoding a long video
    colmap.show_colmap_log(verbose)
    rec = None
    if not is_video:  # every check that needs no work folder comes before one exists
        files = imgs.list_images(source)
        size = check_images(files, source, progress)
        if colmap_model is not None:
            rec = _given_model(colmap_model, source, size)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{secrets.token_hex(4)}"
    try:
        tmp.mkdir()
        work = tmp / "work"
        work.mkdir()
        if is_video:
            files = video_frames(source, work / "frames", frames, sharpest, progress)
            size = check_images(files, source, progress)
            if colmap_model is not None:
                rec = _given_model(colmap_model, files[0].parent, size)
        image_dir, names = files[0].parent, [p.name for p in files]
        used = None  # the structure-from-motion settings that built the model
        if rec is None:
            if matcher == "auto":
                matcher = "sequential" if is_video else "exhaustive"
            rec, used = sfm.run_sfm_child(
                image_dir,
                work,
                names,
                camera_model,
                matcher,
                threads,
                0,
                settings,
                retry,
                size,
                verbose,
                progress,
                note,
            )
        registered = {im.name for im in rec.images.values() if im.has_pose}
        left_out = [n for n in names if n not in registered]
        if len(registered) < 3:
            raise UserError(
                f"{source}: COLMAP registered {len(registered)} of {len(names)} images; at "
                "least 3 needed (more overlap between views, more texture, less blur)"
            )
        if left_out:
            note(
                f"registered {len(registered)} of {len(names)} images; left out: "
                + ", ".join(left_out)
            )
        sfm_cameras = [colmap.camera_dict(c) for c in rec.cameras.values()]
        if any(colmap.has_distortion(c) for c in rec.cameras.values()):
            rec, image_dir = colmap.undistort(rec, image_dir, work, progress)
        cap = colmap.to_capture(rec, image_dir, source, note)
        undistorted = [colmap.camera_dict(c) for c in rec.cameras.values()]
        cap, box = write_images(cap, tmp, downscales, progress)
        rows = llff_rows(cap, note) if "llff" in formats else None
        progress("writing poses", 0, 1)
        if rows is not None:
            write_npy(tmp / "poses_bounds.npy", rows)
        if "transforms" in formats:
            write_json(tmp / "transforms.json", transforms_json(cap))
        # the saved model describes the written (cropped) images: re-usable as it is
        colmap.crop_model(rec, box)
        (tmp / "colmap" / "sparse").mkdir(parents=True)
        rec.write(str(tmp / "colmap" / "sparse"))
        sfm_settings = None
        if used is not None:
            sfm_settings = {"camera_model": camera_model, "matcher": matcher}
            sfm_settings |= dataclasses.asdict(used)
        cameras = {
            "structure_from_motion": sfm_cameras,
            "undistorted": undistorted,
            "written": [colmap.camera_dict(c) for c in rec.cameras.values()],
        }
        report = process_report(source, out, cap, left_out, box, cameras, formats)
        report["settings"] = {
            "model": str(colmap_model) if colmap_model is not None else None,
            "downscales": list(downscales),
            "structure_from_motion": sfm_settings,
        }
        write_json(tmp / "process_data.json", report)
        progress("writing poses", 1, 1)
        shutil.rmtree(work)
        if out.is_dir():
            out.rmdir()  # checked empty above
        os.replace(tmp, out)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        for folder in missing:  # the parents this command created, deepest first
            with contextlib.suppress(OSError):
                folder.rmdir()
        if isinstance(e, OSError) and e.errno in DISK_FULL:
            raise UserError(
                f"{out}: cannot write the scene ({e.strerror}); nothing written"
            ) from None
        raise
    return dataclasses.replace(cap, image_dir=out / "images")
