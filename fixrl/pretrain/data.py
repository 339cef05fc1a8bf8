"""The autoencoders' pretraining databases D^left, D^right (SII-C1a).

For each camera, a regular grid of configurations between the joint limits, rendered
on the empty table and converted to 50 x 50 gray (or colour, ``detector_input="rgb"``)
by ``fixrl.transforms.grayscale.to_small``, the function ``DownsampleGray`` uses. A
camera's image depends only on its own pan and the shared tilt, so the grid is per
camera over (its pan, tilt): a grid over all three joints would repeat each view.
One render serves both cameras: q = (pan_left[i], pan_right[i], tilt[j]) keeps each
camera's own grid point.

Databases are cached as uint8 ``.npy`` files under ``cache_dir()/data/<key>/``, with
``<key>`` a hash of the scene (``StereoHeadSim.scene_hash()``), the grid and the gray
size, so a changed scene never reuses stale images. ``GridSpec.scene`` (beyond the
paper) renders another scene's empty table (its distractors included); the paper's
scene keeps the keys it always had.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.envs import HeadConfig, StereoHeadSim
from fixrl.envs.scene_variation import SceneConfig, as_scene
from fixrl.transforms.grayscale import (
    CHANNELS,
    GRAY_SIZE,
    check_detector_input,
    to_small,
)

CAMERAS = ("left", "right")
GRID = 100  # 100 x 100 = 10,000 images per camera, the paper's database size


def cache_dir(path: str | os.PathLike | None = None) -> Path:
    """The fixrl cache: ``path``, else ``$FIXRL_CACHE``, else ``~/.cache/fixrl``."""
    if path is not None:
        return Path(path).expanduser()
    return Path(os.environ.get("FIXRL_CACHE", "~/.cache/fixrl")).expanduser()


@dataclass(frozen=True)
class GridSpec:
    """A per-camera grid over (pan, tilt) and the image sizes it is rendered at."""

    n_pan: int = GRID
    """Grid points over each camera's pan range."""
    n_tilt: int = GRID
    """Grid points over the tilt range."""
    image_size: int = FULL_IMAGE_SIZE
    """Side of the rendered RGB images (200 in the paper)."""
    gray_size: int = GRAY_SIZE
    """Side of the stored small images (50 in the paper), gray or colour."""
    detector_input: str = "gray"
    """What the detector reads: 'gray' (the paper's) or 'rgb' (colour, 3 channels)."""
    scene: SceneConfig | None = None
    """The scene rendered (``SceneConfig`` or a dict of its fields, as a checkpoint
    stores it); None: the paper's."""

    def __post_init__(self) -> None:
        if self.n_pan < 1 or self.n_tilt < 1:
            raise ValueError(f"grid must be >= 1 x 1, got {self.n_pan} x {self.n_tilt}")
        check_detector_input(self.detector_input)
        scene = as_scene(self.scene)
        # the paper's scene is None, so that its databases and checkpoints are the
        # ones written before scenes could vary
        object.__setattr__(
            self, "scene", None if scene and scene.is_default() else scene
        )


def database_key(scene_hash: str, spec: GridSpec) -> str:
    """Cache key of a database: hash of the scene and of the grid settings (gray
    databases keep the key they had before colour existed; the scene is in
    ``scene_hash``)."""
    fields = asdict(spec)
    del fields["scene"]
    if fields["detector_input"] == "gray":
        del fields["detector_input"]
    text = json.dumps({"scene": scene_hash, **fields}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def grid_joints(sim: StereoHeadSim, spec: GridSpec) -> np.ndarray:
    """(n_pan * n_tilt, 3) configurations q = (pan_l[i], pan_r[i], tilt[j])."""
    low, high = sim.joint_low, sim.joint_high
    pan_l = np.linspace(low[0], high[0], spec.n_pan)
    pan_r = np.linspace(low[1], high[1], spec.n_pan)
    tilt = np.linspace(low[2], high[2], spec.n_tilt)
    i, j = np.meshgrid(np.arange(spec.n_pan), np.arange(spec.n_tilt), indexing="ij")
    return np.stack([pan_l[i.ravel()], pan_r[i.ravel()], tilt[j.ravel()]], axis=1)


def render_database(
    sim: StereoHeadSim, spec: GridSpec, progress: bool = True
) -> dict[str, np.ndarray]:
    """Render the grid on an empty-table ``sim``: {"left"|"right": uint8 (N, C, S, S)}
    (C = 1 gray, 3 rgb)."""
    q_all = grid_joints(sim, spec)
    shape = (len(q_all), CHANNELS[spec.detector_input], spec.gray_size, spec.gray_size)
    out = {c: np.empty(shape, np.uint8) for c in CAMERAS}
    for n, q in enumerate(
        tqdm(q_all, desc="render empty table", disable=not progress, unit="view")
    ):
        sim.set_joints(q)
        for camera, image in zip(CAMERAS, sim.render(), strict=True):
            out[camera][n] = to_small(image, spec.gray_size, spec.detector_input)
    out["joints"] = q_all.astype(np.float32)
    return out


def _empty_table(spec: GridSpec) -> StereoHeadSim:
    """The simulator of the empty table ``spec`` renders (its scene, its image size)."""
    return StereoHeadSim(
        "train",
        HeadConfig(image_size=spec.image_size),
        empty_table=True,
        scene=spec.scene,
    )


def empty_scene_hash(spec: GridSpec) -> str:
    """The hash of the empty table ``spec`` renders (``StereoHeadSim.scene_hash()``),
    which names its databases and autoencoders; renders nothing."""
    sim = _empty_table(spec)
    try:
        return sim.scene_hash()
    finally:
        sim.close()


def load_or_build_database(
    spec: GridSpec | None = None,
    *,
    cache: str | os.PathLike | None = None,
    progress: bool = True,
) -> tuple[dict[str, np.ndarray], str]:
    """The databases of ``spec`` from the cache, rendered and stored first if missing.

    Returns ({"left", "right": uint8 (N, C, S, S), "joints": (N, 3)}, scene_hash).
    """
    spec = spec or GridSpec()
    sim = _empty_table(spec)
    try:
        scene = sim.scene_hash()
        folder = cache_dir(cache) / "data" / database_key(scene, spec)
        names = (*CAMERAS, "joints")
        if not all((folder / f"{n}.npy").is_file() for n in names):
            data = render_database(sim, spec, progress)
            folder.mkdir(parents=True, exist_ok=True)
            for name in names:
                np.save(folder / f"{name}.npy", data[name])
            meta = {"scene_hash": scene, **asdict(spec)}
            (folder / "meta.json").write_text(json.dumps(meta, indent=2))
        data = {n: np.load(folder / f"{n}.npy") for n in names}
        for camera in CAMERAS:  # gray caches of earlier releases: (N, S, S)
            if data[camera].ndim == 3:
                data[camera] = data[camera][:, None]
        return data, scene
    finally:
        sim.close()
