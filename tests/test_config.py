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
from autoint_cli.presets import resolve_config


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
    # A note above the next field, over
    # two lines: the end of its doc.
    box: list[list[float]] | None = None  # the clipping box
    sizes: dict[str, int] = field(
        default_factory=lambda: {
            "x": 1,
        }
    )  # sizes by name


def test_field_docs_reads_fields_after_comment_lines():
    assert field_docs(Noted) == {
        "lr": "learning rate",
        "box": "the clipping box; a note above the next field, over two lines: the end of its doc.",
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


# --------------------------------------------------------------------- base: composition


def cli_error(capsys, argv) -> str:
    """`autoint ARGV`'s one-line error (exit 2)."""
    from autoint_cli.cli.main import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("autoint: error: ") and "\n" not in err, err
    return err.removeprefix("autoint: error: ")


def test_base_merges_key_by_key_child_wins(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "grand.yaml").write_text("name: g\nsizes: [1, 2, 3]\ntrain: {lr: 0.1, steps: 7}\n")
    (tmp_path / "sub" / "parent.yaml").write_text(
        "base: ../grand.yaml\nactivation: sine\ntrain: {steps: 9}\n"
    )
    (tmp_path / "child.yaml").write_text("base: sub/parent.yaml\nsizes: [4]\ntrain: {lr: 0.5}\n")
    cfg = load_config(Cfg, tmp_path / "child.yaml", ["train.amsgrad=true"])
    # name from the grandparent, activation from the parent, train merged over three files,
    # the child's list replacing (not extending) the grandparent's.
    assert (cfg.name, cfg.activation, cfg.sizes) == ("g", "sine", [4])
    assert (cfg.train.lr, cfg.train.steps, cfg.train.amsgrad) == (0.5, 9, True)


def test_base_names_a_preset_and_errors_blame_the_file_that_set_the_key(tmp_path):
    from autoint_cli.training.config import RunConfig

    mine = tmp_path / "mine.yaml"
    mine.write_text("base: blender/cpu\nname: mine\ntrain:\n  lr: 1.0e-3\n")
    cfg, cpu = load_config(RunConfig, mine), load_config(RunConfig, resolve_config("blender/cpu"))
    assert (cfg.name, cfg.train.lr, cfg.train.steps) == ("mine", 1e-3, cpu.train.steps)
    assert (cfg.field, cfg.data) == (cpu.field, cpu.data)
    (tmp_path / "bad.yaml").write_text("train: {lr: abc, steps: 3}\n")
    (tmp_path / "ok.yaml").write_text("base: bad.yaml\nname: ok\n")
    with pytest.raises(UserError, match=r"bad\.yaml: key 'train\.lr': expected float"):
        load_config(Cfg, tmp_path / "ok.yaml")
    with pytest.raises(UserError, match=r"^--set: key 'train\.lr'"):
        load_config(Cfg, tmp_path / "ok.yaml", ["train.lr=xyz"])


def test_base_cycles_and_missing_bases_are_one_line_naming_the_file(tmp_path, capsys):
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nname: b\n")
    (tmp_path / "self.yaml").write_text("base: self.yaml\n")
    (tmp_path / "lost.yaml").write_text("base: blender/nope\n")
    (tmp_path / "list.yaml").write_text("base: [blender/cpu]\n")
    a = tmp_path / "a.yaml"
    assert cli_error(capsys, ["train", str(a)]) == (
        f"{tmp_path / 'b.yaml'}: base 'a.yaml': a cycle (a.yaml → b.yaml → a.yaml)"
    )
    assert cli_error(capsys, ["train", str(tmp_path / "self.yaml")]).endswith(
        "base 'self.yaml': a cycle (self.yaml → self.yaml)"
    )
    err = cli_error(capsys, ["train", str(tmp_path / "lost.yaml")])
    assert err.startswith(f"{tmp_path / 'lost.yaml'}: base 'blender/nope': no such file")
    assert "not a preset name" in err
    assert cli_error(capsys, ["train", str(tmp_path / "list.yaml")]) == (
        f"{tmp_path / 'list.yaml'}: key 'base': expected a preset name or a YAML path, got a list"
    )


def test_shipped_presets_compose():
    from autoint_cli.presets import aliases, list_presets
    from autoint_cli.training.config import RunConfig

    def get(name, *sets):
        return load_config(RunConfig, resolve_config(name), list(sets))

    paper, llff = get("blender/paper"), get("llff/paper")
    assert (paper.field, paper.train.lr) == (llff.field, llff.train.lr)  # one set of networks
    assert (llff.data.format, llff.data.factor, llff.train.rays_per_step) == ("llff", 8, 1024)
    cpu, llff_cpu = get("blender/cpu"), get("llff/cpu")
    assert (llff_cpu.data.format, llff_cpu.data.aabb, llff_cpu.train.rays_per_step) == (
        "llff",
        None,
        512,
    )
    assert llff_cpu.field == cpu.field and llff_cpu.train.lr == cpu.train.lr
    cpu, llff_cpu = get("blender/cpu", "model=nerf"), get("llff/cpu", "model=nerf")
    assert (cpu.nerf.raw_noise_std, llff_cpu.nerf.raw_noise_std) == (0.0, 1.0)
    assert llff_cpu.nerf.width == cpu.nerf.width == 128
    for precision in ("bf16", "fp16"):
        gpu = get(f"blender/gpu_{precision}")
        assert (gpu.train.precision, gpu.train.chunk, gpu.field) == (precision, 4096, paper.field)
    # The former names still resolve: lego/fern with their run names, the rest as aliases.
    assert get("blender/lego") == get("blender/paper", "name=blender_lego")
    assert get("llff/fern").name == "llff_fern" and get("llff/fern").data == llff.data
    assert aliases() == {
        "blender/lego_cpu": "blender/cpu",
        "blender/lego_gpu_bf16": "blender/gpu_bf16",
        "blender/lego_gpu_fp16": "blender/gpu_fp16",
    }
    assert get("blender/lego_cpu") == get("blender/cpu")
    # Every preset's default scene lies under datasets/ (the data root), none elsewhere.
    for name in list_presets():
        if not name.startswith("experiments/") and name != "builtin":
            assert get(name).data.path.startswith("datasets/"), name


def test_a_former_scene_preset_name_says_what_to_use(capsys):
    err = cli_error(capsys, ["train", "blender/chair"])
    assert err == (
        "blender/chair: config file not found and not a preset name (use blender/paper "
        "--data datasets/nerf_synthetic/chair, or blender/cpu)"
    )


def test_train_data_sets_the_scene_and_the_run_name(written, tmp_path, monkeypatch, capsys):
    from autoint_cli.cli.main import main
    from autoint_cli.cli.train import data_overrides
    from autoint_cli.training.config import RunConfig

    assert data_overrides("x/nerf_synthetic/chair/") == [
        "data.path=x/nerf_synthetic/chair/",
        "name=chair",
    ]
    monkeypatch.chdir(tmp_path)
    items = ["data.factor=1", "train.steps=1", "train.max_minutes=0", "train.threads=1"]
    items += ["field.width=16", "field.layers=2"]
    tiny = [x for item in items for x in ("--set", item)]
    scene = written["root"] / "blender"
    assert main(["train", "blender/cpu", "--data", str(scene), *tiny]) == 0
    cfg = load_config(RunConfig, tmp_path / "runs" / "blender" / "config.yaml")
    assert (cfg.name, cfg.data.path, cfg.field.width) == ("blender", str(scene), 16)
    assert main(["train", "blender/cpu", "--data", str(scene), "--set", "name=mine", *tiny]) == 0
    assert (tmp_path / "runs" / "mine" / "config.yaml").is_file()
    capsys.readouterr()
    # A preset's default scene that is not there: the loader's one line, with the download.
    assert cli_error(capsys, ["train", "blender/paper"]) == (
        "datasets/nerf_synthetic/lego: dataset folder not found: fetch it with "
        "`autoint download blender --scenes lego`, or pass --data PATH"
    )


# --------------------------------------------------------------------- YAML robustness


@pytest.mark.parametrize(
    "text, problem",
    [
        ("? [a, b]\n: 1\n", ":1: invalid YAML: a list as a key"),
        ("train:\n  {x: 1}: 2\n", ":2: invalid YAML: a mapping as a key"),
        ("a: " + "[" * 20_000 + "]" * 20_000 + "\n", ": invalid YAML: nested too deeply"),
        ("a:\n" + "".join(f"{' ' * i} b{i}:\n" for i in range(1, 3000)), "nested too deeply"),
    ],
    ids=["unhashable-list-key", "unhashable-mapping-key", "flow-20000-deep", "block-3000-deep"],
)
def test_hostile_yaml_is_one_line_naming_the_file(tmp_path, capsys, text, problem):
    path = write(tmp_path, text)
    with pytest.raises(UserError) as e:
        load_config(Cfg, path, [])
    assert str(e.value).startswith(path) and problem in str(e.value) and "\n" not in str(e.value)
    assert cli_error(capsys, ["train", path]).startswith(path)
    with pytest.raises(UserError, match=r"^--set a: value nested too deeply$"):
        load_config(Cfg, None, ["a=" + "[" * 20_000])


def test_cache_root_is_one_place_and_a_file_there_is_one_line(tmp_path, monkeypatch, capsys):
    from autoint_cli import paths
    from autoint_cli.data import builtin, cache
    from autoint_cli.metrics import weights

    monkeypatch.setenv("AUTOINT_CACHE", "~/c")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert paths.cache_root() == weights.cache_dir() == builtin.cache_dir() == tmp_path / "c"
    assert cache.scene_cache_dir() == tmp_path / "c" / "scenes"
    monkeypatch.delenv("AUTOINT_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert paths.cache_root() == tmp_path / "xdg" / "autoint"
    monkeypatch.setenv("AUTOINT_DATA", str(tmp_path / "d"))
    assert paths.data_root() == tmp_path / "d"
    (tmp_path / "file").write_text("not a folder")
    for value in (tmp_path / "file", tmp_path / "file" / "below"):
        monkeypatch.setenv("AUTOINT_CACHE", str(value))
        err = cli_error(capsys, ["train", "builtin", "--run-dir", str(tmp_path / "r")])
        assert (
            err
            == f"AUTOINT_CACHE={value}: {tmp_path / 'file'} is a file, not a folder (cache root)"
        )
