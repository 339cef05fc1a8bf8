#!/usr/bin/env bash
# The colour detector (blob centre, background floor) on a cluttered table, 4 static
# distractors learned as background, against the paper's table: each scene's
# autoencoders pretrained on its own empty table, the same views, object by object.
# Writes docs/results/clutter/{clean,distractors4}/ and comparison.{json,md}.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT="${OUT:-docs/results/clutter}"
STUDY=(--inputs rgb --centers blob --floors on)
python -m fixrl.pretrain --detector-input rgb --progress false
python -m fixrl.pretrain --detector-input rgb --distractors 4 --progress false
python studies/detection_study.py "${STUDY[@]}" --out "$OUT/clean"
python studies/detection_study.py "${STUDY[@]}" --distractors 4 --out "$OUT/distractors4"
python studies/compare_scenes.py --base "$OUT/clean" --other "$OUT/distractors4" \
    --out "$OUT"
