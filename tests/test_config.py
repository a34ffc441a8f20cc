"""The typed YAML config loader: parsing, overrides, schema errors, round trip."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from autoint_cli.config import (
    ConfigValueError,
    dump_config,
    field_docs,
    load_config,
)
from autoint_cli.errors import UserError
from autoint_cli.fileio import write_text


@dataclass
class Train:
    lr: float = 5e-4  # Adam learning rate
    steps: int = 100  # optimisation steps
    amsgrad: bool = False  # Adam's amsgrad variant

    def validate(self):
        if self.lr <= 0:
            raise ConfigValueError("lr", "must be > 0")


@dataclass
class Cfg:
    name: str = "x"  # run name
    train: Train = field(default_factory=Train)  # optimisation
    activation: Literal["swish", "sine"] = "swish"  # nonlinearity
    sizes: list[int] = field(default_factory=lambda: [1, 2])  # layer sizes
    box: tuple[float, float] = (0.0, 1.0)  # domain
    seed: int | None = None  # random seed (null: nondeterministic)


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return str(p)


def test_defaults_and_file_and_overrides(tmp_path):
    assert load_config(Cfg, None, []) == Cfg()
    path = write(tmp_path, "train:\n  lr: 1e-3\n  steps: 5\nbox: [-1, 2]\nseed: 3\n")
    cfg = load_config(Cfg, path, ["train.steps=7", "activation=sine", "sizes=[4, 5]", "seed=null"])
    assert cfg.train == Train(lr=1e-3, steps=7)
    assert cfg.box == (-1.0, 2.0) and isinstance(cfg.box, tuple)
    assert (cfg.activation, cfg.sizes, cfg.seed) == ("sine", [4, 5], None)
    assert isinstance(cfg.train.lr, float)


@pytest.mark.parametrize(
    "text, message",
    [
        ("train:\n  lr: abc\n", "key 'train.lr': expected float, got 'abc'"),
        ("train:\n  lrr: 1.0\n", "key 'train.lrr': unknown key (did you mean 'lr'?)"),
        ("train:\n  steps: 1.5\n", "key 'train.steps': expected int, got 1.5"),
        ("train:\n  amsgrad: 1\n", "key 'train.amsgrad': expected bool"),
        ("train:\n  lr: -1\n", "key 'train.lr': must be > 0"),
        ("activation: relu\n", "key 'activation': expected one of 'swish', 'sine'"),
        ("sizes: [1, x]\n", "key 'sizes[1]': expected int, got 'x'"),
        ("box: [1, 2, 3]\n", "key 'box': expected 2 items, got 3"),
        ("seed: x\n", "key 'seed': expected int, got 'x'"),
        ("train: 3\n", "key 'train': expected a mapping of Train keys, got 3"),
        ("name: 3\n", "key 'name': expected str, got 3"),
        ("- 1\n", "expected a mapping of keys at the top"),
    ],
)
def test_schema_errors_name_file_and_key(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(UserError) as e:
        load_config(Cfg, path, [])
    assert str(e.value).startswith(f"{path}: ")
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_override_errors_blame_set(tmp_path):
    path = write(tmp_path, "name: a\ntrain:\n  steps: 5\n")
    with pytest.raises(UserError, match=r"^--set: key 'train.lr': expected float, got 'abc'$"):
        load_config(Cfg, path, ["train.lr=abc"])
    with pytest.raises(UserError, match=r"expected key.sub=value"):
        load_config(Cfg, path, ["train.lr"])
    with pytest.raises(UserError, match=r"key 'name' is not a section"):
        load_config(Cfg, path, ["name.x=1"])


def test_invalid_yaml_names_line(tmp_path):
    path = write(tmp_path, "name: a\ntrain:\n  lr: [1, 2\n  steps: 3\n")
    with pytest.raises(UserError, match=rf"^{path}:\d+: invalid YAML"):
        load_config(Cfg, path, [])
    with pytest.raises(UserError, match="config file not found"):
        load_config(Cfg, str(tmp_path / "missing.yaml"), [])


def test_dump_round_trip_with_docs(tmp_path):
    cfg = Cfg(name="run: 1", train=Train(lr=1e-5, steps=3), box=(-2.0, 2.0), seed=4)
    text = dump_config(cfg)
    assert "lr: 1.0e-05  # Adam learning rate" in text
    assert "train:  # optimisation" in text
    path = tmp_path / "out" / "resolved.yaml"
    write_text(path, dump_config(cfg, header="autoint 1.0\ncommit: abc"))
    assert path.read_text().startswith("# autoint 1.0\n# commit: abc\nname: ")
    assert load_config(Cfg, str(path), []) == cfg
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".tmp-")]
    assert field_docs(Train)["steps"] == "optimisation steps"


def test_override_into_missing_section_blames_set(tmp_path):
    path = write(tmp_path, "seed: 1\n")
    with pytest.raises(UserError, match=r"^--set: key 'name': expected str, got a mapping$"):
        load_config(Cfg, path, ["name.x=1"])
    assert load_config(Cfg, path, ["train.lr=0.1"]).train.lr == 0.1


@dataclass
class Noted:
    lr: float = 1e-3  # learning rate
    # A note for the reader about the next field, over
    # two lines: not the field's one-line doc.
    box: list[list[float]] | None = None  # the clipping box
    sizes: dict[str, int] = field(
        default_factory=lambda: {
            "x": 1,
        }
    )  # sizes by name


def test_field_docs_reads_fields_after_comment_lines():
    assert field_docs(Noted) == {
        "lr": "learning rate",
        "box": "the clipping box",
        "sizes": "sizes by name",
    }


def test_train_help_lists_every_config_field_with_its_doc(capsys):
    import dataclasses

    from autoint_cli.cli.main import main
    from autoint_cli.training.config import RunConfig

    with pytest.raises(SystemExit) as e:
        main(["train", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # undo the line wrapping

    def walk(cls, prefix=""):
        docs = field_docs(cls)
        for f in dataclasses.fields(cls):
            key = f"{prefix}{f.name}"
            assert docs.get(f.name), f"{key} has no one-line doc"
            value = getattr(cls(), f.name)
            if dataclasses.is_dataclass(value):  # a section: its heading, then its fields
                assert f"{key}: {docs[f.name]}" in text
                walk(type(value), key + ".")
            else:
                assert f"{key} (" in text and f"): {docs[f.name]}" in text, key

    walk(RunConfig)
    assert "data.aabb (" in text and "test_every" not in text
