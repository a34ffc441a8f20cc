"""Every file autoint writes goes through here: atomically, and with the usual permissions.

A write goes to a temporary name in the target folder, is flushed and fsync'ed, then renamed
over the target (``os.replace``), so a reader — or a run resumed after a crash or kill -9 — sees
the old file or the new one, never half of one. Temporary files are created with mode 0o666
and the kernel applies the umask, so results come out ``-rw-r--r--`` under the usual 022
(``tempfile.mkstemp`` would make them 0600).

Example::

    >>> import tempfile, pathlib
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> write_text(folder / "a.txt", "hello")
    >>> (folder / "a.txt").read_text()
    'hello'
    >>> write_json(folder / "b.json", {"x": 1.5})
    >>> sorted(p.name for p in folder.iterdir())  # no temporary left behind
    ['a.txt', 'b.json']
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .errors import UserError

TEMP_PREFIX = ".tmp-"  # temporaries of atomic writes; a kill -9 mid-write can leave one


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_atomic(path: str | os.PathLike, data: bytes | str) -> None:
    """Write ``data`` (str: UTF-8) to ``path`` atomically; creates the folder if needed."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically."""
    write_atomic(path, text)


MAX_USER_TEXT = 64 << 20  # bytes: a config, camera path or JSON file is far smaller


def read_user_text(path: str | os.PathLike, what: str = "file") -> str:
    """The UTF-8 text of the file at ``path``; a missing file, a folder, other bytes than UTF-8,
    more than `MAX_USER_TEXT` bytes and read errors each raise a one-line `UserError` naming
    ``path`` and ``what`` it should be (e.g. ``"config file"``)."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_USER_TEXT + 1)  # /dev/zero or a huge file: not read whole
        if len(data) > MAX_USER_TEXT:
            raise UserError(f"{path}: larger than {MAX_USER_TEXT >> 20} MiB, not a {what}")
        return data.decode("utf-8")
    except FileNotFoundError:
        raise UserError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a folder, not a {what}") from None
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not UTF-8 text (byte {e.start}); save it as UTF-8") from None
    except OSError as e:
        raise UserError(f"{path}: cannot read {what} ({e.strerror})") from None


def read_json(path: str | os.PathLike) -> dict:
    """Parse a JSON file holding an object, turning every failure into a one-line
    ``UserError``."""
    path = Path(path)
    try:
        data = json.loads(read_user_text(path, "JSON file"))
    except json.JSONDecodeError as e:
        raise UserError(
            f"{path}: not valid JSON (line {e.lineno}, column {e.colno}: {e.msg})"
        ) from None
    except RecursionError:
        raise UserError(f"{path}: not valid JSON (nested too deeply)") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object at the top level")
    return data


def write_json(path: str | os.PathLike, obj, **dumps) -> None:
    """``json.dumps(obj, indent=2, **dumps)`` written atomically, with a final newline."""
    write_atomic(path, json.dumps(obj, **{"indent": 2, **dumps}) + "\n")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` (same extension) for writers that want a file name
    (OpenImageIO, ffmpeg); on a clean exit it is fsync'ed and renamed over ``path``, on an
    exception removed, leaving any old ``path`` untouched.

    The temporary exists (empty, mode 0o666 minus the umask) when the block starts, so a writer
    that truncates it keeps that mode."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{TEMP_PREFIX}{secrets.token_hex(4)}-{path.name}")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as e:  # name the file the caller asked for, not the temporary
        tmp.unlink(missing_ok=True)
        raise OSError(e.errno, e.strerror, str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)


def write_npy(path: str | os.PathLike, array: np.ndarray) -> None:
    """``array`` as a plain .npy file (no pickles: read it with ``allow_pickle=False``)."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(array), allow_pickle=False)
    write_atomic(path, buf.getvalue())


def _fsync_folder(folder: Path) -> None:
    """Make the rename itself durable (POSIX); some file systems refuse, which is harmless."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- images, video


def to_uint8(img: np.ndarray) -> np.ndarray:
    """float [0, 1] → uint8 with rounding (what the PNG writers store).

    >>> to_uint8(np.array([0.0, 0.5, 1.2]))
    array([  0, 128, 255], dtype=uint8)
    """
    return np.clip(np.rint(np.asarray(img) * 255.0), 0, 255).astype(np.uint8)


def write_png(path: str | os.PathLike, img: np.ndarray) -> None:
    """float [H, W, C] in [0, 1] (or uint8), C ∈ {1, 3, 4} → 8-bit PNG (imageio)."""
    import imageio.v3 as iio

    buf = io.BytesIO()
    iio.imwrite(buf, img if img.dtype == np.uint8 else to_uint8(img), extension=".png")
    write_atomic(path, buf.getvalue())


def openimageio(purpose: str):
    """The ``OpenImageIO`` module; a one-line `UserError` naming ``purpose`` when absent."""
    try:
        import OpenImageIO
    except ImportError:
        raise UserError(
            f"{purpose} needs OpenImageIO, which is not installed (pip install OpenImageIO)"
        ) from None
    return OpenImageIO


def has_openimageio() -> bool:
    """Whether ``OpenImageIO`` can be imported (without importing it)."""
    import importlib.util

    try:
        return importlib.util.find_spec("OpenImageIO") is not None
    except ValueError:  # sys.modules["OpenImageIO"] is None (blocked)
        return False


def write_exr(path: str | os.PathLike, depth: np.ndarray) -> None:
    """float depth [H, W] → single-channel float32 OpenEXR ('Z'); needs OpenImageIO."""
    oiio = openimageio(f"{path}: writing EXR")

    with atomic_path(path) as tmp:
        spec = oiio.ImageSpec(depth.shape[1], depth.shape[0], 1, "float")
        spec.channelnames = ("Z",)
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec):
            raise OSError(f"{path}: cannot write EXR ({oiio.geterror()})")
        out.write_image(np.ascontiguousarray(depth, dtype=np.float32))
        out.close()


def write_video(path: str | os.PathLike, frames: list[np.ndarray], fps: int) -> None:
    """float frames [H, W, 3] in [0, 1] → H.264 MP4 through imageio-ffmpeg (its bundled
    ffmpeg). Odd sizes are padded by one edge pixel (yuv420p needs even sizes)."""
    import imageio.v3 as iio

    data = np.stack([to_uint8(f) for f in frames])
    h, w = data.shape[1:3]
    if h % 2 or w % 2:
        data = np.pad(data, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, data, extension=".mp4", fps=fps, codec="libx264", macro_block_size=1)
        if tmp.stat().st_size == 0:  # ffmpeg can give up (e.g. on a frame rate) without raising
            raise OSError(errno.EIO, f"ffmpeg wrote no video at {fps} frames/s")


def save_figure(fig, path: str | os.PathLike, **savefig) -> None:
    """Render a matplotlib figure to PNG and write it atomically; closes the figure.
    ``savefig``: options of ``Figure.savefig`` (default ``dpi=110, bbox_inches="tight"``)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", **{"dpi": 110, "bbox_inches": "tight", **savefig})
    plt.close(fig)
    write_atomic(path, buf.getvalue())
