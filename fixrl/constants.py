"""The paper's numbers that several layers share, defined once (imports nothing).

Every module that needs one of these imports it from here, so that a change is one
line and reading this file shows the setting of Table I and SII at a glance.
"""

FULL_IMAGE_SIZE = 200
"""Side of each camera image in pixels (the paper's 200 x 200 cameras, SII-B)."""

GRAY_SIZE = 50
"""Side of the downsampled images the networks read (50 x 50, SII-C1a)."""

EPISODE_STEPS = 35
"""N_eps: steps per episode (Table I)."""

MAX_STEP_RAD = 0.1
"""Bound of each action component |Delta J_i| in radians (SII-B)."""
