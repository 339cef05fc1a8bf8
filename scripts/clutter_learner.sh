#!/usr/bin/env bash
# Today's default learner on the cluttered table (issue 26: clutter learned as
# background), one run per seed, each on its own layout (clutter_seed = the seed):
# 150,000 steps, 2000 evaluation episodes per set, in the cluttered scene, then the
# report against the same learner's three runs on the paper's table. A run pretrains
# its scene's autoencoders when the cache lacks them. Resumable, one job at a time:
# rerun after an interruption and every evaluated run is skipped, every other run
# resumes from its last checkpoint (about 75 minutes a run on 2 CPU cores).
# SWEEP names the run folders (default runs/clutter_denoising), OUT the report
# (default docs/results/clutter/learner_denoising), SEEDS the seeds (default "0 1"),
# REF the reference runs' folder prefix (REF_s0..2).
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}" WANDB_MODE="${WANDB_MODE:-offline}"
SWEEP="${SWEEP:-runs/clutter_denoising}"
OUT="${OUT:-docs/results/clutter/learner_denoising}"
REF="${REF:-docs/results/table2_denoising/lever_denoising_silhouette}"
read -r -a SEED_LIST <<< "${SEEDS:-0 1}"
ARMS=()
for seed in "${SEED_LIST[@]}"; do
    run="$SWEEP/d4_s$seed"
    ARMS+=("clutter_s$seed=$run")
    [[ -f "$run/evaluation/table.json" ]] && continue  # trained and evaluated
    python recipes/ddpg_filtered.py --seed "$seed" \
        --scene distractors=4 clutter_seed="$seed" --run-dir "$run" \
        --total-steps 150000 --eval-episodes 2000 --eval-sets train test \
        --greedy-eval-every 5000 --greedy-eval-episodes 20 --progress false \
        --resume true
done
python studies/changing_scene_report.py --runs \
    no_change="${REF}_s0" no_change_s1="${REF}_s1" no_change_s2="${REF}_s2" \
    "${ARMS[@]}" --within 0.3 --out "$OUT" --export "$OUT/runs"
