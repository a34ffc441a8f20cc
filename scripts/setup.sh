#!/usr/bin/env bash
# Create .venv and install autoint into it (idempotent; offline except for package registries).
#   bash scripts/setup.sh                          # CPU build of torch 2.13.0
#   PYTHON=python3.12 bash scripts/setup.sh        # the interpreter .venv is made with
#   TORCH_SPEC="torch" bash scripts/setup.sh       # what pip resolves: a CUDA build on Linux
#   TORCH_SPEC="torch==2.11.0" TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 bash scripts/setup.sh
#   AUTOINT_KEEP_TORCH=1 bash scripts/setup.sh     # keep the torch already installed (module/container)
# PYTHON: default python3 when it is 3.11 or newer, else the newest python3.N (N >= 11) on PATH;
# it must be >= 3.11 and able to make a venv (the venv and ensurepip modules).
# Torch: without TORCH_SPEC the pin torch==2.13.0 comes from a wheel pip's own configuration
# provides locally (find-links) when there is one, else from PyTorch's CPU index
# (https://download.pytorch.org/whl/cpu): no CUDA download. TORCH_INDEX_URL (or PIP_INDEX_URL)
# is the index for the torch install only; every other install uses pip's usual configuration.
# TORCH_SPEC replaces the torch in an existing .venv when that one does not satisfy the spec, or is
# a CPU build where a CUDA build is wanted (TORCH_CUDA=1; default: any TORCH_SPEC without "cpu" on
# Linux), and stops if the result still has no CUDA. AUTOINT_KEEP_TORCH=1 never installs, upgrades
# or removes torch: .venv sees the system site-packages, autoint goes in with --no-deps, then its
# pure dependencies; OpenImageIO (depth EXRs only) is optional everywhere.
# LPIPS needs neither the lpips package nor torchvision: autoint ships lpips's linear layers and
# the AlexNet/VGG16 layer definitions.
# `autoint setup-metrics` caches the LPIPS backbone weights (~10 s, once); where they cannot be
# fetched it warns and LPIPS stays unavailable (not a failed set-up).
set -euo pipefail
cd "$(dirname "$0")/.."
say() { echo "setup.sh: $*"; }
die() { echo "setup.sh: error: $*" >&2; exit 1; }
# setup.cfg's install_requires but torch
PURE_DEPS=(numpy pyyaml rich scikit-image matplotlib imageio imageio-ffmpeg scipy)
TORCH_PIN=torch==2.13.0
CPU_INDEX=https://download.pytorch.org/whl/cpu

# "major minor" of interpreter $1; nothing when it does not run
py_version() {
    "$1" -c 'import sys; print(*sys.version_info[:2])' 2>/dev/null || true
}

# the interpreter to make .venv with: $PYTHON, else python3 if new enough, else the newest
# python3.N on PATH (N >= 11), else python3 (refused below with what to install)
choose_python() {
    if [[ -n "${PYTHON:-}" ]]; then echo "$PYTHON"; return; fi
    local best=python3 best_minor=-1 cmd major minor
    read -r major minor <<<"$(py_version python3)"
    if [[ "${major:-}" == 3 && "${minor:-0}" -ge 11 ]]; then echo python3; return; fi
    for cmd in $(compgen -c python3. | sort -u); do
        [[ "$cmd" =~ ^python3\.[0-9]+$ ]] || continue
        read -r major minor <<<"$(py_version "$cmd")"
        if [[ "${major:-}" == 3 && "${minor:-0}" -ge 11 && "$minor" -gt "$best_minor" ]]; then
            best=$cmd best_minor=$minor
        fi
    done
    echo "$best"
}

PY=$(choose_python)
read -r py_major py_minor <<<"$(py_version "$PY")"
what="${PYTHON:+PYTHON=}$PY"
if [[ -z "${py_major:-}" ]]; then
    command -v "$PY" >/dev/null || die "$what: not found: install Python 3.11 or newer, or set \
PYTHON to one (e.g. PYTHON=python3.11)"
    die "$what: does not run: set PYTHON to a working Python 3.11 or newer"
fi
if [[ "$py_major" != 3 || "$py_minor" -lt 11 ]]; then
    die "$what is Python $py_major.$py_minor; autoint needs 3.11 or newer: install python3.11 \
(or newer) and set PYTHON=python3.11"
fi
if ! "$PY" -c 'import venv, ensurepip' 2>/dev/null; then
    die "$what (Python $py_major.$py_minor) cannot make a virtual environment (no venv/ensurepip \
module): install python$py_major.$py_minor-venv, or set PYTHON to another Python 3.11+"
fi

# the index for torch only; the other installs use pip's own configuration
torch_index="${TORCH_INDEX_URL:-${PIP_INDEX_URL:-}}"
unset PIP_INDEX_URL

# "version cuda" of the venv's torch ("-" for no CUDA); nothing when torch does not import
installed_torch() {
    .venv/bin/python -c 'import torch; print(torch.__version__, torch.version.cuda or "-")' \
        2>/dev/null || true
}

# whether installed version $1 satisfies the requirement $2 (pip's own packaging)
satisfies() {
    .venv/bin/python - "$1" "$2" <<'PYEOF'
import sys
try:
    from packaging.requirements import Requirement
except ImportError:
    from pip._vendor.packaging.requirements import Requirement
req = Requirement(sys.argv[2])
sys.exit(0 if req.specifier.contains(sys.argv[1], prereleases=True) else 1)
PYEOF
}

if [[ "${AUTOINT_KEEP_TORCH:-0}" == 1 ]]; then
    [[ -d .venv ]] || "$PY" -m venv --system-site-packages .venv
    read -r version cuda <<<"$(installed_torch)"
    [[ -n "${version:-}" ]] || die "AUTOINT_KEEP_TORCH=1 but .venv/bin/python cannot import torch"
    say "keeping torch $version (CUDA ${cuda/-/none})"
    .venv/bin/pip install -q --no-deps -e ".[dev]"
    .venv/bin/pip install -q "OpenImageIO>=3.0" \
        || say "warning: OpenImageIO not installed: no depth EXRs (depth PNGs are still written)"
    .venv/bin/pip install -q "${PURE_DEPS[@]}" "pytest>=8" "ruff>=0.6" "viser>=1.0" "selenium>=4.20"
else
    "$PY" -m venv .venv
    spec="${TORCH_SPEC:-$TORCH_PIN}"
    want_cuda="${TORCH_CUDA:-}"
    if [[ -z "$want_cuda" ]]; then
        want_cuda=0
        [[ -n "${TORCH_SPEC:-}" && "$spec" != *cpu* && "$(uname -s)" == Linux ]] && want_cuda=1
    fi
    # the pin, no index given: a local wheel (pip's find-links) if there is one, else CPU index
    if [[ -z "$torch_index" && -z "${TORCH_SPEC:-}" ]] \
        && ! .venv/bin/pip install --dry-run --no-deps --no-index -q "$spec" >/dev/null 2>&1; then
        torch_index=$CPU_INDEX
    fi
    index_args=()
    [[ -n "$torch_index" ]] && index_args=(--index-url "$torch_index")
    read -r version cuda <<<"$(installed_torch)"
    if [[ -n "${version:-}" && -n "${TORCH_SPEC:-}" ]]; then
        if ! satisfies "$version" "$spec" || [[ "$want_cuda" == 1 && "$cuda" == - ]]; then
            say "replacing torch $version (CUDA ${cuda/-/none}) by $spec"
            .venv/bin/pip install -q "${index_args[@]}" --force-reinstall --no-deps "$spec"
        fi
    fi
    .venv/bin/pip install -q "${index_args[@]}" "$spec"
    .venv/bin/pip install -q -e ".[dev,exr]"
    if [[ "$want_cuda" == 1 ]]; then
        read -r version cuda <<<"$(installed_torch)"
        [[ "${cuda:--}" != - ]] || die "asked for a CUDA build ($spec) but got torch ${version:-?} \
without CUDA (torch.version.cuda is empty): point pip at a CUDA index (TORCH_INDEX_URL) or set \
TORCH_CUDA=0"
        say "torch $version with CUDA $cuda"
    fi
fi
.venv/bin/autoint setup-metrics
