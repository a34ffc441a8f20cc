"""scripts/setup.sh decisions, run against fake interpreters and ``pip`` that record their calls
and keep a fake torch install ("version cuda") in ``.venv/torch``. PATH holds only the fakes and
the few tools the script uses, so no real interpreter on this machine is picked."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# A fake interpreter "python3.N" (version and ensurepip from its name's entry in FAKE_PYTHONS).
# -m venv [--system-site-packages] .venv: makes .venv/bin with the fakes below.
# -c CODE: answers the version query and the venv/ensurepip probe, runs anything else for real.
INTERPRETER = """#!/bin/bash
name=$(basename "$0"); version={version!r}; ensurepip={ensurepip}
if [[ "$1" == -m && "$2" == venv ]]; then
  echo "$name $*" >> "$FAKE_LOG"
  mkdir -p .venv/bin
  for tool in pip python autoint; do cp "$FAKE_BIN/venv-$tool" ".venv/bin/$tool"; done
elif [[ "$1" == -c && "$2" == *version_info* ]]; then echo "${{version/./ }}"
elif [[ "$1" == -c && "$2" == *ensurepip* ]]; then
  [[ $ensurepip == 1 ]] || {{ echo "No module named 'ensurepip'" >&2; exit 1; }}
else exec "$REAL_PYTHON" "$@"; fi
"""
# pip install: a torch spec installs $FAKE_WHEEL ("version cuda") unless torch is already there
# and --force-reinstall is absent (pip's "already satisfied"); --dry-run --no-index succeeds
# only with FAKE_LOCAL_TORCH=1 (a wheel in pip's find-links) and installs nothing.
PIP = """#!/bin/bash
echo "pip $*" >> "$FAKE_LOG"
[[ -n "${PIP_INDEX_URL:-}" ]] && echo "pip-env PIP_INDEX_URL=$PIP_INDEX_URL" >> "$FAKE_LOG"
[[ -n "${FAKE_PIP_FAIL:-}" && "$*" == *"$FAKE_PIP_FAIL"* ]] && exit 1  # e.g. offline, no wheel
if [[ " $* " == *" --dry-run "* ]]; then [[ "${FAKE_LOCAL_TORCH:-0}" == 1 ]]; exit; fi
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
# what setup.sh and the fakes run besides the interpreters
TOOLS = ("bash", "basename", "cat", "cp", "dirname", "mkdir", "sort", "uname")


def setup(tmp_path, env: dict, torch_installed: str | None = None, pythons=None):
    """Run a copy of setup.sh; returns (exit status, output, calls).

    ``pythons``: fake interpreters on PATH, name -> (version, has ensurepip); default a
    working ``python3`` 3.11.
    """
    repo, bin_dir = tmp_path / "repo", tmp_path / "bin"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    bin_dir.mkdir()
    for tool in TOOLS:
        (bin_dir / tool).symlink_to(shutil.which(tool))
    fakes = [("venv-pip", PIP), ("venv-python", PYTHON), ("venv-autoint", AUTOINT)]
    for name, (version, ensurepip) in (pythons or {"python3": ("3.11", True)}).items():
        fakes.append((name, INTERPRETER.format(version=version, ensurepip=int(ensurepip))))
    for name, text in fakes:
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(stat.S_IRWXU)
    if torch_installed:  # an existing .venv with that torch
        (repo / ".venv" / "bin").mkdir(parents=True)
        for tool in ("pip", "python", "autoint"):
            shutil.copy(bin_dir / f"venv-{tool}", repo / ".venv" / "bin" / tool)
        (repo / ".venv" / "torch").write_text(torch_installed + "\n")
    log = tmp_path / "calls.log"
    run_env = {
        "PATH": str(bin_dir),
        "FAKE_BIN": str(bin_dir),
        "FAKE_LOG": str(log),
        "REAL_PYTHON": sys.executable,  # a binary: PATH holds no interpreter
        "HOME": str(tmp_path),
        **env,
    }
    out = subprocess.run(
        [shutil.which("bash"), str(repo / "scripts" / "setup.sh")],
        capture_output=True, text=True, env=run_env, cwd=tmp_path,
    )  # fmt: skip
    calls = log.read_text().splitlines() if log.exists() else []
    return out.returncode, out.stdout + out.stderr, calls


def pip_calls(calls):
    return [c for c in calls if c.startswith("pip ")]


LOCAL_PROBE = "pip install --dry-run --no-deps --no-index -q torch==2.13.0"
CPU_INDEX = "https://download.pytorch.org/whl/cpu"


def test_default_takes_the_pinned_wheel_from_a_local_pip_config(tmp_path):
    env = {"FAKE_WHEEL": "2.13.0+cpu -", "FAKE_LOCAL_TORCH": "1"}
    rc, out, calls = setup(tmp_path, env)
    assert rc == 0, out
    assert calls[0] == "python3 -m venv .venv"
    assert pip_calls(calls) == [
        LOCAL_PROBE,
        "pip install -q torch==2.13.0",  # no index: pip's configuration has the wheel
        "pip install -q -e .[dev,exr]",
    ]
    assert calls[-1] == "autoint setup-metrics"


def test_default_without_a_local_wheel_uses_the_cpu_index_for_torch_only(tmp_path):
    rc, out, calls = setup(tmp_path, {"FAKE_WHEEL": "2.13.0+cpu -"})
    assert rc == 0, out
    assert pip_calls(calls)[:3] == [
        LOCAL_PROBE,
        f"pip install -q --index-url {CPU_INDEX} torch==2.13.0",
        "pip install -q -e .[dev,exr]",
    ]
    assert sum(CPU_INDEX in c for c in calls) == 1


@pytest.mark.parametrize("var", ["PIP_INDEX_URL", "TORCH_INDEX_URL"])
def test_an_index_given_applies_to_the_torch_install_only(tmp_path, var):
    url = "https://download.pytorch.org/whl/cu126"
    env = {var: url, "TORCH_SPEC": "torch==2.11.0", "FAKE_WHEEL": "2.11.0+cu126 12.6"}
    rc, out, calls = setup(tmp_path, env, torch_installed="2.13.0+cpu -")
    assert rc == 0, out
    assert pip_calls(calls)[:3] == [
        f"pip install -q --index-url {url} --force-reinstall --no-deps torch==2.11.0",
        f"pip install -q --index-url {url} torch==2.11.0",
        "pip install -q -e .[dev,exr]",
    ]
    assert not any(c.startswith("pip-env") for c in calls)  # PIP_INDEX_URL unset for pip
    assert not any(url in c for c in pip_calls(calls)[2:])
    assert "torch 2.11.0+cu126 with CUDA 12.6" in out


def test_python_chooses_the_interpreter(tmp_path):
    pythons = {"python3": ("3.11", True), "python3.12": ("3.12", True)}
    env = {"PYTHON": "python3.12", "FAKE_WHEEL": "2.13.0+cpu -", "FAKE_LOCAL_TORCH": "1"}
    rc, out, calls = setup(tmp_path, env, pythons=pythons)
    assert rc == 0, out
    assert calls[0] == "python3.12 -m venv .venv"
    assert not any(c.startswith("python3 ") for c in calls)


def test_an_old_python3_makes_way_for_the_newest_python3_n_on_path(tmp_path):
    pythons = {"python3": ("3.10", True), "python3.11": ("3.11", True),
               "python3.13": ("3.13", True), "python3.9": ("3.9", True)}  # fmt: skip
    rc, out, calls = setup(
        tmp_path, {"FAKE_WHEEL": "x -", "FAKE_LOCAL_TORCH": "1"}, pythons=pythons
    )
    assert rc == 0, out
    assert calls[0] == "python3.13 -m venv .venv"


def test_python_3_10_is_refused_in_one_line(tmp_path):
    pythons = {"python3": ("3.11", True), "python3.10": ("3.10", True)}
    rc, out, calls = setup(tmp_path, {"PYTHON": "python3.10"}, pythons=pythons)
    assert rc == 1
    assert out == (
        "setup.sh: error: PYTHON=python3.10 is Python 3.10; autoint needs 3.11 or newer: "
        "install python3.11 (or newer) and set PYTHON=python3.11\n"
    )
    assert calls == []  # no venv made, nothing installed


def test_only_an_old_python3_is_refused_in_one_line(tmp_path):
    rc, out, calls = setup(tmp_path, {}, pythons={"python3": ("3.10", True)})
    assert rc == 1
    assert out.count("\n") == 1
    assert out.startswith("setup.sh: error: python3 is Python 3.10; autoint needs 3.11 or newer")
    assert calls == []


def test_a_python_without_venv_support_is_refused_in_one_line(tmp_path):
    rc, out, calls = setup(tmp_path, {}, pythons={"python3": ("3.11", False)})
    assert rc == 1
    assert out == (
        "setup.sh: error: python3 (Python 3.11) cannot make a virtual environment (no "
        "venv/ensurepip module): install python3.11-venv, or set PYTHON to another Python 3.11+\n"
    )
    assert calls == []


def test_a_python_that_is_not_there_is_refused_in_one_line(tmp_path):
    rc, out, calls = setup(tmp_path, {"PYTHON": "python3.14"})
    assert rc == 1
    assert out == (
        "setup.sh: error: PYTHON=python3.14: not found: install Python 3.11 or newer, or set "
        "PYTHON to one (e.g. PYTHON=python3.11)\n"
    )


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
    assert "-m venv" not in " ".join(calls)  # the existing .venv is kept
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
