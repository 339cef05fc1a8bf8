#!/usr/bin/env bash
# A light change during learning (beyond the paper, whose SIV names a changing scene
# as its limit): at step $CHANGE of $TOTAL the light drops to 60 % and tilts 30 deg.
# The defaults (the change at 8,000 of 24,000 steps, seed 0, 200 evaluation episodes
# per set) are the budget that docs/results/changing_scene/light ran on;
# TOTAL=150000 CHANGE=50000 EPISODES=2000 and SEED=0..2 give the full one.
# Resumable, one job at a time: rerun after an interruption and finished runs are
# skipped, the others resume from their last checkpoint.
#   1. the detector through the change without a learner: frozen, adaptive and
#      re-pretrained autoencoders on the same frames (minutes);
#   2. the learner with the paper's frozen autoencoders, without the change (the
#      reference, NO_CHANGE=1), and with each adaptive background of ADAPTIVE, all
#      on the sync collector (which the adaptation needs);
#   3. the report: final e_p against the reference, the detector's recovery, the GP
#      filter's drop rate.
# RUNS names the run folders (default runs/changing_scene), OUT the results, TAG
# the arms' folders (default light), REPORT the report's folder (default $OUT/$TAG).
# The full budget, seed 0 (its adaptive arm ran on 2026-12-20; this adds the frozen one):
#   RUNS=runs/cs_full REPORT=docs/results/changing_scene/light_full TOTAL=150000 \
#   CHANGE=50000 EPISODES=2000 NO_CHANGE=0 ADAPTIVE="adaptive=--adapt-trim 0.05" \
#   OPTS="--greedy-eval-every 5000 --greedy-eval-episodes 20" bash scripts/changing_scene.sh
# OPTS holds the learner options of every run (default: pi's images standardised,
# the greedy curve every 2,000 steps on 20 episodes). NO_CHANGE=0 compares with Table II's filtered runs instead (150,000
# steps, no change). ADAPTIVE lists the adaptive arms as NAME=OPTIONS separated by
# ";" (default: "adaptive", 5 % of each frame trimmed from the loss, and "paused",
# the same with the learner paused while the drift is above 1.5).
# The adaptive arms run their rounds in line (the default); add
# "--adapt-overlap true" to OPTS for the faster, overlapped ones.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
RUNS="${RUNS:-runs/changing_scene}"
OUT="${OUT:-docs/results/changing_scene}"
SEED="${SEED:-0}"
TOTAL="${TOTAL:-24000}"
CHANGE="${CHANGE:-8000}"
EPISODES="${EPISODES:-200}"
TAG="${TAG:-light}"
REPORT="${REPORT:-$OUT/$TAG}"
read -r -a OPTS <<< "${OPTS---policy-normalize --greedy-eval-every 2000 --greedy-eval-episodes 20}"
NO_CHANGE="${NO_CHANGE:-1}"
TRIM=(--adapt-trim 0.05)
IFS=";" read -r -a ADAPTIVE <<< "${ADAPTIVE:-adaptive=${TRIM[*]};paused=${TRIM[*]} --adapt-pause-drift 1.5}"
LIGHT=(light_intensity=0.6 light_elevation_deg=30)
ADAPT=(--adapt-every 50 --adapt-updates 4 --adapt-lr 1e-3)

if [[ ! -f "$OUT/light_detection/study.json" ]]; then
    python studies/scene_change_detection.py --change "${LIGHT[@]}" --change-at 5000 \
        --steps 15000 "${ADAPT[@]}" --floor-rate 0.05 --out "$OUT/light_detection"
fi

learn() {  # learn NAME OPTIONS...: train, or resume, unless evaluated already
    local dir="$RUNS/$1_s$SEED"
    shift
    if [[ -f "$dir/evaluation/table.json" ]]; then return; fi
    python recipes/ddpg_filtered.py --seed "$SEED" --run-dir "$dir" --resume \
        --total-steps "$TOTAL" --eval-episodes "$EPISODES" --progress false \
        "${OPTS[@]}" "$@"
}
CHANGED=(--scene-changes "${LIGHT[@]/#/$CHANGE:}")
learn "${TAG}_frozen" "${CHANGED[@]}" --collector sync
if [[ "$NO_CHANGE" == 1 ]]; then
    learn "${TAG}_none" --collector sync
    REFERENCE=("no_change=$RUNS/${TAG}_none_s$SEED")
else
    REFERENCE=(no_change=docs/results/table2/filtered_s0
        no_change_s1=docs/results/table2/filtered_s1
        no_change_s2=docs/results/table2/filtered_s2)
fi
ARMS=()
for arm in "${ADAPTIVE[@]}"; do
    name="${arm%%=*}"
    read -r -a extra <<< "${arm#*=}"
    learn "${TAG}_$name" "${CHANGED[@]}" --collector sync --adapt-background \
        "${ADAPT[@]}" --adapt-floor-rate 0.05 "${extra[@]}"
    ARMS+=("$name=$RUNS/${TAG}_${name}_s$SEED")
done

python studies/changing_scene_report.py --out "$REPORT" --export "$REPORT/runs" \
    --runs "${ARMS[@]}" "frozen=$RUNS/${TAG}_frozen_s$SEED" "${REFERENCE[@]}"
