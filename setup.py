"""setuptools build hook: ship the top-level ``configs/`` as ``autoint_cli/presets`` package
data (metadata and options are in setup.cfg)."""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONFIGS = Path(__file__).resolve().parent / "configs"


class BuildWithPresets(build_py):
    """``build_py`` that also copies ``configs/**/*.yaml`` into ``autoint_cli/presets/``."""

    def run(self):
        super().run()
        target = Path(self.build_lib) / "autoint_cli" / "presets"
        for stale in target.rglob("*.yaml"):  # a reused build folder: presets since deleted
            stale.unlink()
        for src in sorted(CONFIGS.rglob("*.yaml")):
            dst = target / src.relative_to(CONFIGS)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)


setup(cmdclass={"build_py": BuildWithPresets})
