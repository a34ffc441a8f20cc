"""Plugins from outside the package: an installed distribution's entry points (``autoint.models``,
``autoint.formats``, ``autoint.samplers``) register a model, a format and a sampler.

The "installed package" is a dist-info folder and a module written into a temporary folder on
``sys.path`` (and on ``PYTHONPATH`` for the ``autoint train`` subprocesses): the registries pick
its entry points up, ``autoint train`` trains with its sampler without any registration in this
repository, ``autoint reproduce samplers`` runs it, and a broken entry point is left out with
one warning line while the others still register.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from importlib import import_module
from pathlib import Path

import pytest
import yaml

from autoint_cli.cli.main import main
from autoint_cli.data import detect_format, format_names, load_installed_formats
from autoint_cli.render import registry as model_registry
from autoint_cli.render.samplers import base as sampler_base
from autoint_cli.render.samplers import sampler_names
from autoint_cli.render.samplers.registry import load_installed

from .test_training import TINY

REPO = Path(__file__).resolve().parents[1]
format_registry = import_module("autoint_cli.data.formats")  # the module, not the function

PLUGIN = '''
"""A separately installed autoint plugin: one sampler and one scene format."""
from dataclasses import dataclass

import torch

from autoint_cli.data.formats import SceneFormat
from autoint_cli.render.samplers import RaySamples, Sampler, SamplerConfig, SamplerSpec


@dataclass
class EdgesConfig(SamplerConfig):
    kind: str = "edges"
    power: float = 2.0  # posts at near + (far - near)·(i/N)^power


class Edges(Sampler):
    def sample(self, rays, n=None, probe=None, generator=None, train=False):
        n = n or self.n
        u = torch.linspace(0.0, 1.0, n + 1, dtype=rays.near.dtype) ** self.settings.power
        return RaySamples(rays.near[:, None] + (rays.far - rays.near)[:, None] * u)


EDGES = SamplerSpec("edges", EdgesConfig, Edges, "posts denser near the camera")
NPZ = SceneFormat("npzscene", lambda root, factor, **o: None,
                  lambda root: (root / "scene.npz").is_file(), "scene.npz")
NOT_A_SPEC = 42
'''

ENTRY_POINTS = """
[autoint.samplers]
edges = autoint_tiny_plugin:EDGES
broken = autoint_tiny_plugin_missing:EDGES
[autoint.formats]
npzscene = autoint_tiny_plugin:NPZ
wrong = autoint_tiny_plugin:NOT_A_SPEC
[autoint.models]
dummy = tests.test_model_plugin:DUMMY
"""


@pytest.fixture
def installed(tmp_path, monkeypatch):
    """The plugin installed into a folder on sys.path and PYTHONPATH; the registries restored
    afterwards."""
    site = tmp_path / "site"
    info = site / "autoint_tiny_plugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(
        "Metadata-Version: 2.1\nName: autoint-tiny-plugin\nVersion: 0.1\n"
    )
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    (site / "autoint_tiny_plugin.py").write_text(textwrap.dedent(PLUGIN))
    monkeypatch.syspath_prepend(str(site))
    paths = [str(site), str(REPO), os.environ.get("PYTHONPATH", "")]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in paths if p))
    saved = [(d, dict(d)) for d in (sampler_base._REGISTERED, format_registry._FORMATS,
                                     model_registry._MODELS)]  # fmt: skip
    yield site
    for registry, before in saved:
        registry.clear()
        registry.update(before)
    sys.modules.pop("autoint_tiny_plugin", None)


def test_entry_points_register_a_sampler_a_format_and_a_model(installed, tmp_path, capsys):
    assert "edges" not in sampler_names()
    assert load_installed() == ["edges"]
    assert load_installed_formats() == ["npzscene"]
    assert model_registry.load_installed() == ["dummy"]
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all(line.startswith("autoint: warning: plugin") for line in err)
    assert "'broken' (autoint.samplers) left out: No module named" in err[0]
    assert "'wrong' (autoint.formats) left out: autoint_tiny_plugin:NOT_A_SPEC is a int" in err[1]
    assert sampler_names()[-1] == "edges" and format_names()[-1] == "npzscene"
    assert "dummy" in model_registry.model_names()
    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / "scene.npz").write_bytes(b"")
    assert detect_format(scene) == "npzscene"  # detected after the built-in formats
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    assert "posts denser near the camera (<model section>.sampler.kind: edges)" in text
    assert "dummy.samples (int, default 4)" in text


def test_an_installed_sampler_trains_through_the_cli(installed, written, tmp_path):
    """A fresh `autoint train` process finds the plugin by its entry point alone."""
    run = tmp_path / "run"
    items = [f"data.path={written['root'] / 'blender'}", *TINY, "train.steps=2"]
    items += ["field.sampler.kind=edges", "field.sampler.power=3"]
    cmd = [sys.executable, "-m", "autoint_cli", "train", "--run-dir", str(run)]
    cmd += [a for item in items for a in ("--set", item)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "warning: plugin 'broken'" in done.stderr  # the broken one only warns
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["field"]["sampler"] == {"kind": "edges", "power": 3.0}


def test_an_installed_sampler_is_a_method_of_reproduce_samplers(installed, tmp_path):
    load_installed()  # this process's registry: the study's --samplers choices
    out = tmp_path / "study"
    argv = ["reproduce", "samplers", "--settings", "builtin", "--sections", "4", "--seeds", "0",
            "--samplers", "uniform", "edges", "--minutes", "0.02", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    rows = json.loads((out / "results.json").read_text())
    assert sorted(rows) == ["builtin/N4_edges_s0", "builtin/N4_uniform_s0"]
    edges = rows["builtin/N4_edges_s0"]
    assert edges["steps"] > 0 and 0 < edges["psnr"] < 60 and edges["evals_per_ray"] == 5
    posts = edges["trace"]["posts"][0]  # the plugin's posts: (i/4)² of [near, far]
    fractions = [(p - posts[0]) / (posts[-1] - posts[0]) for p in posts]
    assert fractions == pytest.approx([0.0, 1 / 16, 4 / 16, 9 / 16, 1.0], abs=1e-5)
