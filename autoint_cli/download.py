"""Fetch the official NeRF datasets, resumably, verified, into the layout the configs expect.

The archives are the ones the NeRF authors publish in their Google Drive folder
https://drive.google.com/drive/folders/128yBriW1IG_3NJ5Rp7APSTZsJqdJdfc1 (linked from
https://github.com/bmild/nerf), fetched through Drive's direct-download endpoint:

| dataset | archive | Drive file id | unpacks to |
|---|---|---|---|
| blender | nerf_synthetic.zip | 18JxhpWD-4ZmuFKLzKlAw-w5PpzZxXOcG | nerf_synthetic/<scene> |
| llff | nerf_llff_data.zip | 16VnMcF1KJYxN9QId6TClMsZRahHNMW5g | nerf_llff_data/<scene> |

``--base-url`` (or ``AUTOINT_DATA_URL``) fetches ``<base>/<archive>`` from an http(s) mirror
instead. Partial downloads live in ``DIR/.downloads/<archive>.part`` and continue with an HTTP
Range request, both on a dropped connection and on the next invocation; a server that answers
from another offset than the part file's size is restarted from byte 0, never appended to.

Checks, in order: a download must be a zip archive (zip magic bytes, a readable central
directory, the expected top folder, safe members) before anything about it is recorded; an
HTML reply (Drive's "quota exceeded" page) is refused as a web page, not kept. The authors
publish no checksums, so the sha256 is trust-on-first-use: the first complete, valid download
records it in ``DIR/.downloads/manifest.json`` and every later download (or re-use of the
archive) must match it; ``--forget-checksum`` drops the recorded one and records anew.

A member is *safe* when its name, with the ``<folder>/<scene>/`` prefix cut, stays a relative
path of plain components (no absolute path, no empty, ``.`` or ``..`` component, no
backslash), it is a regular file or a folder (no symlinks or devices), and no name is both a
file and a folder. A scene is unpacked into a fresh ``.<scene>.partial`` folder beside its
destination (refused when that, or the destination, is a symlink), every file created
exclusively and checked to resolve inside it, then renamed into place: a scene folder is
whole or absent. Progress (bytes, rate, time left; files unpacked) goes to a ``meter``: plain
lines by default (:class:`LineMeter`), a live bar from the CLI on a terminal.
"""

from __future__ import annotations

import errno
import hashlib
import http.client
import json
import os
import re
import shutil
import socket
import stat
import time
import urllib.error
import urllib.parse
import urllib.request
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .catalog import DATA_FOLDERS, paper_scenes
from .data import scene_problem
from .errors import UserError
from .fileio import write_text

DRIVE = "https://drive.usercontent.google.com/download?export=download&confirm=t&id="
BASE_URL_ENV = "AUTOINT_DATA_URL"
CHUNK = 1 << 20
RETRIES = 5  # dropped connections resumed within one invocation
#: what no network looks like before the first byte: no route, or the network is down
OFFLINE_ERRNOS = (errno.ENETUNREACH, errno.EHOSTUNREACH, errno.ENETDOWN)


def _offline(reason) -> bool:
    """Whether a connection failure means no network (no name resolution, no route, refused):
    retrying within the same minute will not help."""
    if isinstance(reason, socket.gaierror | ConnectionRefusedError):
        return True
    return isinstance(reason, OSError) and reason.errno in OFFLINE_ERRNOS


@dataclass(frozen=True)
class Archive:
    dataset: str  # blender or llff
    filename: str  # nerf_synthetic.zip
    drive_id: str  # the file in the NeRF authors' Drive folder
    sha256: str | None = None  # published checksum (none is published; see the manifest)

    @property
    def folder(self) -> str:  # top-level folder inside the archive, and under --data-root
        return DATA_FOLDERS[self.dataset]

    def url(self, base: str | None) -> str:
        return f"{base.rstrip('/')}/{self.filename}" if base else DRIVE + self.drive_id


ARCHIVES = {
    "blender": Archive("blender", "nerf_synthetic.zip", "18JxhpWD-4ZmuFKLzKlAw-w5PpzZxXOcG"),
    "llff": Archive("llff", "nerf_llff_data.zip", "16VnMcF1KJYxN9QId6TClMsZRahHNMW5g"),
}


# --------------------------------------------------------------------------- progress


def _size(n: float) -> str:
    """Bytes for people: 512 B, 3.4 kB, 170.0 MB, 1.7 GB."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n:.0f} B"


def _duration(s: float) -> str:
    s = round(s)
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class LineMeter:
    """Progress of one transfer as plain lines through ``say`` (for a log file or a pipe):
    one every 10 % or every ``every`` seconds, whichever comes first, and one at the end.
    ``unit`` is "bytes" (size, rate and time left) or "files" (done of total)."""

    def __init__(self, say, label: str, total: int | None, unit: str, done: int = 0, every=5.0):
        self.say, self.label, self.total, self.unit, self.every = say, label, total, unit, every
        self.start = self.last = time.monotonic()
        self.first = self.done = self.shown = done
        self.tenth = self._tenth(done)

    def _tenth(self, done: int) -> int:
        return 10 * done // self.total if self.total else 0

    def update(self, done: int) -> None:
        self.done, now = done, time.monotonic()
        if self._tenth(done) > self.tenth or now - self.last >= self.every:
            self._show(now)

    def close(self) -> None:
        if self.done != self.shown:
            self._show(time.monotonic())

    def _show(self, now: float) -> None:
        self.last, self.shown, self.tenth = now, self.done, self._tenth(self.done)
        pct = f" ({100 * self.done // self.total}%)" if self.total else ""
        if self.unit == "files":
            self.say(f"{self.label}: {self.done} of {self.total} files{pct}")
            return
        of = f" of {_size(self.total)}" if self.total else ""
        rate = (self.done - self.first) / max(now - self.start, 1e-6)
        left = ""
        if self.total and rate > 0 and self.done < self.total:
            left = f", {_duration((self.total - self.done) / rate)} left"
        self.say(f"{self.label}: {_size(self.done)}{of}{pct}, {_size(rate)}/s{left}")


#: ``meter(label, total, unit, done)`` → an object with ``update(done)`` and ``close()``.
Meter = Callable[[str, "int | None", str, int], LineMeter]


# --------------------------------------------------------------------------- fetching


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def web_page(url: str) -> str:
    return (
        f"{url}: the host returned a web page, not the zip archive (Google Drive does so when "
        "the file is over its download quota); retry later, or fetch it from a mirror with "
        "--base-url"
    )


def _looks_like_html(head: bytes) -> bool:
    head = head.lstrip().lower()
    return head.startswith((b"<!doctype html", b"<html", b"<head", b"<?xml")) or b"<html" in head


def _content_range(response) -> tuple[int, int | None] | None:
    """(first byte, full size or None) of a 206 reply's ``Content-Range`` (None: unreadable)."""
    m = re.fullmatch(r"bytes (\d+)-\d+/(\d+|\*)", response.headers.get("Content-Range", ""))
    return (int(m[1]), int(m[2]) if m[2] != "*" else None) if m else None


def _unsatisfiable_size(header: str) -> int | None:
    """The full size a 416 reply states (``Content-Range: bytes */SIZE``), None if none."""
    m = re.fullmatch(r"bytes \*/(\d+)", header.strip())
    return int(m[1]) if m else None


def fetch(url: str, part: Path, say=print, meter: Meter | None = None) -> None:
    """Download ``url`` into ``part``, continuing what ``part`` already holds with a Range
    request; a reply that starts anywhere else (a server that ignores Range, or resumes at
    another offset) restarts it from byte 0. A dropped connection is resumed the same way, up
    to ``RETRIES`` times, and ``part`` is kept for the next invocation. An HTML reply is
    refused before it touches ``part``."""
    meter = meter or (lambda *a: LineMeter(say, *a))
    if part.is_symlink():
        raise UserError(f"{part}: is a symlink; refusing to write through it (remove it)")
    total = None  # the full size an earlier reply of this call announced
    for attempt in range(RETRIES + 1):
        have = part.stat().st_size if part.exists() else 0
        request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
        try:
            with urllib.request.urlopen(request, timeout=60) as response:
                kind = response.headers.get_content_type()
                if kind in ("text/html", "application/xhtml+xml"):
                    raise UserError(web_page(url))
                start, total = 0, None
                if response.status == 206:
                    start, total = _content_range(response) or (-1, None)
                    if start < 0 and not have:
                        raise UserError(f"{url}: a partial reply without a usable Content-Range")
                if have and response.status != 206:
                    say(f"{url}: the server ignored the resume request; starting again")
                elif have and start not in (have, 0):
                    say(f"{url}: the server resumed at byte {start}, not {have}; starting again")
                    part.unlink()
                    continue
                elif have and start == 0:
                    say(f"{url}: the server sent the file from byte 0; starting again")
                elif have:
                    say(f"resuming {part.name} at {_size(have)}")
                elif start != 0:
                    raise UserError(f"{url}: asked for the whole file, got bytes from {start}")
                length = response.headers.get("Content-Length", "")
                total = total or (start + int(length) if length.isdigit() else None)
                bar = meter(part.name.removesuffix(".part"), total, "bytes", start)
                with open(part, "ab" if start else "wb") as f:
                    done = start
                    while block := response.read(CHUNK):
                        f.write(block)  # block by block: what arrived survives a drop
                        done += len(block)
                        bar.update(done)
                bar.close()
            size = part.stat().st_size
            if total is None or size == total:
                return
            if size > total:
                part.unlink()
                raise UserError(f"{url}: got {size} bytes of a {total}-byte file; removed {part}")
            raise ConnectionError(f"connection closed at {size} of {total} bytes")
        except urllib.error.HTTPError as e:
            if e.code == 416 and have:  # "nothing left to send": trusted only if it says so
                size = _unsatisfiable_size(e.headers.get("Content-Range", ""))
                if size == have and total in (None, have):
                    return  # the part file is complete
                part.unlink()
                said = f"{total}-byte file" if total else "file of unknown size"
                raise UserError(
                    f"{url}: the server refused the rest of a {said} after {have} bytes (HTTP "
                    f"416{f', size {size}' if size is not None else ''}); removed {part}; run "
                    "again to download it anew, or try --base-url"
                ) from None
            raise UserError(f"{url}: HTTP {e.code} {e.reason}") from None
        except ValueError as e:  # urllib's word for a URL it cannot use
            raise UserError(f"{url}: not a usable URL ({e})") from None
        except (urllib.error.URLError, http.client.HTTPException, OSError) as e:
            reason = getattr(e, "reason", e)
            if not have and _offline(reason):
                raise UserError(
                    f"{url}: the network is unreachable ({reason}); nothing was downloaded: "
                    "check the connection (or HTTPS_PROXY) and run the same command again"
                ) from None
            if attempt == RETRIES:
                again = f"resume from {part}" if part.exists() else "try again"
                raise UserError(
                    f"{url}: download interrupted ({type(e).__name__}: {e}); "
                    f"run the same command to {again}"
                ) from None
            say(f"{url}: {type(e).__name__}: {e}; resuming")
    raise UserError(f"{url}: the server keeps resuming at the wrong offset; try --base-url")


# --------------------------------------------------------------------------- the archive


class Manifest:
    """``DIR/.downloads/manifest.json``: archive name → {"sha256", "url"} recorded on first
    download. Anything else in the file is refused (one line), never half-trusted."""

    def __init__(self, path: Path):
        self.path = path
        self.entries = self._read() if path.exists() else {}

    def _read(self) -> dict:
        fix = "delete it to re-record the checksums"
        try:
            entries = json.loads(self.path.read_text())
        except json.JSONDecodeError as e:
            raise UserError(f"{self.path}: not valid JSON ({e.msg}); {fix}") from None
        except (OSError, UnicodeDecodeError) as e:
            raise UserError(f"{self.path}: cannot read ({e}); {fix}") from None
        if not isinstance(entries, dict):
            raise UserError(f"{self.path}: expected a JSON object of archives; {fix}")
        for name, entry in entries.items():
            sha = entry.get("sha256") if isinstance(entry, dict) else None
            if not (isinstance(sha, str) and re.fullmatch(r"[0-9a-f]{64}", sha)):
                raise UserError(
                    f'{self.path}: entry {name!r} is not {{"sha256": <64 hex digits>, '
                    f'"url": ...}} (got {json.dumps(entry)[:60]}); {fix}'
                )
        return entries

    def sha256(self, name: str) -> str | None:
        return self.entries.get(name, {}).get("sha256")

    def record(self, name: str, sha: str, url: str) -> None:
        self.entries[name] = {"sha256": sha, "url": url}
        write_text(self.path, json.dumps(self.entries, indent=2) + "\n")

    def forget(self, name: str) -> None:
        if self.entries.pop(name, None) is not None:
            write_text(self.path, json.dumps(self.entries, indent=2) + "\n")


def _member_problem(info: zipfile.ZipInfo) -> str | None:
    """Why a member may not be unpacked (None: it is safe; see the module docstring)."""
    name = info.filename
    parts = name.removesuffix("/").split("/")
    if name.startswith("/") or any(p in ("", ".", "..") for p in parts):
        return "an absolute path, or an empty, '.' or '..' component"
    if "\\" in name or "\0" in name:
        return "a backslash or NUL in its name"
    kind = stat.S_IFMT(info.external_attr >> 16)
    if kind == stat.S_IFLNK:
        return "a symlink"
    if kind not in (0, stat.S_IFREG, stat.S_IFDIR) or (kind == stat.S_IFDIR) != info.is_dir():
        return "not a regular file or folder"
    return None


class ArchiveProblem(Exception):
    """What makes a file unusable as ``archive`` (the message completes "<file> ...")."""


def check_archive(path: Path, archive: Archive) -> list[zipfile.ZipInfo]:
    """The members of ``path`` to unpack (``__MACOSX`` resource forks left out) after checking
    it is a zip archive of ``archive``'s layout with only safe members; else `ArchiveProblem`."""
    with open(path, "rb") as f:
        head = f.read(1024)
    if not head.startswith(b"PK\x03\x04") and _looks_like_html(head):
        raise ArchiveProblem("is a web page, not a zip archive")
    if not head.startswith(b"PK\x03\x04"):
        raise ArchiveProblem(f"is not a zip archive (starts with {head[:8]!r})")
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as e:
        raise ArchiveProblem(f"is not a readable zip archive ({e})") from None
    infos = [i for i in infos if i.filename.split("/")[0] != "__MACOSX"]
    files: set[str] = set()
    folders: set[str] = set()
    for info in infos:
        if why := _member_problem(info):
            raise ArchiveProblem(f"has an unsafe member {info.filename!r}: {why}")
        name = info.filename.removesuffix("/")
        if not info.is_dir():
            if name in files:
                raise ArchiveProblem(f"has the member {name!r} twice")
            files.add(name)
        else:
            folders.add(name)
        folders.update("/".join(name.split("/")[:k]) for k in range(1, name.count("/") + 1))
    if both := sorted(files & folders):
        raise ArchiveProblem(f"has {both[0]!r} both as a file and as a folder")
    if archive.folder not in folders:
        raise ArchiveProblem(f"has no {archive.folder}/ folder: not {archive.filename}")
    if sum(i.compress_size for i in infos) > path.stat().st_size:
        raise ArchiveProblem("is shorter than its members (truncated)")
    return infos


def _reject(path: Path) -> Path:
    rejected = path.with_name(path.name + ".rejected")
    path.replace(rejected)
    return rejected


def verified_archive(
    archive: Archive,
    root: Path,
    base_url: str | None,
    say=print,
    meter: Meter | None = None,
    forget: bool = False,
) -> tuple[Path, list[zipfile.ZipInfo]]:
    """The archive under ``root/.downloads`` and its members: downloaded (or completed),
    checked to be a zip of the expected layout, then checked against the published sha256,
    else the one recorded in the manifest (recorded now when there is none, or ``forget``)."""
    cache = root / ".downloads"
    path, part = cache / archive.filename, cache / f"{archive.filename}.part"
    manifest = Manifest(cache / "manifest.json")
    url = archive.url(base_url)
    if forget and not path.is_file() and path.with_name(path.name + ".rejected").is_file():
        path.with_name(path.name + ".rejected").replace(path)  # the copy a mismatch kept
    if not path.is_file():
        made = [d for d in (root, cache) if not d.exists()]
        cache.mkdir(parents=True, exist_ok=True)
        say(f"downloading {url}")
        try:
            fetch(url, part, say, meter)
            infos = check_archive(part, archive)
        except ArchiveProblem as e:
            part.unlink()  # nothing recorded or kept from a reply that is no archive
            if "web page" in str(e):
                raise UserError(web_page(url)) from None
            raise UserError(f"{url}: the downloaded {archive.filename} {e}; not kept") from None
        finally:  # a failure leaves no empty folders behind (a part file keeps its own)
            for d in reversed(made):
                if d.is_dir() and not any(d.iterdir()):
                    d.rmdir()
        part.replace(path)
    else:
        try:
            infos = check_archive(path, archive)
        except ArchiveProblem as e:
            if manifest.sha256(archive.filename) == sha256_file(path):
                manifest.forget(archive.filename)  # recorded from this bad file: worthless
            raise UserError(
                f"{path} {e}; moved to {_reject(path)}: run again to download it anew"
            ) from None
    got = sha256_file(path)
    known = archive.sha256 or (None if forget else manifest.sha256(archive.filename))
    if known is None:
        manifest.record(archive.filename, got, url)
        say(
            f"{archive.filename}: sha256 {got} (no published checksum: recorded in "
            f"{manifest.path}; later downloads must match it)"
        )
    elif got != known:
        rejected = _reject(path)
        if archive.sha256:
            raise UserError(
                f"{url}: sha256 mismatch: got {got}, expected {known} (published); kept as "
                f"{rejected}; run again to download it anew"
            )
        raise UserError(
            f"{url}: sha256 mismatch: got {got}, expected {known} (recorded in "
            f"{manifest.path}); kept as {rejected}; run again to download it anew, or with "
            "--forget-checksum to keep this archive and record its checksum instead"
        )
    return path, infos


# --------------------------------------------------------------------------- unpacking


def _destination_problem(root: Path, archive: Archive, scene: str) -> str | None:
    """Why ``scene`` cannot be unpacked under ``root`` (None: it can, or is already there)."""
    folder = root / archive.folder
    dest, tmp = folder / scene, folder / f".{scene}.partial"
    cache = (root / ".downloads", "the download folder")
    for p, what in ((root, "--data-root"), cache, (folder, "the dataset folder")):
        if p.exists() and not p.is_dir():
            return f"{p}: {what} is not a folder"
    if tmp.is_symlink():
        return f"{tmp}: is a symlink; refusing to unpack through it (remove it)"
    if dest.is_symlink() and scene_problem(dest, archive.dataset) is not None:
        return f"{dest}: is a symlink to no {archive.dataset} scene; refusing to unpack through it"
    if dest.exists() and not dest.is_dir():
        return f"{dest}: exists and is not a folder"
    return None


def extract_scenes(
    path: Path,
    archive: Archive,
    scenes: list[str],
    root: Path,
    infos: list[zipfile.ZipInfo] | None = None,
    meter: Meter | None = None,
) -> list[Path]:
    """Unpack ``<folder>/<scene>/`` of each scene from the zip into ``root/<folder>/<scene>``
    (through a fresh temporary folder renamed into place, so a scene folder is whole or
    absent). ``infos``: the members `check_archive` passed (checked now when None)."""
    meter = meter or (lambda *a: LineMeter(print, *a))
    try:
        infos = check_archive(path, archive) if infos is None else infos
    except ArchiveProblem as e:
        raise UserError(f"{path} {e}") from None
    done = []
    with zipfile.ZipFile(path) as zf:
        for scene in scenes:
            dest = root / archive.folder / scene
            prefix = f"{archive.folder}/{scene}/"
            members = [i for i in infos if i.filename.startswith(prefix) and not i.is_dir()]
            if not members:
                raise UserError(f"{path}: no {prefix} in the archive")
            if problem := _destination_problem(root, archive, scene):
                raise UserError(problem)
            if scene_problem(dest, archive.dataset) is None:  # unpacked before
                done.append(dest)
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            need = sum(i.file_size for i in members)
            free = shutil.disk_usage(dest.parent).free
            if need > free:
                raise UserError(f"{dest.parent}: {scene} needs {_size(need)}, {_size(free)} free")
            tmp = dest.with_name(f".{scene}.partial")
            shutil.rmtree(tmp, ignore_errors=True)  # a stale one (a symlink was refused above)
            tmp.mkdir()
            try:
                _unpack(
                    zf,
                    path,
                    members,
                    prefix,
                    tmp,
                    meter(f"unpacking {scene}", len(members), "files", 0),
                )
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            shutil.rmtree(dest, ignore_errors=True)  # an incomplete earlier copy
            os.replace(tmp, dest)
            done.append(dest)
    return done


def _unpack(zf, path: Path, members, prefix: str, tmp: Path, bar) -> None:
    """Write ``members`` (safe, see `check_archive`) below the fresh folder ``tmp``."""
    inside = tmp.resolve()
    for n, info in enumerate(members, 1):
        target = tmp / info.filename[len(prefix) :]
        if not target.resolve().is_relative_to(inside):  # belt and braces: never escape
            raise UserError(f"{path}: member {info.filename!r} would land outside {tmp}")
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            # "x": created anew, never through something already there (a symlink included)
            with zf.open(info) as src, open(target, "xb") as dst:
                shutil.copyfileobj(src, dst, CHUNK)
        except (zipfile.BadZipFile, zlib.error, EOFError) as e:
            raise UserError(
                f"{path}: member {info.filename!r} is corrupt ({e}); delete the archive to "
                "download it again"
            ) from None
        except FileExistsError:
            raise UserError(f"{path}: member {info.filename!r} is there twice") from None
        bar.update(n)
    bar.close()


def _base_url(base_url: str | None) -> str | None:
    """The mirror from ``--base-url`` or the environment, checked to be an http(s) URL."""
    source = "--base-url" if base_url else BASE_URL_ENV
    base_url = base_url or os.environ.get(BASE_URL_ENV) or None
    if base_url is None:
        return None
    parts = urllib.parse.urlsplit(base_url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise UserError(f"{source}: {base_url!r} is not an http:// or https:// URL")
    return base_url


def download(
    dataset: str,
    scenes: list[str] | None,
    root: Path,
    base_url: str | None = None,
    say=print,
    meter: Meter | None = None,
    forget_checksum: bool = False,
) -> list[Path]:
    """Fetch ``dataset``'s archive into ``root`` and unpack ``scenes`` (default: the paper's 8);
    returns the scene folders. Every flag and destination is checked before any download."""
    archive = ARCHIVES[dataset]
    known = paper_scenes(dataset)
    scenes = scenes or known
    bad = [s for s in scenes if s not in known]
    if bad:
        raise UserError(f"--scenes: {', '.join(bad)}: not a {dataset} scene ({', '.join(known)})")
    base_url = _base_url(base_url)
    for scene in scenes:
        if problem := _destination_problem(root, archive, scene):
            raise UserError(problem)
    meter = meter or (lambda *a: LineMeter(say, *a))
    path, infos = verified_archive(archive, root, base_url, say, meter, forget_checksum)
    return extract_scenes(path, archive, scenes, root, infos, meter)
