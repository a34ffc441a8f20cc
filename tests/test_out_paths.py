"""`render`/`eval` refuse an ``--out`` below a file, and `eval` checks every RUN before it
renders any: one line, exit 2, nothing written."""

from __future__ import annotations

import pytest

from autoint_cli.cli.main import main

from .test_bad_inputs import assert_one_error, snapshot
from .test_training import TINY


@pytest.fixture(scope="module")
def run(written, tmp_path_factory):
    folder = tmp_path_factory.mktemp("out") / "run"
    sets = [f"data.path={written['root'] / 'blender'}", "device=cpu", *TINY, "train.steps=2"]
    assert main(["train", "--run-dir", str(folder), *[x for s in sets for x in ("--set", s)]]) == 0
    return folder


@pytest.mark.parametrize("command", ["render", "eval"])
def test_out_below_a_file_is_refused(run, tmp_path, capsys, command):
    (tmp_path / "afile").write_text("x")
    before = snapshot(run)
    assert main([command, str(run), "--out", str(tmp_path / "afile" / "x")]) == 2
    assert_one_error(capsys.readouterr().err, "--out", "lies below the file")
    assert snapshot(run) == before


def test_eval_checks_every_run_before_rendering(run, tmp_path, capsys):
    before = snapshot(run)
    assert main(["eval", str(run), str(tmp_path / "missing"), "--lpips", "none"]) == 2
    assert_one_error(capsys.readouterr().err, "missing", "not a run folder")
    assert snapshot(run) == before  # nothing rendered into the first run
