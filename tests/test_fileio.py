"""The one I/O module: atomic writes keep the old file on failure and honour the umask."""

import os
import stat

import numpy as np
import pytest

from autoint_cli import fileio


@pytest.fixture
def umask():
    """``umask(mask)`` sets the process umask for the test; the old one is restored after."""
    old = os.umask(0o022)
    yield os.umask
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_files_get_0666_minus_the_umask(tmp_path, umask):
    umask(0o022)
    fileio.write_text(tmp_path / "a.txt", "x")
    fileio.write_png(tmp_path / "a.png", np.zeros((4, 4, 3)))
    fileio.write_exr(tmp_path / "a.exr", np.zeros((4, 4), np.float32))
    fileio.write_video(tmp_path / "a.mp4", [np.zeros((5, 7, 3))] * 2, fps=2)
    assert {p.name: mode(p) for p in tmp_path.iterdir()} == dict.fromkeys(
        ["a.txt", "a.png", "a.exr", "a.mp4"], 0o644
    )
    umask(0o077)
    fileio.write_text(tmp_path / "private.txt", "x")
    assert mode(tmp_path / "private.txt") == 0o600


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "config.yaml"
    fileio.write_text(target, "old\n")

    def broken_fsync(fd):  # the data is written, the flush to disk fails
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="No space left"):
        fileio.write_text(target, "new and much longer content\n" * 100)
    monkeypatch.undo()
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["config.yaml"]

    with pytest.raises(KeyboardInterrupt), fileio.atomic_path(target) as tmp:
        tmp.write_text("half a fi")  # a writer interrupted midway
        raise KeyboardInterrupt
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["config.yaml"]


def test_png_round_trip_and_rounding(tmp_path):
    import imageio.v3 as iio

    img = np.linspace(0, 1, 2 * 3 * 3).reshape(2, 3, 3)
    fileio.write_png(tmp_path / "sub" / "x.png", img)  # creates the folder
    back = iio.imread(tmp_path / "sub" / "x.png")
    assert back.dtype == np.uint8
    np.testing.assert_array_equal(back, np.rint(img * 255).astype(np.uint8))


def test_a_video_ffmpeg_leaves_empty_is_an_error_and_no_file(tmp_path, monkeypatch):
    import imageio.v3 as iio

    monkeypatch.setattr(iio, "imwrite", lambda *args, **kwargs: None)  # ffmpeg gave up silently
    with pytest.raises(OSError, match="no video"):
        fileio.write_video(tmp_path / "video.mp4", [np.zeros((4, 4, 3))] * 2, 30)
    assert list(tmp_path.iterdir()) == []
