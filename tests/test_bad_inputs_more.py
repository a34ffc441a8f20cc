"""More bad inputs against `autoint` (see `test_bad_inputs`): nothing is written before the
checks pass, nothing already written is lost, and checkpoints are checked field by field.

Every case asserts the exit code, exactly one ``autoint: error:`` line naming the file or key,
no traceback, and that the run folder is byte-identical afterwards (or, for a fresh run, that
it was never created)."""

from __future__ import annotations

import os
import resource
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.training.checkpoint import list_checkpoints, load_checkpoint

from .test_bad_inputs import CLI, ENV, assert_one_error, snapshot, tiny_args
from .test_bad_inputs import run as run  # noqa: F401 — fixtures
from .test_bad_inputs import scene as scene  # noqa: F401
from .test_bad_inputs import trained as trained  # noqa: F401


def rewrite_all(run, change) -> None:
    """Apply ``change(state) -> state`` to every checkpoint of ``run`` (so none is usable)."""
    for path in list_checkpoints(run):
        torch.save(change(load_checkpoint(path)), path)


def first_weight(state: dict) -> str:
    return next(iter(state["model"]))


def mis_shaped(state):
    k = first_weight(state)
    state["model"][k] = torch.zeros(3, 3)
    return state


def missing_weight(state):
    del state["model"][first_weight(state)]
    return state


def extra_weight(state):
    state["model"]["bogus.weight"] = torch.zeros(2)
    return state


def nan_weight(state):
    k = first_weight(state)
    state["model"][k] = torch.full_like(state["model"][k], float("nan"))
    return state


def field(key, value):
    def change(state):
        state[key] = value
        return state

    return change


def truncate(run):
    for path in list_checkpoints(run):
        path.write_bytes(path.read_bytes()[:100])


def foreign(run):
    rewrite_all(run, field("config", {"model": "nerf"}))


def pickled(run):
    import pickle

    for path in list_checkpoints(run):
        path.write_bytes(pickle.dumps({"model": {}, "step": 1}))


CHECKPOINT_CASES = [  # (id, spoil(run), names in the line)
    ("truncated", truncate, ["step-", "truncated"]),
    ("foreign model", foreign, ["step-", "model"]),
    ("pickled", pickled, ["step-"]),
    ("mis-shaped weight", lambda r: rewrite_all(r, mis_shaped), ["step-", "model:", "needs"]),
    ("missing weight", lambda r: rewrite_all(r, missing_weight), ["model: missing weight"]),
    ("extra weight", lambda r: rewrite_all(r, extra_weight), ["bogus.weight"]),
    ("list for weights", lambda r: rewrite_all(r, field("model", [1, 2])), ["model:"]),
    ("string for weights", lambda r: rewrite_all(r, field("model", "w")), ["model:"]),
    ("NaN weight", lambda r: rewrite_all(r, nan_weight), ["not finite"]),
    ("generator", lambda r: rewrite_all(r, field("generator", "x")), ["generator"]),
    (
        "short generator",
        lambda r: rewrite_all(r, field("generator", torch.zeros(3, dtype=torch.uint8))),
        ["generator"],
    ),  # noqa: E501
    ("torch_rng", lambda r: rewrite_all(r, field("torch_rng", [1])), ["torch_rng"]),
    ("step", lambda r: rewrite_all(r, field("step", "four")), ["step:"]),
    ("negative step", lambda r: rewrite_all(r, field("step", -3)), ["step:"]),
    ("train_seconds", lambda r: rewrite_all(r, field("train_seconds", "x")), ["train_seconds"]),
    (
        "NaN train_seconds",
        lambda r: rewrite_all(r, field("train_seconds", float("nan"))),
        ["train_seconds"],
    ),  # noqa: E501
    ("optimizer", lambda r: rewrite_all(r, field("optimizer", [])), ["optimizer"]),
]


@pytest.mark.parametrize(
    "spoil,names", [c[1:] for c in CHECKPOINT_CASES], ids=[c[0] for c in CHECKPOINT_CASES]
)
def test_refused_resume_changes_nothing(spoil, names, scene, run, capsys):  # noqa: F811
    """A resume with a new allow-listed value (train.steps) refused for its checkpoint leaves
    config.yaml (values and stamp) and everything else byte-identical."""
    spoil(run)
    before = snapshot(run)
    rc = main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=8")])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(run) == before


RENDER_CASES = [c for c in CHECKPOINT_CASES if c[0] not in ("generator", "short generator",
                "torch_rng", "train_seconds", "NaN train_seconds", "optimizer")]  # fmt: skip


@pytest.mark.parametrize("command", ["render", "eval"])
@pytest.mark.parametrize(
    "spoil,names", [c[1:] for c in RENDER_CASES], ids=[c[0] for c in RENDER_CASES]
)
def test_render_and_eval_check_the_checkpoint(command, spoil, names, run, capsys):  # noqa: F811
    spoil(run)
    before = snapshot(run)
    extra = ["--lpips", "none"] if command == "eval" else ["--limit", "1"]
    rc = main([command, str(run), *extra])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(run) == before


def test_restart_with_a_missing_dataset_loses_nothing(run, tmp_path, capsys):  # noqa: F811
    before = snapshot(run)
    missing = tmp_path / "no-such-scene"
    rc = main(["train", "--run-dir", str(run), "--restart", *tiny_args(missing)])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "no-such-scene")
    assert snapshot(run) == before
    assert list_checkpoints(run)


def test_bad_dataset_keeps_a_folders_own_config(tmp_path, capsys):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.yaml").write_text("name: mine  # my own file\n")
    before = snapshot(folder)
    rc = main(["train", "--run-dir", str(folder), *tiny_args(tmp_path / "nowhere")])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "nowhere")
    assert snapshot(folder) == before
    assert sorted(p.name for p in folder.iterdir()) == ["config.yaml"]


def test_diverging_run_keeps_a_folders_own_config(scene, tmp_path, capsys):  # noqa: F811
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "config.yaml").write_text("name: mine  # my own file\n")
    before = snapshot(folder)
    args = tiny_args(scene, "train.steps=20", "train.lr=1e30", "train.ckpt_every=100")
    rc = main(["train", "--run-dir", str(folder), *args])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "diverged")
    assert snapshot(folder) == before
    assert sorted(p.name for p in folder.iterdir()) in (["config.yaml"], [".lock", "config.yaml"])


@pytest.mark.parametrize("device", ["bogus", "cuda:99"])
def test_bad_device_writes_nothing(device, scene, tmp_path, capsys):  # noqa: F811
    new = tmp_path / "new"
    rc = main(["train", "--run-dir", str(new), *tiny_args(scene), "--device", device])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "device")
    assert not new.exists()


def test_file_size_limit_on_a_fresh_run_writes_nothing(scene, tmp_path):  # noqa: F811
    new = tmp_path / "new"

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    done = subprocess.run(
        [*CLI, "train", "--run-dir", str(new), *tiny_args(scene)],
        capture_output=True,
        text=True,
        env=ENV,
        preexec_fn=small_files,
        timeout=300,
    )
    assert done.returncode == 2, done.stderr
    assert_one_error(done.stderr, "cannot write checkpoint", "File too large")
    assert not new.exists()


def test_sigterm_while_setting_up_leaves_no_folder(scene, tmp_path, monkeypatch, capsys):  # noqa: F811
    """SIGTERM once the folder is being set up (here: while the trainer is built, where the
    heavy imports and allocations are) is an exit 143 with the folder taken back."""
    from autoint_cli import runs

    real = runs.Trainer

    def terminated(*a, **k):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
        return real(*a, **k)

    monkeypatch.setattr(runs, "Trainer", terminated)
    new = tmp_path / "new"
    previous = signal.getsignal(signal.SIGTERM)
    try:
        rc = main(["train", "--run-dir", str(new), *tiny_args(scene)])
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    assert rc == 143
    assert "Traceback" not in capsys.readouterr().err
    assert not new.exists()


def test_sigterm_before_the_folder_is_touched(scene, tmp_path):  # noqa: F811
    """SIGTERM at any moment before the folder step (here: at once, while Python imports)
    leaves nothing: the folder is the last thing start-up creates."""
    new = tmp_path / "new"
    proc = subprocess.Popen([*CLI, "train", "--run-dir", str(new), *tiny_args(scene)], env=ENV)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) in (-signal.SIGTERM, 143)
    assert not new.exists()
    shutil.rmtree(new, ignore_errors=True)


# -- every value bounded ------------------------------------------------------------------------

BIG = "1000000000000"
BOUND_CASES = [  # (--set item, names in the line)
    *[(f"data.{k}={BIG}", [f"data.{k}", "needs about", "this machine has"])
      for k in ("builtin_size", "builtin_views")],
    *[(f"field.{k}={BIG}", [f"field.{k}", "needs about", "for the weights"])
      for k in ("width", "layers", "position_bands", "orientation_bands", "sampler.width",
                "sampler.layers")],
    ("field.width=1000000000000000000000000000000", ["field.width", "needs about"]),
    (f"train.rays_per_step={BIG}", ["train.rays_per_step", "needs about"]),
    (f"train.threads={BIG}", ["train.threads", "per CPU core"]),
    ("train.seed=-1", ["train.seed", "2**63-1"]),
    (f"train.seed={2**64}", ["train.seed", "2**63-1"]),
    ("train.lr=1e39", ["train.lr", "float32"]),
    ("field.sampler.lr_scale=1e300", ["field.sampler.lr_scale", "float32"]),
    ("render.fps=1000000000000", ["render.fps", "≤"]),
    ("field.sampler.kind=quantile", None),  # placeholder, replaced below
]  # fmt: skip
BOUND_CASES[-1] = (
    "field.train_sections_max=2",
    ["field.train_sections_max"],
    ["field.sampler.kind=quantile", "field.train_sections_min=4"],
)
BOUND_CASES = [c if len(c) == 3 else (*c, []) for c in BOUND_CASES]
NERF = [f"nerf.{k}" for k in ("width", "layers", "position_bands", "direction_bands",
                              "samples")]  # fmt: skip


@pytest.mark.parametrize("item,names,extra", BOUND_CASES, ids=[c[0] for c in BOUND_CASES])
def test_sizes_are_bounded(item, names, extra, scene, tmp_path, capsys):  # noqa: F811
    new = tmp_path / "new"
    args = tiny_args(scene, *extra, item)
    rc = main(["train", "--run-dir", str(new), *args])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert not new.exists()


@pytest.mark.parametrize("key", NERF)
def test_nerf_sizes_are_bounded(key, scene, tmp_path, capsys):  # noqa: F811
    new = tmp_path / "new"
    rc = main(["train", "--run-dir", str(new), *tiny_args(scene, "model=nerf", f"{key}={BIG}")])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, key, "needs about")
    assert not new.exists()


# -- the scene cache: entries checked by content, rebuilt with a note -------------------------


@pytest.fixture
def cached(tmp_path, monkeypatch):
    """A 16-px Blender scene loaded once into a private cache: (root, entry, reference)."""
    from autoint_cli.data import builtin
    from autoint_cli.data.blender import load_blender

    builtin.write_blender(tmp_path / "scene", 16, views=3, test_views=1, seed=4, n_samples=32)
    monkeypatch.setenv("AUTOINT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("AUTOINT_SCENE_CACHE", "1")
    ref = load_blender(tmp_path / "scene", factor=2).images
    (entry,) = (tmp_path / "cache" / "scenes").glob("*.npz")
    return tmp_path / "scene", entry, ref


def _as_directory(entry):
    entry.unlink()
    entry.mkdir()


@pytest.mark.parametrize(
    "spoil,why",
    [
        (lambda e: np.savez(e, images=np.zeros((5, 2, 2, 3), np.float32)), "shape"),
        (lambda e: np.savez(e, images=np.full((5, 8, 8, 3), np.nan, np.float32)), "finite"),
        (lambda e: np.savez(e, images=np.zeros((5, 8, 8, 3), np.float64)), "float32"),
        (_as_directory, "not a file"),
    ],
    ids=["wrong shape", "all NaN", "float64", "directory"],
)
def test_bad_cache_entry_is_rebuilt(spoil, why, cached, capsys):
    from autoint_cli.data.blender import load_blender

    root, entry, ref = cached
    spoil(entry)
    again = load_blender(root, factor=2).images
    np.testing.assert_array_equal(again, ref)  # decoded anew, not the planted arrays
    err = capsys.readouterr().err
    assert "autoint: note: scene cache entry" in err and why in err, err
    assert "autoint: error" not in err
    with np.load(entry, allow_pickle=False) as z:  # rewritten whole
        np.testing.assert_array_equal(z["images"], ref)


def test_cache_size_limit_not_a_number(cached, monkeypatch, tmp_path, capsys):  # noqa: F811
    root, _, _ = cached
    monkeypatch.setenv("AUTOINT_SCENE_CACHE_MAX_MB", "abc")
    new = tmp_path / "new"
    rc = main(["train", "--run-dir", str(new), *tiny_args(root)])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "AUTOINT_SCENE_CACHE_MAX_MB", "abc")
    assert not new.exists()


# -- malformed dataset files: one line naming the file and key --------------------------------


def edit_transforms(change):
    def spoil(root):
        import json

        for js in root.glob("transforms_*.json"):
            meta = json.loads(js.read_text())
            change(meta)
            js.write_text(json.dumps(meta))

    return spoil


def set_key(key, value):
    return edit_transforms(lambda meta: meta.__setitem__(key, value))


def poses_file(make):
    def spoil(root):
        path = root / "poses_bounds.npy"
        n = np.load(path).shape[0]
        np.save(path, make(n))

    return spoil


def zero_poses(n):
    arr = np.zeros((n, 17))
    arr[:, 15:] = [1.0, 5.0]  # valid depth bounds: only the poses are degenerate
    return arr


DATA_CASES = [  # (id, format, spoil(root), names in the line)
    ("bounding_box of 3", "blender", set_key("bounding_box", [1, 2, 3]), ["bounding_box"]),
    ("bounding_box a word", "blender", set_key("bounding_box", "big"), ["bounding_box"]),
    ("w a word", "blender", set_key("w", "abc"), ["'w'", "abc"]),
    ("w zero", "blender", set_key("w", 0), ["'w'"]),
    ("poses of strings", "llff", poses_file(lambda n: np.full((n, 17), "x")), ["poses_bounds"]),
    (
        "structured poses",
        "llff",
        poses_file(lambda n: np.zeros(n, dtype=[("a", "f8", (17,))])),
        ["poses_bounds"],
    ),
    ("all-zero poses", "llff", poses_file(zero_poses), ["poses_bounds", "not a rotation"]),
]


@pytest.mark.parametrize(
    "fmt,spoil,names", [c[1:] for c in DATA_CASES], ids=[c[0] for c in DATA_CASES]
)
def test_malformed_dataset_is_one_line(fmt, spoil, names, scene_copy, tmp_path, capsys):
    root = scene_copy(fmt)
    spoil(root)
    new = tmp_path / "new"
    rc = main(["train", "--run-dir", str(new), *tiny_args(root)])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert not new.exists()


# -- command-line arguments: one line, exit 2, nothing written ----------------------------------


def _file(tmp):
    (tmp / "afile").write_text("x")
    return tmp / "afile"


ARG_CASES = [  # (id, argv builder(tmp), names in the line)
    ("demo --steps 0", lambda t: ["demo", "--steps", "0", "--run-dir", str(t / "new")],
     ["--steps"]),
    ("experiment --threads", lambda t: ["experiment", "1d", "--threads", BIG,
                                        "--out", str(t / "new")], ["--threads"]),
    ("experiment --out a file", lambda t: ["experiment", "1d", "--out", str(_file(t))],
     ["--out", "is a file"]),
    ("experiment --out below a file", lambda t: ["experiment", "1d", "--out",
                                                 str(_file(t) / "x")], ["--out"]),
    ("make-scene --size", lambda t: ["make-scene", str(t / "new"), "--size", "1000000000"],
     ["--size"]),
    ("make-scene --views", lambda t: ["make-scene", str(t / "new"), "--views", BIG], ["--views"]),
    *[(f"reproduce {flag} {v}", lambda t, flag=flag, v=v: ["reproduce", "--dry-run", "--out",
       str(t / "new"), flag, v], [flag])
      for flag, v in (("--every", "0"), ("--gpus-per-task", "0"), ("--cpus-per-task", "-1"),
                      ("--parallel", "0"))],
    *[(f"reproduce --set {item}", lambda t, item=item: ["reproduce", "--dry-run", "--out",
       str(t / "new"), "--set", item], names)
      for item, names in (("bogus.key=1", ["bogus"]), ("field.width=0", ["field.width"]),
                          ("novalue", ["novalue"]))],
]  # fmt: skip


@pytest.mark.parametrize("build,names", [c[1:] for c in ARG_CASES], ids=[c[0] for c in ARG_CASES])
def test_bad_arguments(build, names, tmp_path, capsys):
    argv = build(tmp_path)
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert not (tmp_path / "new").exists()
