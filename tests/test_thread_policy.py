"""The CLI's thread policy: idle OpenMP workers sleep (``OMP_WAIT_POLICY=PASSIVE``) unless the
user chose, set before torch loads libgomp; the thread count stays the user's.

What libgomp actually took is read from its own report (``OMP_DISPLAY_ENV=VERBOSE``, printed
when the library loads), in fresh processes: this one imported torch long ago."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest

from autoint_cli.threads import WAIT_VARS, set_wait_policy

# libgomp's spin count for each wait policy: unset 300000, PASSIVE 0, ACTIVE 30 billion.
SLEEPS, SPINS_BRIEFLY, SPINS = "0", "300000", "30000000000"


@pytest.mark.parametrize(
    ("env", "after", "changed"),
    [
        ({}, {"OMP_WAIT_POLICY": "PASSIVE"}, True),
        ({"OMP_WAIT_POLICY": " "}, {"OMP_WAIT_POLICY": "PASSIVE"}, True),  # blank: unset
        ({"OMP_WAIT_POLICY": "ACTIVE"}, {"OMP_WAIT_POLICY": "ACTIVE"}, False),
        ({"GOMP_SPINCOUNT": "1000"}, {"GOMP_SPINCOUNT": "1000"}, False),
        ({"OMP_NUM_THREADS": "3"}, {"OMP_NUM_THREADS": "3", "OMP_WAIT_POLICY": "PASSIVE"}, True),
    ],
)
def test_set_wait_policy_fills_only_an_unset_policy(env, after, changed):
    assert set_wait_policy(env) is changed
    assert env == after


def run_python(code: str, args: list[str] = (), **env: str) -> tuple[dict[str, str], str]:
    """(libgomp's settings as it loaded, stdout) of ``python -c code`` in an environment with
    no wait policy or thread count of this process's, plus ``env``."""
    base = {k: v for k, v in os.environ.items() if k not in (*WAIT_VARS, "OMP_NUM_THREADS")}
    proc = subprocess.run(
        [sys.executable, "-c", code, *args],
        env={**base, "OMP_DISPLAY_ENV": "VERBOSE", **env},
        capture_output=True,
        text=True,
        check=True,
    )
    settings = dict(re.findall(r"^\s+(\w+) = '([^']*)'$", proc.stderr, re.MULTILINE))
    assert "GOMP_SPINCOUNT" in settings, proc.stderr  # torch's OpenMP is libgomp
    return settings, proc.stdout


# Importing the CLI and building its parser imports every subcommand, hence torch.
CLI = "from autoint_cli.cli.main import build_parser; build_parser(); import torch; "


def test_the_cli_makes_workers_sleep_before_torch_loads():
    settings, out = run_python(CLI + "print(torch.get_num_threads())")
    assert settings["OMP_WAIT_POLICY"] == "PASSIVE" and settings["GOMP_SPINCOUNT"] == SLEEPS
    assert int(out) == len(os.sched_getaffinity(0))  # the count is still torch's default
    # without the CLI, libgomp's own default (what autoint had before): a brief spin
    settings, _ = run_python("import torch")
    assert settings["GOMP_SPINCOUNT"] == SPINS_BRIEFLY


@pytest.mark.parametrize(
    ("env", "spins", "threads"),
    [
        ({"OMP_WAIT_POLICY": "ACTIVE"}, SPINS, None),
        ({"OMP_WAIT_POLICY": "passive"}, SLEEPS, None),
        ({"GOMP_SPINCOUNT": "1000"}, "1000", None),
        ({"OMP_NUM_THREADS": "1"}, SLEEPS, 1),
    ],
)
def test_a_users_settings_win(env, spins, threads):
    settings, out = run_python(CLI + "print(torch.get_num_threads())", **env)
    assert settings["GOMP_SPINCOUNT"] == spins
    assert int(out) == (threads or len(os.sched_getaffinity(0)))


def test_train_threads_sets_the_count_under_the_policy(tmp_path):
    tiny = ["data.builtin_size=8", "data.builtin_views=2", "field.width=16", "field.layers=2"]
    tiny += ["field.sampler.width=16", "train.steps=1", "train.rays_per_step=64", "device=cpu"]
    threads = len(os.sched_getaffinity(0)) + 1  # not torch's default (the core count)
    tiny += [f"train.threads={threads}"]
    args = ["train", "builtin", "--run-dir", str(tmp_path / "run")]
    args += [x for item in tiny for x in ("--set", item)]
    code = "import sys; from autoint_cli.cli.main import main; import torch; "
    code += "rc = main(sys.argv[1:]); print(rc, torch.get_num_threads())"
    settings, out = run_python(code, args)
    assert settings["GOMP_SPINCOUNT"] == SLEEPS
    assert out.split()[-2:] == ["0", str(threads)]
