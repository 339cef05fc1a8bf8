"""The tensordict key vocabulary of fixrl, in one place.

Observations the policy may read: ``PIXELS_LEFT``, ``PIXELS_RIGHT``, ``JOINTS`` and the
transforms' ``GRAY_LEFT``/``GRAY_RIGHT``. Everything under the ``"truth"`` prefix is
privileged simulator ground truth (exact projections, e_p): it feeds the supervised
reward (eqs. 9-10) and the evaluation (eq. 11) and must never reach the policy.
"""

PIXELS_LEFT = "pixels_left"  # uint8 (H, W, 3) RGB image of the left camera
PIXELS_RIGHT = "pixels_right"
JOINTS = "joints"  # q = (J1, J2, J3) = (left pan, right pan, tilt), radians
ACTION = "action"  # Delta q, radians

TRUTH = "truth"
# exact pinhole projection of the object's centre of gravity, pixels of the full
# (H, W) frame, (u, v) = (column, row), continuous coordinates (pixel i spans [i, i+1))
PROJECTION_LEFT = (TRUTH, "projection_left")
PROJECTION_RIGHT = (TRUTH, "projection_right")
IN_VIEW_LEFT = (TRUTH, "in_view_left")  # the projection lies inside the image
IN_VIEW_RIGHT = (TRUTH, "in_view_right")
FIXATION_ERROR_PX = (TRUTH, "fixation_error_px")  # e_p, eq. 11
# bool (n_cameras,): the step's detection is an impulse of ImpulseNoise (beyond the
# paper: the controlled impulse study), for the filter's precision and recall
IMPULSE = (TRUTH, "impulse")

# beyond the paper, scene variation (fixrl.envs.scene_variation): int64 (1,), the
# number of scheduled scene changes applied so far, for logs to say when one came
SCENE = "scene"
SCENE_VERSION = (SCENE, "version")

GRAY_LEFT = "gray_left"  # float (1, 50, 50) grayscale image in [0, 1]
GRAY_RIGHT = "gray_right"
# float (3, 50, 50) RGB in [0, 1]: the colour anomaly detector's input (beyond the
# paper, DownsampleColor); training envs drop it after the detection
COLOR_LEFT = "color_left"
COLOR_RIGHT = "color_right"
# beyond the paper, pi's colour input (--policy-input rgb): float (3, S, S) RGB in
# [0, 1] at the policy's own size, apart from the detector's COLOR_*
POLICY_COLOR_LEFT = "policy_color_left"
POLICY_COLOR_RIGHT = "policy_color_right"
# beyond the paper, pi's foveated input (--policy-input fovea): float (2, S, S) gray in
# [0, 1], channel 0 the whole frame and channel 1 its central square (FoveatedGray)
POLICY_FOVEA_LEFT = "policy_fovea_left"
POLICY_FOVEA_RIGHT = "policy_fovea_right"
# beyond the paper, pi's anomaly input (--policy-input anomaly / gray_anomaly): float
# (C, S, S) in [0, 1], the detector's error map above its floor (ErrorMapImages),
# after the gray image for gray_anomaly (C = 2)
POLICY_ANOMALY_LEFT = "policy_anomaly_left"
POLICY_ANOMALY_RIGHT = "policy_anomaly_right"
DETECTION_LEFT = "detection_left"  # P_O^c, eq. 6, (u, v) in the full-frame pixels
DETECTION_RIGHT = "detection_right"
# |I - I_hat| of the autoencoder (Fig. 4), float (H, W) on the gray map; optional,
# written by AnomalyDetection(error_map_keys=...) for figures and pi's anomaly input
ERROR_MAP_LEFT = "error_map_left"
ERROR_MAP_RIGHT = "error_map_right"
# written by AnomalyDetection(raw_error_map_keys=...): the error before the background
# floor is subtracted, for the adaptive background model (its drift and floor)
RAW_ERROR_MAP_LEFT = "raw_error_map_left"
RAW_ERROR_MAP_RIGHT = "raw_error_map_right"

REWARD = "reward"
REWARD_LEFT = "reward_left"  # r^c, eq. 7 (or r_sup^c, eq. 9)
REWARD_RIGHT = "reward_right"
REWARD_VERGENCE = "reward_vergence"  # vergence penalty (SIII-C, first trick)

DETECTION_CHANGE_PX = "detection_change_px"  # Delta Det per camera, SII-C3
JOINT_STEP_NORM = "joint_step_norm"  # ||Delta q||_2 of the executed move
INLIER = "inlier"  # GP outlier filter decision (Algorithm 1, line 3)
# beyond the paper, DetectionChange(two_step=True): the detections (n_cameras, 2) and
# joints of the step before, carried one step, and Delta Det / ||Delta q||_2 over two
# steps (t-1 -> t+1), with which the filter blames an isolated impulse on one transition
DETECTION_BEFORE = "detection_before"
JOINTS_BEFORE = "joints_before"
DETECTION_CHANGE_2_PX = "detection_change_2_px"
JOINT_STEP_NORM_2 = "joint_step_norm_2"
# the last k-1 raw reward terms of the episode, (n_terms, k-1), NaN-padded: the state
# of RewardMedianFilter (beyond the paper, its ref. [11])
REWARD_MEDIAN_HISTORY = "reward_median_history"
