#!/usr/bin/env bash
# Makes the bundled expert weights (src/ecnn/weights/<expert>-sim-v1.*) from simulator data of
# expert-train objects only (random_urdfs 000-599). Every step resumes where it stopped: rerun
# this script after an interruption. Two training lanes run side by side, one core each.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
DATA=runs/data
W=src/ecnn/weights
EPOCHS=${EPOCHS:-10}
mkdir -p "$DATA" "$W" runs/logs
export OMP_NUM_THREADS=1

$BIN/ecnn sim generate --out $DATA/expert-physics --objects expert-train-physics \
  --scenes 500 --grasps-per-scene 16 --workers 2 --seed 1 --json > $DATA/expert-physics.json
$BIN/ecnn sim generate --out $DATA/expert-analytic --objects expert-train-analytic \
  --scenes 200 --grasps-per-scene 32 --workers 2 --seed 2 --json > $DATA/expert-analytic.json
[ -f runs/grconvnet-cornell.safetensors ] || $BIN/ecnn weights import grconvnet \
  ../shared/data/weights/grconvnet3-cornell-rgbd-ch16/epoch_20_iou_0.97 \
  --out runs/grconvnet-cornell.safetensors

train() {  # train NAME OUT ARGS...: resume when a checkpoint exists
  local name=$1 out=$2
  shift 2
  local resume=()
  [ -f "${out%.safetensors}.ckpt" ] && resume=(--resume)
  $BIN/ecnn train expert "$name" --out "$out" --seed 0 "$@" "${resume[@]}" --json \
    > "runs/logs/$(basename "${out%.safetensors}").json" 2> "runs/logs/$(basename "${out%.safetensors}").log"
}

lane_depth() {
  train ggcnn $W/ggcnn-sim-v1.safetensors --data $DATA/expert-physics \
    --objects expert-train-physics --epochs "$EPOCHS"
  train gqcnn runs/gqcnn-analytic.safetensors --data $DATA/expert-analytic \
    --objects expert-train-analytic --label analytic --epochs "$EPOCHS"
  train gqcnn $W/gqcnn-sim-v1.safetensors --data $DATA/expert-physics \
    --objects expert-train-physics --label physics --max-scenes 100 \
    --init runs/gqcnn-analytic.safetensors --epochs 6
}

lane_rgb() {
  train ggcnn-rgb $W/ggcnn-rgb-sim-v1.safetensors --data $DATA/expert-physics \
    --objects expert-train-physics --epochs $((2 * EPOCHS))  # RGB learns slower
  train grconvnet $W/grconvnet-sim-v1.safetensors --data $DATA/expert-physics \
    --objects expert-train-physics --init runs/grconvnet-cornell.safetensors --max-scenes 150 \
    --epochs 3 --lr 1e-4  # 1e-3 undid the Cornell start (validation 0.09 against 0.29)
}

lane_depth & a=$!
lane_rgb & b=$!
fail=0
wait $a || fail=1
wait $b || fail=1
exit $fail
