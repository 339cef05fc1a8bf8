#!/usr/bin/env bash
# The denoising autoencoders on a cluttered table (issue 26: clutter as background;
# issue 24: the denoising autoencoders). As scripts/clutter_detection.sh, with both
# pairs of autoencoders per scene, the paper's and the denoising ones (SHARE, default
# 0.5, of their inputs occluded), each pretrained on its own empty table (the 4
# distractors of clutter seed 0 are background); then the detection study in both
# scenes, both pairs on the same renders, and the comparison object by object, per
# pair. Minutes each (a pretraining about 5-10); one job at a time. CENTERS (default
# blob) picks the detector's centre: CENTERS="blob silhouette"
# OUT=docs/results/clutter/denoising_silhouette measures the 0.3.0 default's
# silhouette beside the blob.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT="${OUT:-docs/results/clutter/denoising}"
SHARE="${SHARE:-0.5}"
read -r -a CENTER_LIST <<< "${CENTERS:-blob}"
for d in 0 4; do
    for share in 0 "$SHARE"; do
        python -m fixrl.pretrain --detector-input rgb --distractors "$d" \
            --occluders "$share" --if-missing --progress false
    done
done
STUDY=(--inputs rgb --centers "${CENTER_LIST[@]}" --floors on --occluders 0 "$SHARE")
[[ -f "$OUT/clean/study.json" ]] || \
    python studies/detection_study.py "${STUDY[@]}" --out "$OUT/clean"
[[ -f "$OUT/distractors4/study.json" ]] || \
    python studies/detection_study.py "${STUDY[@]}" --distractors 4 --out "$OUT/distractors4"
python studies/compare_scenes.py --base "$OUT/clean" --other "$OUT/distractors4" \
    --out "$OUT"
