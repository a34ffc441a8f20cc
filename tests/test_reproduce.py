"""`autoint reproduce`: the plan of Tables 1-2 + Fig. 6, missing data, SLURM script, local runs."""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import yaml

from autoint_cli.cli.main import main
from autoint_cli.config import load_config
from autoint_cli.data import builtin
from autoint_cli.reproduce import plan
from autoint_cli.reproduce.launch import STOPPED, SlurmOptions, run_local, write_slurm
from autoint_cli.reproduce.plan import CONFIGS, DONE_MARKER, cpu_config, cpu_sections
from autoint_cli.training.checkpoint import list_checkpoints
from autoint_cli.training.config import RunConfig

ROW = re.compile(r"^\s*(\d+)\s+(\S+)\s+(\w+)/(\w+)/(\S+)\s+(\S+)\s+\[(.+)\]$")
# Tiny runs of the built-in scene: seconds per training on a busy CPU.
TINY = [
    f"--set={s}"
    for s in (
        "train.steps=3",
        "train.threads=1",
        "train.val_every=0",
        "train.ckpt_every=1",
        "train.rays_per_step=128",
        "data.builtin_size=16",
        "data.builtin_views=8",
        "field.width=16",
        "field.layers=2",
        "field.sampler.width=16",
        "nerf.width=16",
        "nerf.layers=2",
        "nerf.skip=0",
        "nerf.samples=8",
        "nerf.sampler.fine=8",
    )
]


def listing(capsys, *args) -> list[tuple]:
    assert main(["reproduce", "--dry-run", *args]) == 0
    return [m.groups() for line in capsys.readouterr().out.splitlines() if (m := ROW.match(line))]


def test_full_dry_run_lists_64_table_runs_and_9_more_for_fig6(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rows = listing(capsys)
    # 16 scenes × 4 methods = 64 for Tables 1-2; Fig. 6's 12 lego settings share N=8/16/32 with
    # the sampler with Table 2, so 9 runs more: 73 distinct runs, each in its own folder.
    assert len(rows) == 73
    assert [int(r[0]) for r in rows] == list(range(73))
    tables = [r for r in rows if "table" in r[1]]
    assert len(tables) == 64
    assert sum(r[1] == "table1" for r in rows) == 32 and {r[2] for r in rows[:32]} == {"llff"}
    assert sum("table2" in r[1] for r in rows) == 32
    assert sum("fig6" in r[1] for r in rows) == 12
    shared = sorted(r[4] for r in rows if r[1] == "table2+fig6")
    assert shared == ["autoint16", "autoint32", "autoint8"]
    assert len({r[5] for r in rows}) == 73
    for _, _, ds, scene, method, folder, state in rows:
        assert folder == f"runs/reproduce-paper/{ds}/{scene}/{method}"
        assert state == "no data"  # tmp_path/data holds nothing
    assert {(r[3], r[4]) for r in rows if r[2] == "blender" and r[3] == "lego"} >= {
        ("lego", f"autoint{n}{s}") for n in (2, 4, 8, 16, 32, 64) for s in ("", "-nosampler")
    }
    assert len(listing(capsys, "--parts", "table1,table2")) == 64
    assert main(["reproduce", "--dry-run", "--scenes", "lgo"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("autoint: error: --scenes 'lgo': unknown lgo") and "\n" not in err


def test_runs_are_shipped_configs_with_method_and_data_overrides(tmp_path):
    runs = plan("lego,fern", "nerf,autoint8", None, "paper", str(tmp_path), str(tmp_path / "o"))
    by = {(r.scene, r.method): r for r in runs}
    nerf = by["lego", "nerf"]
    assert nerf.config.resolve() == CONFIGS / "blender" / "paper.yaml"
    assert nerf.folder == tmp_path / "o" / "blender" / "lego" / "nerf"
    cfg = load_config(RunConfig, nerf.config, list(nerf.overrides))
    assert cfg.model == "nerf" and cfg.data.path == str(tmp_path / "nerf_synthetic" / "lego")
    assert cfg.name == "blender_lego"  # the run name of the former per-scene preset
    cfg = load_config(
        RunConfig, by["fern", "autoint8"].config, list(by["fern", "autoint8"].overrides)
    )
    assert (cfg.model, cfg.field.n_sections, cfg.field.sampler.kind) == ("autoint", 8, "paper")
    nosampler = by["lego", "autoint2-nosampler"]
    cfg = load_config(RunConfig, nosampler.config, list(nosampler.overrides))
    assert (cfg.field.n_sections, cfg.field.sampler.kind) == (2, "uniform")
    assert nosampler.parts == ("fig6",) and by["lego", "autoint8"].parts == ("table2", "fig6")


def test_cpu_scale_prefers_cpu_yaml_and_lays_cpu_settings_over_llff(tmp_path):
    configs = tmp_path / "configs"
    shutil.copytree(CONFIGS / "blender", configs / "blender")
    shutil.copytree(CONFIGS / "llff", configs / "llff")
    (configs / "llff" / "cpu.yaml").unlink(missing_ok=True)
    (configs / "blender" / "cpu.yaml").unlink(missing_ok=True)
    config, sets = cpu_config("blender", configs, configs / "blender" / "lego.yaml")
    assert config == configs / "blender" / "lego_cpu.yaml" and sets == ()
    # LLFF without cpu.yaml: the fern paper config with the Blender CPU config's model/train.
    fern = configs / "llff" / "fern.yaml"
    config, sets = cpu_config("llff", configs, fern)
    assert config == fern
    cpu = load_config(RunConfig, configs / "blender" / "lego_cpu.yaml")
    got = load_config(RunConfig, fern, list(sets))
    for section in cpu_sections("autoint"):  # train, render and the model's own section
        assert getattr(got, section) == getattr(cpu, section)
    assert got.data == load_config(RunConfig, fern).data  # data settings stay LLFF's
    shutil.copy(configs / "blender" / "lego_cpu.yaml", configs / "blender" / "cpu.yaml")
    assert cpu_config("blender", configs, fern)[0] == configs / "blender" / "cpu.yaml"
    (configs / "llff" / "cpu.yaml").write_text(yaml.safe_dump({"name": "llff_cpu"}))
    assert cpu_config("llff", configs, fern) == (configs / "llff" / "cpu.yaml", ())


def test_missing_data_is_reported_up_front_one_line_each(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "datasets"  # the default data root, as `autoint download` fills it
    builtin.write_blender(root / "nerf_synthetic" / "lego", 16, views=4, test_views=1)
    (root / "nerf_synthetic" / "ship").mkdir()  # an empty folder is no scene either
    args = ["--parts", "table2", "--scenes", "lego,chair,ship", "--launcher", "slurm"]
    assert main(["reproduce", *args]) == 0
    err = capsys.readouterr().err.splitlines()
    missing = [line for line in err if line.startswith("missing data:")]
    methods = ("nerf", "autoint8", "autoint16", "autoint32")
    assert missing[:4] == [
        f"missing data: runs/reproduce-paper/blender/chair/{m}: datasets/nerf_synthetic/chair: "
        "no such folder"
        for m in methods
    ]
    assert len(missing) == 8 and all("ship: not a recognised scene" in x for x in missing[4:])
    assert any(
        "autoint download blender --scenes chair,ship --data-root datasets" in x for x in err
    )
    lines = (tmp_path / "runs/reproduce-paper/slurm/runs.txt").read_text().splitlines()
    assert [line.split()[0] for line in lines] == [
        f"runs/reproduce-paper/blender/lego/{m}" for m in methods
    ]
    assert (
        "#SBATCH --array=0-3\n"
        in (tmp_path / "runs/reproduce-paper/slurm/reproduce.sbatch").read_text()
    )


def run_task(script: Path, task: int) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    env["SLURM_ARRAY_TASK_ID"] = str(task)  # as sbatch sets it; no SLURM_JOB_ID: no srun
    return subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True)


def test_slurm_script_maps_tasks_to_runs_and_resumes(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["--scenes", "builtin", "--parts", "table2", "--methods", "nerf,autoint8"]
    rc = main(["reproduce", *args, "--launcher", "slurm", "--gpus-per-task", "2", *TINY])
    assert rc == 0
    out = capsys.readouterr().out
    script = tmp_path / "runs/reproduce-paper/slurm/reproduce.sbatch"
    assert f"sbatch {script.relative_to(tmp_path)}" in out
    assert "autoint eval runs/reproduce-paper/blender/builtin/nerf " in out  # the collect command
    assert "--compare paper --out runs/reproduce-paper/eval/table2" in out
    text = script.read_text()
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    assert "#SBATCH --array=0-1\n" in text and "#SBATCH --gpus-per-task=2\n" in text
    assert 'NPROC="${AUTOINT_NPROC:-2}"' in text  # 2 GPUs: 2 processes
    assert '--standalone\n    --nproc_per_node="$NPROC" -m autoint_cli train' in text  # DDP
    assert "#SBATCH --requeue\n" in text and "#SBATCH --signal=B:USR1@120\n" in text
    runs = plan("builtin", "nerf,autoint8", "table2", "paper", "data", "runs/reproduce-paper", [])
    target = runs[1].folder  # task 1 → line 2: autoint8
    # A preempted task: trained to step 2 of 3, then killed (checkpoint, no done marker).
    assert main(["train", *runs[1].train_args(), *TINY, "--set", "train.steps=2"]) == 0
    assert [p.name for p in list_checkpoints(target)][-1] == "step-00000002.pt"
    capsys.readouterr()
    done = run_task(script, 1)
    assert done.returncode == 0, done.stderr
    assert f"task 1: training {target}" in done.stdout
    assert f"resuming {target} at step 2/3" in done.stderr
    assert list_checkpoints(target)[-1].name == "step-00000003.pt"
    assert (target / DONE_MARKER).is_file() and not runs[0].folder.exists()
    again = run_task(script, 1)  # re-submitted after it finished: nothing to do
    assert again.returncode == 0 and f"task 1: {target} already trained" in again.stdout
    beyond = run_task(script, 2)
    assert beyond.returncode == 2 and "task 2: no line 3" in beyond.stderr


def test_local_cpu_reproduction_of_builtin_scene_makes_both_tables(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["--scenes", "builtin", "--methods", "nerf,autoint8", "--scale", "cpu"]
    rc = main(
        ["reproduce", *args, "--launcher", "local", "--parallel", "2", "--lpips", "none", *TINY]
    )
    assert rc == 0
    for part, dataset in (("table1", "LLFF"), ("table2", "Blender")):
        tables = (tmp_path / "runs/reproduce-cpu/eval" / part / "tables.md").read_text()
        assert f"Protocol: {dataset}, test split" in tables
        for row in (
            "| NeRF |",
            "| AutoInt N=8 |",
            "| AutoInt N=8 (paper) |",
            "| AutoInt N=32 (paper) |",
        ):
            assert row in tables
        psnr_block = tables.split("\n\n")[0]
        assert psnr_block.startswith("| PSNR")
        row = r"^\| (?:NeRF|AutoInt N=8) \| ([\d.]+)(?: ± [\d.]+)? \|"  # mean ± std over views
        psnr = [float(m) for m in re.findall(row, psnr_block, re.M)]
        assert len(psnr) == 2 and all(5 < p < 60 for p in psnr)  # measured, not placeholders
    # A second launch finds every run done and trains nothing.
    runs = plan("builtin", "nerf,autoint8", None, "cpu", "data", "runs/reproduce-cpu")
    stamps = [list_checkpoints(r.folder)[-1].stat().st_mtime_ns for r in runs]
    said = []
    assert run_local(runs, 2, said.append) == []
    assert said == [f"skip {r.folder}: already trained" for r in runs]
    assert [list_checkpoints(r.folder)[-1].stat().st_mtime_ns for r in runs] == stamps


def test_slurm_script_asks_for_gres_and_a_stopped_task_exits_143_then_resumes(tmp_path):
    """SIGUSR1 to the script (SLURM's time-limit warning): it stops the training at a step
    boundary with a checkpoint and exits 143, no done marker; run again it resumes and
    finishes."""
    runs = plan("builtin", "autoint8", "table2", "paper", "data", str(tmp_path / "runs"), [])
    opts = SlurmOptions(gpus_per_task=2, cpus_per_task=3, gpu_request="gres")
    _, script = write_slurm(runs, tmp_path / "slurm", opts)
    text = script.read_text()
    assert "#SBATCH --gres=gpu:2\n" in text and "--gpus-per-task" not in text
    assert "#SBATCH --cpus-per-task=3\n" in text and "29500" not in text  # no fixed port
    env = {k: v for k, v in os.environ.items() if not k.startswith("SLURM_")}
    env.update(SLURM_ARRAY_TASK_ID="0", AUTOINT_NPROC="1", OMP_NUM_THREADS="1", COLUMNS="500")
    long = [*TINY, "--set=train.steps=100000", "--set=train.keep_checkpoints=100"]
    runs_file = tmp_path / "slurm" / "runs.txt"
    runs_file.write_text(runs_file.read_text().rstrip("\n") + " " + " ".join(long) + "\n")
    task = subprocess.Popen(["bash", str(script)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    folder = runs[0].folder
    deadline = time.monotonic() + 120
    while not list_checkpoints(folder):
        assert task.poll() is None and time.monotonic() < deadline, task.communicate()
        time.sleep(0.05)
    task.send_signal(signal.SIGUSR1)
    out, err = task.communicate(timeout=120)
    assert task.returncode == STOPPED == 143, err
    assert "task 0: time limit near (SIGUSR1): stopping at the next step" in out
    assert f"task 0: stopped {folder} at a checkpoint (exit 143): resumable" in out
    assert "SIGTERM: saved checkpoint at step" in err and "Traceback" not in err
    at = int(" ".join(err.split()).split("saved checkpoint at step ")[1].split()[0])
    assert list_checkpoints(folder)[-1].name == f"step-{at:08d}.pt"
    assert not (folder / DONE_MARKER).exists()
    runs_file.write_text(
        runs_file.read_text().replace("train.steps=100000", f"train.steps={at + 1}")
    )
    done = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert f"resuming {folder} at step {at}/{at + 1}" in " ".join(done.stderr.split())
    assert (folder / DONE_MARKER).is_file()
