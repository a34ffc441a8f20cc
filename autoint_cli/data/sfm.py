"""Structure from motion with a retry schedule, run in a child process.

**The schedule.** COLMAP's defaults fail on some captures that it registers with one setting
changed: small forward-facing captures, whose views are close together, find no initial pair
whose points are triangulated at 16°; small or low-contrast images give SIFT too few features.
When a run builds no model or registers under :data:`ENOUGH` of the images, the next step of
:func:`schedule` relaxes one thing, and the best model of all the runs is kept:

1. the initial pair's minimum triangulation angle 16° → 8° → 4° (the matches are re-used);
2. then new features: twice as many, SIFT's peak threshold a third lower (fainter blobs), and
   images under 1000 px upsampled ×2 (bicubic) before SIFT, mapped at the lowest angle; the
   model is scaled back to the images' own size. On fern at 504×378 with a tenth of its
   contrast (``scripts/hazy_capture.py``) the defaults build no model and this step registers
   all 20 views, within 0.7 % / 0.3° / 2.2 % of the published centres / rotations / focal.

**The child process.** COLMAP's C++ neither returns to Python for minutes (matching) nor lets
a SIGTERM through cleanly (glog prints a stack trace). It runs in a child of its own session,
its output in ``work/colmap.log`` (or on the terminal with ``verbose``); progress, notes and
the result come back as JSON lines on a pipe. A stop (SIGTERM, Ctrl-C) of the parent kills the
child, so the caller can remove its work folder and exit at once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from .colmap import Note, ReportPhase, _quiet, largest_model, require_pycolmap, show_colmap_log

#: a run that registers at least this share of the images ends the schedule
ENOUGH = 0.9
#: images smaller than this (longest side, px) are upsampled on the last retry
SMALL_IMAGE = 1000


@dataclass(frozen=True)
class Settings:
    """One structure-from-motion attempt: ``min_tri_angle`` (degrees, the initial pair's),
    ``max_features`` and ``peak_threshold`` (SIFT), ``upsample`` (images enlarged by this
    integer factor for SIFT and mapping; the model is scaled back)."""

    min_tri_angle: float = 16.0
    max_features: int = 8192
    peak_threshold: float = 0.02 / 3  # COLMAP's default: 0.02 / octave resolution (3)
    upsample: int = 1

    def changes(self, before: Settings) -> str:
        """What differs from ``before``, for the retry's one line."""
        labels = {
            "min_tri_angle": ("initial-pair triangulation angle", "{:g}°"),
            "max_features": ("SIFT features", "{}"),
            "peak_threshold": ("SIFT peak threshold", "{:.4f}"),
            "upsample": ("images upsampled", "×{}"),
        }
        parts = []
        for key, (label, fmt) in labels.items():
            a, b = getattr(before, key), getattr(self, key)
            if a != b:
                parts.append(f"{label} {fmt.format(a)} → {fmt.format(b)}")
        return ", ".join(parts)


def schedule(first: Settings, image_size: tuple[int, int]) -> list[Settings]:
    """The attempts, in order: ``first``, then the angle halved down to 4°, then new features
    (see the module docstring). ``image_size`` (width, height) decides the upsampling.

    Example::

        [s.min_tri_angle for s in schedule(Settings(), (504, 378))]  # [16.0, 8.0, 4.0, 4.0]
        schedule(Settings(), (504, 378))[-1].upsample  # 2
    """
    out = [first]
    angle = first.min_tri_angle
    while angle / 2 >= 4 - 1e-9:
        angle /= 2
        out.append(dataclasses.replace(out[-1], min_tri_angle=angle))
    out.append(
        dataclasses.replace(
            out[-1],
            max_features=2 * first.max_features,
            peak_threshold=first.peak_threshold * 2 / 3,
            upsample=2 * first.upsample if max(image_size) < SMALL_IMAGE else first.upsample,
        )
    )
    return out


def upsampled(image_dir: Path, names: Sequence[str], factor: int, out: Path) -> Path:
    """``names`` of ``image_dir`` enlarged ``factor`` times (bicubic) in ``out``. Pixel
    centres keep COLMAP's convention (continuous coordinates scale by exactly ``factor``)."""
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        with Image.open(image_dir / name) as im:
            big = im.convert("RGB").resize((im.width * factor, im.height * factor), Image.BICUBIC)
        big.save(out / name)
    return out


def scaled_back(rec, factor: int) -> None:
    """A model of images enlarged ``factor`` times, in place, made that of the originals."""
    import numpy as np

    for cam in rec.cameras.values():
        cam.rescale(cam.width // factor, cam.height // factor)
    for im in rec.images.values():
        for p in im.points2D:
            p.xy = np.asarray(p.xy) / factor


def _features(pycolmap, db, image_dir, names, camera_model, threads, s: Settings, progress):
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.sift.max_num_features = s.max_features
    extraction.sift.peak_threshold = s.peak_threshold
    # Batches only so the user sees a count; after the first, the batches reuse its camera.
    step = max(1, min(16, len(names) // 10 or 1))
    for start in range(0, len(names), step):
        progress("features", start, len(names))
        pycolmap.extract_features(
            db,
            image_dir,
            image_names=list(names[start : start + step]),
            camera_mode=pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
        reader.existing_camera_id = 1
    progress("features", len(names), len(names))


def _match(pycolmap, db, names, matcher, threads, progress, note) -> None:
    with contextlib.closing(pycolmap.Database.open(db)) as d:
        no_features = [
            im.name for im in d.read_all_images() if d.num_keypoints_for_image(im.image_id) == 0
        ]
    if no_features:
        note(f"no features found in {len(no_features)} image(s): {', '.join(no_features)}")
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    # exhaustive: every pair; sequential: each image with its next few (counted per image)
    count = len(names) * (len(names) - 1) // 2 if matcher == "exhaustive" else len(names)
    progress("matching", 0, count)
    cpu = pycolmap.Device.cpu
    if matcher == "sequential":
        pycolmap.match_sequential(db, matching_options=matching, device=cpu)
    else:
        pycolmap.match_exhaustive(db, matching_options=matching, device=cpu)
    with contextlib.closing(pycolmap.Database.open(db)) as d:
        verified = d.num_verified_image_pairs()
    progress("matching", count, count)
    note(f"{verified} image pairs share verified matches")


def _map(pycolmap, db, image_dir, sparse, n, threads, seed, angle, phase, progress) -> dict:
    options = pycolmap.IncrementalPipelineOptions()
    options.num_threads = threads
    options.random_seed = seed
    options.min_model_size = 3
    options.mapper.init_min_tri_angle = angle
    registered = [0]

    def registered_one(count: int = 1) -> None:
        registered[0] += count
        progress(phase, min(registered[0], n), n)

    progress(phase, 0, n)
    sparse.mkdir(parents=True, exist_ok=True)
    return pycolmap.incremental_mapping(
        db,
        image_dir,
        sparse,
        options,
        initial_image_pair_callback=lambda: registered_one(2),
        next_image_callback=registered_one,
    )


def run_sfm(
    image_dir: Path,
    work: Path,
    names: Sequence[str],
    camera_model: str = "SIMPLE_RADIAL",
    matcher: str = "exhaustive",
    threads: int = -1,
    seed: int = 0,
    first: Settings = Settings(),
    retry: bool = True,
    image_size: tuple[int, int] = (0, 0),
    progress: ReportPhase = _quiet,
    note: Note = _quiet,
):
    """COLMAP on the CPU in this process: SIFT features, exhaustive or sequential matching,
    incremental mapping, and with ``retry`` the :func:`schedule` until a run registers
    :data:`ENOUGH` of ``names``. One camera is shared by all images. Returns (the model with
    most registered images, the :class:`Settings` that built it); ``UserError`` when no run
    built one."""
    pycolmap = require_pycolmap()
    steps = schedule(first, image_size) if retry else [first]
    best, best_settings, done, db = None, first, None, None
    for k, s in enumerate(steps):
        features = (s.max_features, s.peak_threshold, s.upsample)
        if k:
            count = best.num_reg_images() if best is not None else 0
            note(
                f"retry {k} of {len(steps) - 1} (registered {count} of {len(names)}): "
                f"{s.changes(steps[k - 1])}"
            )
        if features != done:  # new features and matches; a new angle re-uses them
            db = work / f"database-{k}.db"
            images = image_dir
            if s.upsample > 1:
                images = upsampled(image_dir, names, s.upsample, work / f"upsampled-{k}")
            _features(pycolmap, db, images, names, camera_model, threads, s, progress)
            _match(pycolmap, db, names, matcher, threads, progress, note)
            done = features
        phase = "mapping" if not k else f"mapping, retry {k}"
        models = _map(
            pycolmap,
            db,
            images,
            work / f"sparse-{k}",
            len(names),
            threads,
            seed,
            s.min_tri_angle,
            phase,
            progress,
        )
        if models:
            model = largest_model(models, image_dir, note if len(models) > 1 else _quiet)
            progress(phase, model.num_reg_images(), len(names))
            if s.upsample > 1:
                scaled_back(model, s.upsample)
            if best is None or model.num_reg_images() > best.num_reg_images():
                best, best_settings = model, s
        if best is not None and best.num_reg_images() >= ENOUGH * len(names):
            break
    if best is None:
        tried = f" with any of {len(steps)} settings" if retry else " (--no-retry)"
        raise UserError(
            f"{image_dir}: COLMAP built no model{tried}: too little overlap or texture "
            "between the views (more images, closer together, sharper)"
        )
    return best, best_settings


# ------------------------------------------------------------------------------- child process


def _send(fd: int, **message) -> None:
    os.write(fd, (json.dumps(message) + "\n").encode())


def worker(spec: dict, fd: int) -> int:
    """The child's side: run :func:`run_sfm` from ``spec``, write the model to
    ``spec['out']``, report on ``fd``."""
    from PIL import Image  # noqa: F401 — before pycolmap (its bundled zlib would serve PIL)

    show_colmap_log(spec["verbose"])
    try:
        model, used = run_sfm(
            Path(spec["image_dir"]),
            Path(spec["work"]),
            spec["names"],
            spec["camera_model"],
            spec["matcher"],
            spec["threads"],
            spec["seed"],
            Settings(**spec["settings"]),
            spec["retry"],
            tuple(spec["image_size"]),
            progress=lambda *a: _send(fd, progress=a),
            note=lambda text: _send(fd, note=text),
        )
    except UserError as e:
        _send(fd, error=str(e))
        return 2
    out = Path(spec["out"])
    out.mkdir(parents=True, exist_ok=True)
    model.write(str(out))
    _send(fd, done=dataclasses.asdict(used))
    return 0


def run_sfm_child(
    image_dir: Path,
    work: Path,
    names: Sequence[str],
    camera_model: str = "SIMPLE_RADIAL",
    matcher: str = "exhaustive",
    threads: int = -1,
    seed: int = 0,
    first: Settings = Settings(),
    retry: bool = True,
    image_size: tuple[int, int] = (0, 0),
    verbose: bool = False,
    progress: ReportPhase = _quiet,
    note: Note = _quiet,
):
    """:func:`run_sfm` in a child process (see the module docstring); the same result. A
    signal in this process (KeyboardInterrupt, or what its SIGTERM handler raises) kills the
    child before it propagates."""
    pycolmap = require_pycolmap()
    out = work / "sfm-model"
    spec = {
        "image_dir": str(image_dir),
        "work": str(work),
        "names": list(names),
        "camera_model": camera_model,
        "matcher": matcher,
        "threads": threads,
        "seed": seed,
        "settings": dataclasses.asdict(first),
        "retry": retry,
        "image_size": list(image_size),
        "verbose": verbose,
        "out": str(out),
    }
    package_root = str(Path(__file__).resolve().parents[2])  # this autoint_cli, not another
    env = os.environ | {
        "PYTHONPATH": os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")])
    }
    log_path = work / "colmap.log"
    read, write = os.pipe()
    with open(log_path, "wb") as log:
        sink = None if verbose else log
        proc = subprocess.Popen(
            [sys.executable, "-m", "autoint_cli.data.sfm", json.dumps(spec), str(write)],
            stdin=subprocess.DEVNULL,
            stdout=sink,
            stderr=sink,
            pass_fds=(write,),
            start_new_session=True,  # the terminal's Ctrl-C reaches us, and we stop the child
            env=env,
        )
    os.close(write)
    used, error = None, None
    try:
        with os.fdopen(read) as messages:
            for line in messages:
                m = json.loads(line)
                if "progress" in m:
                    progress(*m["progress"])
                elif "note" in m:
                    note(m["note"])
                elif "error" in m:
                    error = m["error"]
                elif "done" in m:
                    used = Settings(**m["done"])
        code = proc.wait()
    finally:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if error is not None:
        raise UserError(error)
    if code != 0 or used is None:
        how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit status {code}"
        last = [ln for ln in log_path.read_text(errors="replace").splitlines() if ln.strip()]
        raise UserError(
            f"{image_dir}: COLMAP stopped ({how}): {last[-1] if last else 'no output'}"
            " (run again with --verbose to see its log)"
        )
    return pycolmap.Reconstruction(str(out)), used


if __name__ == "__main__":
    sys.exit(worker(json.loads(sys.argv[1]), int(sys.argv[2])))
