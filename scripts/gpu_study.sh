#!/usr/bin/env bash
# The prepared GPU study of the samplers, at most 9 minutes on one GPU (set up by
# scripts/setup.sh, e.g. AUTOINT_KEEP_TORCH=1 beside a CUDA torch; this installs nothing):
#   1. readiness: CUDA visible to the venv's torch, a short engine benchmark on CUDA,
#   2. `autoint reproduce samplers --device cuda`: AutoInt N=8 with uniform posts, the paper's
#      sampling network and the occupancy grid on lego at 400×400 and fern at 504×378, two
#      seeds each, TRAIN_MINUTES of GPU (wall) time per run, PARALLEL runs at a time,
# then its one table (PSNR per sampler and seed, ms/frame, evaluations per ray).
#
#   bash scripts/gpu_study.sh                           # data: the data root (datasets/)
#   bash scripts/gpu_study.sh --data-root /data --out /tmp/gpu_study
#   bash scripts/gpu_study.sh --dry-run                 # print the plan; needs no GPU
# Environment: TRAIN_MINUTES (default 1.5), PARALLEL (default 4), PYTHON (default .venv).
set -euo pipefail
cd "$(dirname "$0")/.."

ROOT=datasets
OUT=runs/gpu_study
DRY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --data-root) ROOT="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) echo "gpu_study: error: unknown argument $1" >&2; exit 2 ;;
  esac
done
PY=${PYTHON:-.venv/bin/python}
MIN=${TRAIN_MINUTES:-1.5}
PAR=${PARALLEL:-4}

step() {  # print the command; run it unless --dry-run
  echo "+ $*"
  [ "$DRY" = 1 ] || "$@"
}

if [ "$DRY" = 0 ]; then
  [ -x "$PY" ] || { echo "gpu_study: error: $PY: run scripts/setup.sh first" >&2; exit 2; }
  for scene in nerf_synthetic/lego nerf_llff_data/fern; do
    [ -d "$ROOT/$scene" ] || { echo "gpu_study: error: $ROOT/$scene: not found (--data-root)" >&2; exit 2; }
  done
  "$PY" -c "import torch, sys; sys.exit(not torch.cuda.is_available())" \
    || { echo "gpu_study: error: CUDA is not available to $PY" >&2; exit 2; }
fi
echo "plan: readiness (CUDA, engine benchmark); AutoInt N=8 uniform / paper / occupancy on"
echo "      lego 400×400 and fern 504×378, seeds 0 1, ${MIN} GPU-min each, ${PAR} at a time → $OUT"
step mkdir -p "$OUT"
step timeout 60 "$PY" -c "import torch; print('device:', torch.cuda.get_device_name(0), torch.__version__)"
step timeout 90 "$PY" scripts/bench_engine.py --device cuda --sizes paper --batches 32768 \
  --rounds 3 --steps 3 --json "$OUT/bench_engine.json"
step timeout 420 "$PY" -m autoint_cli reproduce samplers --device cuda --settings lego400 fern400 \
  --samplers uniform paper occupancy --sections 8 --seeds 0 1 --minutes "$MIN" \
  --parallel "$PAR" --every 25 --data-root "$ROOT" --out "$OUT/samplers"
