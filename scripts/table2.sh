#!/usr/bin/env bash
# The Table II and impulse-study experiments, in the order they run, one job at a time, resumable: rerun
# this script after an interruption and every finished run is skipped, every other
# run resumes from its last checkpoint (step 1: 15 runs of about 75 min each on 2
# CPU cores, then the impulse study).
#   1. Table II at this release's defaults (the 0.2.0 runs are docs/results/table2/,
#      the 0.3.0 ones go to OUT): noisy, filtered, supervised x seeds 0-2, 150,000
#      steps, 3 x 2000 evaluation episodes each (train, test, eval), then the
#      paper's gray detector on the same learner (noisy_gray, filtered_gray x seeds
#      0-2). The filtered runs are the lever_denoising_silhouette runs of SWEEP
#      (the same options: tests/test_ablation.py), linked, not rerun; the paper's own
#      configuration (case paper) is not rerun either: its options are those of
#      docs/results/table2/paper_s0 (tests/test_ablation.py);
#   2. the controlled impulse study (--preset impulse: 19 runs, 52,500 steps);
#   3. the reports, and copies of the run folders for docs/results/ (a run linked
#      from there is not copied onto itself).
# SWEEP and STUDY name the run folders (default runs/table2_denoising, runs/impulse_study),
# OUT the copies for the docs (default docs/results/table2_denoising; the default of
# 0.3.0 before the denoising detector ran into runs/table2_anomaly and
# docs/results/table2_maps).
set -euo pipefail
cd "$(dirname "$0")/.."
SWEEP="${SWEEP:-runs/table2_denoising}"
OUT="${OUT:-docs/results/table2_denoising}"
STUDY="${STUDY:-runs/impulse_study}"
TABLE=(--cases noisy filtered supervised --eval-sets train test eval)
GRAY=(--cases noisy_gray filtered_gray --eval-sets train test eval)

mkdir -p "$SWEEP"
# In a new checkout the finished runs are only in docs/results/: link their committed
# copies into the sweep, which then skips them (a copy has no checkpoint, so the sweep
# refuses to re-evaluate one rather than retrain it). OUT/filtered_s<seed> are
# committed links to the lever's runs beside them.
for seed in 0 1 2; do
    lever="lever_denoising_silhouette_s$seed"
    if [ -d "$SWEEP/$lever" ] && [ ! -e "$SWEEP/filtered_s$seed" ]; then
        ln -s "$lever" "$SWEEP/filtered_s$seed"  # made as the lever's
    fi
    for case in noisy filtered supervised noisy_gray filtered_gray; do
        if [ -d "$OUT/${case}_s$seed" ] && [ ! -e "$SWEEP/${case}_s$seed" ]; then
            ln -s "$(realpath "$OUT/${case}_s$seed")" "$SWEEP/${case}_s$seed"
        fi
    done
done
python recipes/ablation_noise.py "${TABLE[@]}" --seeds 0 --sweep-dir "$SWEEP"
python recipes/ablation_noise.py "${TABLE[@]}" --sweep-dir "$SWEEP"
# the paper's gray detector on the same learner, like for like (issue 24, item 6)
python recipes/ablation_noise.py "${GRAY[@]}" --sweep-dir "$SWEEP"
python recipes/ablation_noise.py --preset impulse --sweep-dir "$STUDY"

python recipes/ablation_noise.py "${TABLE[@]}" --report-only --sweep-dir "$SWEEP" \
    --export-dir "$OUT"
python recipes/ablation_noise.py "${TABLE[@]}" --report-only \
    --sweep-dir "$OUT" --report-dir "$OUT/report"
python recipes/ablation_noise.py "${GRAY[@]}" --report-only --sweep-dir "$SWEEP" \
    --export-dir "$OUT"
python recipes/ablation_noise.py "${GRAY[@]}" --report-only \
    --sweep-dir "$OUT" --report-dir "$OUT/report_gray"
python recipes/ablation_noise.py --preset impulse --report-only --sweep-dir "$STUDY" \
    --export-dir docs/results/impulse_study/runs
python recipes/ablation_noise.py --preset impulse --report-only \
    --sweep-dir docs/results/impulse_study/runs \
    --report-dir docs/results/impulse_study/report
python studies/detector_vs_policy.py \
    --runs "$OUT/filtered_s0" "$OUT/filtered_s1" "$OUT/filtered_s2" \
    --out "$OUT/detector_vs_policy"
