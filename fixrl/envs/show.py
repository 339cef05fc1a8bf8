"""Look at the world: ``python -m fixrl.envs.show --out DIR``.

Writes PNGs of
- both camera views at s_0 and at the oracle fixation, with the image centre P_I
  (red cross) and the exact projection of the object (green cross), like paper
  Fig. 1 (one PNG per view plus ``fixation.png`` with all four and e_p, eq. 11);
- ``objects.png``: every object of the training and test sets on the table, with
  its name, like Fig. 7, and of the evaluation-only set (beyond the paper);
- ``scene.png``: the scene from ``overview_camera``, head geoms shown (the head's
  own cameras never draw them; ``--head false`` hides them here too).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")  # headless: files only
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fixrl.cli import parse
from fixrl.constants import FULL_IMAGE_SIZE
from fixrl.envs.objects import load_object_set  # noqa: E402
from fixrl.envs.scene import HEAD_GROUP, OBJECT_GROUP  # noqa: E402
from fixrl.envs.scene_variation import SCENE_FIELDS, SceneConfig  # noqa: E402
from fixrl.envs.simulator import HeadConfig, StereoHeadSim  # noqa: E402
from fixrl.options import NonNegativeInt  # noqa: E402

RED, GREEN = (255, 0, 0), (0, 255, 0)  # RGB
UPSCALE = 2  # 200 px views are small on screen; crosses are drawn after upscaling
OBJECT_VIEW = (240, 240)  # (width, height) of each close-up in objects.png
SCENE_VIEW = (640, 400)  # must fit <global offwidth/offheight> of the scene file


def _scene_option(show_head: bool) -> mujoco.MjvOption:
    option = mujoco.MjvOption()
    option.geomgroup[HEAD_GROUP] = int(show_head)
    option.geomgroup[OBJECT_GROUP] = 0  # parked objects stay hidden
    return option


def annotate(image: np.ndarray, uv_full: np.ndarray) -> np.ndarray:
    """Upscaled copy of a camera image with P_I (red) and the projection (green).

    ``uv_full`` is in the 200 x 200 frame, continuous pixel coordinates (geometry.py).
    """
    scale = UPSCALE * image.shape[1] / FULL_IMAGE_SIZE
    big = cv2.resize(
        image, None, fx=UPSCALE, fy=UPSCALE, interpolation=cv2.INTER_NEAREST
    )
    size = max(8, big.shape[0] // 12)
    centre = (big.shape[1] // 2, big.shape[0] // 2)
    cv2.drawMarker(big, centre, RED, cv2.MARKER_CROSS, size, 2)
    if np.all(np.isfinite(uv_full)):
        point = tuple(int(np.floor(c * scale)) for c in uv_full)  # the pixel holding it
        cv2.drawMarker(big, point, GREEN, cv2.MARKER_CROSS, size, 2)
    return big


def fixation_views(sim: StereoHeadSim, out: Path) -> list[Path]:
    """Fig. 1: both views at s_0 and at the oracle fixation, crosses drawn."""
    paths, panels = [], []
    for label, q in (
        ("s0", sim.config.initial_joints),
        ("oracle", sim.oracle_joints()),
    ):
        sim.set_joints(np.asarray(q, dtype=float))
        uv_l, uv_r, _ = sim.projections_px()
        e_p = sim.fixation_error_px()
        for side, image, uv in zip(
            ("left", "right"), sim.render(), (uv_l, uv_r), strict=True
        ):
            big = annotate(image, uv)
            path = out / f"{side}_{label}.png"
            cv2.imwrite(str(path), cv2.cvtColor(big, cv2.COLOR_RGB2BGR))
            paths.append(path)
            panels.append((f"{side}, {label}: e_p = {e_p:.2f} px", big))
    fig, axes = plt.subplots(2, 2, figsize=(7, 7.4))
    for ax, (title, big) in zip(axes.flat, panels, strict=True):
        ax.imshow(big)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.suptitle("red: image centre P_I; green: true projection (Fig. 1)")
    fig.tight_layout()
    paths.append(out / "fixation.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths


def object_overview(out: Path, seed: int, scene: SceneConfig | None = None) -> Path:
    """Fig. 7: each training and test object on the table, seen by a close camera,
    and the evaluation-only objects."""
    names = {"training set": "train", "test set": "test", "evaluation only": "eval"}
    sets = {label: load_object_set(name) for label, name in names.items()}
    rng = np.random.default_rng(seed)
    camera = mujoco.MjvCamera()
    camera.azimuth, camera.elevation = 90.0, -35.0  # from the head's side, looking down
    option = _scene_option(show_head=False)
    ncols = max(len(objects) for objects in sets.values())
    fig, axes = plt.subplots(
        len(sets), ncols, figsize=(1.6 * ncols, 2.0 * len(sets)), squeeze=False
    )
    for row, (label, objects) in enumerate(sets.items()):
        sim = StereoHeadSim(names[label], scene=scene)
        renderer = mujoco.Renderer(sim.model, OBJECT_VIEW[1], OBJECT_VIEW[0])
        for col in range(ncols):
            ax = axes[row, col]
            ax.axis("off")
            if col >= len(objects):
                continue
            sim.place_object(rng, col)
            camera.lookat[:] = sim.object_position
            camera.distance = 0.15 + 3.0 * sim.objects[col].footprint_radius
            renderer.update_scene(sim.data, camera, option)
            ax.imshow(renderer.render())
            ax.set_title(objects[col].name, fontsize=7)
        renderer.close()
        sim.close()
        axes[row, 0].text(
            -0.1,
            0.5,
            label,
            transform=axes[row, 0].transAxes,
            rotation=90,
            va="center",
            ha="right",
            fontsize=9,
        )
    fig.suptitle("Training and test sets (Fig. 7), evaluation-only set")
    fig.tight_layout()
    path = out / "objects.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def scene_overview(sim: StereoHeadSim, out: Path, show_head: bool) -> Path:
    """The whole scene from ``overview_camera`` (head geoms visible if asked)."""
    renderer = mujoco.Renderer(sim.model, SCENE_VIEW[1], SCENE_VIEW[0])
    sim.set_joints(np.asarray(sim.config.initial_joints, dtype=float))
    renderer.update_scene(sim.data, "overview_camera", _scene_option(show_head))
    image = renderer.render()
    renderer.close()
    path = out / "scene.png"
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return path


@dataclass(frozen=True)
class ShowOptions(SceneConfig):
    """The command line of ``python -m fixrl.envs.show``: the views, and the scene
    (``SceneConfig``'s options; the defaults are the paper's scene)."""

    out: Path = Path("runs/show")
    """Folder for the PNGs (created)."""
    object_set: str = "train"
    """Object set of the fixation views: "train", "test", "eval", "all" or a JSON
    file."""
    seed: NonNegativeInt = 0
    """Seed of the placement."""
    head: bool = True
    """Draw the head's geoms in scene.png."""


def parse_args(argv: list[str] | None = None) -> ShowOptions:
    return parse(
        ShowOptions,
        argv,
        prog="python -m fixrl.envs.show",
        description=__doc__.split("\n\n")[0],
    )


def main(argv: list[str] | None = None) -> list[Path]:
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    scene = SceneConfig(**{name: getattr(args, name) for name in SCENE_FIELDS})
    sim = StereoHeadSim(args.object_set, HeadConfig(), scene=scene)
    sim.place_object(np.random.default_rng(args.seed))
    paths = fixation_views(sim, args.out)
    paths.append(scene_overview(sim, args.out, args.head))
    sim.close()
    paths.append(object_overview(args.out, args.seed, scene))
    for path in paths:
        print(path)
    return paths


if __name__ == "__main__":
    main()
