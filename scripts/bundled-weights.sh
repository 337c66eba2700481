#!/usr/bin/env bash
# Makes the bundled expert weights (src/ecnn/weights/<expert>-sim-v3.*). Each expert learns on
# its own source domain, as published networks do, from simulator scenes of expert-train objects
# (random_urdfs 000-599; gate-train 600-749, test 750-899 and the hold-out 900-999 are never
# used):
#   gqcnn      Dex-Net-like: clean depth, dense analytic labels only,        objects 400-599
#   ggcnn      angle-resolved maps (16 bins) of dense analytic grasps, clean depth, 000-199
#   ggcnn-rgb  the same on RGB under strong lighting/texture randomisation,      200-399
#   grconvnet  the published Cornell trunk under a new angle-resolved head, RGB-D through the
#              realsense sensor model,                                           000-399
# Each generative run stops when its validation read-out AUC has not risen for --patience epochs
# (the cards' history holds the curve; benchmarks/expert_curves.py plots it).
# Each model card records its source, per-epoch validation and the output calibration fitted on
# the physics labels (floating hand) of its own validation objects.
#
# Every step resumes where it stopped (scene folders and training checkpoints): run it again
# after an interruption, in this session or a later one. Two lanes train side by side, one core
# each; progress bars and logs go to runs/logs/. DEVICE=cuda trains on a GPU when there is one.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
DATA=runs/data/sim-v3
W=src/ecnn/weights
TAG=sim-v3
SCENES=${SCENES:-200}
DEVICE=${DEVICE:-cpu}
mkdir -p "$DATA" "$W" runs/logs
export OMP_NUM_THREADS=1

generate() {  # generate NAME OBJECTS SEED ARGS...: dense analytic + physics-labelled scenes
  local name=$1 objects=$2 seed=$3
  shift 3
  "$BIN/ecnn" sim generate --out "$DATA/$name" --objects "$objects" --scenes "$SCENES" \
    --grasps-per-scene 16 --dense 1024 --workers 2 --seed "$seed" --json "$@" \
    > "$DATA/$name.json"
}

train() {  # train NAME ARGS...: resume when a checkpoint exists
  local name=$1 out=$W/$1-$TAG.safetensors
  shift
  local resume=()
  [ -f "${out%.safetensors}.ckpt" ] && resume=(--resume)
  "$BIN/ecnn" train expert "$name" --data "$DATA/$name-source" --out "$out" --seed 0 \
    --label analytic --device "$DEVICE" "$@" "${resume[@]}" --json \
    > "runs/logs/$name-$TAG.json" 2> "runs/logs/$name-$TAG.log"
}

lane_depth() {  # each lane makes its data just before it trains on it
  generate ggcnn-source random:0-199 12 --sensor clean
  train ggcnn --bins 16 --epochs 40 --patience 5
  generate gqcnn-source random:400-599 11 --sensor clean
  train gqcnn --epochs 5 --patience 3 --batch-size 64 --size 32 --crop-scale 3
}

lane_rgb() {
  generate ggcnn-rgb-source random:200-399 13 --sensor clean --appearance strong
  train ggcnn-rgb --bins 16 --epochs 40 --patience 5
  generate grconvnet-source random:0-399 14 --sensor realsense
  [ -f runs/grconvnet-cornell.safetensors ] || "$BIN/ecnn" weights import grconvnet \
    ../shared/data/weights/grconvnet3-cornell-rgbd-ch16/epoch_20_iou_0.97 \
    --out runs/grconvnet-cornell.safetensors
  train grconvnet --bins 16 --init runs/grconvnet-cornell.safetensors --epochs 60 --patience 4 \
    --lr 5e-4
}

lane_depth & a=$!
lane_rgb & b=$!
fail=0
wait $a || fail=1
wait $b || fail=1
exit $fail
