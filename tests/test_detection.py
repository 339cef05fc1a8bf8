"""Tests of the anomaly detection (Fig. 4, eqs. 5-6): synthetic error maps, renders."""

import math

import numpy as np
import pytest
import torch

from fixrl import keys
from fixrl.transforms.anomaly import AnomalyDetection, kde_detect


def _blob_map(centre=(30, 12), size=50, sigma=2.0, seed=0):
    """A Gaussian blob of error at ``centre`` = (col, row) plus weak uniform noise."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:size, 0:size]
    blob = 0.5 * np.exp(
        -((cols - centre[0]) ** 2 + (rows - centre[1]) ** 2) / (2 * sigma**2)
    )
    return torch.tensor(blob + 0.05 * rng.random((size, size)), dtype=torch.float32)


def test_planted_blob_found_at_its_centre():
    """The detection is the centre pixel of a planted blob (pixel centre, +0.5)."""
    pos = kde_detect(_blob_map())
    assert pos.tolist() == [30.5, 12.5]


def test_isolated_bright_pixels_do_not_move_the_detection():
    """Three isolated maximal pixels leave the KDE on the blob; a plain argmax moves."""
    error = _blob_map()
    for col, row in [(5, 40), (45, 45), (8, 3)]:
        error[row, col] = 1.0
    pos = kde_detect(error)
    flat = int(error.flatten().argmax())
    argmax = [flat % 50 + 0.5, flat // 50 + 0.5]
    assert pos.tolist() == [30.5, 12.5]
    assert math.dist(argmax, [30.5, 12.5]) > 20  # the plain argmax lands on a spike


def test_unsquared_norm_also_finds_blob_and_batches():
    """Eq. 5 read literally (unsquared norm) works too; batch dims are kept."""
    maps = torch.stack([_blob_map((30, 12)), _blob_map((10, 40), seed=1)])
    pos = kde_detect(maps[None], squared_norm=False)
    assert pos.shape == (1, 2, 2)
    assert pos[0].tolist() == [[30.5, 12.5], [10.5, 40.5]]


def _brute_force_detection(error: np.ndarray, n_top=150, h=1.0) -> list[float]:
    """Eqs. 5-6 written out with NumPy: the N x N pairwise Gaussian kernel."""
    flat = error.ravel()
    index = np.argsort(-flat, kind="stable")[:n_top]
    cols = error.shape[1]
    points = np.stack([index % cols, index // cols], 1).astype(float)
    d2 = ((points[:, None] - points[None]) ** 2).sum(-1) / h**2
    density = (np.exp(-0.5 * d2) * flat[index][None]).sum(1) / (2 * np.pi * n_top)
    return (points[density.argmax()] + 0.5).tolist()


@pytest.mark.parametrize("bandwidth", [1.0, 2.5])
def test_separable_density_matches_the_pairwise_kernel(bandwidth):
    """The separable G S G evaluation of eq. 5 picks the same P_k as the N x N kernel,
    on 60 maps with a blob, impulses and noise at random places."""
    rng = np.random.default_rng(3)
    maps = []
    for _ in range(60):
        error = rng.random((50, 50)) ** 6
        col, row = rng.integers(5, 45, size=2)
        error[row - 3 : row + 3, col - 3 : col + 3] += rng.random()
        error[rng.integers(0, 50, 5), rng.integers(0, 50, 5)] = 1.0
        maps.append(error)
    stacked = torch.tensor(np.stack(maps), dtype=torch.float32)
    got = kde_detect(stacked, bandwidth=bandwidth)
    for error, pos in zip(maps, got.tolist(), strict=True):
        expected = _brute_force_detection(error.astype(np.float32), h=bandwidth)
        assert pos == expected


def test_n_top_out_of_range_is_refused():
    """n_top beyond the map size raises an error naming the bound."""
    with pytest.raises(ValueError, match=r"n_top must be in \[1, 2500\]"):
        kde_detect(_blob_map(), n_top=3000)


class _Mean(torch.nn.Module):
    """A stand-in autoencoder reconstructing every image as its mean gray."""

    def forward(self, x):
        return x.mean(dim=(-1, -2), keepdim=True).expand_as(x)


def test_transform_scales_to_full_frame_and_keeps_error_map():
    """A dark square at (col 20, row 35) of a 50 map is detected at (82, 142) in 200."""
    gray = torch.full((1, 50, 50), 0.8)
    gray[:, 33:38, 18:23] = 0.0
    t = AnomalyDetection(
        [_Mean(), _Mean()],
        error_map_keys=(keys.ERROR_MAP_LEFT, keys.ERROR_MAP_RIGHT),
        refine_steps=0,  # eq. 6 literally: the argmax cell's centre
    )
    from tensordict import TensorDict

    td = t(TensorDict({keys.GRAY_LEFT: gray, keys.GRAY_RIGHT: gray.clone()}, []))
    assert td[keys.DETECTION_LEFT].tolist() == [82.0, 142.0]
    assert td[keys.ERROR_MAP_LEFT].shape == (50, 50)


def test_mean_shift_refinement_finds_off_grid_blob_centre():
    """A blob centred between pixels: the refinement lands within 0.1 map px of its
    centre, the bare argmax (eq. 6, ``refine_steps=0``) only at a cell centre."""
    centre = (30.3, 12.7)  # index coordinates; pixel centres are +0.5
    truth = [centre[0] + 0.5, centre[1] + 0.5]
    error = _blob_map(centre)
    for col, row in [(5, 40), (45, 45), (8, 3)]:  # isolated spikes still ignored
        error[row, col] = 1.0
    literal = kde_detect(error).tolist()
    refined = kde_detect(error, refine_steps=3, refine_bandwidth=3.0).tolist()
    assert literal == [30.5, 13.5]
    assert math.dist(refined, truth) < 0.1 < math.dist(literal, truth)
    with pytest.raises(ValueError, match="refine_steps"):
        kde_detect(error, refine_steps=-1)


def test_transform_refinement_is_a_parameter():
    """The transform's default refines; ``refine_steps=0`` is the literal argmax."""
    from tensordict import TensorDict

    gray = torch.full((1, 50, 50), 0.8)
    gray[:, 33:38, 18:24] = 0.0  # an even-width square: centre between two cells
    td = TensorDict({keys.GRAY_LEFT: gray, keys.GRAY_RIGHT: gray.clone()}, [])
    refined = AnomalyDetection([_Mean(), _Mean()])(td.clone())
    literal = AnomalyDetection([_Mean(), _Mean()], refine_steps=0)(td.clone())
    assert refined[keys.DETECTION_LEFT] == pytest.approx([84.0, 142.0], abs=0.2)
    assert literal[keys.DETECTION_LEFT].tolist() in ([82.0, 142.0], [86.0, 142.0])


def test_end_to_end_tiny_autoencoder_detects_better_than_chance(tmp_path):
    """On real renders, a tiny pretrained AE's detection is within 25 px of the truth
    far more often than a uniformly random guess (chance ~5 %)."""
    from torchrl.envs import Compose, TransformedEnv

    from fixrl.envs import StereoFixationEnv
    from fixrl.models import AutoencoderConfig
    from fixrl.pretrain import GridSpec, PretrainConfig, load_autoencoders, pretrain
    from fixrl.transforms import DownsampleGray

    cfg = PretrainConfig(
        grid=GridSpec(12, 12, 64, 16),
        model=AutoencoderConfig(16, 4, 128, 32),
        epochs=100,
        batch_size=16,
        lr=3e-3,
        cache=str(tmp_path),
        progress=False,
        threads=1,
    )
    summary = pretrain(cfg)
    assert summary["cameras"]["left"]["val_mse"] < 0.01
    env = StereoFixationEnv(seed=1, image_size=64)
    aes = load_autoencoders(env.sim.scene_hash(), tmp_path)
    env = TransformedEnv(env, Compose(DownsampleGray(size=16), AnomalyDetection(aes)))
    errors = []
    for _ in range(30):
        td = env.reset()  # a new random object, seen from s_0
        for det, proj, seen in (
            (keys.DETECTION_LEFT, keys.PROJECTION_LEFT, keys.IN_VIEW_LEFT),
            (keys.DETECTION_RIGHT, keys.PROJECTION_RIGHT, keys.IN_VIEW_RIGHT),
        ):
            if td[seen].item():
                errors.append(float((td[det] - td[proj]).norm()))
    chance = math.pi * 25**2 / 200**2
    hit_rate = float(np.mean(np.array(errors) < 25))
    assert len(errors) >= 30 and hit_rate > 4 * chance
    env.close()


def test_spearman_is_the_rank_correlation_with_mean_ranks_for_ties():
    from fixrl.experiments.detection_stats import spearman

    assert spearman([1, 2, 3, 4], [10, 20, 30, 400]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    # ties share their mean rank: ranks (0.5, 0.5, 2, 3) against (0, 1, 2, 3)
    assert spearman([5, 5, 7, 9], [1, 2, 3, 4]) == pytest.approx(0.9486833, abs=1e-6)
    with pytest.raises(ValueError, match="length >= 3"):
        spearman([1, 2], [1, 2])
