"""`autoint download` against a loopback HTTP server serving an archive the test builds."""

from __future__ import annotations

import hashlib
import io
import json
import threading
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from autoint_cli.cli.main import main
from autoint_cli.download import BASE_URL_ENV, download

FILES = {
    "nerf_synthetic/lego/transforms_train.json": b'{"camera_angle_x": 0.69, "frames": []}',
    "nerf_synthetic/lego/train/r_0.png": bytes(range(256)) * 40,
    "nerf_synthetic/chair/transforms_train.json": b"{}",
    "__MACOSX/nerf_synthetic/lego/._r_0.png": b"resource fork",
}


def build_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:  # stored: big enough to cut
        for name, data in FILES.items():  # fixed member times: the same bytes on every call
            zf.writestr(zipfile.ZipInfo(name), data)
    return buf.getvalue()


class Server:
    """Serves ``files`` with HTTP Range support; ``cut_once`` drops the next response after that
    many bytes (announcing the full length), as a lost connection does. ``types`` sets a
    file's Content-Type; ``wrong_start`` answers a Range request with a 206 from that byte
    instead (a misbehaving proxy)."""

    def __init__(self):
        self.files: dict[str, bytes] = {}
        self.types: dict[str, str] = {}
        self.requests: list[tuple[str, str | None]] = []  # (path, Range header)
        self.sent = 0  # body bytes sent in all
        self.cut_once: int | None = None
        self.wrong_start: int | None = None
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                server.requests.append((self.path, self.headers.get("Range")))
                data = server.files.get(self.path)
                if data is None:
                    self.send_error(404)
                    return
                start = 0
                if rng := self.headers.get("Range"):
                    start = int(rng.removeprefix("bytes=").rstrip("-"))
                    start = start if server.wrong_start is None else server.wrong_start
                    if start >= len(data):
                        self.send_error(416)
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                else:
                    self.send_response(200)
                self.send_header("Content-Length", str(len(data) - start))
                if self.path in server.types:
                    self.send_header("Content-Type", server.types[self.path])
                self.end_headers()
                body = data[start:]
                if server.cut_once is not None:
                    body, server.cut_once = body[: server.cut_once], None
                    self.close_connection = True
                server.sent += len(body)  # counted first: the client may finish before we return
                self.wfile.write(body)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_port}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server():
    with Server() as s:
        s.files["/nerf_synthetic.zip"] = build_zip()
        yield s


def test_download_extracts_selected_scenes_and_records_sha256(server, tmp_path, capsys):
    rc = main(
        [
            "download",
            "blender",
            "--scenes",
            "lego",
            "--data-root",
            str(tmp_path),
            "--base-url",
            server.url,
        ]
    )
    assert rc == 0
    lego = tmp_path / "nerf_synthetic" / "lego"
    for name, data in FILES.items():
        if name.startswith("nerf_synthetic/lego/"):
            assert (lego / name.removeprefix("nerf_synthetic/lego/")).read_bytes() == data
    assert not (tmp_path / "nerf_synthetic" / "chair").exists()  # not asked for
    assert not (tmp_path / "__MACOSX").exists()
    manifest = json.loads((tmp_path / ".downloads" / "manifest.json").read_text())
    archive = server.files["/nerf_synthetic.zip"]
    assert manifest["nerf_synthetic.zip"]["sha256"] == hashlib.sha256(archive).hexdigest()
    assert str(lego) in capsys.readouterr().out  # says where it put them
    # A later call for another scene re-uses the verified archive: no second request.
    assert download("blender", ["chair"], tmp_path, server.url, say=lambda s: None) == [
        tmp_path / "nerf_synthetic" / "chair"
    ]
    assert len(server.requests) == 1


def test_dropped_connection_resumes_with_range(server, tmp_path, monkeypatch):
    archive = server.files["/nerf_synthetic.zip"]
    server.cut_once = 4000
    monkeypatch.setenv(BASE_URL_ENV, server.url)  # the environment override
    download("blender", ["lego"], tmp_path, say=lambda s: None)
    assert server.requests == [
        ("/nerf_synthetic.zip", None),
        ("/nerf_synthetic.zip", "bytes=4000-"),
    ]
    assert server.sent == len(archive)  # nothing fetched twice
    assert (tmp_path / ".downloads" / "nerf_synthetic.zip").read_bytes() == archive
    assert (tmp_path / "nerf_synthetic" / "lego" / "transforms_train.json").is_file()


def test_partial_file_from_an_earlier_run_is_continued(server, tmp_path):
    archive = server.files["/nerf_synthetic.zip"]
    half = len(archive) // 2
    part = tmp_path / ".downloads" / "nerf_synthetic.zip.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(archive[:half])
    download("blender", ["lego"], tmp_path, server.url, say=lambda s: None)
    assert server.requests == [("/nerf_synthetic.zip", f"bytes={half}-")]
    assert server.sent == len(archive) - half
    assert not part.exists()


def test_checksum_mismatch_fails_with_one_line(server, tmp_path, capsys):
    manifest = tmp_path / ".downloads" / "manifest.json"
    manifest.parent.mkdir(parents=True)
    manifest.write_text(json.dumps({"nerf_synthetic.zip": {"sha256": "0" * 64, "url": "x"}}))
    rc = main(["download", "blender", "--data-root", str(tmp_path), "--base-url", server.url])
    assert rc == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(errors) == 1
    assert errors[0].startswith("autoint: error: ") and "sha256 mismatch" in errors[0]
    assert "0" * 64 in errors[0]
    assert not (tmp_path / "nerf_synthetic").exists()  # nothing unpacked from a bad archive
    assert (tmp_path / ".downloads" / "nerf_synthetic.zip.rejected").is_file()
    assert json.loads(manifest.read_text())["nerf_synthetic.zip"]["sha256"] == "0" * 64


def test_missing_archive_and_unknown_scene_are_one_line_errors(server, tmp_path, capsys):
    rc = main(["download", "llff", "--data-root", str(tmp_path), "--base-url", server.url])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("autoint: error: ") and "HTTP 404" in err
    rc = main(["download", "blender", "--scenes", "fern", "--data-root", str(tmp_path)])
    assert rc == 2
    assert "fern: not a blender scene" in capsys.readouterr().err
    assert len(server.requests) == 1  # the scene was checked before any download
