#!/usr/bin/env bash
# The paper's table on egopose's own validation clips: each clip of the list below (all held out
# of every model's training by models/train/split.toml) is simulated, replayed once per row and
# detector, and scored by `egopose eval` per clip and pooled. Deterministic: the same seed gives
# the same recordings and bit-identical CSVs; rerunning skips the recordings already made.
#
#   [EGOPOSE_BIN=path] scripts/validation_table.sh [DATA_DIR] [OUT_DIR] [SEED]
#     DATA_DIR  the shared mocap (default ../shared/data)
#     OUT_DIR   default out/validation
#   Writes OUT_DIR/<detector>/<clip>/{gt,raw,smooth,no-local,no-global,full}.csv, cam.txt,
#   gt_cam.txt, OUT_DIR/<detector>/table.txt and one PNG per clip, for detector = noisy
#   (mode b) and model (mode a, the shipped CNN in tract).
set -euo pipefail
DATA=${1:-../shared/data}
OUT=${2:-out/validation}
SEED=${3:-1}
# Validation clips of 3 s or more (the split's jog and run clips are 0.8-1.3 s, too short for
# a segment pipeline and its fusion to settle), from walking to acrobatics (docs/eval.md):
CLIPS=(
  "cmu_cc3/003_02.bvh"        # walk on uneven terrain, 3.0 s
  "cmu_raw/bvh11/131_03.bvh"  # start, hop, stop (locomotion), 9.2 s
  "cmu_cc3/001_08.bvh"        # playground: climb, sit, lower self to the ground, 21.8 s
  "cmu_daz/94_08.bvh"         # Indian dance, 22.9 s
  "cmu_daz/135_06.bvh"        # karate, 27.2 s
  "cmu_jump/85_05.txt"        # jump twists, handstand kicks, 13.6 s
)
# EGOPOSE_BIN=path uses that binary as it is; otherwise the release build is brought up to date.
if [ -n "${EGOPOSE_BIN:-}" ]; then
  BIN=$EGOPOSE_BIN
else
  BIN=target/release/egopose
  cargo build --release --quiet
fi
mkdir -p "$OUT/rec"
for clip in "${CLIPS[@]}"; do
  name=$(basename "$clip"); name=${name%.*}
  path="$DATA/$clip"
  [ -f "$path" ] || { echo "clip $path not found (DATA_DIR is the shared data folder)" >&2; exit 1; }
  rec="$OUT/rec/$name.mcap"
  if [ ! -f "$rec" ]; then
    echo "== simulating $clip"
    "$BIN" sim "$path" --seed "$SEED" --out "$rec.tmp" && mv "$rec.tmp" "$rec"
  fi
  for det in noisy model; do
    run="$OUT/$det/$name"
    mkdir -p "$run"
    echo "== $name: replaying 5 rows, detector $det"
    for v in raw smooth no-local no-global full; do
      extra=()
      [ "$v" = raw ] && extra=(--gt "$run/gt.csv" --traj "$run/cam.txt" --gt-traj "$run/gt_cam.txt")
      "$BIN" replay "$rec" --variant "$v" --detector "$det" --seed "$SEED" --no-progress \
        --out "$run/$v.csv" "${extra[@]}" > "$run/$v.log"
    done
  done
done
for det in noisy model; do
  dirs=()
  for d in "$OUT/$det"/*/; do dirs+=(--dir "${d%/}"); done
  "$BIN" eval "${dirs[@]}" --png "$OUT/$det/png" | tee "$OUT/$det/table.txt"
done
