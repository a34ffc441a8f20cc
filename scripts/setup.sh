#!/usr/bin/env bash
# Create .venv and install autoint into it (idempotent; offline except for package registries).
#   bash scripts/setup.sh                          # CPU build of torch 2.13.0 (the wheel on disk here)
#   TORCH_SPEC="torch" bash scripts/setup.sh       # what pip resolves: a CUDA build on Linux
#   TORCH_SPEC="torch==2.11.0" PIP_INDEX_URL=https://download.pytorch.org/whl/cu128 bash scripts/setup.sh
#   AUTOINT_KEEP_TORCH=1 bash scripts/setup.sh     # keep the torch already installed (module/container)
# TORCH_SPEC replaces the torch in an existing .venv when that one does not satisfy the spec, or is
# a CPU build where a CUDA build is wanted (TORCH_CUDA=1; default: any TORCH_SPEC without "cpu" on
# Linux), and stops if the result still has no CUDA. AUTOINT_KEEP_TORCH=1 never installs, upgrades
# or removes torch: .venv sees the system site-packages, autoint goes in with --no-deps, then its
# pure dependencies; OpenImageIO (EXR output, downscaling) is optional there.
# lpips is installed without its dependencies: it needs torchvision's AlexNet/VGG layer
# definitions only, which autoint provides, and PyPI's torchvision does not import beside the
# CPU torch build. `autoint setup-metrics` caches the LPIPS backbone weights (~10 s, once); where
# they cannot be fetched it warns and LPIPS stays unavailable (not a failed set-up).
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "setup.sh: $*"; }
die() { echo "setup.sh: error: $*" >&2; exit 1; }
PURE_DEPS=(numpy pyyaml rich scipy scikit-image matplotlib tqdm imageio imageio-ffmpeg)

# "version cuda" of the venv's torch ("-" for no CUDA); nothing when torch does not import
installed_torch() {
    .venv/bin/python -c 'import torch; print(torch.__version__, torch.version.cuda or "-")' \
        2>/dev/null || true
}

# whether installed version $1 satisfies the requirement $2 (pip's own packaging)
satisfies() {
    .venv/bin/python - "$1" "$2" <<'EOF'
import sys
try:
    from packaging.requirements import Requirement
except ImportError:
    from pip._vendor.packaging.requirements import Requirement
req = Requirement(sys.argv[2])
sys.exit(0 if req.specifier.contains(sys.argv[1], prereleases=True) else 1)
EOF
}

if [[ "${AUTOINT_KEEP_TORCH:-0}" == 1 ]]; then
    [[ -d .venv ]] || python3 -m venv --system-site-packages .venv
    read -r version cuda <<<"$(installed_torch)"
    [[ -n "${version:-}" ]] || die "AUTOINT_KEEP_TORCH=1 but .venv/bin/python cannot import torch"
    say "keeping torch $version (CUDA ${cuda/-/none})"
    .venv/bin/pip install -q --no-deps -e ".[dev]"
    .venv/bin/pip install -q "OpenImageIO>=3.0" \
        || say "warning: OpenImageIO not installed: no depth EXRs, no downscaling (data.factor > 1)"
    .venv/bin/pip install -q "${PURE_DEPS[@]}" "pytest>=8" "ruff>=0.6"
else
    python3 -m venv .venv
    spec="${TORCH_SPEC:-torch==2.13.0}"
    want_cuda="${TORCH_CUDA:-}"
    if [[ -z "$want_cuda" ]]; then
        want_cuda=0
        [[ -n "${TORCH_SPEC:-}" && "$spec" != *cpu* && "$(uname -s)" == Linux ]] && want_cuda=1
    fi
    read -r version cuda <<<"$(installed_torch)"
    if [[ -n "${version:-}" && -n "${TORCH_SPEC:-}" ]]; then
        if ! satisfies "$version" "$spec" || [[ "$want_cuda" == 1 && "$cuda" == - ]]; then
            say "replacing torch $version (CUDA ${cuda/-/none}) by $spec"
            .venv/bin/pip install -q --force-reinstall --no-deps "$spec"
        fi
    fi
    .venv/bin/pip install -q "$spec" -e ".[dev]"
    if [[ "$want_cuda" == 1 ]]; then
        read -r version cuda <<<"$(installed_torch)"
        [[ "${cuda:--}" != - ]] || die "asked for a CUDA build ($spec) but got torch ${version:-?} \
without CUDA (torch.version.cuda is empty): point pip at a CUDA index (PIP_INDEX_URL) or set TORCH_CUDA=0"
        say "torch $version with CUDA $cuda"
    fi
fi
.venv/bin/pip install -q --no-deps lpips==0.1.4
.venv/bin/autoint setup-metrics
