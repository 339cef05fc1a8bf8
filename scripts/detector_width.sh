#!/usr/bin/env bash
# The colour detector with narrower autoencoders (issue 24: the colour stack's cost).
# The stacked forward is bound by memory bandwidth: it reads the fully connected
# weights, 18 MB at the default hidden width 256, on every env step
# (benchmarks/bench_autoencoder.py). For each width of WIDTHS (default "128 64"):
# pretrain both colour autoencoders at that width on the paper's empty table, into a
# cache of their own under CACHES (the renders are shared with the default cache:
# they do not depend on the width), run the detection study on them with the same
# placements as the default width's (BASE), and compare object by object. Then the
# forward's cost by width, and the whole reward stack at the last width against the
# default one, alternating (3 pairs). Minutes each; one job at a time.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
OUT="${OUT:-docs/results/detection/hidden_width}"
CACHES="${CACHES:-runs/caches}"
BASE="${BASE:-docs/results/clutter/clean}"  # the default width, the paper's table
read -r -a WIDTHS <<< "${WIDTHS:-128 64}"
STUDY=(--inputs rgb --centers blob --floors on)
DATA="$(python -c 'from fixrl.pretrain.data import cache_dir; print(cache_dir())')/data"
for h in "${WIDTHS[@]}"; do
    cache="$CACHES/hidden$h"
    mkdir -p "$cache"
    [[ -e "$cache/data" ]] || ln -s "$DATA" "$cache/data"
    python -m fixrl.pretrain --detector-input rgb --hidden "$h" --out "$cache" \
        --progress false
    FIXRL_CACHE="$cache" python studies/detection_study.py "${STUDY[@]}" \
        --out "$OUT/hidden$h"
    python studies/compare_scenes.py --base "$BASE" --other "$OUT/hidden$h" \
        --out "$OUT/hidden$h"
done
for h in 256 "${WIDTHS[@]}"; do
    python benchmarks/bench_autoencoder.py --hidden "$h" --out "$OUT/forward_$h.json"
done
last="${WIDTHS[-1]}"
BENCH=(--detector-input rgb --center blob --floor --repeats 5)
for i in 1 2 3; do
    python benchmarks/bench_reward.py "${BENCH[@]}" --out "$OUT/stack_256_$i.json"
    FIXRL_CACHE="$CACHES/hidden$last" python benchmarks/bench_reward.py "${BENCH[@]}" \
        --out "$OUT/stack_${last}_$i.json"
done
