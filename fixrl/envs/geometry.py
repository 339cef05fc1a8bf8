"""Exact camera geometry of the head: pinhole projection and inverse kinematics.

Privileged knowledge: it feeds the supervised reward (eqs. 9-10), e_p (eq. 11) and the
oracle floor of e_p. The learner's weak reward never uses it.

Pixel convention: (u, v) = (column, row) in continuous coordinates where pixel i spans
[i, i + 1); the image centre P_I of a W x H image is (W / 2, H / 2).

Joint signs (q = (left pan, right pan, tilt), Fig. 2): a positive pan turns that
camera to the right, so the projection of a fixed point moves *left* in its image
(u decreases) and the other camera's image does not change; a positive tilt looks
further down, so the projection moves *up* (v decreases) in both images.
Tested in ``tests/test_geometry.py``.
"""

from __future__ import annotations

import math

import numpy as np


def focal_px(fovy_deg: float, height: int) -> float:
    """Focal length in pixels of a MuJoCo camera (square pixels)."""
    return 0.5 * height / math.tan(math.radians(fovy_deg) / 2)


def project_point(
    point: np.ndarray,
    cam_pos: np.ndarray,
    cam_mat: np.ndarray,
    fovy_deg: float,
    width: int,
    height: int,
) -> tuple[np.ndarray, bool]:
    """Pinhole projection of a world point into a MuJoCo camera.

    ``cam_mat`` is ``data.cam_xmat`` reshaped (3, 3): its columns are the camera's x
    (image right), y (image up) and z (backwards) axes. Returns ((u, v), in_view),
    where in_view is False for points behind the camera or outside the image.
    """
    local = np.asarray(cam_mat).reshape(3, 3).T @ (np.asarray(point) - cam_pos)
    depth = -local[2]
    if depth <= 1e-9:
        return np.array([np.nan, np.nan]), False
    f = focal_px(fovy_deg, height)
    u = width / 2 + f * local[0] / depth
    v = height / 2 - f * local[1] / depth
    return np.array([u, v]), bool(0 <= u < width and 0 <= v < height)


def eye_angles(point: np.ndarray, optical_centre: np.ndarray) -> tuple[float, float]:
    """(pan, tilt) that put ``point`` on the optical axis of a camera of the head.

    The head rotates tilt about -x, then pan about the tilted -z axis, so the optical
    axis is d = (sin pan, cos tilt cos pan, -sin tilt cos pan); inverting it gives
    pan = asin(d_x) and tilt = atan2(-d_z, d_y).
    """
    d = np.asarray(point, dtype=float) - np.asarray(optical_centre, dtype=float)
    d /= np.linalg.norm(d)
    return math.asin(d[0]), math.atan2(-d[2], d[1])


def fixating_joints(
    point: np.ndarray, left_centre: np.ndarray, right_centre: np.ndarray
) -> np.ndarray:
    """Inverse kinematics: q = (left pan, right pan, tilt) fixating ``point`` with both.

    The two optical centres lie on the tilt axis, so both cameras need the same tilt
    and the fixation is exact (the oracle behind the floor of e_p).
    """
    left_pan, tilt = eye_angles(point, left_centre)
    right_pan, _ = eye_angles(point, right_centre)
    return np.array([left_pan, right_pan, tilt])
