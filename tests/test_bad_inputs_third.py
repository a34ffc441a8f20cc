"""A third pass of bad inputs and faults against `autoint` (see `test_bad_inputs`), table-driven.

Every refused case asserts exit 2 (143/130 for signals), exactly one ``autoint: error:`` line
naming the offending file, key or flag, no traceback, and that the run folder, OUT and the
files around them are byte for byte as before the command."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import textwrap

import pytest

from autoint_cli.training.checkpoint import latest_checkpoint, list_checkpoints, load_checkpoint

from .test_bad_inputs import CLI, ENV, assert_one_error, snapshot, tiny_args
from .test_bad_inputs import run as run  # noqa: F401 — fixtures
from .test_bad_inputs import scene as scene  # noqa: F401
from .test_bad_inputs import trained as trained  # noqa: F401
from .test_bad_inputs_more import field, rewrite_all


def flat(text: str) -> str:
    """``text`` with rich's line wrapping undone (one space between words)."""
    return " ".join(text.split())


# -- a stop during the final validation keeps every trained step -------------------------------

#: `autoint train` with each validation view slowed to 0.3 s, so a signal lands mid-validation.
SLOW_VALIDATION = textwrap.dedent(
    """
    import sys, time
    from autoint_cli.training import trainer
    real = trainer.render_rays
    def slow(*a, **k):
        print("validating a view", file=sys.stderr, flush=True)
        time.sleep(0.3)
        return real(*a, **k)
    trainer.render_rays = slow
    from autoint_cli.cli.main import main
    sys.exit(main(sys.argv[1:]))
    """
)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
@pytest.mark.parametrize("ckpt_every", [1000, 2], ids=["no-checkpoint-yet", "checkpoints"])
def test_stop_during_final_validation_keeps_the_run(scene, tmp_path, sig, ckpt_every):  # noqa: F811
    """A 6-step run whose only validation is the final one, stopped while it renders: exit
    128 + signal, a checkpoint at step 6 (the last), a message that says how to resume; the
    resume validates and finishes at step 6 without training a step more."""
    run = tmp_path / "run"
    steps = ["train.steps=6", "train.val_every=6", "data.val_views=20", "train.log_every=1"]
    args = [
        "train",
        "--run-dir",
        str(run),
        *tiny_args(scene, *steps, f"train.ckpt_every={ckpt_every}"),
    ]
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_VALIDATION, *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    seen = []
    for line in proc.stderr:
        seen.append(line)
        if line.startswith("validating a view"):
            proc.send_signal(sig)
            break
    err = flat("".join(seen) + proc.stderr.read())
    assert proc.wait(120) == 128 + sig, err
    assert "6/6 steps" in err, err
    assert "Traceback" not in err, err
    name = signal.Signals(sig).name
    assert f"{name}: saved checkpoint at step 6 in {run}; run the same command to resume" in err
    assert load_checkpoint(latest_checkpoint(run))["step"] == 6
    done = subprocess.run([*CLI, *args], capture_output=True, text=True, env=ENV, timeout=300)
    assert done.returncode == 0, done.stderr
    out = flat(done.stderr)
    assert f"resuming {run} at step 6/6" in out and "validation PSNR" in out, out
    assert f"trained {run} to step 6" in out, out
    history = load_checkpoint(latest_checkpoint(run))["history"]
    assert [r["step"] for r in history if "val_psnr" in r] == [6]


def test_stop_while_closing_the_logs_names_the_kept_step(scene, tmp_path, monkeypatch, capsys):  # noqa: F811
    """SIGTERM after the loop finished (here: as the logs close) keeps the run and says so,
    not 'stopped before training started'."""
    import os

    from autoint_cli.cli.main import main
    from autoint_cli.training import logs

    real = logs.TrainLog.close

    def close(self):
        real(self)
        os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(logs.TrainLog, "close", close)
    run = tmp_path / "run"
    previous = signal.getsignal(signal.SIGTERM)
    try:
        rc = main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=3")])
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    err = flat(capsys.readouterr().err)
    assert rc == 143, err
    assert f"SIGTERM: saved checkpoint at step 3 in {run}" in err, err
    assert [p.name for p in list_checkpoints(run)] == ["step-00000003.pt"]


def test_ctrl_c_during_the_imports_is_quiet(tmp_path):
    """SIGINT while `autoint` imports its subcommands (torch): exit 130, no traceback."""
    code = "import signal, os; os.kill(os.getpid(), signal.SIGINT)"
    wrapper = (
        "import importlib, sys\n"
        "real = importlib.import_module\n"
        "def hit(name, *a):\n"
        f"    if name.endswith('.render'): exec({code!r})\n"
        "    return real(name, *a)\n"
        "importlib.import_module = hit\n"
        "from autoint_cli.cli.main import main\n"
        "sys.exit(main(['--version']))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", wrapper], capture_output=True, text=True, env=ENV, timeout=120
    )
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "autoint: interrupted" in done.stderr
    assert snapshot(tmp_path) == {}


# -- orchestrators check everything they pass on before OUT exists or a job starts -------------


def bad_yaml(tmp):
    path = tmp / "bad.yaml"
    path.write_text("train:\n  lr: fast\n")
    return str(path)


def scene_root(scene, tmp):
    """A data root holding ``scene`` as nerf_synthetic/lego (what the studies look for)."""
    root = tmp / "data"
    (root / "nerf_synthetic").mkdir(parents=True, exist_ok=True)
    link = root / "nerf_synthetic" / "lego"
    if not link.exists():
        link.symlink_to(scene)
    return root


COMPARE = ["compare", "--minutes", "0.01", "--sections", "4", "--no-nerf", "--lpips", "none"]
FIG6 = ["reproduce", "fig6", "--steps", "2", "--sections", "2"]
SAMPLERS = ["reproduce", "samplers", "--minutes", "0.01", "--sections", "4", "--seeds", "0"]
CONSISTENCY = ["reproduce", "consistency", "remedies", "--scene", "lego", "--minutes", "0.01"]

# (id, argv builder(scene, tmp) -> argv (OUT is tmp/out unless the case says), names in the line)
ORCHESTRATOR_CASES = [
    ("compare flag", lambda s, t: [*COMPARE, str(s), "--every", "-1"], ["--every"]),
    ("compare --also", lambda s, t: [*COMPARE, str(s), "--also", "grid@x"], ["--also grid@x"]),
    (
        "compare --also N",
        lambda s, t: [*COMPARE, str(s), "--also", "grid@100000"],
        ["autoint100000_grid", "field.n_sections"],
    ),
    ("compare config", lambda s, t: [*COMPARE, str(s), "--config", bad_yaml(t)], ["bad.yaml"]),
    ("compare --set", lambda s, t: [*COMPARE, str(s), "--set", "train.lr=fast"], ["train.lr"]),
    ("compare --set key", lambda s, t: [*COMPARE, str(s), "--set", "train.lrr=1"], ["train.lrr"]),
    ("compare scene", lambda s, t: [*COMPARE, str(t / "nosuch")], ["nosuch"]),
    (
        "compare 2nd scene",  # the first scene's OUT is not made either
        lambda s, t: [*COMPARE, str(s), str(t / "nosuch")],
        ["nosuch"],
    ),
    ("compare out file", lambda s, t: [*COMPARE, str(s), "--out", str(t / "f")], ["--out"]),
    (
        "compare out under a file",
        lambda s, t: [*COMPARE, str(s), "--out", str(t / "f" / "x")],
        ["--out", "lies below the file"],
    ),
    (
        "compare out dangling",
        lambda s, t: [*COMPARE, str(s), "--out", str(t / "dangling" / "x")],
        ["--out", "dangling"],
    ),
    ("fig6 flag", lambda s, t: [*FIG6, "--data", str(s), "--steps", "0"], ["--steps"]),
    ("fig6 config", lambda s, t: [*FIG6, "--data", str(s), "--config", bad_yaml(t)], ["bad.yaml"]),
    ("fig6 --set", lambda s, t: [*FIG6, "--data", str(s), "--set", "train.lr=fast"], ["train.lr"]),
    ("fig6 scene", lambda s, t: [*FIG6, "--data", str(t / "nosuch")], ["nosuch"]),
    ("fig6 out file", lambda s, t: [*FIG6, "--data", str(s), "--out", str(t / "f")], ["--out"]),
    (
        "samplers flag",
        lambda s, t: [*SAMPLERS, "--data-root", str(scene_root(s, t)), "--minutes", "0"],
        ["--minutes"],
    ),
    (
        "samplers --set",
        lambda s, t: [*SAMPLERS, "--data-root", str(scene_root(s, t)), "--set", "field.width=0"],
        ["field.width"],
    ),
    ("samplers scene", lambda s, t: [*SAMPLERS, "--data-root", str(t / "nosuch")], ["nosuch"]),
    (
        "samplers out file",
        lambda s, t: [*SAMPLERS, "--data-root", str(scene_root(s, t)), "--out", str(t / "f")],
        ["--out"],
    ),
    (
        "consistency flag",
        lambda s, t: [*CONSISTENCY, "--data", str(s), "--minutes", "0"],
        ["--minutes"],
    ),
    ("consistency scene", lambda s, t: [*CONSISTENCY, "--data", str(t / "nosuch")], ["nosuch"]),
    (
        "consistency --sections",
        lambda s, t: [*CONSISTENCY, "--data", str(s), "--sections", "4", "8"],
        ["--sections"],
    ),
    (
        "consistency out file",
        lambda s, t: [*CONSISTENCY, "--data", str(s), "--out", str(t / "f")],
        ["--out"],
    ),
]


@pytest.mark.parametrize(
    "build,names", [c[1:] for c in ORCHESTRATOR_CASES], ids=[c[0] for c in ORCHESTRATOR_CASES]
)
def test_orchestrator_checks_before_out(build, names, scene, tmp_path, monkeypatch, capsys):  # noqa: F811
    """Refused before OUT (or runs/…) is created and before any job starts: exit 2, one line
    naming the flag, file, key or scene; the working folder byte for byte as before."""
    from autoint_cli.cli.main import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "f").write_text("a file\n")
    (tmp_path / "dangling").symlink_to(tmp_path / "gone")
    argv = build(scene, tmp_path)
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    before = snapshot(tmp_path)
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own one-line errors
        rc = e.code
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(tmp_path) == before
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


# -- a refused resume rewrites nothing: the training state is checked whole --------------------


def dropped(key):
    def change(state):
        del state[key]
        return state

    return change


RESUME_CASES = [  # (id, change(state) -> state, names in the line)
    ("empty optimizer", field("optimizer", {}), ["optimizer"]),
    (
        "optimizer of no weights",
        field("optimizer", {"state": {}, "param_groups": []}),
        ["optimizer"],
    ),
    (
        "optimizer of another model",
        field("optimizer", {"state": {}, "param_groups": [{"params": [0, 1]}]}),
        ["optimizer", "2 weights"],
    ),
    ("no torch_rng", dropped("torch_rng"), ["torch_rng", "missing"]),
    ("no generator", dropped("generator"), ["generator", "missing"]),
    ("no optimizer", dropped("optimizer"), ["optimizer", "missing"]),
    ("no scheduler", dropped("scheduler"), ["scheduler", "missing"]),
    ("scaler string", field("scaler", "x"), ["scaler"]),
]


@pytest.mark.parametrize(
    "change,names", [c[1:] for c in RESUME_CASES], ids=[c[0] for c in RESUME_CASES]
)
def test_refused_resume_keeps_config_yaml(change, names, scene, run, capsys):  # noqa: F811
    """A resume with a new train.steps refused for its checkpoint's training state leaves
    config.yaml and every other file byte for byte as they were."""
    from autoint_cli.cli.main import main

    rewrite_all(run, change)
    before = snapshot(run)
    rc = main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=8")])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "step-", *names)
    assert snapshot(run) == before


# -- the environment: one line naming the variable, never a traceback ------------------------

TRAIN_BUILTIN = ["train", "builtin", "--run-dir", "r", "--set", "train.steps=1"]

ENV_CASES = [  # (id, environment, argv, names in the line)
    ("cache ~user", {"AUTOINT_CACHE": "~nosuchuser/x"}, TRAIN_BUILTIN, ["AUTOINT_CACHE", "user"]),
    ("data ~user", {"AUTOINT_DATA": "~nosuchuser/x"}, ["download", "blender"], ["AUTOINT_DATA"]),
    ("cache loop", {"AUTOINT_CACHE": "{tmp}/loop/x"}, TRAIN_BUILTIN, ["AUTOINT_CACHE", "loop"]),
    ("cache dangling", {"AUTOINT_CACHE": "{tmp}/dangling"}, TRAIN_BUILTIN, ["dangling"]),
    ("cache a file", {"AUTOINT_CACHE": "{tmp}/f/x"}, TRAIN_BUILTIN, ["AUTOINT_CACHE", "file"]),
    ("WORLD_SIZE abc", {"WORLD_SIZE": "abc"}, TRAIN_BUILTIN, ["WORLD_SIZE=abc"]),
    ("WORLD_SIZE without RANK", {"WORLD_SIZE": "2"}, TRAIN_BUILTIN, ["RANK", "torchrun"]),
    (
        "RANK too high",
        {"WORLD_SIZE": "2", "RANK": "5", "MASTER_ADDR": "localhost", "MASTER_PORT": "29999"},
        TRAIN_BUILTIN,
        ["RANK=5"],
    ),
    (
        "MASTER_PORT",
        {"WORLD_SIZE": "2", "RANK": "0", "MASTER_ADDR": "localhost", "MASTER_PORT": "x"},
        TRAIN_BUILTIN,
        ["MASTER_PORT"],
    ),
]


def hostile_folder(tmp):
    (tmp / "f").write_text("a file\n")
    (tmp / "loop").symlink_to(tmp / "loop2")
    (tmp / "loop2").symlink_to(tmp / "loop")
    (tmp / "dangling").symlink_to(tmp / "gone")


@pytest.mark.parametrize(
    "env,argv,names", [c[1:] for c in ENV_CASES], ids=[c[0] for c in ENV_CASES]
)
def test_bad_environment_is_one_line(env, argv, names, tmp_path):
    hostile_folder(tmp_path)
    env = {k: v.format(tmp=tmp_path) for k, v in env.items()}
    before = snapshot(tmp_path)
    version = subprocess.run(
        [*CLI, "--version"], capture_output=True, text=True, env={**ENV, **env}, cwd=tmp_path
    )
    assert version.returncode == 0 and "autoint" in version.stdout, version.stderr
    done = subprocess.run(
        [*CLI, *argv], capture_output=True, text=True, env={**ENV, **env}, cwd=tmp_path, timeout=300
    )
    assert done.returncode == 2, done.stderr
    assert_one_error(done.stderr, *names)
    assert snapshot(tmp_path) == before and not (tmp_path / "r").exists()


def test_presets_read_the_data_root(scene, tmp_path):  # noqa: F811
    """`train blender/cpu` reads its default scene from $AUTOINT_DATA: missing, the error names
    that folder (not datasets/); there, it trains on it."""
    env = {**ENV, "AUTOINT_DATA": str(tmp_path / "data")}
    tiny = tiny_args(scene, "train.steps=1")[2:]  # without data.path
    argv = [*CLI, "train", "blender/cpu", "--run-dir", "r", *tiny]
    done = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    line = assert_one_error(done.stderr, str(tmp_path / "data" / "nerf_synthetic" / "lego"))
    assert "--data-root datasets" not in line and not (tmp_path / "r").exists()
    scene_root(scene, tmp_path)
    done = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "trained r to step 1" in flat(done.stderr)


# -- a download is complete only when the server says so --------------------------------------


@pytest.mark.parametrize("range_header", [None, "bytes */{double}"], ids=["bare 416", "416 size"])
def test_lying_content_length_then_416_is_not_complete(range_header, tmp_path, capsys):
    """A server announcing twice the body's length, then answering the resume with 416: the
    short file is not accepted, no checksum is recorded, nothing is unpacked."""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    from autoint_cli.cli.main import main

    from .test_download import build_zip

    body = build_zip()

    class Liar(BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            if self.headers.get("Range"):
                self.send_response(416)
                if range_header:
                    self.send_header("Content-Range", range_header.format(double=2 * len(body)))
                self.send_header("Content-Length", "0")
                self.end_headers()
                return
            self.send_response(200)
            self.send_header("Content-Length", str(2 * len(body)))
            self.end_headers()
            self.wfile.write(body)
            self.close_connection = True

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Liar)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    root = tmp_path / "data"
    try:
        url = f"http://127.0.0.1:{httpd.server_port}"
        rc = main(
            ["download", "blender", "--scenes", "lego", "--data-root", str(root), "--base-url", url]
        )
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert rc == 2
    assert_one_error(capsys.readouterr().err, "416", f"{2 * len(body)}-byte file")
    assert snapshot(tmp_path) == {}  # no archive, part file, manifest or scene


# -- camera paths: rigid poses, a frame size and frame rate that can be rendered ---------------

EYE = [1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4, 0, 0, 0, 1]  # 4 units back along +z


def frame(pose=EYE):
    return {"camera_to_world": pose, "fov": 50}


def scaled(s):
    return [s, 0, 0, 0, 0, s, 0, 0, 0, 0, s, 4, 0, 0, 0, 1]


SHEAR = [1.0, 0.5, 0, 0, 0, 1, 0, 0, 0, 0, 1, 4, 0, 0, 0, 1]
MIRROR = [1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 4, 0, 0, 0, 1]

CAMERA_PATH_CASES = [  # (id, file contents, extra flags, names in the line)
    (
        "scaled pose",
        {"camera_path": [frame(), frame(scaled(2.0))]},
        [],
        ["camera_path[1]", "not a rotation"],
    ),
    ("sheared pose", {"camera_path": [frame(SHEAR)]}, [], ["camera_path[0]", "not a rotation"]),
    ("mirrored pose", {"camera_path": [frame(MIRROR)]}, [], ["camera_path[0]", "reflection"]),
    ("bottom row 5", {"camera_path": [frame([*EYE[:15], 5])]}, [], ["bottom row"]),
    (
        "NaN height",
        {"camera_path": [frame()], "render_height": float("nan")},
        [],
        ["render_height"],
    ),
    ("inf width", {"camera_path": [frame()], "render_width": float("inf")}, [], ["render_width"]),
    (
        "huge frame",
        {"camera_path": [frame()], "render_height": 100000, "render_width": 100000},
        [],
        ["render_height/width", "needs about"],
    ),
    (
        "huge --resolution",
        {"camera_path": [frame()]},
        ["--resolution", "200000x200000"],
        ["--resolution"],
    ),
    ("inf fps", {"camera_path": [frame()], "fps": float("inf")}, [], ["fps"]),
    ("fps 1e9", {"camera_path": [frame()], "fps": 1e9}, [], ["fps", "frames/s"]),
    ("tiny seconds", {"camera_path": [frame()], "seconds": 1e-12}, [], ["seconds", "frames/s"]),
    ("--fps inf", {"camera_path": [frame()]}, ["--fps", "inf"], ["--fps"]),
    ("--fps nan", {"camera_path": [frame()]}, ["--fps", "nan"], ["--fps"]),
    ("--fps 1e6", {"camera_path": [frame()]}, ["--fps", "1e6"], ["--fps"]),
    ("--factor inf", {"camera_path": [frame()]}, ["--factor", "inf"], ["--factor"]),
]


@pytest.mark.parametrize(
    "data,extra,names", [c[1:] for c in CAMERA_PATH_CASES], ids=[c[0] for c in CAMERA_PATH_CASES]
)
def test_bad_camera_path_renders_nothing(data, extra, names, run, tmp_path, capsys):  # noqa: F811
    import json

    from autoint_cli.cli.main import main

    path = tmp_path / "path.json"
    path.write_text(json.dumps(data))
    before = snapshot(run)
    out = tmp_path / "frames"
    rc = main(["render", str(run), "--camera-path", str(path), "--out", str(out), *extra])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(run) == before and not out.exists()


def test_rigid_camera_path_still_renders(run, tmp_path):  # noqa: F811
    """A rotated pose written with float32 rounding is a rotation: it renders, one frame."""
    import json

    import numpy as np

    from autoint_cli.cli.main import main

    c, s = np.cos(0.3), np.sin(0.3)
    pose = np.array([[c, 0, s, 4 * s], [0, 1, 0, 0], [-s, 0, c, 4 * c], [0, 0, 0, 1]], np.float32)
    path = tmp_path / "path.json"
    path.write_text(
        json.dumps({"camera_path": [frame([float(x) for x in pose.reshape(-1)])], "fps": 0.5})
    )
    out = tmp_path / "frames"
    assert main(["render", str(run), "--camera-path", str(path), "--out", str(out)]) == 0
    assert (out / "video.mp4").stat().st_size > 0


# -- values without bounds or with the wrong blame --------------------------------------------

LONG = "1" * 5000  # beyond Python's int-string limit (4300 digits)


def fresh(*items):
    return lambda scene, tmp: ["train", "--run-dir", str(tmp / "new"), *tiny_args(scene, *items)]


def config_file(text):
    def build(scene, tmp):
        (tmp / "bad.yaml").write_text(text)
        return ["train", str(tmp / "bad.yaml"), "--run-dir", str(tmp / "new"), *tiny_args(scene)]

    return build


def blender_copy(change):
    """A copy of the scene with ``change(folder)`` applied, trained into tmp/new."""

    def build(scene, tmp):
        import shutil

        copy = tmp / "scene"
        shutil.copytree(scene, copy)
        change(copy)
        return ["train", "--run-dir", str(tmp / "new"), *tiny_args(scene, f"data.path={copy}")]

    return build


def long_file_path(folder):
    import json

    js = folder / "transforms_train.json"
    data = json.loads(js.read_text())
    data["frames"][0]["file_path"] = "./" + "x" * 5000
    js.write_text(json.dumps(data))


def no_train_views(folder):
    import json

    js = folder / "transforms_train.json"
    data = json.loads(js.read_text())
    data["frames"] = []
    js.write_text(json.dumps(data))


def infinite_far(scene, tmp):
    """The Blender scene's training views as one transforms.json whose far is Infinity."""
    import json

    js = json.loads((scene / "transforms_train.json").read_text())
    frames = [dict(f, camera_angle_x=js["camera_angle_x"]) for f in js["frames"]]
    folder = tmp / "t"
    shutil.copytree(scene / "train", folder / "train")
    data = {"frames": frames, "near": 2.0, "far": float("inf"), "w": 32, "h": 32}
    (folder / "transforms.json").write_text(json.dumps(data))
    return ["train", "--run-dir", str(tmp / "new"), *tiny_args(scene, f"data.path={folder}")]


VALUE_CASES = [  # (id, argv builder(scene, tmp), names in the line)
    ("far Infinity in transforms.json", infinite_far, ["/t: far inf", "data.far"]),
    ("long int in YAML", config_file(f"train:\n  steps: {LONG}\n"), ["bad.yaml", "too long"]),
    ("long int in --set", fresh(f"train.steps={LONG}"), ["train.steps", "too long"]),
    ("lr 1e38", fresh("train.lr=1e38"), ["train.lr", "Adam"]),
    ("empty data.path", fresh("data.path="), ["data.path", "empty"]),
    (
        "/dev/zero config",
        lambda s, t: ["train", "/dev/zero", "--run-dir", str(t / "new")],
        ["/dev/zero"],
    ),
    ("huge data.factor", fresh("data.factor=100000"), ["data.factor", "larger than"]),
    ("data.factor not dividing", fresh("data.factor=5"), ["data.factor", "divide"]),
    ("over-long file_path", blender_copy(long_file_path), ["file_path", "too long"]),
    ("no training views", blender_copy(no_train_views), ["train"]),
    (
        "negative_penalty huge",
        fresh("field.negative_penalty=1e300", "train.steps=3"),
        ["diverged", "field.negative_penalty"],
    ),
]


@pytest.mark.parametrize(
    "build,names", [c[1:] for c in VALUE_CASES], ids=[c[0] for c in VALUE_CASES]
)
def test_bad_value_names_its_key(build, names, scene, tmp_path, capsys):  # noqa: F811
    from autoint_cli.cli.main import main

    argv = build(scene, tmp_path)
    rc = main(argv)
    assert rc == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert not (tmp_path / "new").exists()


def test_lock_that_is_a_folder_is_named(scene, run, capsys):  # noqa: F811
    from autoint_cli.cli.main import main

    (run / ".lock").unlink()
    (run / ".lock").mkdir()
    before = snapshot(run)
    rc = main(["train", "--run-dir", str(run), *tiny_args(scene, "train.steps=8")])
    assert rc == 2
    assert_one_error(capsys.readouterr().err, str(run / ".lock"), "a folder")
    assert snapshot(run) == before


# -- eval: every output folder checked before anything renders --------------------------------


def images_file(tmp):
    (tmp / "o" / "images").parent.mkdir(parents=True, exist_ok=True)
    (tmp / "o" / "images").write_text("a file\n")


def images_run_dangling(tmp):
    (tmp / "o" / "images").mkdir(parents=True, exist_ok=True)
    (tmp / "o" / "images" / "run").symlink_to(tmp / "gone")


EVAL_CASES = [  # (id, setup(tmp), extra flags, names in the line)
    ("--out dangling", None, ["--out", "{tmp}/dangling"], ["--out", "dangling"]),
    ("--out in a loop", None, ["--out", "{tmp}/loop/x"], ["--out", "symbolic links"]),
    ("--out below a file", None, ["--out", "{tmp}/f/x"], ["--out", "lies below the file"]),
    ("images a file", images_file, ["--out", "{tmp}/o", "--save-images"], ["--save-images"]),
    (
        "images/run dangling",
        images_run_dangling,
        ["--out", "{tmp}/o", "--save-images"],
        ["--save-images", "dangling"],
    ),
]


@pytest.mark.parametrize(
    "setup,extra,names", [c[1:] for c in EVAL_CASES], ids=[c[0] for c in EVAL_CASES]
)
def test_eval_checks_its_outputs_first(setup, extra, names, run, tmp_path, capsys):  # noqa: F811
    from autoint_cli.cli.main import main

    hostile_folder(tmp_path)
    if setup:
        setup(tmp_path)
    before, around = snapshot(run), snapshot(tmp_path)
    argv = ["eval", str(run), "--lpips", "none", *(a.format(tmp=tmp_path) for a in extra)]
    assert main(argv) == 2
    assert_one_error(capsys.readouterr().err, *names)
    assert snapshot(run) == before and snapshot(tmp_path) == around


def test_eval_renders_folder_a_file_is_named(run, tmp_path, capsys):  # noqa: F811
    from autoint_cli.cli.main import main

    (run / "renders").write_text("a file\n")
    before = snapshot(run)
    assert main(["eval", str(run), "--lpips", "none", "--out", str(tmp_path / "o")]) == 2
    assert_one_error(capsys.readouterr().err, str(run), "is a file")
    assert snapshot(run) == before and not (tmp_path / "o").exists()


def test_eval_images_of_two_runs_of_one_name_both_kept(trained, tmp_path, capsys):  # noqa: F811
    import shutil

    from autoint_cli.cli.main import main

    a, b = tmp_path / "a" / "run", tmp_path / "b" / "run"
    shutil.copytree(trained, a)
    shutil.copytree(trained, b)
    argv = [
        "eval",
        str(a),
        str(b),
        "--lpips",
        "none",
        "--save-images",
        "--out",
        str(tmp_path / "o"),
    ]
    assert main(argv) == 0
    folders = sorted(p.name for p in (tmp_path / "o" / "images").iterdir())
    assert folders == ["a-run", "b-run"]
    for name in folders:
        assert len(list((tmp_path / "o" / "images" / name).rglob("*.png"))) >= 2


@pytest.mark.parametrize("kind", ["file", "dangling link"])
def test_render_into_a_renders_that_is_not_a_folder(kind, run, tmp_path, capsys):  # noqa: F811
    from autoint_cli.cli.main import main

    shutil.rmtree(run / "renders", ignore_errors=True)
    if kind == "file":
        (run / "renders").write_text("a file\n")
    else:
        (run / "renders").symlink_to(tmp_path / "gone")
    before = snapshot(run)
    assert main(["render", str(run), "--limit", "1"]) == 2
    assert_one_error(capsys.readouterr().err, str(run / "renders"))
    assert snapshot(run) == before and not (tmp_path / "gone").exists()


def test_eval_on_a_nearly_full_disk_writes_nothing(run, tmp_path, monkeypatch, capsys):  # noqa: F811
    """Too little free space for the renders (here: 1 KiB free) is refused before RUN/renders
    or OUT is written, naming the folder and the free space."""
    from autoint_cli.cli import preflight
    from autoint_cli.cli.main import main

    monkeypatch.setattr(preflight, "free_bytes", lambda folder: 1024)
    before = snapshot(run)
    out = tmp_path / "o"
    assert main(["eval", str(run), "--lpips", "none", "--out", str(out), "--save-float"]) == 2
    assert_one_error(capsys.readouterr().err, str(run / "renders"), "1.0 KiB free")
    assert snapshot(run) == before and not out.exists()
