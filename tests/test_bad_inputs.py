"""Bad inputs and faults against `autoint`, table-driven.

Every case asserts: the exit code, exactly one ``autoint: error:`` line that names the file or
key, no traceback, and that the files already in the run folder are byte-identical afterwards.
CLI cases run in-process (`main(argv)`); locks, signals, `ulimit -f` and a read-only folder use
subprocesses."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from autoint_cli.cli.main import main
from autoint_cli.training.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint
from autoint_cli.training.run import scene_source
from autoint_cli.training.trainer import Interrupted, Trainer

from .test_training import TINY, tiny_cfg

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
CLI = [sys.executable, "-m", "autoint_cli.cli.main"]


def sets(*items: str) -> list[str]:
    return [x for item in items for x in ("--set", item)]


def tiny_args(scene, *extra: str) -> list[str]:
    return sets(f"data.path={scene}", "device=cpu", "train.threads=1", *TINY, *extra)


def snapshot(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (the lock file holds the last writer's pid)."""
    if not folder.exists():
        return {}
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def assert_one_error(err: str, *names: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("autoint: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    for name in names:
        assert name in lines[0], (name, lines[0])
    return lines[0]


# -- fixtures -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene(written):
    return written["root"] / "blender"


@pytest.fixture(scope="module")
def trained(scene, tmp_path_factory):
    """A run trained for 4 steps (checkpoints at 2 and 4), copied per test."""
    run = tmp_path_factory.mktemp("trained") / "run"
    args = [
        "train",
        "--run-dir",
        str(run),
        *tiny_args(scene, "train.steps=4", "train.ckpt_every=2"),
    ]
    assert main(args) == 0
    return run


@pytest.fixture
def run(trained, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(trained, copy)
    return copy


class Evil:
    """A pickle that would create ``marker`` when unpickled."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def plant(path: Path, obj, legacy: bool = False) -> None:
    if legacy:
        path.write_bytes(pickle.dumps(obj))
    else:
        torch.save(obj, path)


def nan_checkpoint(run: Path) -> None:
    """Overwrite the latest checkpoint with one whose weights hold NaN."""
    path = latest_checkpoint(run)
    state = load_checkpoint(path)
    name = next(iter(state["model"]))
    state["model"][name] = torch.full_like(state["model"][name], float("nan"))
    torch.save(state, path)


# -- the table ----------------------------------------------------------------------------------
# (id, argv builder(scene, run, tmp) -> argv, names the error line must contain, exit code).
# `run` is a fresh copy of a trained run; `tmp` a fresh empty folder.

FRESH = "fresh"  # marker: the case trains into tmp/new (must not be created)


def train_set(*items):
    return lambda scene, run, tmp: [
        "train",
        "--run-dir",
        str(tmp / "new"),
        *tiny_args(scene, "train.steps=2", *items),
    ]


def train_file(text: str | bytes, *names):
    def build(scene, run, tmp):
        cfg = tmp / "bad.yaml"
        cfg.write_bytes(text if isinstance(text, bytes) else text.encode())
        return ["train", str(cfg), "--run-dir", str(tmp / "new"), *tiny_args(scene)]

    return build


CONFIG_VALUES = [
    ("width=0", "field.width=0", "field.width"),
    ("width<0", "field.width=-4", "field.width"),
    ("layers=0", "field.layers=0", "field.layers"),
    ("position_bands=-1", "field.position_bands=-1", "field.position_bands"),
    ("orientation_bands=-1", "field.orientation_bands=-1", "field.orientation_bands"),
    ("sampler_layers=0", "field.sampler.layers=0", "field.sampler.layers"),
    ("sampler_width=0", "field.sampler.width=0", "field.sampler.width"),
    ("samples_per_section huge", "field.samples_per_section=100000", "samples_per_section"),
    ("n_sections=257", "field.n_sections=257", "field.n_sections"),
    ("ckpt_every=0", "train.ckpt_every=0", "train.ckpt_every"),
    ("log_every=0", "train.log_every=0", "train.log_every"),
    ("threads=-1", "train.threads=-1", "train.threads"),
    ("keep_checkpoints=-1", "train.keep_checkpoints=-1", "train.keep_checkpoints"),
    ("keep_checkpoints=0", "train.keep_checkpoints=0", "train.keep_checkpoints"),
    ("val_every=-1", "train.val_every=-1", "train.val_every"),
    ("val_views=0", "data.val_views=0", "data.val_views"),
    ("lr=inf", "train.lr=.inf", "train.lr"),
    ("lr=nan", "train.lr=.nan", "train.lr"),
    ("lr=-1", "train.lr=-1", "train.lr"),
    ("lr=abc", "train.lr=abc", "train.lr"),
    ("lr_decay_steps=-1", "train.lr_decay_steps=-1", "train.lr_decay_steps"),
    ("max_minutes=nan", "train.max_minutes=nan", "train.max_minutes"),
    ("render.chunk=0", "render.chunk=0", "render.chunk"),
    ("render.fps=0", "render.fps=0", "render.fps"),
    ("builtin_size=0", "data.builtin_size=0", "data.builtin_size"),
    ("steps=0", "train.steps=0", "train.steps"),
    ("unknown key", "train.stepz=3", "train.stepz"),
    ("nerf.layers=0", "nerf.layers=0", "nerf.layers"),
]
# a model's section is checked in runs of that model (other models' sections are ignored)
MODEL_OF = {"nerf.layers": "model=nerf"}
CASES = [
    (f"config {n}", train_set(*filter(None, [MODEL_OF.get(name), item])), [name], 2)
    for n, item, name in CONFIG_VALUES
]

CASES += [
    ("yaml not UTF-8", train_file(b"train:\n  lr: 1e-3 # \xff\xfe\n"), ["bad.yaml", "UTF-8"], 2),
    (
        "yaml duplicate key",
        train_file("train:\n  lr: 1e-3\ntrain:\n  steps: 3\n"),
        ["bad.yaml:3"],
        2,
    ),
    (
        "yaml duplicate nested key",
        train_file("train:\n  lr: 1e-3\n  lr: 1e-2\n"),
        ["bad.yaml:3", "duplicate key 'lr'"],
        2,
    ),
    ("yaml top-level list", train_file("- 1\n- 2\n"), ["bad.yaml"], 2),
    ("yaml invalid", train_file("train: [1,\n"), ["bad.yaml"], 2),
    (
        "config is a folder",
        lambda scene, run, tmp: ["train", str(tmp), "--run-dir", str(tmp / "new")],
        ["is a folder"],
        2,
    ),
]


def dataset(kind: str):
    """A copy of the test scene with one fault."""

    def build(scene, run, tmp):
        bad = tmp / "scene"
        if kind == "file":
            bad.write_text("not a folder\n")
        elif kind.startswith("angle="):
            shutil.copytree(scene, bad)
            js = bad / "transforms_train.json"
            meta = json.loads(js.read_text())
            meta["camera_angle_x"] = json.loads(kind.partition("=")[2])
            js.write_text(json.dumps(meta))
        return ["train", "--run-dir", str(tmp / "new"), *tiny_args(bad, "train.steps=2")]

    return build


def llff(kind: str):
    def build(scene, run, tmp):
        bad = tmp / "llff"
        shutil.copytree(scene.parent / "llff", bad)
        npy = bad / "poses_bounds.npy"
        if kind == "text":
            np.savetxt(npy, np.load(npy))  # a text file under the .npy name
        else:
            arr = np.load(npy)
            arr[0, 3] = np.nan
            np.save(npy, arr)
        return ["train", "--run-dir", str(tmp / "new"), *tiny_args(bad, "train.steps=2")]

    return build


CASES += [
    ("dataset path is a file", dataset("file"), ["scene", "is a file"], 2),
    ("camera_angle_x 0", dataset("angle=0"), ["transforms_train.json", "camera_angle_x"], 2),
    ("camera_angle_x string", dataset('angle="wide"'), ["transforms_train.json", "'wide'"], 2),
    ("camera_angle_x > pi", dataset("angle=4"), ["camera_angle_x"], 2),
    ("poses_bounds text", llff("text"), ["poses_bounds.npy", "not a NumPy .npy file"], 2),
    ("poses_bounds NaN: plain ints", llff("nan"), ["poses_bounds.npy", "index (0, 3)"], 2),
]


def resume(*items, config=None):
    def build(scene, run, tmp):
        cfg = []
        if config is not None:
            cfg = [str(tmp / "other.yaml")]
            (tmp / "other.yaml").write_text(config)
        return ["train", *cfg, "--run-dir", str(run), *tiny_args(scene, *items)]

    return build


def with_run(fault, *argv):
    """Apply ``fault(run, tmp)`` then run ``argv`` (``RUN`` is replaced by the run folder)."""

    def build(scene, run, tmp):
        fault(run, tmp)
        return [str(run) if a == "RUN" else a for a in argv] + (
            tiny_args(scene) if argv[0] == "train" else []
        )

    return build


def truncate_all(run, tmp):
    for p in list_checkpoints(run):
        p.write_bytes(p.read_bytes()[:100])


def foreign(run, tmp):
    """Replace the latest checkpoint with one of a run of another width."""
    state = load_checkpoint(latest_checkpoint(run))
    state["config"]["field"]["width"] = 8
    state["model"] = {k: v[..., :1] for k, v in state["model"].items()}
    torch.save(state, latest_checkpoint(run))


def not_a_dict(run, tmp):
    torch.save([1, 2, 3], latest_checkpoint(run))


def no_config(run, tmp):
    (run / "config.yaml").unlink()


def evil(legacy: bool):
    def fault(run, tmp):
        plant(run / "checkpoints" / "step-99999999.pt", Evil(tmp / "MARKER"), legacy)

    return fault


def renders_file(run, tmp):
    (tmp / "out").write_text("a file\n")


CASES += [
    (
        "resume: other config file",
        resume(config="field:\n  activation: sine\n"),
        ["run", "field.activation"],
        2,
    ),
    ("resume: --set field.width", resume("field.width=32"), ["field.width", "--restart"], 2),
    ("resume: --set train.seed", resume("train.seed=7"), ["train.seed"], 2),
    ("resume: bad config value", resume("train.keep_checkpoints=-1"), ["keep_checkpoints"], 2),
    ("resume: foreign checkpoint", with_run(foreign, "train", "--run-dir", "RUN"), ["width"], 2),
    ("render: foreign checkpoint", with_run(foreign, "render", "RUN"), ["field.width"], 2),
    ("eval: foreign checkpoint", with_run(foreign, "eval", "RUN", "--lpips", "none"), ["width"], 2),
    (
        "resume: all checkpoints truncated",
        with_run(truncate_all, "train", "--run-dir", "RUN"),
        ["step-00000004.pt", "truncated"],
        2,
    ),
    (
        "render: all checkpoints truncated",
        with_run(truncate_all, "render", "RUN"),
        ["step-00000004.pt"],
        2,
    ),
    ("render: checkpoint not a dict", with_run(not_a_dict, "render", "RUN"), ["step-00000004"], 2),
    (
        "resume: checkpoints, no config",
        with_run(no_config, "train", "--run-dir", "RUN"),
        ["run"],
        2,
    ),
    ("render: no config", with_run(no_config, "render", "RUN"), ["not a run folder"], 2),
    ("render: NaN weights", with_run(lambda r, t: nan_checkpoint(r), "render", "RUN"), ["NaN"], 2),
    (
        "eval: NaN weights",
        with_run(lambda r, t: nan_checkpoint(r), "eval", "RUN", "--lpips", "none"),
        ["NaN"],
        2,
    ),
    (
        "resume: NaN weights",
        with_run(lambda r, t: nan_checkpoint(r), "train", "--run-dir", "RUN"),
        ["NaN"],
        2,
    ),
]
for legacy in (False, True):
    kind = "legacy pickle" if legacy else "torch zip"
    names = ["step-99999999.pt", "refused"] + ([] if legacy else ["posix.system"])
    CASES += [
        (f"render: malicious {kind}", with_run(evil(legacy), "render", "RUN"), names, 2),
        (
            f"eval: malicious {kind}",
            with_run(evil(legacy), "eval", "RUN", "--lpips", "none"),
            names,
            2,
        ),
        (
            f"resume: malicious {kind}",
            with_run(evil(legacy), "train", "--run-dir", "RUN"),
            names,
            2,
        ),
    ]


def flags(command, *argv):
    return with_run(lambda r, t: None, command, "RUN", *argv)


def out_file(command, *argv):
    def build(scene, run, tmp):
        renders_file(run, tmp)
        return [command, str(run), "--out", str(tmp / "out"), *argv]

    return build


CASES += [
    ("render --sections -1", flags("render", "--sections", "-1"), ["--sections"], 2),
    ("render --sections 0", flags("render", "--sections", "0"), ["--sections"], 2),
    ("render --sections 100000", flags("render", "--sections", "100000"), ["--sections"], 2),
    ("render --every 0", flags("render", "--every", "0"), ["--every"], 2),
    ("render --limit -1", flags("render", "--limit", "-1"), ["--limit"], 2),
    ("render --limit 0", flags("render", "--limit", "0"), ["--limit"], 2),
    ("render --out is a file", out_file("render"), ["--out", "is a file"], 2),
    ("eval --every 0", flags("eval", "--every", "0"), ["--every"], 2),
    ("eval --sections 0", flags("eval", "--sections", "0"), ["--sections"], 2),
    ("eval --sections 300", flags("eval", "--sections", "4,300"), ["--sections"], 2),
    ("eval --sections abc", flags("eval", "--sections", "abc"), ["--sections"], 2),
    ("eval --out is a file", out_file("eval", "--lpips", "none"), ["--out", "is a file"], 2),
    ("render: not a run", lambda s, r, t: ["render", str(t)], ["not a run folder"], 2),
    ("eval: not a run", lambda s, r, t: ["eval", str(t), "--lpips", "none"], ["not a run"], 2),
    (
        "render: no checkpoint yet",
        with_run(lambda r, t: shutil.rmtree(r / "checkpoints"), "render", "RUN"),
        ["no checkpoint"],
        2,
    ),
    ("eval --split path", flags("eval", "--split", "path"), ["--split", "invalid choice"], 2),
    ("render --every abc", flags("render", "--every", "abc"), ["--every"], 2),
    ("train --set without =", train_set("train.steps"), ["--set", "train.steps"], 2),
    ("train unknown flag", lambda s, r, t: ["train", "--bogus"], ["--bogus"], 2),
]


@pytest.mark.parametrize("build,names,code", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(build, names, code, scene, run, tmp_path, capsys):
    work = tmp_path / "work"
    work.mkdir()
    argv = build(scene, run, work)
    before = snapshot(run)
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    assert rc == code
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(run) == before  # nothing already in the run folder changed
    assert not (work / "new").exists()  # a rejected config creates no run folder
    assert not (work / "MARKER").exists()  # no planted pickle ran


def test_the_table_covers_enough_cases():
    assert len(CASES) >= 80, len(CASES)


# -- recoveries (exit 0) ------------------------------------------------------------------------


def test_truncated_latest_falls_back_to_the_newest_valid(scene, run, capsys):
    newest = latest_checkpoint(run)
    newest.write_bytes(newest.read_bytes()[:200])
    assert main(["render", str(run), "--limit", "1"]) == 0
    err = capsys.readouterr().err
    assert "autoint: note: skipped" in err and "step-00000002.pt" in err
    assert "step 2" in err
    args = ["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=5")]
    assert main(args) == 0
    assert "resuming" in capsys.readouterr().err
    assert [p.name for p in list_checkpoints(run)][-1] == "step-00000005.pt"


def test_stale_temp_files_are_removed_on_start(scene, run):
    stale = [run / ".tmp-abcconfig.yaml", run / "checkpoints" / ".tmp-xyzstep-00000006.pt"]
    for p in stale:
        p.write_bytes(b"half a file")
    assert main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=5")]) == 0
    assert not any(p.exists() for p in stale)


def test_resume_may_extend_steps_and_restart_starts_over(scene, run, capsys):
    assert main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=6")]) == 0
    assert load_checkpoint(latest_checkpoint(run))["step"] == 6
    assert "steps: 6" in (run / "config.yaml").read_text()
    (run / "renders").mkdir()
    args = ["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=3", "field.width=8")]
    assert main(args) == 2
    capsys.readouterr()
    assert main([*args, "--restart"]) == 0
    assert "training" in capsys.readouterr().err
    assert [p.name for p in list_checkpoints(run)] == ["step-00000002.pt", "step-00000003.pt"]
    assert not (run / "renders").exists()
    assert load_checkpoint(latest_checkpoint(run))["config"]["field"]["width"] == 8


def test_planted_checkpoint_runs_nothing(run, tmp_path, capsys):
    """The pickle really is live: plain pickle.loads would create the marker."""
    marker = tmp_path / "MARKER"
    pickle.loads(pickle.dumps(Evil(marker)))
    assert marker.exists()
    marker.unlink()
    plant(run / "checkpoints" / "step-99999999.pt", Evil(marker))
    for argv in (["render", str(run)], ["eval", str(run), "--lpips", "none"]):
        assert main(argv) == 2
        assert_one_error(capsys.readouterr().err, "refused")
    assert not marker.exists()


# -- divergence ---------------------------------------------------------------------------------


def test_divergence_keeps_the_last_finite_checkpoint(scene, tmp_path):
    cfg = tiny_cfg(scene, "train.steps=4", "train.ckpt_every=2", "device=cpu")
    trainer = Trainer(cfg, tmp_path, scene_source(cfg), torch.device("cpu"))
    trainer.fit()
    before = snapshot(tmp_path)
    longer = tiny_cfg(scene, "train.steps=10", "train.ckpt_every=1", "device=cpu")
    trainer = Trainer(longer, tmp_path, scene_source(longer), torch.device("cpu"))
    for group in trainer.opt.param_groups:
        group["lr"] = float("inf")  # what train.lr=.inf did before it was rejected
    with pytest.raises(Exception, match="diverged at step 5") as info:
        trainer.fit()
    assert "step-00000004.pt" in str(info.value)
    assert snapshot(tmp_path) == before
    state = load_checkpoint(latest_checkpoint(tmp_path))
    assert state["step"] == 4
    assert all(torch.isfinite(t).all() for t in state["model"].values())


def test_diverging_cli_run_stops_in_one_line_and_keeps_finite_checkpoints(scene, tmp_path, capsys):
    run = tmp_path / "run"
    extra = ("train.lr=1e30", "train.ckpt_every=1", "train.steps=30")
    assert main(["train", "--run-dir", str(run), *tiny_args(scene, *extra)]) == 2
    assert_one_error(capsys.readouterr().err, str(run), "diverged", "kept step-", "train.lr")
    assert list_checkpoints(run)  # the finite ones before the divergence
    for path in list_checkpoints(run):
        state = load_checkpoint(path)
        assert all(torch.isfinite(t).all() for t in state["model"].values()), path


# -- signals: stop at a step boundary -----------------------------------------------------------


def final_weights(folder):
    return load_checkpoint(latest_checkpoint(folder))["model"]


def test_interrupt_then_resume_is_bit_identical(scene, tmp_path):
    steps = ["train.steps=10", "train.ckpt_every=100", "train.log_every=1", "device=cpu"]
    cfg = tiny_cfg(scene, *steps)
    Trainer(cfg, tmp_path / "straight", scene_source(cfg), torch.device("cpu")).fit()

    def interrupt_at_4(log):
        if log.step == 4:
            os.kill(os.getpid(), signal.SIGINT)

    first = Trainer(cfg, tmp_path / "cut", scene_source(cfg), torch.device("cpu"))
    with pytest.raises(Interrupted):
        first.fit(on_log=interrupt_at_4)
    assert load_checkpoint(latest_checkpoint(tmp_path / "cut"))["step"] == 4
    resumed = Trainer(cfg, tmp_path / "cut", scene_source(cfg), torch.device("cpu"))
    assert resumed.step == 4
    resumed.fit()
    a, b = final_weights(tmp_path / "straight"), final_weights(tmp_path / "cut")
    for k in a:
        assert torch.equal(a[k], b[k]), k


def start_training(scene, run, *extra):
    args = [*CLI, "train", "--run-dir", str(run)]
    args += tiny_args(scene, "train.steps=100000", "train.log_every=1", *extra)
    return subprocess.Popen(
        args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV
    )


def wait_for(condition, seconds=120.0):
    deadline = time.time() + seconds
    while time.time() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    raise AssertionError("timed out")


def wait_for_steps(proc, n=3):
    """Read the plain log lines until step ``n`` was logged."""
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith(f"train: {n}/"):
            return seen
    raise AssertionError("".join(seen))


# -- one writer per run folder, SIGTERM, a second Ctrl-C ----------------------------------------


def test_two_writers_then_sigterm_saves_a_step_boundary(scene, tmp_path, capsys):
    """A second `train` into a training run is refused naming the holder's pid; render may read
    the run meanwhile; SIGTERM (what schedulers send) then stops the holder at a step boundary
    with a checkpoint and exit status 143, and the lock is free again."""
    run = tmp_path / "run"
    proc = start_training(scene, run, "train.ckpt_every=2")
    wait_for_steps(proc)
    wait_for(lambda: latest_checkpoint(run) is not None)
    args = ["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=100000")]
    assert main(args) == 2
    assert_one_error(capsys.readouterr().err, str(run), f"pid {proc.pid}", "in use")
    assert main(["render", str(run), "--limit", "1", "--out", str(tmp_path / "r")]) == 0
    proc.send_signal(signal.SIGTERM)
    err = proc.stderr.read()
    assert proc.wait(60) == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "SIGTERM: saved checkpoint at step" in err, err
    at = int(err.split("SIGTERM: saved checkpoint at step ")[1].split()[0])
    assert load_checkpoint(latest_checkpoint(run))["step"] == at  # not just the last even step
    assert main(["train", "--run-dir", str(run), *tiny_args(scene, f"train.steps={at}")]) == 0


def test_lock_of_a_killed_process_is_free(scene, run, capsys):
    """flock dies with its process: after kill -9 of the holder the folder is usable at once."""
    hold = (
        "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, b'%d' % os.getpid()); print(flush=True); "
        "time.sleep(600)"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", hold, str(run / ".lock")], stdout=subprocess.PIPE, text=True
    )
    holder.stdout.readline()
    args = ["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=4")]
    assert main(args) == 2
    assert_one_error(capsys.readouterr().err, f"pid {holder.pid}")
    holder.kill()
    holder.wait()
    holder.stdout.close()
    assert main(args) == 0
    assert (run / ".lock").read_text().strip() == str(os.getpid())


def test_second_ctrl_c_exits_without_traceback(scene, tmp_path):
    run = tmp_path / "run"
    proc = start_training(scene, run, "train.ckpt_every=100000")
    wait_for_steps(proc)
    proc.send_signal(signal.SIGINT)
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(60) == 128 + signal.SIGINT, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


# -- disk full and read-only folders ------------------------------------------------------------


def test_file_size_limit_is_one_line_and_keeps_checkpoints(scene, run):
    before = {k: v for k, v in snapshot(run).items() if k.startswith("checkpoints")}
    # Between the largest other file (config.yaml, log.csv: rewritten on resume) and the
    # smallest checkpoint, so that the checkpoint write is the one that fails.
    others = max(p.stat().st_size for p in run.rglob("*") if p.is_file() and p.suffix != ".pt")
    smallest = min(p.stat().st_size for p in list_checkpoints(run))
    assert others < smallest
    limit = (others + smallest) // 2

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    args = [*CLI, "train", "--run-dir", str(run), *tiny_args(scene, "train.steps=6")]
    done = subprocess.run(
        args, capture_output=True, text=True, env=ENV, preexec_fn=small_files, timeout=300
    )
    assert done.returncode == 2, done.stderr
    # refused by the start-up check (a checkpoint-sized test file), before any step
    assert_one_error(done.stderr, "checkpoints", "cannot write checkpoint")
    after = {k: v for k, v in snapshot(run).items() if k.startswith("checkpoints")}
    assert after == before


def without_root_powers() -> list[str]:
    """A command prefix under which file permissions apply to us (root drops the capability to
    override them); [] when we are not root anyway."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("root without setpriv: cannot make a folder read-only to ourselves")
    return ["setpriv", "--bounding-set=-dac_override,-dac_read_search,-fowner"]


# Runs several CLI commands in one process (one torch import), each with its stderr apart.
DRIVER = """
import contextlib, io, json, sys
from autoint_cli.cli.main import main
done = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        done.append([main(argv), err.getvalue()])
print(json.dumps(done))
"""


def test_read_only_run_folder(scene, trained, tmp_path):
    """train and render on read-only run folders: one line, before any work, nothing changed.
    ``part``: only checkpoints/ read-only; ``full``: the whole folder."""
    prefix = without_root_powers()
    part, full = tmp_path / "part", tmp_path / "full"
    for run in (part, full):
        shutil.copytree(trained, run)
        (run / ".lock").unlink(missing_ok=True)  # else its owner could still open it
    before = {run: snapshot(run) for run in (part, full)}
    read_only = [part / "checkpoints", *(p for p in [full, *full.rglob("*")] if p.is_dir())]
    cases = [  # (argv, what the line names)
        (["train", "--run-dir", str(part), *tiny_args(scene, "train.steps=8")], "checkpoints:"),
        (["train", "--run-dir", str(full), *tiny_args(scene, "train.steps=8")], f"{full}:"),
        (["render", str(full), "--limit", "1"], str(full / "renders")),
    ]
    for p in read_only:
        p.chmod(0o555)
    try:
        argv = json.dumps([c[0] for c in cases])
        done = subprocess.run(
            [*prefix, sys.executable, "-c", DRIVER, argv], capture_output=True, text=True, env=ENV
        )
    finally:
        for p in read_only:
            p.chmod(0o755)
    assert done.returncode == 0, done.stderr
    for (rc, err), (_, name) in zip(json.loads(done.stdout), cases, strict=True):
        assert rc == 2, err
        assert_one_error(err, name, "Permission denied")
        assert "train: 1/" not in err  # train refused before training any step
    assert {run: snapshot(run) for run in (part, full)} == before
