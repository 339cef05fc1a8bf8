#!/usr/bin/env bash
# The Table II and impulse-study experiments, in the order they run, one job at a time, resumable: rerun
# this script after an interruption and every finished run is skipped, every other
# run resumes from its last checkpoint (about 11 h of training on 2 CPU cores).
#   1. Table II at the defaults: noisy, filtered, supervised x seeds 0-2, 150,000
#      steps, 2 x 2000 evaluation episodes each, and the paper's own configuration
#      (case paper) at seed 0;
#   2. the controlled impulse study (--preset impulse: 19 runs, 52,500 steps);
#   3. the reports, and copies of the run folders for docs/results/.
# SWEEP and STUDY name the run folders (default runs/table2, runs/impulse_study).
set -euo pipefail
cd "$(dirname "$0")/.."
SWEEP="${SWEEP:-runs/table2}"
STUDY="${STUDY:-runs/impulse_study}"
TABLE=(--cases noisy filtered supervised paper --case-seeds paper=0)

python recipes/ablation_noise.py --cases noisy filtered supervised paper --seeds 0 \
    --sweep-dir "$SWEEP"
python recipes/ablation_noise.py "${TABLE[@]}" --sweep-dir "$SWEEP"
python recipes/ablation_noise.py --preset impulse --sweep-dir "$STUDY"

python recipes/ablation_noise.py "${TABLE[@]}" --report-only --sweep-dir "$SWEEP" \
    --export-dir docs/results/table2
python recipes/ablation_noise.py "${TABLE[@]}" --report-only \
    --sweep-dir docs/results/table2 --report-dir docs/results/table2/report
python recipes/ablation_noise.py --preset impulse --report-only --sweep-dir "$STUDY" \
    --export-dir docs/results/impulse_study/runs
python recipes/ablation_noise.py --preset impulse --report-only \
    --sweep-dir docs/results/impulse_study/runs \
    --report-dir docs/results/impulse_study/report
python studies/detector_vs_policy.py \
    --runs docs/results/table2/filtered_s0 docs/results/table2/filtered_s1 \
    docs/results/table2/filtered_s2 --out docs/results/table2/detector_vs_policy
