"""Tests of the colour detector and the blob centre: a luminance-matched
object, the rgb path end to end, wrong-input errors, the centre of a ring."""

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from fixrl import keys
from fixrl.models import AutoencoderConfig
from fixrl.pretrain import GridSpec, PretrainConfig, load_autoencoders, pretrain
from fixrl.pretrain.data import database_key
from fixrl.pretrain.train import checkpoint_dir
from fixrl.transforms import (
    AnomalyDetection,
    DownsampleColor,
    DownsampleGray,
    FixationReward,
)
from fixrl.transforms.centre import blob_centroid, silhouette_centroid
from fixrl.transforms.grayscale import to_small

IMAGE, SMALL = 100, 25  # a tiny scene: 100 px renders, 25 x 25 detector maps
DETECTIONS = (keys.DETECTION_LEFT, keys.DETECTION_RIGHT)


def _ring_map(centre=(20.0, 30.0), radius=6.0, size=50):
    rows, cols = np.mgrid[0:size, 0:size] + 0.5
    r = np.hypot(cols - centre[0], rows - centre[1])
    ring = np.exp(-((r - radius) ** 2) / (2 * 1.0**2))
    return torch.tensor(ring, dtype=torch.float32)


def test_blob_centroid_of_a_ring_is_its_centre():
    """Seeded on the ring, the blob estimate returns the ring's centre, not a rim
    point."""
    ring = _ring_map()
    seed = torch.tensor([26.5, 30.5])  # on the rim
    centre = blob_centroid(ring, seed)
    assert centre.tolist() == pytest.approx([20.0, 30.0], abs=0.05)


def test_detector_blob_centre_vs_kde_on_a_ring():
    """Through the transform: center='blob' finds the ring's centre, the KDE argmax
    stays on its rim."""

    class Zero(torch.nn.Module):
        config = AutoencoderConfig(image_size=50)

        def forward(self, x):
            return torch.zeros_like(x)

    ring = _ring_map().unsqueeze(0)  # (1, 50, 50) "image" = its own error map
    td = TensorDict({keys.GRAY_LEFT: ring, keys.GRAY_RIGHT: ring.clone()}, [])
    blob = AnomalyDetection([Zero(), Zero()], center="blob", stacked=False)(td.clone())
    kde = AnomalyDetection([Zero(), Zero()], center="kde", stacked=False)(td.clone())
    truth = torch.tensor([80.0, 120.0])  # (20, 30) map px x 4
    assert (blob[keys.DETECTION_LEFT] - truth).norm() < 0.5
    assert (kde[keys.DETECTION_LEFT] - truth).norm() > 15  # ~ radius 6 x 4 px


def test_blob_centroid_checks_its_arguments():
    """A bad threshold or seed shape names the value."""
    with pytest.raises(ValueError, match="rel_threshold"):
        blob_centroid(_ring_map(), torch.zeros(2), rel_threshold=0.0)
    with pytest.raises(ValueError, match="seeds"):
        blob_centroid(_ring_map(), torch.zeros(3))


def _two_tone_disc(weak=0.5, centre=(25.0, 25.0), radius=8.0, size=50, noise=0.0):
    """A disc whose upper half differs strongly from the table (error 1) and whose
    lower half weakly (``weak``), as a lit white sphere above its shaded side, on a
    background of uniform noise in [0, noise)."""
    rows, cols = np.mgrid[0:size, 0:size] + 0.5
    inside = np.hypot(cols - centre[0], rows - centre[1]) <= radius
    emap = np.random.default_rng(0).uniform(0, noise, (size, size)) if noise else 0
    emap = np.where(inside, np.where(rows < centre[1], 1.0, weak), emap)
    return torch.tensor(emap, dtype=torch.float32)


def test_silhouette_centroid_is_not_pulled_by_the_objects_contrast():
    """On a disc lit above and shaded below, the blob estimate is pulled into the lit
    half; the silhouette estimate is at the disc's centre while the shaded half's
    error is above the weights' cap (0.5 x peak), and much nearer to it than the
    blob's when that half is below the blob's threshold; over background noise too.
    On a ring it still finds the centre."""
    seed, centre = torch.tensor([25.5, 21.5]), torch.tensor([25.0, 25.0])
    for noise in (0.0, 0.08):
        half = _two_tone_disc(weak=0.5, noise=noise)
        assert (blob_centroid(half, seed) - centre).norm() > 1.0
        assert silhouette_centroid(half, seed).tolist() == pytest.approx(
            centre.tolist(), abs=0.3
        )
        faint = _two_tone_disc(weak=0.2, noise=noise)  # below 0.3 x peak
        blob = (blob_centroid(faint, seed) - centre).norm()
        silhouette = (silhouette_centroid(faint, seed) - centre).norm()
        assert blob > 3.0 and silhouette < blob - 1.5, (noise, blob, silhouette)
    ring = silhouette_centroid(_ring_map(), torch.tensor([26.5, 30.5]))
    assert ring.tolist() == pytest.approx([20.0, 30.0], abs=0.05)
    # where the background's noise is as strong as the faint half, neither is grown
    # into: the estimate stays on the lit half, as the blob's
    loud = _two_tone_disc(weak=0.2, noise=0.12)
    assert silhouette_centroid(loud, seed).tolist() == pytest.approx(
        blob_centroid(loud, seed).tolist(), abs=0.3
    )
    assert blob_centroid(loud, seed)[1] < 22.0


def test_silhouette_centroid_through_the_transform_and_its_arguments():
    """center='silhouette' reaches the estimate (full-frame pixels); bad parameters
    name the value."""

    class Zero(torch.nn.Module):
        config = AutoencoderConfig(image_size=50)

        def forward(self, x):
            return torch.zeros_like(x)

    disc = _two_tone_disc().unsqueeze(0)
    td = TensorDict({keys.GRAY_LEFT: disc, keys.GRAY_RIGHT: disc.clone()}, [])
    out = AnomalyDetection([Zero(), Zero()], center="silhouette", stacked=False)(td)
    assert out[keys.DETECTION_LEFT].tolist() == pytest.approx([100.0, 100.0], abs=1.2)
    for kwargs, name in (
        ({"low": 0.0}, "low"),
        ({"cap": 1.5}, "cap"),
        ({"noise_factor": -1.0}, "noise_factor"),
        ({"ring": 1.5}, "ring"),
        ({"rel_threshold": 0.0}, "rel_threshold"),
    ):
        with pytest.raises(ValueError, match=name):
            silhouette_centroid(_ring_map(), torch.zeros(2), **kwargs)
    with pytest.raises(ValueError, match="center must be one of"):
        AnomalyDetection([Zero(), Zero()], center="silhuette")


def _tiny_pretrain(cache, mode: str) -> dict:
    cfg = PretrainConfig(
        grid=GridSpec(12, 12, IMAGE, SMALL, mode),
        model=AutoencoderConfig(SMALL, 4, 128, 32),
        epochs=60,
        batch_size=16,
        cache=str(cache),
        progress=False,
    )
    return pretrain(cfg)


@pytest.fixture(scope="module")
def tiny_cache(tmp_path_factory):
    """Gray and colour autoencoders of the tiny scene, in one cache."""
    cache = tmp_path_factory.mktemp("cache")
    summaries = {mode: _tiny_pretrain(cache, mode) for mode in ("gray", "rgb")}
    return cache, summaries


def test_colour_cache_is_separate_and_wrong_input_is_refused(tiny_cache):
    """rgb has its own database key and checkpoint folder; loading or feeding the
    wrong input fails with the command that makes the right one."""
    cache, summaries = tiny_cache
    scene = summaries["gray"]["scene_hash"]
    gray_grid = GridSpec(12, 12, IMAGE, SMALL, "gray")
    rgb_grid = GridSpec(12, 12, IMAGE, SMALL, "rgb")
    assert database_key(scene, gray_grid) != database_key(scene, rgb_grid)
    assert checkpoint_dir(scene, cache, "rgb") != checkpoint_dir(scene, cache)
    rgb = load_autoencoders(scene, cache, detector_input="rgb")
    assert rgb[0].config.channels == 3
    gray = load_autoencoders(scene, cache)
    assert gray[0].config.channels == 1
    # a gray checkpoint where the colour one should be
    other = cache / "other"
    folder = checkpoint_dir(scene, other, "rgb")
    folder.mkdir(parents=True)
    for camera in ("left", "right"):
        (folder / f"{camera}.pt").write_bytes(
            (checkpoint_dir(scene, cache) / f"{camera}.pt").read_bytes()
        )
    with pytest.raises(ValueError, match="--detector-input rgb"):
        load_autoencoders(scene, other, detector_input="rgb")
    with pytest.raises(FileNotFoundError, match="--detector-input rgb"):
        load_autoencoders("0" * 16, cache, detector_input="rgb")
    # colour images into gray autoencoders
    td = TensorDict(
        {
            keys.GRAY_LEFT: torch.rand(3, SMALL, SMALL),
            keys.GRAY_RIGHT: torch.rand(3, SMALL, SMALL),
        },
        [],
    )
    with pytest.raises(ValueError, match="fixrl.pretrain --detector-input rgb"):
        AnomalyDetection(gray)(td)


def test_colour_path_end_to_end(tiny_cache):
    """rgb pretraining -> DownsampleColor -> AnomalyDetection -> FixationReward on a
    real env: detections near the truth at the oracle fixation, a reward per camera."""
    from torchrl.envs import Compose, TransformedEnv

    from fixrl.envs import StereoFixationEnv

    cache, summaries = tiny_cache
    assert summaries["rgb"]["cameras"]["left"]["val_mse"] < 0.01
    base = StereoFixationEnv("train", seed=3, image_size=IMAGE)
    aes = load_autoencoders(base.sim.scene_hash(), cache, detector_input="rgb")
    env = TransformedEnv(
        base,
        Compose(
            DownsampleColor(size=SMALL),
            AnomalyDetection(aes, center="blob"),
            FixationReward(),
        ),
    )
    td = env.reset()
    assert td[keys.COLOR_LEFT].shape == (3, SMALL, SMALL)
    errors = []
    for _ in range(8):
        td = env.reset()
        base.set_joints(base.oracle_joints())
        td = env.step(td.set(keys.ACTION, torch.zeros(3)))["next"]
        for det, proj in (
            (keys.DETECTION_LEFT, keys.PROJECTION_LEFT),
            (keys.DETECTION_RIGHT, keys.PROJECTION_RIGHT),
        ):
            errors.append(float((td[det] - td[proj]).norm()))
        assert td[keys.REWARD_LEFT].shape == (1,)
    assert np.median(errors) < 25  # 25 x 25 maps: 8 px of the frame per map pixel
    env.close()


def _box_set(path, colour) -> None:
    """An object set of one flat box (its top faces up, shaded as the tabletop)."""
    box = {"name": "box", "shape": "box", "size": [0.07, 0.07, 0.004]}
    colour = [round(float(v), 4) for v in colour]
    path.write_text(json.dumps({"objects": [{**box, "color": colour}]}))


def _object_and_table(image, uv) -> tuple[np.ndarray, np.ndarray]:
    """Mean rendered RGB at the object's centre and on the table in a ring around it
    (``uv`` in the 200 x 200 frame)."""
    uv = np.asarray(uv) * image.shape[1] / 200
    rows, cols = np.mgrid[0 : image.shape[0], 0 : image.shape[1]] + 0.5
    r = np.hypot(cols - uv[0], rows - uv[1])
    return image[r < 3].mean(0), np.median(image[(r > 16) & (r < 22)], axis=0)


def _luminance_matched_colour(tmp_path) -> np.ndarray:
    """The box colour whose render has the table's luminance, with the opposite hue.

    A mid-gray box is rendered first: the ratio of its rendered to its material
    luminance is the lighting's gain, the same for the table's face-up top.
    """
    from fixrl.envs import HeadConfig, StereoHeadSim

    probe = tmp_path / "probe.json"
    _box_set(probe, (0.5, 0.5, 0.5))
    sim = StereoHeadSim(probe, HeadConfig(image_size=IMAGE))
    sim.place_object(np.random.default_rng(0), 0)
    sim.set_joints(sim.oracle_joints())
    left, _ = sim.render()
    obj, table = _object_and_table(left / 255.0, sim.projections_px()[0])
    sim.close()
    weights = np.array([0.299, 0.587, 0.114])  # OpenCV's RGB -> gray
    gain = float(weights @ obj) / 0.5
    target = float(weights @ table) / gain  # material luminance of the table's render
    # the hue opposite the table's in the plane of constant luminance: minus the
    # part of the table's chroma orthogonal to the luminance weights
    direction = -np.cross(weights, np.cross(table - weights @ table, weights))
    direction /= np.linalg.norm(direction)
    room = min((1 - target) / d if d > 0 else target / -d for d in direction if d)
    return target + 0.9 * room * direction


def test_luminance_matched_object_seen_in_colour_not_in_gray(tiny_cache, tmp_path):
    """An object of the table's luminance: the colour detector finds it within a
    few pixels, the gray one does not (their errors near fixation, same renders)."""
    from fixrl.envs import HeadConfig, StereoHeadSim

    cache, summaries = tiny_cache
    scene = summaries["gray"]["scene_hash"]
    object_set = tmp_path / "matched.json"
    _box_set(object_set, _luminance_matched_colour(tmp_path))
    sim = StereoHeadSim(object_set, HeadConfig(image_size=IMAGE))
    gray = AnomalyDetection(load_autoencoders(scene, cache), center="blob")
    rgb = AnomalyDetection(
        load_autoencoders(scene, cache, detector_input="rgb"), center="blob"
    )
    rng = np.random.default_rng(0)
    err = {"gray": [], "rgb": []}
    contrast = []
    for _ in range(10):
        sim.place_object(rng, 0)
        sim.set_joints(sim.oracle_joints() + rng.uniform(-0.03, 0.03, 3))
        images = sim.render()
        uv = sim.projections_px()[:2]
        td = TensorDict(
            {
                keys.PIXELS_LEFT: torch.from_numpy(images[0]),
                keys.PIXELS_RIGHT: torch.from_numpy(images[1]),
            },
            [],
        )
        td = DownsampleColor(size=SMALL)(DownsampleGray(size=SMALL)(td))
        for name, det in (("gray", gray), ("rgb", rgb)):
            out = det(td.clone())
            for key, truth in zip(
                (keys.DETECTION_LEFT, keys.DETECTION_RIGHT), uv, strict=True
            ):
                err[name].append(float(np.linalg.norm(out[key].numpy() - truth)))
        # the object against the table around it, in gray and in colour
        obj, table = _object_and_table(images[0].astype(float), uv[0])
        weights = np.array([0.299, 0.587, 0.114])
        contrast.append(abs(weights @ (obj - table)))
        assert np.abs(obj - table).max() > 40
    sim.close()
    assert np.median(contrast) < 8  # of 255: nearly invisible in gray
    assert np.median(err["rgb"]) < 10
    assert np.median(err["gray"]) > 3 * np.median(err["rgb"])


def test_background_floor_lookup_and_removal():
    """The floor is the max over the 2 x 2 grid poses around the joints, dilated by
    one pixel; above it, a background edge vanishes and an object stays."""
    from fixrl.transforms.background import BackgroundErrors

    pans, tilt = np.linspace(-0.5, 0.5, 3), np.linspace(0.4, 1.2, 5)
    maps = np.zeros((3, 5, 50, 50), np.uint8)
    maps[1, 2, 10, 10] = 255  # grid pose (pan 0.0, tilt 0.8): one bright pixel
    maps[0, 4, 40, 40] = 128  # (-0.5, 1.2)
    bg = BackgroundErrors([maps, maps], [pans, pans], tilt)
    floor = bg.floor(0, torch.tensor(0.1), torch.tensor(0.85))  # between 4 poses
    assert floor[10, 10] == 1.0 and floor[9, 11] == 1.0  # dilated by one pixel
    assert floor[12, 10] == 0.0 and floor[40, 40] == 0.0  # far pixel, far pose
    batch = bg.floor(1, torch.tensor([0.1, -0.45]), torch.tensor([0.85, 1.15]))
    assert batch.shape == (2, 50, 50) and batch[1, 40, 40] == pytest.approx(128 / 255)
    with pytest.raises(ValueError, match="uint8"):
        BackgroundErrors([maps.astype(np.float32)], [pans], tilt)

    class Zero(torch.nn.Module):
        config = AutoencoderConfig(image_size=50)

        def forward(self, x):
            return torch.zeros_like(x)

    image = torch.zeros(1, 50, 50)
    image[0, 8:13, 8:13] = 1.0  # a "table edge" the empty scene has too
    image[0, 30:33, 20:23] = 0.6  # the object
    td = TensorDict(
        {
            keys.GRAY_LEFT: image,
            keys.GRAY_RIGHT: image.clone(),
            keys.JOINTS: torch.tensor([0.0, 0.0, 0.8]),
        },
        [],
    )
    maps[1, 2, 8:13, 8:13] = 255
    bg = BackgroundErrors([maps, maps], [pans, pans], tilt)
    plain = AnomalyDetection([Zero(), Zero()], stacked=False)(td.clone())
    above = AnomalyDetection([Zero(), Zero()], stacked=False, background=bg)(td.clone())
    assert (plain[keys.DETECTION_LEFT] - torch.tensor([42.0, 42.0])).norm() < 4
    assert (above[keys.DETECTION_LEFT] - torch.tensor([86.0, 126.0])).norm() < 4
    # the error before the floor (the adaptive model's input) beside the one above it
    maps_keys = dict(error_map_keys=("e0", "e1"), raw_error_map_keys=("r0", "r1"))
    both = AnomalyDetection([Zero(), Zero()], stacked=False, background=bg, **maps_keys)
    out = both(td.clone())
    assert torch.equal(out["r0"], image[0]) and out["e0"][10, 10] == 0.0
    assert out["e0"][31, 21] == pytest.approx(0.6)
    assert torch.equal(out[keys.DETECTION_LEFT], above[keys.DETECTION_LEFT])


def test_every_cameras_floor_in_one_lookup():
    """``floors`` gives each camera's ``floor`` (its own pan grid, the shared tilt)
    at once, the same values on any batch shape and at the grids' ends; an
    in-place update of one camera's maps (the adaptive floor's) reaches it."""
    from fixrl.transforms.background import BackgroundErrors

    generator = torch.Generator().manual_seed(0)
    maps = [
        torch.randint(0, 256, (4, 6, 20, 20), dtype=torch.uint8, generator=generator)
        for _ in range(2)
    ]
    pans = [np.linspace(-0.5, 0.5, 4), np.linspace(-0.3, 0.6, 4)]
    bg = BackgroundErrors(maps, pans, np.linspace(0.4, 1.2, 6))
    q = torch.rand(7, 3, generator=generator) * 1.6 - torch.tensor([0.8, 0.8, -0.2])
    q[0] = torch.tensor([-0.5, 0.6, 1.2])  # on the grids' ends
    for joints in (q, q[1], q.reshape(7, 1, 3)):
        each = torch.stack(
            [bg.floor(c, joints[..., c], joints[..., 2]) for c in (0, 1)]
        )
        assert torch.equal(bg.floors(joints), each)
    bg.maps_1.zero_()
    assert bg.floors(q)[1].sum() == 0 and bg.floors(q)[0].sum() > 0


def test_the_floors_dilation_is_a_3x3_max_pool():
    """``dilate3`` on uint8 maps: the values of a 3 x 3 max pool of stride 1 on their
    floats, on any leading shape and at the borders."""
    from fixrl.transforms.background import dilate3

    generator = torch.Generator().manual_seed(0)
    for shape in [(50, 50), (5, 50, 50), (2, 3, 7, 9), (1, 1)]:
        maps = torch.randint(0, 256, shape, dtype=torch.uint8, generator=generator)
        pooled = F.max_pool2d(maps.float().reshape(-1, 1, *shape[-2:]), 3, 1, 1)
        assert dilate3(maps).dtype == torch.uint8
        assert torch.equal(dilate3(maps).float(), pooled.reshape(shape)), shape


def test_background_errors_made_and_cached(tiny_cache):
    """Pretraining stores the floor beside the checkpoints; ``load_background``
    reads it (and remakes it when deleted); at a database pose the empty scene's
    error is under its floor."""
    from fixrl.envs import HeadConfig, StereoHeadSim
    from fixrl.pretrain import load_background
    from fixrl.transforms.background import FILE

    cache, summaries = tiny_cache
    scene = summaries["rgb"]["scene_hash"]
    folder = checkpoint_dir(scene, cache, "rgb")
    assert (folder / FILE).is_file()
    bg = load_background(scene, cache, detector_input="rgb")
    assert bg.maps_0.shape == (12, 12, SMALL, SMALL)
    (folder / FILE).unlink()
    again = load_background(scene, cache, detector_input="rgb")
    assert torch.equal(again.maps_0, bg.maps_0) and (folder / FILE).is_file()
    sim = StereoHeadSim("train", HeadConfig(image_size=IMAGE), empty_table=True)
    q = np.array([bg.pan_0[5].item(), bg.pan_1[5].item(), bg.tilt[7].item()])
    sim.set_joints(q)
    left, _ = sim.render()
    sim.close()
    aes = load_autoencoders(scene, cache, detector_input="rgb")
    det = AnomalyDetection(aes)
    image = torch.from_numpy(to_small(left, SMALL, "rgb")).float() / 255
    error = det.error_map(image, 0)
    floor = bg.floor(0, torch.tensor(q[0]), torch.tensor(q[2]))
    assert float((error - floor).max()) < 0.01


def test_all_zero_map_gives_a_finite_detection():
    """Nothing above the floor (an all-zero residual): KDE and blob stay finite."""
    from fixrl.transforms.kde import kde_detect

    zero = torch.zeros(2, 50, 50)
    pos = kde_detect(zero, refine_steps=3, refine_bandwidth=3.0)
    assert torch.isfinite(pos).all()
    assert torch.isfinite(blob_centroid(zero, pos)).all()
    assert torch.isfinite(silhouette_centroid(zero, pos)).all()
    nan_seed = blob_centroid(_ring_map(), torch.tensor([float("nan"), 1.0]))
    assert torch.isnan(nan_seed[0])
    assert torch.isnan(silhouette_centroid(_ring_map(), nan_seed)[0])
