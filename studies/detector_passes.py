"""Does a second pass with the anomaly inpainted rescue the detector on large objects?

A large object in view (the evaluation set's violet box, twice the training boxes'
size) corrupts the autoencoder's code: its reconstruction of the whole view
degrades, the error map is high everywhere, and the detection lands on the image's
edge (docs/results/detection/eval_set/). Here, per camera, the detector runs up to
P passes: after each, the fraction ``f`` of pixels with the largest error above the
background floor is replaced by that pass's reconstruction, and the next pass
encodes the image so inpainted; the last pass's error against the original image is
located as usual (the default detector's KDE seed and blob centre).
``maps.png`` shows, for each object's first placement, the left camera's frame and
its error map above the floor after each variant (white: the largest error of that
map), with crosses at the object's true position (green) and the detection (red).

    python studies/detector_passes.py --object-set eval \
        --variants 1:0 2:0.1 2:0.2 3:0.1 --out docs/results/detection/passes
    python studies/detector_passes.py --object-set eval --variants 1:0 \
        --occluders 0 0.5 --out docs/results/detection/denoising/maps

``--occluders`` runs every variant on each pair of autoencoders named (0: the
paper's; 0.5: the denoising ones of ``python -m fixrl.pretrain --occluders 0.5``).

Near fixation (the detection study's placements: q = oracle + U(-0.05, 0.05) rad per
joint, both cameras), per object and variant: the median error and the share of
impulses (error > ``fixrl.constants.DETECTION_IMPULSE_PX``). Writes ``study.json``,
``table.md`` and ``maps.png``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import torch
from tqdm import tqdm

from fixrl import keys
from fixrl.cli import parse
from fixrl.constants import DETECTION_IMPULSE_PX
from fixrl.envs import StereoHeadSim
from fixrl.evaluation.video import GREEN, RED, draw_cross
from fixrl.options import NON_EMPTY, NonNegativeInt, PositiveInt
from fixrl.pretrain import load_detector
from fixrl.transforms.anomaly import AnomalyDetection, channel_error
from fixrl.transforms.grayscale import small_views

NEAR_RAD = 0.05  # the detection study's near-fixation spread per joint


def parse_variant(text: str) -> tuple[int, float]:
    """'P:f' -> (passes P >= 1, inpainted fraction f in [0, 1))."""
    try:
        passes, fraction = text.split(":")
        out = int(passes), float(fraction)
    except ValueError:
        raise ValueError(
            f"a variant is 'passes:fraction', e.g. 2:0.1; got {text!r}"
        ) from None
    if out[0] < 1 or not 0 <= out[1] < 1 or (out[0] > 1 and out[1] == 0):
        raise ValueError(
            f"variant {text!r}: passes must be >= 1 and the fraction in [0, 1), "
            "above 0 when there is more than one pass"
        )
    return out


@torch.no_grad()
def error_after_passes(
    det: AnomalyDetection, images: torch.Tensor, q: torch.Tensor, passes: int, f: float
) -> torch.Tensor:
    """(C, K, S, S) images of both cameras -> (C, S, S) error above the floor after
    ``passes`` passes, the ``f`` most anomalous pixels inpainted between passes."""
    floors = det.background.floors(q)
    seen = images
    for p in range(passes):
        reconstruction = torch.stack(
            [ae(x) for ae, x in zip(det.autoencoders, seen, strict=True)]
        )
        error = (channel_error(images, reconstruction) - floors).clamp(min=0.0)
        if p == passes - 1:
            return error
        flat = error.reshape(error.shape[0], -1)
        k = max(1, int(round(f * flat.shape[1])))
        threshold = flat.topk(k, dim=1).values[:, -1, None, None]
        inpaint = (error >= threshold).unsqueeze(-3)
        seen = torch.where(inpaint, reconstruction, images)
    raise AssertionError("unreachable")


def _panel(error: torch.Tensor, truth, found, size: int) -> np.ndarray:
    """An (S, S) error map as a frame-sized gray RGB image, with the true position
    (green) and the detection (red), full-frame px."""
    e = error.numpy()
    e = (255 * e / max(float(e.max()), 1e-9)).astype(np.uint8)
    e = cv2.resize(e, (size, size), interpolation=cv2.INTER_NEAREST)
    panel = cv2.cvtColor(e, cv2.COLOR_GRAY2RGB)
    draw_cross(panel, truth, GREEN)
    draw_cross(panel, found, RED)
    return panel


@dataclasses.dataclass(frozen=True)
class Options:
    """The command line of ``studies/detector_passes.py``."""

    object_set: str = "eval"
    """Objects placed: 'train', 'test', 'eval', 'all' or an object-set JSON file."""
    variants: Annotated[tuple[str, ...], NON_EMPTY] = ("1:0", "2:0.1", "2:0.2", "3:0.1")
    """Detector variants as passes:fraction (1:0 is the default detector)."""
    occluders: Annotated[tuple[float, ...], NON_EMPTY] = (0.0,)
    """The autoencoders, by the share of occluded inputs they were pretrained with
    (0: the paper's; above 0: the denoising ones, ``fixrl.pretrain.occluders``);
    every variant runs on each."""
    placements: PositiveInt = 20
    """Near-fixation placements per object (x 2 cameras)."""
    seed: NonNegativeInt = 0
    """Seed of the placements."""
    out: Path = Path("docs/results/detection/passes")
    """Folder of study.json and table.md."""


def main() -> None:
    a = parse(Options, description=__doc__.splitlines()[0])
    torch.set_num_threads(1)
    sim = StereoHeadSim(a.object_set)
    detectors = {
        share: load_detector(
            sim.scene_hash(),
            detector_input="rgb",
            occluders=share,
            center="blob",
            floor=True,
        )
        for share in a.occluders
    }
    variants = {  # name -> (autoencoders, passes, fraction)
        v + (f" occluders {share:g}" if share else ""): (share, *parse_variant(v))
        for share in a.occluders
        for v in a.variants
    }
    rng = np.random.default_rng(a.seed)
    errors = {o.name: {v: [] for v in variants} for o in sim.objects}
    rows = []  # the figure: one row per object, its first placement
    for k, obj in enumerate(tqdm(sim.objects, desc="objects", unit="object")):
        for n in range(a.placements):
            sim.place_object(rng, k)
            sim.set_joints(sim.oracle_joints() + rng.uniform(-NEAR_RAD, NEAR_RAD, 3))
            left, right = sim.render()
            td = small_views(left, right, sim.joints)
            images = torch.stack([td[keys.COLOR_LEFT], td[keys.COLOR_RIGHT]])
            uv_l, uv_r, seen = sim.projections_px()
            truth = np.stack([uv_l, uv_r])
            row = [left.copy()]
            for name, (share, passes, f) in variants.items():
                det = detectors[share]
                error = error_after_passes(det, images, td[keys.JOINTS], passes, f)
                found = det.locate(error).numpy()
                row.append(_panel(error[0], truth[0], found[0], left.shape[0]))
                for c in np.flatnonzero(seen):
                    errors[obj.name][name].append(
                        float(np.linalg.norm(found[c] - truth[c]))
                    )
            if n == 0:
                draw_cross(row[0], truth[0], GREEN)
                rows.append(np.concatenate(row, axis=1))
    table = {
        obj: {
            v: {
                "median_px": float(np.median(e)),
                "impulse_rate": float(np.mean(np.asarray(e) > DETECTION_IMPULSE_PX)),
                "n": len(e),
            }
            for v, e in per.items()
        }
        for obj, per in errors.items()
    }
    a.out.mkdir(parents=True, exist_ok=True)
    config = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items()}
    (a.out / "study.json").write_text(
        json.dumps({"config": config, "objects": table}, indent=1) + "\n"
    )
    head = "| object | " + " | ".join(f"passes:fraction {v}" for v in variants)
    lines = [
        "Near fixation: median error (px) / impulses (> "
        f"{DETECTION_IMPULSE_PX:g} px), {a.placements} placements x 2 cameras.",
        "",
        head + " |",
        "|---" * (len(variants) + 1) + "|",
    ]
    for obj, per in table.items():
        cells = [
            f"{s['median_px']:.2f} / {s['impulse_rate']:.0%}" for s in per.values()
        ]
        lines.append(f"| {obj} | " + " | ".join(cells) + " |")
    (a.out / "table.md").write_text("\n".join(lines) + "\n")
    figure = np.concatenate(rows, axis=0)
    cv2.imwrite(str(a.out / "maps.png"), cv2.cvtColor(figure, cv2.COLOR_RGB2BGR))
    print("\n".join(lines))
    sim.close()


if __name__ == "__main__":
    main()
