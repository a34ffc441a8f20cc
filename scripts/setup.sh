#!/usr/bin/env bash
# Create .venv and install autoint into it (idempotent; offline except for package registries).
#   bash scripts/setup.sh                 # CPU build of torch (the wheel this machine kind has on disk)
#   TORCH_SPEC="torch" bash scripts/setup.sh   # whatever torch pip resolves (a CUDA build on Linux)
# lpips is installed without its dependencies: it needs torchvision's AlexNet/VGG layer
# definitions only, which autoint provides, and PyPI's torchvision does not import beside the
# CPU torch build. `autoint setup-metrics` caches the LPIPS backbone weights (~10 s, once).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/pip install -q ${TORCH_SPEC:-torch==2.13.0} -e ".[dev]"
.venv/bin/pip install -q --no-deps lpips==0.1.4
.venv/bin/autoint setup-metrics
