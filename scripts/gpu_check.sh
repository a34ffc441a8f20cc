#!/usr/bin/env bash
# The prepared GPU check: on a CUDA machine set up by scripts/setup.sh (this installs
# nothing), in about 8 minutes:
#   1. the engine benchmark on CUDA (paper size, batch 32768, interleaved rounds),
#   2. lego at 400×400 (factor 2) trained for TRAIN_MINUTES each with AutoInt N=8 and NeRF,
#   3. each evaluated on every EVAL_EVERY-th test view,
# then one summary: device name, it/s, rays/s, ms/frame and test PSNR per method.
#
#   bash scripts/gpu_check.sh                         # data: datasets/nerf_synthetic/lego
#   bash scripts/gpu_check.sh --data /path/to/lego --out /tmp/gpu_check
#   bash scripts/gpu_check.sh --dry-run               # print the plan; needs no GPU
# Environment: TRAIN_MINUTES (default 2), EVAL_EVERY (default 20), PYTHON (default .venv).
set -euo pipefail
cd "$(dirname "$0")/.."

DATA=datasets/nerf_synthetic/lego
OUT=runs/gpu_check
DRY=0
while [ $# -gt 0 ]; do
  case "$1" in
    --data) DATA="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --dry-run) DRY=1; shift ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) echo "gpu_check: error: unknown argument $1" >&2; exit 2 ;;
  esac
done
PY=${PYTHON:-.venv/bin/python}
MIN=${TRAIN_MINUTES:-2}
EVERY=${EVAL_EVERY:-20}
TRAIN=(-m autoint_cli.cli.main train configs/blender/lego.yaml --device cuda
       --set "data.path=$DATA" --set data.factor=2 --set "train.max_minutes=$MIN"
       --set train.steps=1000000 --set train.val_every=0 --set train.ckpt_every=1000000)
declare -A EXTRA=([autoint_n8]="--set field.n_sections=8" [nerf]="--set model=nerf")

step() {  # print the command; run it unless --dry-run
  echo "+ $*"
  [ "$DRY" = 1 ] || "$@"
}

if [ "$DRY" = 0 ]; then
  [ -x "$PY" ] || { echo "gpu_check: error: $PY: run scripts/setup.sh first" >&2; exit 2; }
  [ -d "$DATA" ] || { echo "gpu_check: error: $DATA: lego folder not found (--data)" >&2; exit 2; }
  "$PY" -c "import torch, sys; sys.exit(not torch.cuda.is_available())" \
    || { echo "gpu_check: error: CUDA is not available to $PY" >&2; exit 2; }
fi
echo "plan: engine benchmark on CUDA; lego 400×400 AutoInt N=8 and NeRF, ${MIN} min each;"
echo "      test PSNR on every ${EVERY}th test view; output in $OUT"
step mkdir -p "$OUT"
step timeout 150 "$PY" scripts/bench_engine.py --device cuda --sizes paper --batches 32768 \
  --rounds 5 --steps 5 --json "$OUT/bench_engine.json"
for run in autoint_n8 nerf; do
  # shellcheck disable=SC2086  # EXTRA holds two words on purpose
  step timeout 240 "$PY" "${TRAIN[@]}" ${EXTRA[$run]} --run-dir "$OUT/$run"
  step timeout 90 "$PY" -m autoint_cli.cli.main eval "$OUT/$run" --every "$EVERY" --lpips none \
    --device cuda --out "$OUT/$run/eval"
done
step "$PY" scripts/gpu_check_summary.py "$OUT/autoint_n8" "$OUT/nerf"
