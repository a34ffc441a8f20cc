"""`autoint download` against hostile or broken replies: crafted archives, web pages, bad
resumes, planted symlinks, bad flags and manifests, on the loopback server of test_download.

Every refusal asserts: exit 2, exactly one ``autoint: error:`` line naming the problem, no
traceback, nothing written outside the data root, and the data root unchanged byte for byte
(files, folders and symlinks alike)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import stat
import zipfile
from pathlib import Path

import pytest

from autoint_cli import download as dl
from autoint_cli.cli.main import main

from .test_download import FILES, Server, build_zip

LEGO = {k: v for k, v in FILES.items() if k.startswith("nerf_synthetic/lego/")}


def crafted(members: list[tuple[str, bytes, int | None]]) -> bytes:
    """A zip of the real lego files plus ``members`` (name, data, unix mode or None)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in LEGO.items():  # fixed member times: the same bytes on every call
            zf.writestr(zipfile.ZipInfo(name), data)
        for name, data, mode in members:
            info = zipfile.ZipInfo(name)
            if mode is not None:
                info.create_system, info.external_attr = 3, mode << 16
            zf.writestr(info, data)
    return buf.getvalue()


def snapshot(folder: Path) -> dict[str, tuple]:
    """Everything under ``folder``, symlinks not followed: file → sha256, link → target."""
    out = {}
    for dirpath, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(dirpath) / name
            key = str(p.relative_to(folder))
            if p.is_symlink():
                out[key] = ("link", os.readlink(p))
            elif p.is_dir():
                out[key] = ("dir",)
            else:
                out[key] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def one_error(err: str, *needles: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("autoint: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture
def server():
    with Server() as s:
        yield s


@pytest.fixture
def root(tmp_path):
    """A data root that already holds something (it must survive every refusal untouched)."""
    data = tmp_path / "data"
    (data / "nerf_synthetic" / "chair").mkdir(parents=True)
    (data / "nerf_synthetic" / "chair" / "note.txt").write_text("mine")
    return data


def fetch_lego(server, root, *extra: str) -> int:
    argv = ["download", "blender", "--scenes", "lego", "--data-root", str(root)]
    return main([*argv, "--base-url", server.url, *extra])


SYMLINK = stat.S_IFLNK | 0o777
HOSTILE = {  # id: (extra members, what the error line says)
    "absolute-after-prefix": ([("nerf_synthetic/lego//{out}/ESCAPED", b"x", None)], "unsafe"),
    "dotdot": ([("nerf_synthetic/lego/../../../{out}/ESCAPED", b"x", None)], "unsafe"),
    "absolute": ([("/{out}/ESCAPED", b"x", None)], "unsafe"),
    "symlink": ([("nerf_synthetic/lego/link", b"{out}", SYMLINK)], "a symlink"),
    "symlink-then-under-it": (
        [
            ("nerf_synthetic/lego/link", b"{out}", SYMLINK),
            ("nerf_synthetic/lego/link/ESCAPED", b"x", None),
        ],
        "a symlink",
    ),
    "file-and-folder": (
        [("nerf_synthetic/lego/a", b"1", None), ("nerf_synthetic/lego/a/b", b"2", None)],
        "both as a file and as a folder",
    ),
    "fifo": ([("nerf_synthetic/lego/pipe", b"", stat.S_IFIFO | 0o644)], "not a regular file"),
}


@pytest.mark.parametrize("case", HOSTILE, ids=list(HOSTILE))
def test_hostile_member_refused_before_anything_is_written(case, server, root, tmp_path, capsys):
    out = tmp_path / "outside"
    out.mkdir()
    members, says = HOSTILE[case]
    fill = lambda s: s.replace("/{out}", str(out)).replace("{out}", str(out))  # noqa: E731
    members = [(fill(n), fill(d.decode()).encode(), m) for n, d, m in members]
    server.files["/nerf_synthetic.zip"] = crafted(members)
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    line = one_error(capsys.readouterr().err, says, "not kept")
    assert server.url in line
    assert snapshot(root) == before  # no archive, no manifest entry, no scene, no temporaries
    assert list(out.iterdir()) == []


def test_duplicate_member_is_refused(server, root, capsys):
    with pytest.warns(UserWarning, match="Duplicate name"):
        data = crafted([("nerf_synthetic/lego/train/r_0.png", b"other", None)])
    server.files["/nerf_synthetic.zip"] = data
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, "twice")
    assert snapshot(root) == before


@pytest.mark.parametrize("content_type", [None, "text/html; charset=utf-8"])
def test_web_page_reply_records_nothing_and_the_real_archive_then_works(
    content_type, server, root, capsys
):
    page = b"<!DOCTYPE html><html><head><title>Google Drive - Quota exceeded</title></head></html>"
    server.files["/nerf_synthetic.zip"] = page
    if content_type:
        server.types["/nerf_synthetic.zip"] = content_type
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, "web page", "quota", "retry later", "--base-url")
    assert snapshot(root) == before  # in particular: no checksum recorded from the page
    server.files["/nerf_synthetic.zip"] = build_zip()
    server.types.clear()
    assert fetch_lego(server, root) == 0
    manifest = json.loads((root / ".downloads" / "manifest.json").read_text())
    assert manifest["nerf_synthetic.zip"]["sha256"] == hashlib.sha256(build_zip()).hexdigest()
    assert (root / "nerf_synthetic" / "lego" / "train" / "r_0.png").read_bytes() == (
        FILES["nerf_synthetic/lego/train/r_0.png"]
    )


@pytest.mark.parametrize(
    "data, says",
    [
        (b"\x00" * 5000, "not a zip archive"),
        (build_zip()[: len(build_zip()) // 2], "not a readable zip archive"),
        (b"", "not a zip archive"),
    ],
    ids=["zeros", "truncated", "empty"],
)
def test_not_a_zip_is_refused_and_not_recorded(data, says, server, root, capsys):
    server.files["/nerf_synthetic.zip"] = data
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, says)
    assert snapshot(root) == before


def test_zip_of_another_dataset_is_refused(server, root, capsys):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("nerf_llff_data/fern/poses_bounds.npy", b"x")
    server.files["/nerf_synthetic.zip"] = buf.getvalue()
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, "no nerf_synthetic/ folder")
    assert snapshot(root) == before


def test_a_web_page_cached_by_an_older_version_is_set_aside_with_its_checksum(server, root, capsys):
    """The poisoned state an unchecked first download left: the page as the archive, its
    sha256 in the manifest. One run sets both aside; the next fetches the real archive."""
    page = b"<html><body>Quota exceeded</body></html>"
    cache = root / ".downloads"
    cache.mkdir()
    (cache / "nerf_synthetic.zip").write_bytes(page)
    sha = hashlib.sha256(page).hexdigest()
    (cache / "manifest.json").write_text(json.dumps({"nerf_synthetic.zip": {"sha256": sha}}))
    server.files["/nerf_synthetic.zip"] = build_zip()
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, "web page", "nerf_synthetic.zip.rejected", "run again")
    assert json.loads((cache / "manifest.json").read_text()) == {}
    assert fetch_lego(server, root) == 0
    assert (root / "nerf_synthetic" / "lego" / "transforms_train.json").is_file()


def test_mismatch_names_the_way_out_and_forget_checksum_re_records(server, root, capsys):
    server.files["/nerf_synthetic.zip"] = build_zip()
    manifest = root / ".downloads" / "manifest.json"
    manifest.parent.mkdir()
    manifest.write_text(json.dumps({"nerf_synthetic.zip": {"sha256": "0" * 64, "url": "x"}}))
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, "sha256 mismatch", "--forget-checksum", str(manifest))
    assert fetch_lego(server, root, "--forget-checksum") == 0
    sha = hashlib.sha256(build_zip()).hexdigest()
    assert json.loads(manifest.read_text())["nerf_synthetic.zip"]["sha256"] == sha
    assert len(server.requests) == 1  # the copy the mismatch kept was re-used, not re-fetched
    assert (root / "nerf_synthetic" / "lego" / "transforms_train.json").is_file()


@pytest.mark.parametrize("place", ["nerf_synthetic/.lego.partial", "nerf_synthetic/lego"])
def test_planted_symlink_is_never_followed(place, server, root, tmp_path, capsys):
    server.files["/nerf_synthetic.zip"] = build_zip()
    out = tmp_path / "outside"
    out.mkdir()
    (root / place).symlink_to(out, target_is_directory=True)
    before = snapshot(root)
    assert fetch_lego(server, root) == 2
    one_error(capsys.readouterr().err, str(root / place), "symlink")
    assert list(out.iterdir()) == []
    assert snapshot(root) == before
    assert server.requests == []  # refused before a byte was downloaded


def test_symlink_planted_after_the_download_is_still_refused(server, root, tmp_path, capsys):
    server.files["/nerf_synthetic.zip"] = build_zip()
    assert dl.download("blender", ["chair"], root, server.url, say=lambda s: None)
    out = tmp_path / "outside"
    out.mkdir()
    (root / "nerf_synthetic" / ".lego.partial").symlink_to(out)
    path = root / ".downloads" / "nerf_synthetic.zip"
    with pytest.raises(dl.UserError, match="symlink"):
        dl.extract_scenes(path, dl.ARCHIVES["blender"], ["lego"], root)
    assert list(out.iterdir()) == []


@pytest.mark.parametrize(
    "setup, extra, says",
    [
        ("file-root", (), "--data-root is not a folder"),
        ("file-downloads", (), "the download folder is not a folder"),
        ("manifest:[1]", (), "expected a JSON object"),
        ('manifest:{"x": "abc"}', (), "entry 'x'"),
        ('manifest:{"nerf_synthetic.zip": 5}', (), "entry 'nerf_synthetic.zip'"),
        ("manifest:{", (), "not valid JSON"),
        ("", ("--base-url", "notaurl"), "--base-url: 'notaurl' is not an http"),
        ("", ("--base-url", "ftp://host/x"), "is not an http"),
    ],
    ids=["root-file", "downloads-file", "list", "str-entry", "int-entry", "json", "url", "ftp"],
)
def test_bad_flags_roots_and_manifests_are_one_line(setup, extra, says, server, tmp_path, capsys):
    server.files["/nerf_synthetic.zip"] = build_zip()
    root = tmp_path / "data"
    if setup == "file-root":
        root.write_text("not a folder")
    elif setup == "file-downloads":
        root.mkdir()
        (root / ".downloads").write_text("not a folder")
    elif setup.startswith("manifest:"):
        (root / ".downloads").mkdir(parents=True)
        (root / ".downloads" / "manifest.json").write_text(setup.removeprefix("manifest:"))
    before = snapshot(tmp_path)
    argv = ["download", "blender", "--scenes", "lego", "--data-root", str(root)]
    argv += list(extra) or ["--base-url", server.url]
    assert main(argv) == 2
    line = one_error(capsys.readouterr().err, says)
    if setup.startswith("manifest:"):
        assert "manifest.json" in line and "delete it" in line
    assert snapshot(tmp_path) == before
    assert server.requests == []


def test_bad_base_url_from_the_environment_names_the_variable(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv(dl.BASE_URL_ENV, "mirror.example")
    assert main(["download", "blender", "--data-root", str(tmp_path / "d")]) == 2
    one_error(capsys.readouterr().err, dl.BASE_URL_ENV, "not an http")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("wrong_start", [10, 0])
def test_resume_at_another_offset_restarts_from_zero(wrong_start, server, tmp_path):
    archive = build_zip()
    server.files["/nerf_synthetic.zip"] = archive
    server.wrong_start = wrong_start
    half = len(archive) // 2
    part = tmp_path / ".downloads" / "nerf_synthetic.zip.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(archive[:half])
    said = []
    dl.download("blender", ["lego"], tmp_path, server.url, say=said.append)
    assert (tmp_path / ".downloads" / "nerf_synthetic.zip").read_bytes() == archive
    if wrong_start:  # a reply from the middle is useless: asked again for the whole file
        assert server.requests == [
            ("/nerf_synthetic.zip", f"bytes={half}-"),
            ("/nerf_synthetic.zip", None),
        ]
    else:  # a 206 from byte 0 is the whole file: written from the start, not appended
        assert server.requests == [("/nerf_synthetic.zip", f"bytes={half}-")]
    assert any(f"at byte {wrong_start}" in s or "from byte 0" in s for s in said), said


def test_progress_lines_when_stderr_is_not_a_terminal(server, root, monkeypatch, capsys):
    big = {
        **LEGO,
        **{f"nerf_synthetic/lego/train/r_{i}.png": os.urandom(3000) for i in range(1, 30)},
    }
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, data in big.items():
            zf.writestr(name, data)
    server.files["/nerf_synthetic.zip"] = buf.getvalue()
    monkeypatch.setattr(dl, "CHUNK", 4096)  # many blocks: a line per 10 %
    assert fetch_lego(server, root) == 0
    err = capsys.readouterr().err.splitlines()
    size = dl._size(len(buf.getvalue()))
    fetched = [
        ln for ln in err if re.match(rf"nerf_synthetic\.zip: .* of {size} \(\d+%\), .*/s", ln)
    ]
    percents = [int(re.search(r"\((\d+)%\)", ln)[1]) for ln in fetched]
    assert len(percents) >= 5 and percents == sorted(percents) and percents[-1] == 100, err
    assert any("left" in ln for ln in fetched[:-1]), fetched  # time left while under way
    unpacked = [ln for ln in err if ln.startswith("unpacking lego: ")]
    assert unpacked[-1] == f"unpacking lego: {len(big)} of {len(big)} files (100%)", err


def test_line_meter_speaks_every_tenth_and_every_few_seconds(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(dl.time, "monotonic", lambda: now[0])
    said = []
    meter = dl.LineMeter(said.append, "x.zip", 1000, "bytes", every=5.0)
    for done in range(10, 1001, 10):  # 100 bytes a second: a tenth a second, well under 5 s
        now[0] += 0.1
        meter.update(done)
    meter.close()
    assert len(said) == 10  # 10 %, 20 %, ... each shown once
    assert said[0] == "x.zip: 100 B of 1.0 kB (10%), 100 B/s, 0m09s left"
    assert said[-1] == "x.zip: 1.0 kB of 1.0 kB (100%), 100 B/s"
    slow, now[0] = [], 0.0
    meter = dl.LineMeter(slow.append, "y.zip", None, "bytes", every=5.0)  # size unknown
    for done in range(1, 13):
        now[0] += 1.0
        meter.update(done)
    assert slow == ["y.zip: 5 B, 1 B/s", "y.zip: 10 B, 1 B/s"]


def test_bar_meter_on_a_terminal():
    from rich.console import Console

    from autoint_cli.cli.download import BarMeter

    out = io.StringIO()
    bar = BarMeter(Console(file=out, force_terminal=True, width=100), "x.zip", 2_000_000, "bytes")
    bar.update(1_000_000)
    bar.close()
    assert "x.zip" in out.getvalue() and "2.0 MB" in out.getvalue()
