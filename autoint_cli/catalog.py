"""What datasets exist and where they live: the scene formats, the folder each paper dataset
unpacks to under the data root (`autoint_cli.paths.data_root`), and the paper's scenes.

A *dataset* is ``blender`` (NeRF-synthetic) or ``llff`` (forward-facing photos); a *scene* is
one folder of it, ``<data root>/<DATA_FOLDERS[dataset]>/<scene>``, e.g.
``datasets/nerf_synthetic/lego``. The scene lists are the paper tables' columns, in order
(checked against the shipped ``paper_tables.json``)::

    >>> from autoint_cli.evaluation.tables import paper_tables, scene_key
    >>> tables = paper_tables()["datasets"]
    >>> all(paper_scenes(d) == [scene_key(s) for s in tables[d]["scenes"]] for d in DATA_FOLDERS)
    True
    >>> scene_folder("llff", "fern", Path("datasets")).as_posix()
    'datasets/nerf_llff_data/fern'
"""

from __future__ import annotations

from pathlib import Path

#: The formats the built-in scene is written in (``builtin:<format>``, `autoint make-scene`);
#: every format the loaders read is in `autoint_cli.data.format_names`.
FORMATS = ("blender", "llff", "deepvoxels")
#: The paper datasets' folders under the data root (as the official archives unpack).
DATA_FOLDERS = {"blender": "nerf_synthetic", "llff": "nerf_llff_data"}
_PAPER_SCENES = {
    "blender": ("chair", "drums", "ficus", "hotdog", "lego", "materials", "mic", "ship"),
    "llff": ("room", "fern", "leaves", "fortress", "orchids", "flower", "trex", "horns"),
}


def paper_scenes(dataset: str) -> list[str]:
    """Folder names of a paper table's scenes, in the paper's column order ("T-Rex" → trex)."""
    return list(_PAPER_SCENES[dataset])


def scene_folder(dataset: str, scene: str, root: Path) -> Path:
    """Where ``scene`` of the paper ``dataset`` lives under the data root ``root``."""
    return Path(root) / DATA_FOLDERS[dataset] / scene
