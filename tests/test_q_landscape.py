"""studies/q_landscape.py's parts: the action grid, the argmax search on a critic of
known maximum, and the geometry of one more step on the real simulator."""

import numpy as np
import pytest
import torch
from conftest import load_study
from torch import nn

from fixrl.envs import StereoHeadSim


def _module():
    return load_study("q_landscape")


class PeakedCritic(nn.Module):
    """Q(s, a) = -||a - peak||^2 whatever the images: a critic whose maximum is
    known, with the trunk / value split the study reads."""

    def __init__(self, peak):
        super().__init__()
        self.peak = torch.tensor(peak)
        self.trunk = lambda left, right: torch.zeros(left.shape[0], 4)

    def value(self, features, joints, action):
        return -(action - self.peak).square().sum(-1, keepdim=True)


def _sim():
    sim = StereoHeadSim("train")
    sim.place_object(np.random.default_rng(3))
    return sim


def test_the_grid_spans_the_width_around_its_centre():
    grid = _module().grid_actions(np.array([0.01, 0.0, -0.02]), 0.03, 5)
    assert grid.shape == (125, 3)
    assert np.allclose(grid.min(0), [-0.02, -0.03, -0.05])
    assert np.allclose(grid.max(0), [0.04, 0.03, 0.01])
    assert np.any(np.all(np.isclose(grid, [0.01, 0.0, -0.02]), axis=1))


def test_the_search_finds_the_critics_maximum_between_grid_points():
    """A peak off the coarse grid is found to the fine grid's resolution."""
    mod = _module()
    peak = [0.0123, -0.0071, 0.0044]
    sim = _sim()
    obs = {
        "left": torch.zeros(1, 8, 8),
        "right": torch.zeros(1, 8, 8),
        "joints": torch.as_tensor(sim.joints).float(),
    }
    land = mod.Landscape(PeakedCritic(peak), obs, sim, bound=0.1)
    best = land.best(np.zeros(3), width=0.03, points=7)
    fine_step = 2 * (2 * 0.03 / 6) / 6
    assert np.abs(best - peak).max() <= fine_step / 2 + 1e-9
    assert land.values(np.array([peak]))[0] == pytest.approx(0.0, abs=1e-9)


def test_one_more_step_is_measured_and_undone():
    """The oracle's joint delta fixates (e_p ~ 0, the reward's maximum 2); the
    joints are back where they were after each measurement."""
    mod = _module()
    sim = _sim()
    sim.set_joints(sim.oracle_joints() + np.array([0.02, -0.01, 0.015]))
    q = np.asarray(sim.joints).copy()
    obs = {"l": torch.zeros(1, 4, 4), "r": torch.zeros(1, 4, 4), "q": torch.zeros(3)}
    land = mod.Landscape(PeakedCritic([0.0, 0.0, 0.0]), obs, sim, bound=0.1)
    e_now, _, none = land.errors(np.zeros(3))
    assert none is None  # no detector: nothing rendered
    assert e_now == pytest.approx(sim.fixation_error_px()) and e_now > 2
    e_star, d_star, _ = land.errors(sim.oracle_joints() - q)
    assert e_star < 0.05 and mod.reward_of(d_star) == pytest.approx(2.0, abs=1e-3)
    assert np.array_equal(np.asarray(sim.joints), q)
    assert mod.reward_of([mod.D_MAX / 2, 0.0]) == pytest.approx(1.0)
    # the run's exponent: 2 px from the centre in one camera at p = 1/2
    sharp = 1 + 1 - 2 * (2 / mod.D_MAX) ** 0.5
    assert mod.reward_of([2.0, 0.0], 0.5) == pytest.approx(sharp, abs=1e-9)


def test_with_a_detector_the_view_after_the_step_is_rendered_and_detected():
    """A colour detector (tiny, untrained autoencoders) gives a distance per camera
    inside the frame's half diagonal; the joints are put back."""
    from fixrl.models import AutoencoderConfig, TiedAutoencoder
    from fixrl.transforms import AnomalyDetection

    mod = _module()
    sim = _sim()
    q = np.asarray(sim.joints).copy()
    cfg = AutoencoderConfig(50, conv_channels=2, hidden=8, code=4, channels=3)
    torch.manual_seed(0)
    detector = AnomalyDetection([TiedAutoencoder(cfg), TiedAutoencoder(cfg)])
    obs = {"l": torch.zeros(1, 4, 4), "r": torch.zeros(1, 4, 4), "q": torch.zeros(3)}
    land = mod.Landscape(PeakedCritic([0.0] * 3), obs, sim, 0.1, detector)
    _, _, detected = land.errors(np.array([0.01, 0.0, -0.01]))
    assert len(detected) == 2 and all(0 <= d <= mod.D_MAX for d in detected)
    assert np.array_equal(np.asarray(sim.joints), q)
