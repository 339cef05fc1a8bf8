#!/usr/bin/env bash
# Install fixrl and run the main job: pretrain the autoencoders on the empty table
# (first run only, cached), learn fixations with the filtered weak reward
# (Algorithm 1, 150,000 steps) and evaluate on training and test objects
# (Algorithm 2). Extra arguments go to the recipe, e.g. `--preset quick`.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}" WANDB_MODE=offline
python -m pip install --quiet "torch==2.13.0"
python -m pip install --quiet -e .
python recipes/ddpg_filtered.py "$@"
