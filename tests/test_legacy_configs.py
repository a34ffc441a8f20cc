"""Old spellings: configs and run folders from before samplers had their own subsection.

`training/legacy.py` translates them in one place: the old keys of `field` and `nerf` into the
section's `sampler:` subsection, the grid sampler's old weight names in checkpoints. An old run
folder (its config.yaml and its checkpoints' configs in the old spelling, its weights under the
old names) resumes, renders and evaluates; a config mixing an old key with a `sampler:`
subsection is refused in one line naming the key and its new spelling.
"""

from __future__ import annotations

import math

import pytest
import torch
import yaml

from autoint_cli.cli.main import main
from autoint_cli.config import ConfigValueError, load_config
from autoint_cli.errors import UserError
from autoint_cli.evaluation import read_metrics_json
from autoint_cli.training.checkpoint import latest_checkpoint
from autoint_cli.training.config import RunConfig
from autoint_cli.training.legacy import translate, translate_weights
from autoint_cli.training.logs import read_log

from .test_training import TINY


def test_old_field_keys_become_the_sampler_subsection():
    old = {"field": {"width": 64, "use_sampler": True, "sampler": "grid", "grid_resolution": 16,
                     "grid_posts": "span", "sampler_width": 32, "coarse_sections": 8,
                     "min_section_width": 0.1}}  # fmt: skip
    assert translate(old) == {"field": {"width": 64, "sampler": {
        "kind": "grid", "resolution": 16, "posts": "span", "min_width": 0.1}}}  # fmt: skip
    off = {"field": {"use_sampler": False, "sampler": "paper", "sampler_width": 32}}
    assert translate(off) == {"field": {"sampler": {"kind": "uniform"}}}
    paper = {"field": {"sampler_width": 32, "sampler_lr_scale": 2.0, "sampler_bins": 8}}
    assert translate(paper) == {
        "field": {"sampler": {"kind": "paper", "width": 32, "lr_scale": 2.0}}
    }
    nerf = {"model": "nerf", "nerf": {"coarse_samples": 32, "fine_samples": 16, "width": 8}}
    assert translate(nerf) == {
        "model": "nerf",
        "nerf": {"samples": 32, "width": 8, "sampler": {"kind": "coarse-fine", "fine": 16}},
    }
    # another model's section is not this run's: left alone (the loader drops it)
    assert translate({"model": "nerf", "field": {"use_sampler": False}}) == {
        "model": "nerf",
        "field": {"use_sampler": False},
    }
    new = {"field": {"sampler": {"kind": "grid"}}}
    assert translate(new) is new  # nothing old: the same mapping
    assert translate_weights({"density_grid.grid": 1, "nets.0.w": 2}) == {
        "sampler.density.grid": 1,
        "nets.0.w": 2,
    }


def test_an_old_key_beside_the_new_subsection_is_refused_in_one_line():
    with pytest.raises(ConfigValueError) as e:
        translate({"field": {"sampler": {"kind": "grid"}, "grid_resolution": 16}})
    assert e.value.key == "field.grid_resolution"
    assert "write it field.sampler.resolution (kind grid)" in e.value.message
    with pytest.raises(UserError) as e:
        load_config(RunConfig, "configs/blender/cpu.yaml", ["field.use_sampler=false"])
    assert str(e.value) == (
        "--set: key 'field.use_sampler': an old spelling beside field.sampler: write it "
        "field.sampler.kind (uniform for false)"
    )


def test_old_keys_load_to_the_same_config_as_the_new_ones():
    old = load_config(RunConfig, None, ["field.sampler=grid", "field.grid_resolution=8"])
    new = load_config(RunConfig, None, ["field.sampler.kind=grid", "field.sampler.resolution=8"])
    assert old == new and new.field.sampler.resolution == 8
    nerf = load_config(RunConfig, None, ["model=nerf", "nerf.coarse_samples=8"])
    assert nerf.nerf.samples == 8 and nerf.nerf.sampler.kind == "coarse-fine"


def _to_old_spelling(config: dict) -> dict:
    """A new-spelling run config written as an autoint before the sampler subsection did."""
    field = dict(config["field"])
    sampler = field.pop("sampler")
    names = {"resolution": "grid_resolution", "warmup": "grid_warmup", "fraction":
             "grid_fraction", "min_width": "min_section_width"}  # fmt: skip
    field["use_sampler"], field["sampler"] = True, sampler.pop("kind")
    for key, value in sampler.items():
        field[names.get(key, f"grid_{key}")] = value
    field["sampler_width"], field["sampler_layers"] = 16, 2  # inert keys of another kind
    render = config["render"]
    return {**config, "field": field, "render": render}


def test_an_old_run_folder_resumes_renders_and_evaluates(written, tmp_path, capsys):
    run = tmp_path / "old"
    sets = [f"data.path={written['root'] / 'blender'}", *TINY, "field.sampler.kind=grid",
            "field.sampler.resolution=6", "field.sampler.warmup=2", "train.steps=3",
            "train.ckpt_every=3", "train.log_every=1"]  # fmt: skip
    flags = [x for s in sets for x in ("--set", s)]
    assert main(["train", "--run-dir", str(run), *flags]) == 0
    # rewrite it as an old autoint left it: config.yaml, the checkpoint's config and weights
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    (run / "config.yaml").write_text(yaml.safe_dump(_to_old_spelling(cfg)))
    path = latest_checkpoint(run)
    state = torch.load(path, weights_only=True)
    state["config"] = _to_old_spelling(state["config"])
    state["model"] = {k.replace("sampler.density.", "density_grid."): v
                      for k, v in state["model"].items()}  # fmt: skip
    assert "density_grid.grid" in state["model"]
    torch.save(state, path)

    assert main(["train", "--run-dir", str(run), "--set", "train.steps=5"]) == 0
    assert [r["step"] for r in read_log(run / "log.csv")] == [1, 2, 3, 4, 5]
    saved = yaml.safe_load((run / "config.yaml").read_text())  # written back in the new spelling
    assert saved["field"]["sampler"]["kind"] == "grid" and "grid_resolution" not in saved["field"]
    assert main(["render", str(run), "--split", "test", "--limit", "1"]) == 0
    out = tmp_path / "eval"
    assert main(["eval", str(run), "--lpips", "none", "--out", str(out)]) == 0
    views, scenes, _ = read_metrics_json(out / "metrics.json")
    assert math.isfinite(scenes[0].psnr) and scenes[0].psnr > 5


def test_the_presets_use_the_new_spelling():
    from autoint_cli.config import read_config
    from autoint_cli.presets import find_preset, list_presets

    runs = [n for n in list_presets() if not n.startswith("experiments/")]
    assert "blender/cpu" in runs and "builtin" in runs
    for name in runs:
        data, _ = read_config(find_preset(name))
        for model in ("autoint", "nerf"):
            mapping = {**data, "model": model}
            assert translate(mapping) is mapping, name  # no old key for either model
