#!/usr/bin/env bash
# The denoising autoencoders beside the paper's (issue 24, items 4 and 5): pretrain
# both colour autoencoders with SHARE (default 0.5) of their inputs carrying a random
# occluder, the clean render as the target (fixrl.pretrain.occluders), into the cache
# beside the plain ones; then the detection study on the same renders for both, with
# the blob and the silhouette centre, on the training and test objects and on the
# evaluation-only set. Minutes each (the pretraining about 7 on one core); one job at
# a time. Skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT="${OUT:-docs/results/detection/denoising}"
SHARE="${SHARE:-0.5}"
for share in 0 "$SHARE"; do  # both pairs, pretrained where missing
    python -m fixrl.pretrain --detector-input rgb --occluders "$share" --if-missing \
        --progress false
done
STUDY=(--inputs rgb --centers blob silhouette --floors on --occluders 0 "$SHARE"
       --placements 100 --episodes 100)
for set in eval all; do
    [[ -f "$OUT/$set/study.json" ]] && continue
    python studies/detection_study.py "${STUDY[@]}" --object-set "$set" --out "$OUT/$set"
done
