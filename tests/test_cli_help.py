"""Help that answers: every subcommand described, every argument helped with its default shown;
multi-line config docs whole in `train --help`; one error prefix; the download hint for a
missing paper scene; shell completion."""

import argparse
import sys
from dataclasses import dataclass

import pytest

from autoint_cli.cli.main import HelpFormatter, build_parser, main
from autoint_cli.config import field_docs

#: actions whose help needs no default: flags (their absence is "off") and --help/--version
NO_DEFAULT = (
    argparse._StoreTrueAction,
    argparse._StoreConstAction,
    argparse._HelpAction,
    argparse._VersionAction,
)


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_subcommand_has_a_description_and_every_argument_help_with_its_default():
    problems = []
    for name, parser in subcommands().items():
        if not (parser.description or "").strip():
            problems.append(f"{name}: no description")
        for action in parser._actions:
            flag = "/".join(action.option_strings) or action.dest
            if action.help == argparse.SUPPRESS:
                continue  # hidden: internal flags a command passes to itself
            if not (action.help or "").strip():
                problems.append(f"{name} {flag}: no help")
                continue
            if isinstance(action, NO_DEFAULT) or not action.option_strings:
                continue
            shown = "%(default)" in HelpFormatter("x")._get_help_string(action)
            if not shown and "default" not in action.help:  # None: the help says what then
                problems.append(f"{name} {flag}: default neither shown nor said")
    assert not problems, problems


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_every_help_prints_with_defaults(name, capsys):
    with pytest.raises(SystemExit) as e:
        main([name, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: autoint {name}")
    defaults = [
        a for a in subcommands()[name]._actions if a.option_strings and a.default not in (None, [])
    ]
    for a in defaults:
        if not isinstance(a, NO_DEFAULT):
            assert f"(default: {a.default})" in " ".join(out.split()), a.dest


def test_multi_line_field_docs_are_kept_whole():
    @dataclass
    class Docs:
        lr: float = 1e-3  # learning rate, halved
        # every 1000 steps

        # a note above steps, over
        # two lines
        steps: int = 10  # optimisation steps
        seed: int = 0  # seeds everything

    assert field_docs(Docs) == {
        "lr": "learning rate, halved every 1000 steps",
        "steps": "optimisation steps; a note above steps, over two lines",
        "seed": "seeds everything",
    }


def test_two_line_doc_whole_in_train_help(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # undo the wrapping
    assert (
        "train.precision (Literal['fp32', 'bf16', 'fp16'], default fp32): autocast for the grad "
        "networks; fp16 adds loss scaling, for GPUs without bf16 train.fused_kernels"
    ) in text
    assert (
        "train.clock (Literal['wall', 'cpu'], default wall): what max_minutes counts; wall: "
        "elapsed time; cpu: this process's CPU time"
    ) in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["train", "--stesp=3"],
            "unrecognized arguments: --stesp=3; did you mean --set? (see autoint train --help)",
        ),  # fmt: skip
        (["render"], "the following arguments are required: run (see autoint render --help)"),
        (["eval", "r", "--split", "x"], "argument --split: invalid choice: 'x'"),
        (["nope"], "argument COMMAND: invalid choice: 'nope'"),
    ],
)
def test_argparse_errors_have_one_prefix(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"autoint: error: {message}"), err
    assert err.count("autoint:") == 1 and err.count("\n") == 1 and "usage:" not in err


def test_missing_paper_scene_suggests_the_download_command(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AUTOINT_DATA", raising=False)
    assert main(["train", "blender/lego", "--run-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()  # (the progress display may leave a blank line)
    assert err == (
        "autoint: error: datasets/nerf_synthetic/lego: dataset folder not found: fetch it with "
        "`autoint download blender --scenes lego`, or pass --data PATH"
    )
    fern = tmp_path / "elsewhere" / "nerf_llff_data" / "fern"
    assert main(["train", "llff/cpu", "--data", str(fern), "--run-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert f"`autoint download llff --scenes fern --data-root {tmp_path / 'elsewhere'}`" in err
    other = tmp_path / "mine" / "scene"  # not a paper scene: nothing to download
    assert main(["train", "--data", str(other), "--run-dir", str(tmp_path / "q")]) == 2
    assert capsys.readouterr().err.strip() == f"autoint: error: {other}: dataset folder not found"


def test_completion_script(capsys):
    pytest.importorskip("shtab")
    for shell in ("bash", "zsh"):
        assert main(["completion", shell]) == 0
        script = capsys.readouterr().out
        for word in ("make-scene", "--camera-path", "--set", "blender", "completion"):
            assert word in script, (shell, word)
    assert "complete" in script or "compdef" in script


def test_completion_without_shtab_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "shtab", None)  # import shtab → ImportError
    assert main(["completion", "bash"]) == 2
    assert capsys.readouterr().err == (
        "autoint: error: completion: needs the shtab package: pip install shtab\n"
    )
