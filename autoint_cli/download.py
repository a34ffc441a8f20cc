"""Fetch the official NeRF datasets, resumably, verified, into the layout the configs expect.

The archives are the ones the NeRF authors publish in their Google Drive folder
https://drive.google.com/drive/folders/128yBriW1IG_3NJ5Rp7APSTZsJqdJdfc1 (linked from
https://github.com/bmild/nerf), fetched through Drive's direct-download endpoint:

| dataset | archive | Drive file id | unpacks to |
|---|---|---|---|
| blender | nerf_synthetic.zip | 18JxhpWD-4ZmuFKLzKlAw-w5PpzZxXOcG | nerf_synthetic/<scene> |
| llff | nerf_llff_data.zip | 16VnMcF1KJYxN9QId6TClMsZRahHNMW5g | nerf_llff_data/<scene> |

The authors publish no checksums, so the sha256 is trust-on-first-use: the first complete
download records it in ``DIR/.downloads/manifest.json`` and every later download (or re-use of the
archive) must match it. ``--base-url`` (or ``AUTOINT_DATA_URL``) fetches ``<base>/<archive>``
from a mirror instead. Partial downloads live in ``DIR/.downloads/<archive>.part`` and continue
with an HTTP Range request, both on a dropped connection and on the next invocation.
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import shutil
import urllib.error
import urllib.request
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .errors import UserError
from .fileio import write_text
from .reproduce.plan import DATA_FOLDERS, paper_scenes, scene_problem

DRIVE = "https://drive.usercontent.google.com/download?export=download&confirm=t&id="
BASE_URL_ENV = "AUTOINT_DATA_URL"
CHUNK = 1 << 20
RETRIES = 5  # dropped connections resumed within one invocation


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


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(CHUNK):
            h.update(block)
    return h.hexdigest()


def _total_size(response, offset: int) -> int | None:
    """The full file size a (partial) response announces (None: not announced)."""
    content_range = response.headers.get("Content-Range", "")
    if content_range.rpartition("/")[2].isdigit():
        return int(content_range.rpartition("/")[2])
    length = response.headers.get("Content-Length")
    return offset + int(length) if length and length.isdigit() else None


def fetch(url: str, part: Path, say=print) -> None:
    """Download ``url`` into ``part``, continuing what ``part`` already holds with a Range
    request (a server that ignores Range restarts it); a dropped connection is resumed the
    same way, up to ``RETRIES`` times, and ``part`` is kept for the next invocation."""
    for attempt in range(RETRIES + 1):
        have = part.stat().st_size if part.exists() else 0
        request = urllib.request.Request(url, headers={"Range": f"bytes={have}-"} if have else {})
        try:
            with urllib.request.urlopen(request, timeout=60) as response:
                resumed = response.status == 206
                if have and not resumed:
                    say(f"{url}: the server ignored the resume request; starting again")
                elif have:
                    say(f"resuming {part.name} at {have / 1e6:.1f} MB")
                total = _total_size(response, have if resumed else 0)
                with open(part, "ab" if resumed else "wb") as f:
                    while block := response.read(CHUNK):
                        f.write(block)  # block by block: what arrived survives a drop
            size = part.stat().st_size
            if total is None or size == total:
                return
            if size > total:
                part.unlink()
                raise UserError(f"{url}: got {size} bytes of a {total}-byte file; removed {part}")
            raise ConnectionError(f"connection closed at {size} of {total} bytes")
        except urllib.error.HTTPError as e:
            if e.code == 416 and have:  # nothing left to send: the part file is complete
                return
            raise UserError(f"{url}: HTTP {e.code} {e.reason}") from None
        except (urllib.error.URLError, http.client.HTTPException, OSError) as e:
            if attempt == RETRIES:
                raise UserError(
                    f"{url}: download interrupted ({type(e).__name__}: {e}); "
                    f"run the same command to resume from {part}"
                ) from None
            say(f"{url}: {type(e).__name__}: {e}; resuming")


class Manifest:
    """``DIR/.downloads/manifest.json``: archive name → sha256 recorded on first download."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.entries = json.loads(path.read_text()) if path.is_file() else {}
        except json.JSONDecodeError as e:
            raise UserError(f"{path}: not valid JSON ({e.msg}); delete it to re-record") from None

    def record(self, name: str, sha: str, url: str) -> None:
        self.entries[name] = {"sha256": sha, "url": url}
        write_text(self.path, json.dumps(self.entries, indent=2) + "\n")


def verified_archive(archive: Archive, root: Path, base_url: str | None, say=print) -> Path:
    """The archive under ``root/.downloads``, downloaded (or completed) and checked against the
    published sha256, else the one recorded in the manifest (recorded now when there is none)."""
    cache = root / ".downloads"
    cache.mkdir(parents=True, exist_ok=True)
    path, part = cache / archive.filename, cache / f"{archive.filename}.part"
    manifest = Manifest(cache / "manifest.json")
    url = archive.url(base_url)
    if not path.is_file():
        say(f"downloading {url}")
        fetch(url, part, say)
        part.replace(path)
    got = sha256_file(path)
    known = archive.sha256 or manifest.entries.get(archive.filename, {}).get("sha256")
    if known is None:
        manifest.record(archive.filename, got, url)
        say(
            f"{archive.filename}: sha256 {got} (no published checksum: recorded in "
            f"{manifest.path}; later downloads must match it)"
        )
    elif got != known:
        rejected = path.with_name(path.name + ".rejected")
        path.replace(rejected)
        source = "published" if archive.sha256 else f"recorded in {manifest.path}"
        raise UserError(
            f"{url}: sha256 mismatch: got {got}, expected {known} ({source}); kept as {rejected}"
        )
    return path


def extract_scenes(path: Path, archive: Archive, scenes: list[str], root: Path) -> list[Path]:
    """Unpack ``<folder>/<scene>/`` of each scene from the zip into ``root/<folder>/<scene>``
    (through a temporary folder renamed into place, so a scene folder is whole or absent)."""
    try:
        zf = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise UserError(f"{path}: not a zip archive") from None
    done = []
    with zf:
        names = [n for n in zf.namelist() if not n.startswith("__MACOSX")]
        for scene in scenes:
            dest = root / archive.folder / scene
            prefix = f"{archive.folder}/{scene}/"
            members = [n for n in names if n.startswith(prefix) and not n.endswith("/")]
            if not members:
                raise UserError(f"{path}: no {prefix} in the archive")
            if scene_problem(dest, archive.dataset) is None:  # unpacked before
                done.append(dest)
                continue
            tmp = dest.with_name(f".{scene}.partial")
            shutil.rmtree(tmp, ignore_errors=True)
            for name in members:
                target = tmp / name[len(prefix) :]
                if ".." in Path(name).parts or Path(name).is_absolute():
                    raise UserError(f"{path}: unsafe member name {name!r}")
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(name) as src, open(target, "wb") as dst:
                    shutil.copyfileobj(src, dst, CHUNK)
            shutil.rmtree(dest, ignore_errors=True)  # an incomplete earlier copy
            os.replace(tmp, dest)
            done.append(dest)
    return done


def download(
    dataset: str, scenes: list[str] | None, root: Path, base_url: str | None = None, say=print
) -> list[Path]:
    """Fetch ``dataset``'s archive into ``root`` and unpack ``scenes`` (default: the paper's 8);
    returns the scene folders."""
    archive = ARCHIVES[dataset]
    known = paper_scenes(dataset)
    scenes = scenes or known
    bad = [s for s in scenes if s not in known]
    if bad:
        raise UserError(f"--scenes: {', '.join(bad)}: not a {dataset} scene ({', '.join(known)})")
    base_url = base_url or os.environ.get(BASE_URL_ENV) or None
    path = verified_archive(archive, root, base_url, say)
    return extract_scenes(path, archive, scenes, root)
