"""The paper's numbers that several layers share, defined once (imports nothing).

The sizes, N_eps and the step bound live here because the env, the transforms, the
models and the learner all need them. Numbers of one part only stay beside it, with
their Table I or section reference: N_gp and the filter threshold in
``fixrl.transforms.gp_filter``, N_b and the other learner settings in
``fixrl.config.learner.LearnerConfig``.
"""

FULL_IMAGE_SIZE = 200
"""Side of each camera image in pixels (the paper's 200 x 200 cameras, SII-B)."""

GRAY_SIZE = 50
"""Side of the downsampled images the networks read (50 x 50, SII-C1a)."""

EPISODE_STEPS = 35
"""N_eps: steps per episode (Table I)."""

MAX_STEP_RAD = 0.1
"""Bound of each action component |Delta J_i| in radians (SII-B)."""

DETECTION_IMPULSE_PX = 20.0
"""An "impulse": a detection at least this far (200 x 200 pixels) from the truth."""

NEAR_FIXATION_PX = 10.0
"""A camera is near fixation when the object's true projection lies within this many
pixels of its image centre (the training log's detection error is measured there)."""
