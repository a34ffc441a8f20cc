"""The paper's experiments as a list of independent `autoint train` runs.

Table 1 (LLFF) and Table 2 (Blender) are 8 scenes × 4 methods each (NeRF, AutoInt N=8/16/32):
64 runs. Figure 6 is lego AutoInt at N ∈ {2, 4, 8, 16, 32, 64} with and without the sampling
network: 12 settings, of which N = 8/16/32 with the sampler *are* Table 2's lego runs (the
shipped configs train with the sampler), so Fig. 6 adds 9 runs: 73 in all. A run planned by two
parts is trained once and listed once, with both parts named.

Each run is the shipped config plus ``--set`` overrides (data path, method, the user's own), in
its own run folder ``OUT/<dataset>/<scene>/<method>``; `autoint train` resumes that folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from ..catalog import DATA_FOLDERS, paper_scenes
from ..config import load_config, to_dict
from ..data import scene_problem
from ..errors import UserError
from ..paths import data_root as default_data_root
from ..presets import presets_root
from ..render.registry import model_spec, model_specs
from ..runs import SPEED_SECTIONS as FIG6_SECTIONS  # the N of Figure 6, defined once
from ..training.checkpoint import list_checkpoints
from ..training.config import DEFAULT_MODEL, RunConfig

CONFIGS = presets_root()  # the shipped presets: <dataset>/paper.yaml, <dataset>/cpu.yaml
TABLE_DATASETS = {"table1": "llff", "table2": "blender"}
PARTS = ("table1", "table2", "fig6")
PART_TITLES = {"table1": "Table 1 (LLFF)", "table2": "Table 2 (Blender)", "fig6": "Fig. 6 (lego)"}
BUILTIN = "builtin"  # the procedural scene, in both formats, in place of the paper's scenes
DONE_MARKER = "reproduce.done"  # written when `autoint train` of the run exited 0
# The CPU settings the LLFF paper config borrows from the Blender CPU config when there is no
# configs/llff/cpu.yaml: everything but the data section (steps, budget, threads), plus the
# section of each model it is run with (`cpu_sections`).
CPU_SECTIONS = ("train", "render")


def cpu_sections(model: str) -> tuple[str, ...]:
    """The sections of a ``model`` run laid over the LLFF paper config at CPU scale."""
    key = model_spec(model).key
    return CPU_SECTIONS + ((key,) if key else ())


def autoint(n: int, sampler: bool = True) -> tuple[str, tuple[str, ...]]:
    """(method name, overrides) of AutoInt with ``n`` sections, with or without the sampler
    (Figure 6's settings)."""
    name = f"autoint{n}" + ("" if sampler else "-nosampler")
    sets = ("model=autoint", f"field.n_sections={n}")
    return name, sets + (() if sampler else ("field.sampler.kind=uniform",))


def table_methods() -> dict[str, tuple[str, ...]]:
    """The table methods of every registered model (`ModelSpec.methods`): name → ``--set``
    items (NeRF: ``nerf``; AutoInt: ``autoint8``, ``autoint16``, ``autoint32``)."""
    return {name: sets for spec in model_specs() for name, sets in spec.methods().items()}


def method_model(sets: tuple[str, ...]) -> str:
    """The model a method's ``--set`` items choose (the default model without one)."""
    chosen = [item.partition("=")[2] for item in sets if item.startswith("model=")]
    return chosen[-1] if chosen else DEFAULT_MODEL


@dataclass(frozen=True)
class PlannedRun:
    parts: tuple[str, ...]  # the tables/figure this run is in, e.g. ("table2", "fig6")
    dataset: str  # blender or llff
    scene: str  # lego, fern, ... or builtin
    method: str  # nerf, autoint8, autoint8-nosampler, ...
    config: Path  # the shipped config it starts from
    overrides: tuple[str, ...]  # --set KEY=VALUE items, in order
    folder: Path  # its run folder
    data: Path | None  # the scene folder it reads (None: the built-in scene)

    def train_args(self) -> list[str]:
        """Arguments of `autoint train` for this run (after ``train``)."""
        sets = [a for item in self.overrides for a in ("--set", item)]
        return [str(self.config), "--run-dir", str(self.folder), *sets]

    def missing_data(self) -> str | None:
        """Why the run cannot start for lack of data (None: its data is there)."""
        return None if self.data is None else scene_problem(self.data, self.dataset)

    def state(self) -> str:
        """done (trained to the end), partial (has checkpoints: will resume) or new."""
        if (self.folder / DONE_MARKER).is_file():
            return "done"
        return "partial" if list_checkpoints(self.folder) else "new"


def _shown(path: Path) -> Path:
    """``path`` relative to the working directory when it lies below it (shorter commands)."""
    try:
        return path.relative_to(Path.cwd())
    except ValueError:
        return path


def _split(text: str | None, allowed: list[str], what: str) -> list[str] | None:
    if text is None:
        return None
    items = [s.strip().lower() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise UserError(
            f"--{what} {text!r}: unknown {', '.join(bad) or '(empty)'} "
            f"(choose from {', '.join(allowed)})"
        )
    return items


def _flatten(data: dict, prefix: str = "") -> list[str]:
    """A nested YAML mapping as KEY=VALUE override items (values as YAML scalars)."""
    out = []
    for key, value in data.items():
        if isinstance(value, dict):
            out += _flatten(value, f"{prefix}{key}.")
        else:
            text = yaml.safe_dump(value, default_flow_style=True).removesuffix("...\n")
            out.append(f"{prefix}{key}={text.strip()}")
    return out


def cpu_config(
    dataset: str, configs: Path, scene_config: Path, model: str = DEFAULT_MODEL
) -> tuple[Path, tuple[str, ...]]:
    """The CPU-scale config of ``dataset`` and the overrides it needs for a ``model`` run:
    ``<dataset>/cpu.yaml``, else ``<dataset>/lego_cpu.yaml``, else (LLFF) the scene's paper
    config with the CPU sections (`cpu_sections`) of the Blender CPU config laid over it."""
    for name in ("cpu.yaml", "lego_cpu.yaml"):
        if (configs / dataset / name).is_file():
            return configs / dataset / name, ()
    if dataset == "blender":
        raise UserError(f"{configs / 'blender'}: no cpu.yaml or lego_cpu.yaml for --scale cpu")
    base, sets = cpu_config("blender", configs, scene_config, model)
    # Every key of the resolved sections, not just those the file spells out: a key it leaves
    # at its default (fused_kernels) must not keep the paper config's value.
    cpu = to_dict(load_config(RunConfig, base, [*sets, f"model={model}"]))
    return scene_config, tuple(_flatten({k: cpu[k] for k in cpu_sections(model)}))


def plan(
    scenes: str | None = None,
    methods: str | None = None,
    parts: str | None = None,
    scale: str = "paper",
    data_root: str | None = None,
    out: str | None = None,
    overrides: list[str] = (),
    configs: Path = CONFIGS,
) -> list[PlannedRun]:
    """The runs of the selected ``parts`` (comma-separated; default all), ``scenes`` (names,
    ``blender``/``llff`` for a whole table, or ``builtin``) and table ``methods``."""
    every = paper_scenes("llff") + paper_scenes("blender")
    scene_list = _split(scenes, [*every, "blender", "llff", BUILTIN], "scenes") or every
    table = table_methods()
    method_list = _split(methods, list(table), "methods") or list(table)
    part_list = _split(parts, list(PARTS), "parts") or list(PARTS)
    root = Path(out or f"runs/reproduce-{scale}")
    wanted = {
        ds: [s for s in paper_scenes(ds) if s in scene_list or ds in scene_list]
        + ([BUILTIN] if BUILTIN in scene_list else [])
        for ds in DATA_FOLDERS
    }
    settings: dict[tuple[str, str, str], list] = {}  # (dataset, scene, method) -> parts, sets
    for part in part_list:
        if part == "fig6":
            if "lego" in wanted["blender"]:
                for n in FIG6_SECTIONS:
                    for sampler in (True, False):
                        name, sets = autoint(n, sampler)
                        settings.setdefault(("blender", "lego", name), [[], sets])[0].append(part)
            continue
        ds = TABLE_DATASETS[part]
        for scene in wanted[ds]:
            for name in method_list:
                key = (ds, scene, name)
                settings.setdefault(key, [[], table[name]])[0].append(part)
    runs = []
    for (ds, scene, name), (in_parts, method_sets) in settings.items():
        runs.append(
            _run(
                ds,
                scene,
                name,
                tuple(in_parts),
                method_sets,
                scale,
                Path(data_root) if data_root is not None else default_data_root(),
                root,
                tuple(overrides),
                configs,
            )
        )
    return runs


def _run(
    ds, scene, name, in_parts, method_sets, scale, data_root, root, user, configs
) -> PlannedRun:
    if scene == BUILTIN:
        config, base, data = configs / "builtin.yaml", (f"data.path=builtin:{ds}",), None
    else:
        data = data_root / DATA_FOLDERS[ds] / scene
        config = configs / ds / "paper.yaml"  # one preset per dataset and scale
        base = (f"name={ds}_{scene}",)  # the run name of the former per-scene presets
        if scale == "cpu":
            config, base = cpu_config(ds, configs, config, method_model(method_sets))
        base = (*base, f"data.path={data}")
    if not config.is_file():
        raise UserError(f"{config}: shipped config not found")
    folder = root / ds / scene / name
    return PlannedRun(
        in_parts, ds, scene, name, _shown(config), (*base, *method_sets, *user), folder, data
    )


def summary(runs: list[PlannedRun]) -> str:
    """One line: runs per part, the shared ones, and the total."""
    counts = []
    for part in PARTS:
        n = sum(part in r.parts for r in runs)
        shared = sum(part in r.parts and r.parts[0] != part for r in runs)
        if n:
            counts.append(f"{PART_TITLES[part]}: {n}" + (f" ({shared} shared)" if shared else ""))
    return f"{len(runs)} runs — " + ", ".join(counts)
