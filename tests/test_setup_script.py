"""scripts/setup.sh decisions, run against a fake ``python3``/``pip`` that record their calls and
keep a fake torch install ("version cuda") in ``.venv/torch``."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# python3 -m venv [--system-site-packages] .venv: makes .venv/bin with the fakes below
PYTHON3 = """#!/bin/bash
echo "python3 $*" >> "$FAKE_LOG"
mkdir -p .venv/bin
for tool in pip python autoint; do cp "$FAKE_BIN/venv-$tool" ".venv/bin/$tool"; done
"""
# pip install: a torch spec installs $FAKE_WHEEL ("version cuda") unless torch is already there
# and --force-reinstall is absent (pip's "already satisfied")
PIP = """#!/bin/bash
echo "pip $*" >> "$FAKE_LOG"
[[ -n "${FAKE_PIP_FAIL:-}" && "$*" == *"$FAKE_PIP_FAIL"* ]] && exit 1  # e.g. offline, no wheel
for a in "$@"; do
  if [[ "$a" == torch* ]]; then
    if [[ ! -f .venv/torch || " $* " == *" --force-reinstall "* ]]; then
      echo "$FAKE_WHEEL" > .venv/torch
    fi
  fi
done
"""
# python -c '...torch...': prints the fake install; python - V REQ: the real version check
PYTHON = """#!/bin/bash
if [[ "$1" == -c ]]; then [[ -f .venv/torch ]] && cat .venv/torch || exit 1
else exec "$REAL_PYTHON" "$@"; fi
"""
AUTOINT = """#!/bin/bash
echo "autoint $*" >> "$FAKE_LOG"
"""


def setup(tmp_path, env: dict, torch_installed: str | None = None):
    """Run a copy of setup.sh; returns (exit status, output, calls)."""
    repo, bin_dir = tmp_path / "repo", tmp_path / "bin"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    bin_dir.mkdir()
    for name, text in [("python3", PYTHON3), ("venv-pip", PIP), ("venv-python", PYTHON),
                       ("venv-autoint", AUTOINT)]:  # fmt: skip
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(stat.S_IRWXU)
    if torch_installed:  # an existing .venv with that torch
        (repo / ".venv" / "bin").mkdir(parents=True)
        for tool in ("pip", "python", "autoint"):
            shutil.copy(bin_dir / f"venv-{tool}", repo / ".venv" / "bin" / tool)
        (repo / ".venv" / "torch").write_text(torch_installed + "\n")
    log = tmp_path / "calls.log"
    run_env = {
        "PATH": f"{bin_dir}:/usr/bin:/bin",
        "FAKE_BIN": str(bin_dir),
        "FAKE_LOG": str(log),
        "REAL_PYTHON": shutil.which("python3") or "/usr/bin/python3",
        "HOME": str(tmp_path),
        **env,
    }
    out = subprocess.run(
        ["bash", str(repo / "scripts" / "setup.sh")],
        capture_output=True, text=True, env=run_env, cwd=tmp_path,
    )  # fmt: skip
    calls = log.read_text().splitlines() if log.exists() else []
    return out.returncode, out.stdout + out.stderr, calls


def pip_calls(calls):
    return [c for c in calls if c.startswith("pip ")]


def test_default_installs_the_pinned_cpu_build(tmp_path):
    rc, out, calls = setup(tmp_path, {"FAKE_WHEEL": "2.13.0+cpu -"})
    assert rc == 0, out
    assert calls[0] == "python3 -m venv .venv"
    assert pip_calls(calls) == [
        "pip install -q torch==2.13.0 -e .[dev]",
        "pip install -q --no-deps lpips==0.1.4",
    ]
    assert calls[-1] == "autoint setup-metrics"


def test_torch_spec_replaces_an_existing_cpu_build(tmp_path):
    env = {"TORCH_SPEC": "torch", "FAKE_WHEEL": "2.13.0+cu128 12.8"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.13.0+cpu -")
    assert rc == 0, out
    assert "replacing torch 2.13.0+cpu (CUDA none) by torch" in out
    assert pip_calls(calls)[0] == "pip install -q --force-reinstall --no-deps torch"
    assert "torch 2.13.0+cu128 with CUDA 12.8" in out


def test_torch_spec_keeps_a_build_that_already_fits(tmp_path):
    env = {"TORCH_SPEC": "torch>=2.11", "FAKE_WHEEL": "2.13.0+cu128 12.8"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.11.0+cu126 12.6")
    assert rc == 0, out
    assert not any("--force-reinstall" in c for c in calls)
    assert "torch 2.11.0+cu126 with CUDA 12.6" in out


def test_torch_spec_replaces_a_version_outside_the_spec(tmp_path):
    env = {"TORCH_SPEC": "torch==2.12.0+cpu", "FAKE_WHEEL": "2.12.0+cpu -"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.13.0+cpu -")
    assert rc == 0, out
    assert pip_calls(calls)[0] == "pip install -q --force-reinstall --no-deps torch==2.12.0+cpu"


def test_cuda_asked_but_cpu_build_resolved_stops_loudly(tmp_path):
    env = {"TORCH_SPEC": "torch", "TORCH_CUDA": "1", "FAKE_WHEEL": "2.13.0+cpu -"}
    rc, out, calls = setup(tmp_path, env)
    assert rc == 1
    assert (
        "setup.sh: error: asked for a CUDA build (torch) but got torch 2.13.0+cpu without CUDA"
        in out
    )
    assert "autoint setup-metrics" not in calls


def test_keep_torch_never_touches_torch(tmp_path):
    env = {"AUTOINT_KEEP_TORCH": "1", "FAKE_WHEEL": "9.9.9 -"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.11.0+cu126 12.6")
    assert rc == 0, out
    assert "keeping torch 2.11.0+cu126 (CUDA 12.6)" in out
    assert "python3" not in " ".join(calls)  # the existing .venv is kept
    assert pip_calls(calls)[0] == "pip install -q --no-deps -e .[dev]"
    assert not any("torch" in c for c in pip_calls(calls))
    assert (tmp_path / "repo" / ".venv" / "torch").read_text().strip() == "2.11.0+cu126 12.6"


def test_keep_torch_without_openimageio_still_succeeds(tmp_path):
    env = {"AUTOINT_KEEP_TORCH": "1", "FAKE_WHEEL": "x -", "FAKE_PIP_FAIL": "OpenImageIO"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.11.0+cu126 12.6")
    assert rc == 0, out
    assert "warning: OpenImageIO not installed: no depth EXRs" in out
    assert calls[-1] == "autoint setup-metrics"


def test_keep_torch_makes_a_venv_that_sees_the_system_torch(tmp_path):
    rc, out, calls = setup(tmp_path, {"AUTOINT_KEEP_TORCH": "1", "FAKE_WHEEL": "x -"})
    assert rc == 1 and "cannot import torch" in out  # the fake system has no torch
    assert calls[0] == "python3 -m venv --system-site-packages .venv"


@pytest.mark.skipif(os.name != "posix", reason="bash script")
def test_setup_script_is_valid_bash():
    assert subprocess.run(["bash", "-n", str(ROOT / "scripts" / "setup.sh")]).returncode == 0
