"""Exact geometry: pinhole projection vs rendered pixels, joint signs, IK oracle."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fixrl.envs import HeadConfig, StereoFixationEnv, StereoHeadSim
from fixrl.envs.geometry import eye_angles, fixating_joints

MARKER_RADIUS_M = 0.01  # ~4 px wide at 200 px: centroid ~ projected centre


@pytest.fixture(scope="module")
def marker_sim(tmp_path_factory):
    """The scene with one object: a small pure-magenta sphere (the marker)."""
    path = tmp_path_factory.mktemp("marker") / "marker.json"
    marker = {
        "name": "marker",
        "shape": "sphere",
        "size": [MARKER_RADIUS_M],
        "color": [1.0, 0.0, 1.0],
    }
    path.write_text(json.dumps({"objects": [marker]}))
    sim = StereoHeadSim(path, HeadConfig(image_size=200))
    yield sim
    sim.close()


def _marker_centroid(image: np.ndarray) -> tuple[np.ndarray, int]:
    """Centroid (u, v) of the magenta pixels, continuous coordinates (+0.5 = centre)."""
    rgb = image.astype(int)
    mask = (rgb[..., 0] - rgb[..., 1] > 100) & (rgb[..., 2] - rgb[..., 1] > 100)
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean() + 0.5, rows.mean() + 0.5]), int(mask.sum())


@pytest.mark.parametrize("seed", range(4))
def test_marker_lands_on_projection(marker_sim, seed):
    """A marker at a known 3D point is drawn where project_point puts it (<= 1 px)."""
    rng = np.random.default_rng(seed)
    marker_sim.place_object(rng)
    low, high = marker_sim.joint_low, marker_sim.joint_high
    # s_0 (marker off-centre) and a random configuration around the oracle one
    configs = [
        np.array(marker_sim.config.initial_joints),
        np.clip(marker_sim.oracle_joints() + rng.uniform(-0.15, 0.15, 3), low, high),
    ]
    for q in configs:
        marker_sim.set_joints(q)
        images = marker_sim.render()
        for image, (uv, in_view) in zip(
            images, marker_sim.project(marker_sim.object_position), strict=True
        ):
            assert in_view
            centroid, n_pixels = _marker_centroid(image)
            assert n_pixels >= 8
            assert np.linalg.norm(centroid - uv) <= 1.0, (q, centroid, uv)


def test_positive_pan_moves_projection_left_and_tilt_moves_it_up(marker_sim):
    """Pan right (positive left_pan) => u decreases in the left image only; tilt
    down (positive tilt) => v decreases in both (the signs documented in geometry)."""
    marker_sim.place_object(np.random.default_rng(0))
    point = marker_sim.object_position
    q0 = np.array(marker_sim.config.initial_joints)
    marker_sim.set_joints(q0)
    (uv_l, _), (uv_r, _) = marker_sim.project(point)
    marker_sim.set_joints(q0 + [0.1, 0.0, 0.0])
    (uv_l_pan, _), (uv_r_pan, _) = marker_sim.project(point)
    assert uv_l_pan[0] < uv_l[0] - 5
    np.testing.assert_allclose(uv_r_pan, uv_r)
    marker_sim.set_joints(q0 + [0.0, 0.0, 0.1])
    (uv_l_tilt, _), (uv_r_tilt, _) = marker_sim.project(point)
    assert uv_l_tilt[1] < uv_l[1] - 5 and uv_r_tilt[1] < uv_r[1] - 5


def test_eye_angles_straight_ahead_and_sideways():
    """eye_angles inverts the head's kinematics on points with known angles."""
    centre = np.array([0.0, 0.0, 1.0])
    pan, tilt = eye_angles(centre + [0.0, 1.0, -1.0], centre)
    assert pan == pytest.approx(0.0) and tilt == pytest.approx(np.pi / 4)
    pan, tilt = eye_angles(centre + [1.0, 1.0, 0.0], centre)
    assert pan == pytest.approx(np.pi / 4) and tilt == pytest.approx(0.0)
    q = fixating_joints(
        centre + [0.0, 1.0, -1.0], centre - [0.05, 0, 0], centre + [0.05, 0, 0]
    )
    assert q[0] > 0 > q[1]  # both cameras converge on a point between them


@pytest.mark.parametrize("object_set", ["train", "test"])
def test_oracle_fixates_random_objects(object_set):
    """The IK oracle gives e_p <= 2 px on both cameras for random placements."""
    env = StereoFixationEnv(object_set, seed=5, image_size=32)
    errors = []
    for _ in range(100):
        env.reset()
        env.set_joints(env.oracle_joints())
        errors.append(env.object_to_center_px())
    env.close()
    assert np.max(errors) <= 2.0
