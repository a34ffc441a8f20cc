"""Hostile inputs against ``autoint process-data``, table-driven.

The rule for every case: exit 2, exactly one ``autoint: error:`` line naming the offending file
(or flag), no traceback, no OUT, and every file under the test's folder — INPUT, the model, the
files a crafted model points at, the parents of OUT — byte for byte as before. Crafted COLMAP
models come in both encodings: text as written by hand, binary converted from it by pycolmap.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autoint_cli.cli.main import main

from .test_process_data import colmap_model, needs_pycolmap, pycolmap, rendered, transforms_scene

__all__ = ["rendered"]  # a fixture, used by name

pytestmark = needs_pycolmap


def tree(folder: Path) -> dict[str, str]:
    """Every path under ``folder``: sha256 of files, the target of links, 'dir' for folders."""
    out = {}
    for p in sorted(folder.rglob("*")):
        key = str(p.relative_to(folder))
        if p.is_symlink():
            out[key] = "-> " + os.readlink(p)
        elif p.is_dir():
            out[key] = "dir"
        else:
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def refused(capsys, root: Path, argv: list, *words: str) -> str:
    """Run process-data, assert the rule above; returns the error line."""
    before = tree(root)
    code = main(["process-data", *map(str, argv)])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("autoint: error: ")]
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    for w in words:
        assert str(w) in lines[0], (w, lines[0])
    assert tree(root) == before
    return lines[0]


@pytest.fixture
def capture(rendered, tmp_path):
    """INPUT (a copy of the rendered images), a text model of them, a victim file beside."""
    root, written = rendered
    shutil.copytree(root / "images", tmp_path / "input")
    colmap_model(tmp_path / "bin", written)
    rec = pycolmap.Reconstruction(str(tmp_path / "bin"))
    (tmp_path / "txt").mkdir()
    rec.write_text(str(tmp_path / "txt"))
    for kind in ("frames", "rigs"):  # COLMAP 3's layout: the poses are in images.txt
        (tmp_path / "txt" / f"{kind}.txt").unlink()
    shutil.rmtree(tmp_path / "bin")
    (tmp_path / "victim.png").write_bytes(written.files[0].read_bytes())
    return tmp_path, written


def edit(model: Path, kind: str, change) -> None:
    """Rewrite ``model/kind.txt`` with ``change(lines) -> lines`` (comments kept apart)."""
    path = model / f"{kind}.txt"
    lines = path.read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    path.write_text("\n".join(head + change([ln for ln in lines if not ln.startswith("#")])))


def rename_first(name: str):
    def change(lines):
        # images.txt: a pose line (… NAME) then its points line
        fields = lines[0].split()
        lines[0] = " ".join(fields[:9] + [name])
        return lines

    return change


def camera(**values):
    def change(lines):
        f = lines[0].split()  # ID MODEL W H fx fy cx cy
        keys = ["id", "model", "w", "h", "fx", "fy", "cx", "cy"]
        row = dict(zip(keys, f, strict=True)) | {k: str(v) for k, v in values.items()}
        lines[0] = " ".join(row[k] for k in keys)
        return lines

    return change


def zero_quaternion(lines):
    f = lines[0].split()
    lines[0] = " ".join(f[:1] + ["0", "0", "0", "0"] + f[5:])
    return lines


def as_binary(model: Path) -> Path:
    """The text model converted to .bin by pycolmap (in a sibling folder)."""
    out = model.with_name(model.name + "_bin")
    out.mkdir()
    pycolmap.Reconstruction(str(model)).write_binary(str(out))
    return out


def nan_focal_binary(model: Path) -> None:
    """fx of the first camera of ``model/cameras.bin`` set to NaN in place (pycolmap writes no
    such file): after the count (8 bytes), id and model (4 + 4), width and height (8 + 8)."""
    path = model / "cameras.bin"
    data = bytearray(path.read_bytes())
    data[32:40] = struct.pack("<d", float("nan"))
    path.write_bytes(bytes(data))


# (id, file edited, change, words the error must contain — {root} is the test's folder)
MODEL_CASES = [
    ("dotdot", "images", rename_first("../victim.png"), ["images", "'../victim.png'"]),
    ("absolute", "images", rename_first("{root}/victim.png"), ["images", "victim.png"]),
    ("subfolder", "images", rename_first("sub/r_0.png"), ["images", "'sub/r_0.png'"]),
    ("focal0", "cameras", camera(fx=0, fy=0), ["cameras", "focal length 0"]),
    ("focal_nan", "cameras", camera(fx="nan"), ["cameras"]),
    ("camera32", "cameras", camera(w=32, h=32), ["cameras", "32x32", "64x48"]),
    ("camera_huge", "cameras", camera(w=100000, h=100000), ["cameras", "100000x100000"]),
    ("centre_out", "cameras", camera(cx=5000), ["cameras", "principal point"]),
    ("zero_quat", "images", zero_quaternion, ["images", "quaternion", "unit length"]),
]


@pytest.mark.parametrize("binary", [False, True], ids=["txt", "bin"])
@pytest.mark.parametrize(("case", "kind", "change", "words"), MODEL_CASES, ids=lambda c: c)
def test_crafted_model_is_refused(capture, capsys, case, kind, change, words, binary):
    root, _ = capture
    if case == "absolute":
        change = rename_first(f"{root}/victim.png")
    if case == "focal_nan" and binary:
        model = as_binary(root / "txt")
        nan_focal_binary(model)
    else:
        edit(root / "txt", kind, change)
        model = as_binary(root / "txt") if binary else root / "txt"
    ext = ".bin" if binary else ".txt"
    words = [w + ext if w in ("images", "cameras") else w for w in words]
    out = root / "a" / "b" / "out"  # its parents must go again too
    refused(capsys, root, [root / "input", out, "--colmap-model", model], *words)
    assert not (root / "a").exists()


def test_symlinked_image_leading_out_is_refused(capture, capsys):
    root, written = capture
    name = written.files[0].name
    (root / "input" / name).unlink()
    os.symlink(root / "victim.png", root / "input" / name)  # same name as in the model
    refused(capsys, root, [root / "input", root / "out", "--colmap-model", root / "txt"], name)
    # and without a model (structure from motion would read it): the same check first
    refused(capsys, root, [root / "input", root / "out"], name, "outside")


@pytest.mark.parametrize("cut", [8, 40])
def test_truncated_binary_file_is_refused(capture, capsys, cut):
    root, _ = capture
    model = as_binary(root / "txt")
    for kind in ("cameras", "images"):
        path = model / f"{kind}.bin"
        data = path.read_bytes()
        path.write_bytes(data[:-cut])
        refused(capsys, root, [root / "input", root / "out", "--colmap-model", model], path)
        path.write_bytes(data)


@pytest.mark.parametrize(
    ("out", "words"),
    [
        ("file.txt/out", ["file.txt", "not a folder"]),
        ("dangling", ["dangling", "a link to nothing"]),
        ("dangling/out", ["dangling", "a link to nothing"]),
    ],
)
def test_out_that_cannot_be_created(capture, capsys, out, words):
    root, _ = capture
    (root / "file.txt").write_text("mine")
    os.symlink(root / "nowhere", root / "dangling")
    for model in (["--colmap-model", root / "txt"], []):  # no structure from motion first
        refused(capsys, root, [root / "input", root / out, *model], *words)


@pytest.mark.parametrize("threads", ["-5", "0", str(10**12)])
def test_threads_out_of_range(capture, capsys, threads):
    root, _ = capture
    refused(capsys, root, [root / "input", root / "x" / "out", "--threads", threads], "--threads")


def test_full_disk_names_out_not_an_input_image(capture):
    """``ulimit -f`` below one image: the write fails (EFBIG) as a full disk would."""
    root, written = capture
    limit = min(p.stat().st_size for p in (root / "input").iterdir()) // 2

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    before = tree(root)
    args = ["process-data", "input", "out", "--colmap-model", "txt"]
    done = subprocess.run(
        [sys.executable, "-m", "autoint_cli", *args],
        cwd=root,
        capture_output=True,
        text=True,
        preexec_fn=small_files,
        timeout=300,
    )
    lines = [ln for ln in done.stderr.splitlines() if ln.startswith("autoint: error: ")]
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith("autoint: error: out: cannot write the scene"), lines
    assert "input" not in lines[0] and "Traceback" not in done.stderr
    assert tree(root) == before


# ---------------------------------------------------------------- transforms.json, not rigid


@pytest.mark.parametrize(
    ("matrix", "words"),
    [
        (np.diag([0.0, 0, 0, 1]), ["frame 2", "not a rotation"]),
        (np.diag([1.0, 1, 1, 5]), ["frame 2", "bottom row"]),
        (np.diag([2.0, 2, 2, 1]), ["frame 2", "not a rotation"]),
        (np.diag([1.0, 1, -1, 1]), ["frame 2", "not a rotation"]),  # a mirror
        (np.array([[1, 1e-3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), ["frame 2"]),
    ],
    ids=["singular", "bottom5", "scaled", "mirror", "shear"],
)
def test_transforms_pose_not_rigid(rendered, tmp_path, capsys, matrix, words):
    import json

    _, written = rendered
    js = transforms_scene(tmp_path / "t", written)
    js["frames"][2]["transform_matrix"] = matrix.tolist()
    (tmp_path / "t" / "transforms.json").write_text(json.dumps(js))
    before = tree(tmp_path)
    assert main(["scene-info", str(tmp_path / "t")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "transforms.json" in lines[0], lines
    for w in words:
        assert w in lines[0], lines[0]
    assert tree(tmp_path) == before
