"""fixrl: learning binocular fixations with an anomaly-detection reward and DDPG.

Reimplementation of "Learning of Binocular Fixations using Anomaly Detection with
Deep Reinforcement Learning" on MuJoCo and TorchRL. See README.md and docs/.
"""

import os

# Headless rendering: EGL (Mesa llvmpipe on CPU-only machines). Must be set before
# the first `import mujoco`; a user's own choice is respected.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.2.0"
