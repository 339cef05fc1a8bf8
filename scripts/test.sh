#!/usr/bin/env bash
# Install fixrl with its test extra (CPU torch pinned first: an unpinned torch may pull
# a multi-GB CUDA build) and run the default test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}" WANDB_MODE=offline
python -m pip install --quiet "torch==2.13.0"
python -m pip install --quiet -e ".[test]"
python -m pytest -q -x tests
